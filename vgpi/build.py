"""Build a versioned dataset folder from an official VGPI release (or, later, VGPI-Sim).

A build reads everything, writes into a temporary folder beside the target, validates that
folder, and only then renames it into place; on any error nothing is left behind.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from vgpi import __version__
from vgpi.errors import Problem, ValidationError, VgpiError
from vgpi.formats import hf
from vgpi.formats.official import (
    read_attribute_vocab,
    read_detections,
    read_image_folder,
    read_refexp_tsv,
    read_sample_list,
)
from vgpi.model import InstructionTable, Scene

DATASET_VERSION = "1.0.0"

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


def generated_train_configs(
    scenes: list[Scene], existing: dict[str, InstructionTable] | None = None
) -> tuple[dict[str, InstructionTable], dict[str, str]]:
    """`train-env1` / `train-env2`: every registered generator run over each environment's train
    scenes (from their detections), after any instructions the source already had."""
    from vgpi.generators.preprocess import SceneInput
    from vgpi.generators.registry import generator_names, get_generator

    existing = existing or {}
    configs: dict[str, InstructionTable] = {}
    versions: dict[str, str] = {}
    for env in ("env1", "env2"):
        config = f"train-{env}"
        inputs = [
            SceneInput(s.image_id, s.width, s.height, s.detections, s.attribute_detections)
            for s in scenes
            if s.subset == f"{env}-train" and len(s.detections)
        ]
        tables = [existing[config]] if config in existing else []
        for name in generator_names() if inputs else []:
            gen = get_generator(name)
            tables.append(gen.generate(inputs).with_uid_prefix(f"{config}/{name}/"))
            versions[name] = gen.version
        if tables:
            configs[config] = InstructionTable.concat(tables)
    return configs, versions


def card_body(name: str) -> str:
    """The dataset card text (below the YAML header) from the `cards/` templates."""
    from importlib.resources import files

    return files("vgpi.cards").joinpath(f"{name}.md").read_text(encoding="utf-8")


def _scene_environment_splits(scenes: list[Scene]) -> dict[str, list[Scene]]:
    out: dict[str, list[Scene]] = {}
    for s in scenes:
        out.setdefault(s.environment, []).append(s)
    return dict(sorted(out.items()))


def write_dataset(inputs: BuildInputs, out: str | Path, version: str = DATASET_VERSION) -> Path:
    """Write, validate and atomically move a dataset folder into place; return its path."""
    from tqdm.auto import tqdm

    from vgpi.validate import validate_folder

    out = Path(out)
    if out.exists() and not (out / hf.MANIFEST).is_file() and any(out.iterdir()):
        raise VgpiError(f"{out}: exists and is not a vgpi dataset folder; choose another --out")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        scenes_by_id = {s.image_id: s for s in inputs.scenes}
        tables: dict[tuple[str, str], object] = {}
        for env, group in _scene_environment_splits(inputs.scenes).items():
            tables[(hf.SCENES, env)] = group
        for config, table in inputs.configs.items():
            tables[(config, hf.split_name(config))] = table
        shards: dict[str, dict[str, int]] = {}
        files: dict[str, dict] = {}
        for (config, split), payload in tqdm(tables.items(), desc="writing shards", unit="shard"):
            if config == hf.SCENES:
                arrow = hf.scene_arrow(payload)  # type: ignore[arg-type]
            else:
                embed = (
                    scenes_by_id if config in hf.TEST_CONFIGS or config == hf.VAL_CONFIG else None
                )
                arrow = hf.instruction_arrow(payload, embed)  # type: ignore[arg-type]
            rel = hf.shard_path(config, split)
            hf.write_parquet(arrow, tmp / rel)
            shards.setdefault(config, {})[split] = arrow.num_rows
            files[rel] = {"sha256": hf.sha256_file(tmp / rel), "rows": arrow.num_rows}
        manifest = {
            "name": inputs.name,
            "dataset_version": version,
            "vgpi_version": __version__,
            "seed": inputs.seed,
            "source": {"kind": inputs.source_kind, "files": inputs.source_files},
            "generators": inputs.generators,
            "configs": shards,
            "files": files,
            "fingerprint": _fingerprint(files),
        }
        (tmp / hf.MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        hf.write_card(tmp, shards, f"{inputs.name} {version}", inputs.card_body)
        problems = validate_folder(tmp)
        if problems:
            raise ValidationError(problems)
        _swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _fingerprint(files: dict[str, dict]) -> str:
    import hashlib

    h = hashlib.sha256()
    for rel in sorted(files):
        h.update(f"{rel}:{files[rel]['sha256']}\n".encode())
    return h.hexdigest()


def _swap_into_place(tmp: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def build_official(
    source: str | Path, out: str | Path | None = None, version: str = DATASET_VERSION
) -> Path:
    """`vgpi build --source DIR`: read, report every problem of the source, write and validate."""
    problems: list[Problem] = []
    inputs = read_official_source(source, problems)
    if problems:
        raise ValidationError(problems)
    target = Path(out) if out is not None else default_home() / f"vgpi-{version}"
    return write_dataset(inputs, target, version)
