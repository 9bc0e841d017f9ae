"""Read an official VGPI release folder (flat, or the official README's data/train + data/test
layout) into the shared data model: the inputs a build writes."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from vgpi.errors import Problem, ValidationError, VgpiError, raise_or_collect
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


# where the official README puts the release (data/train/ENV1_train/, data/test/Test-H.tsv, ...),
# and the flat layout (everything in one folder), in the order they are searched
SEARCH_DIRS = ("", "test", "train", "data/test", "data/train", "data")


def locate(source: Path, name: str, problems: list[Problem] | None) -> Path | None:
    """The release file or folder `name` in `source` or one of the official sub-folders; None
    when absent. A link that leaves `source` or points nowhere is a problem, never followed."""
    for sub in SEARCH_DIRS:
        path = source / sub / name
        if path.is_symlink() and not path.exists():
            raise_or_collect(Problem(str(path), None, "a link that points nowhere"), problems)
            return None
        if not path.exists():
            continue
        try:
            inside = path.resolve().is_relative_to(source.resolve())
        except (OSError, RuntimeError):
            inside = False
        if not inside:
            raise_or_collect(
                Problem(str(path), None, "a link that leaves the source folder; refused"), problems
            )
            return None
        return path
    return None


def read_official_source(
    source: str | Path,
    problems: list[Problem] | None = None,
    log: Callable[[str], None] | None = None,
) -> BuildInputs:
    """Read an official release folder into scenes and instruction configs: the flat layout or
    the official README's data/train + data/test layout (see DESIGN.md)."""
    source = Path(source)
    if not source.is_dir():
        raise VgpiError(f"{source}: not a folder")
    scenes: dict[str, Scene] = {}
    configs: dict[str, InstructionTable] = {}
    used: list[Path] = []
    found: list[str] = []

    def add_scenes(new: list[Scene]) -> None:
        for s in new:
            scenes.setdefault(s.image_id, s)

    def seen(path: Path) -> None:
        found.append(str(path.relative_to(source)))

    for folder, (subset, env) in TRAIN_FOLDERS.items():
        where = locate(source, folder, problems)
        if where is not None and where.is_dir():
            seen(where)
            got = read_image_folder(where, subset, env, problems)
            add_scenes(got)
            used += [Path(s.image_path) for s in got if s.image_path]
    for fname, (config, env) in OFFICIAL_TSV.items():
        where = locate(source, fname, problems)
        if where is not None:
            seen(where)
            table, got = read_refexp_tsv(where, config, env, problems)
            configs[config] = table
            add_scenes(got)
            used.append(where)
    for fname, (config, subset, folder, env, generator) in OFFICIAL_LISTS.items():
        where = locate(source, fname, problems)
        if where is None:
            continue
        seen(where)
        image_dir = locate(source, folder, problems) or where.parent / folder
        table, got = read_sample_list(where, image_dir, subset, env, generator, problems)
        if len(table) == 0:
            raise_or_collect(Problem(str(where), None, "no usable records"), problems)
            continue
        configs[config] = table
        add_scenes(got)
        used.append(where)
        used += [Path(s.image_path) for s in got if s.image_path and config == "test-e"]
    if not configs and not scenes:
        if problems:
            raise ValidationError(problems)
        raise VgpiError(
            f"{source}: no VGPI release files found (expected Test-H.tsv, Test-R.tsv, Test-E.pth, "
            "ENV1_generated_samples.pth, ENV1_train/, ..., in the folder or in data/test/ and "
            "data/train/ as the official README arranges them)"
        )
    vocab_files = sorted(p for p in source.rglob("attributes_vocab.txt") if p.is_file())
    vocab = read_attribute_vocab(vocab_files[0]) if vocab_files else None
    used += vocab_files[:1]
    for det_file in sorted(source.rglob("*detection_results*.pth")):
        subset = next(
            (v for k, v in DETECTION_PREFIXES.items() if det_file.name.startswith(k)), None
        )
        if subset is None or locate(det_file.parent, det_file.name, problems) is None:
            continue
        seen(det_file)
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
    for image_id, s in scenes.items():  # attribute detections reach the models' detections
        if s.attribute_detections is not None and len(s.detections):
            scenes[image_id] = dataclasses.replace(
                s, detections=s.detections.with_attributes_from(s.attribute_detections)
            )
    if log is not None:
        log(f"found {len(found)}: " + ", ".join(found))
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
