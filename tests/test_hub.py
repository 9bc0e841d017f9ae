"""A built folder as Hugging Face users meet it: every config loads offline, batches with a
DataLoader, and its card is one the Hub accepts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vgpi.formats import hf

HUB_TASKS = {"zero-shot-object-detection", "object-detection"}


def _configs(folder: Path) -> dict[str, dict[str, int]]:
    return hf.read_manifest(folder)["configs"]


@pytest.mark.parametrize("which", ["sim_built", "built"])
def test_every_config_loads_through_datasets(
    which: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    import datasets

    folder = request.getfixturevalue(which)
    configs = _configs(folder)
    assert "test-h" in configs
    for config, splits in configs.items():
        ds = datasets.load_dataset(str(folder), config, cache_dir=str(tmp_path / config))
        assert {s: len(ds[s]) for s in ds} == splits, config


def test_instruction_configs_batch_with_the_default_collate(
    sim_built: Path, tmp_path: Path
) -> None:
    import datasets
    import torch
    from torch.utils.data import DataLoader

    for config in _configs(sim_built):
        if config == hf.SCENES:
            continue
        ds = datasets.load_dataset(str(sim_built), config, cache_dir=str(tmp_path / config))
        split = next(iter(ds.values())).with_format("torch")
        batch = next(iter(DataLoader(split, batch_size=4)))
        assert batch["box"].shape == (4, 4), config
        assert batch["reference_box"].shape == (4, 4), config
        if "image" in batch:
            assert batch["image"].shape[0] == 4 and batch["image"].dtype == torch.uint8


def test_scenes_batch_with_the_shipped_collate(sim_built: Path, tmp_path: Path) -> None:
    import datasets
    from torch.utils.data import DataLoader

    from vgpi.formats.collate import collate_scenes

    ds = datasets.load_dataset(str(sim_built), "scenes", split="env1", cache_dir=str(tmp_path))
    batch = next(iter(DataLoader(ds.with_format("torch"), batch_size=3, collate_fn=collate_scenes)))
    assert batch["width"].tolist() == [372, 372, 372]
    assert len(batch["detections"]) == 3 and batch["intrinsics"].shape == (3, 9)
    sizes = {len(d["labels"]) for d in batch["detections"]}
    assert sizes and all(n > 0 for n in sizes)


def test_card_is_one_the_hub_accepts(sim_built: Path) -> None:
    """The Hub's own validator needs the network; this checks what it checks offline: the YAML
    parses with huggingface_hub, the required metadata is there with values from the Hub's lists."""
    from huggingface_hub import DatasetCard

    card = DatasetCard.load(sim_built / "README.md")
    d = card.data.to_dict()
    assert d["license"] == "mit" and d["language"] == ["en"] and d["pretty_name"]
    assert set(d["task_categories"]) <= HUB_TASKS
    assert d["size_categories"][0] in {"n<1K", "1K<n<10K", "10K<n<100K", "100K<n<1M"}
    infos = {i["config_name"]: i for i in d["dataset_info"]}
    for config, splits in _configs(sim_built).items():
        for s in infos[config]["splits"]:
            assert s["num_bytes"] > 0 and s["num_examples"] == splits[s["name"]]
    assert "@inproceedings{kim2023gvcci" in card.text
    assert all(f"`{c}`:" in card.text for c in _configs(sim_built))


def test_validate_compares_the_card_with_the_shards(sim_built: Path, tmp_path: Path) -> None:
    import shutil

    from vgpi.validate import validate_folder

    bad = tmp_path / "bad"
    shutil.copytree(sim_built, bad)
    text = (bad / "README.md").read_text()
    # give val the train features, the defect a user hit: load_dataset("val") failed
    import yaml

    head, _, body = text[4:].partition("\n---\n")
    meta = yaml.safe_load(head)
    by_name = {i["config_name"]: i for i in meta["dataset_info"]}
    by_name["val"]["features"] = by_name["train-env1"]["features"]
    (bad / "README.md").write_text("---\n" + yaml.safe_dump(meta, sort_keys=False) + "---\n" + body)
    problems = [str(p) for p in validate_folder(bad)]
    assert any("schema differs from the card's features for config 'val'" in p for p in problems)
    (bad / "test-h" / "test-00001-of-00001.parquet").write_bytes(b"x")
    assert any("load_dataset would read it" in str(p) for p in validate_folder(bad))
    m = json.loads((bad / "manifest.json").read_text())
    m["fingerprint"] = "0" * 64
    (bad / "manifest.json").write_text(json.dumps(m))
    assert any("fingerprint" in str(p) for p in validate_folder(bad))


def test_column_constants_match_the_features() -> None:
    assert tuple(hf.features("train")) == hf.INSTRUCTION_COLUMNS
    assert tuple(hf.features("scenes")) == hf.SCENE_COLUMNS
