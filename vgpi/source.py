"""Read an official VGPI release folder (flat, or the official README's data/train + data/test
layout) into the shared data model: the inputs a build writes."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

from vgpi.errors import Problem, VgpiError
from vgpi.formats import hf
from vgpi.formats.official import (
    read_attribute_vocab,
    read_detections,
    read_image_folder,
    read_refexp_tsv,
    read_sample_list,
)
from vgpi.model import InstructionTable, Scene

# official file name -> (config, subset, environment)
OFFICIAL_TSV = {"Test-H.tsv": ("test-h", "env1"), "Test-R.tsv": ("test-r", "env1")}
OFFICIAL_LISTS = {
    "Test-E.pth": ("test-e", "test-e", "Test-E", "env2", "human"),
    "ENV1_generated_samples.pth": (
        "train-env1",
        "env1-train",
        "ENV1_train",
        "env1",
        "gvcci-official",
    ),
    "ENV2_generated_samples.pth": (
        "train-env2",
        "env2-train",
        "ENV2_train",
        "env2",
        "gvcci-official",
    ),
}
TRAIN_FOLDERS = {"ENV1_train": ("env1-train", "env1"), "ENV2_train": ("env2-train", "env2")}
DETECTION_PREFIXES = {
    "ENV1_train": "env1-train",
    "ENV2_train": "env2-train",
    "Test-E": "test-e",
    "Test-H": "test-h",
    "Test-R": "test-r",
}


@dataclass
class BuildInputs:
    """Everything a dataset folder is written from."""

    name: str
    scenes: list[Scene]
    configs: dict[str, InstructionTable]
    source_kind: str
    source_files: dict[str, str] = field(default_factory=dict)
    generators: dict[str, str] = field(default_factory=dict)
    seed: int = 0
    card_body: str = ""


def default_home() -> Path:
    """Where builds go by default: $VGPI_HOME, else ./vgpi-data."""
    return Path(os.environ.get("VGPI_HOME", "vgpi-data"))


def read_official_source(source: str | Path, problems: list[Problem] | None = None) -> BuildInputs:
    """Read an official release folder into scenes and instruction configs (see DESIGN.md layout)."""
    source = Path(source)
    if not source.is_dir():
        raise VgpiError(f"{source}: not a folder")
    scenes: dict[str, Scene] = {}
    configs: dict[str, InstructionTable] = {}
    used: list[Path] = []

    def add_scenes(new: list[Scene]) -> None:
        for s in new:
            scenes.setdefault(s.image_id, s)

    for folder, (subset, env) in TRAIN_FOLDERS.items():
        if (source / folder).is_dir():
            found = read_image_folder(source / folder, subset, env, problems)
            add_scenes(found)
            used += [Path(s.image_path) for s in found if s.image_path]
    for fname, (config, env) in OFFICIAL_TSV.items():
        if (source / fname).is_file():
            table, found = read_refexp_tsv(source / fname, config, env, problems)
            configs[config] = table
            add_scenes(found)
            used.append(source / fname)
    for fname, (config, subset, folder, env, generator) in OFFICIAL_LISTS.items():
        if (source / fname).is_file():
            table, found = read_sample_list(
                source / fname, source / folder, subset, env, generator, problems
            )
            configs[config] = table
            add_scenes(found)
            used.append(source / fname)
            used += [Path(s.image_path) for s in found if s.image_path and config == "test-e"]
    if not configs and not scenes:
        raise VgpiError(
            f"{source}: no VGPI release files found (expected Test-H.tsv, Test-R.tsv, Test-E.pth, "
            "ENV1_generated_samples.pth, ENV1_train/, ...)"
        )
    vocab_files = sorted(source.rglob("attributes_vocab.txt"))
    vocab = read_attribute_vocab(vocab_files[0]) if vocab_files else None
    used += vocab_files[:1]
    for det_file in sorted(source.rglob("*detection_results*.pth")):
        subset = next(
            (v for k, v in DETECTION_PREFIXES.items() if det_file.name.startswith(k)), None
        )
        if subset is None:
            continue
        dets = read_detections(det_file, vocab, problems)
        used.append(det_file)
        attr = "attr" in det_file.name
        for file_name, d in dets.items():
            image_id = f"{subset}/{Path(file_name).stem}"
            if image_id in scenes:
                s = scenes[image_id]
                scenes[image_id] = dataclasses.replace(
                    s, **({"attribute_detections": d} if attr else {"detections": d})
                )
    return BuildInputs(
        name="vgpi",
        scenes=sorted(scenes.values(), key=lambda s: s.image_id),
        configs=configs,
        source_kind="official",
        source_files={str(p.relative_to(source)): hf.sha256_file(p) for p in sorted(set(used))},
        generators={"gvcci-official": "release"}
        if any(c.startswith("train") for c in configs)
        else {},
        card_body=card_body("vgpi"),
    )


def card_body(name: str) -> str:
    """The dataset card text (below the YAML header) from the `cards/` templates."""
    from importlib.resources import files

    return files("vgpi.cards").joinpath(f"{name}.md").read_text(encoding="utf-8")
