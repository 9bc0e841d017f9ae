"""Build a versioned dataset folder from an official VGPI release (or VGPI-Sim).

A build reads everything, writes into a temporary folder beside the target, validates that
folder, and only then renames it into place; on any error nothing is left behind.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

from vgpi import __version__
from vgpi.errors import Problem, ValidationError, VgpiError
from vgpi.formats import hf
from vgpi.model import InstructionTable, Scene
from vgpi.source import BuildInputs, card_body, default_home, read_official_source

__all__ = ["BuildInputs", "build_official", "card_body", "read_official_source", "write_dataset"]

DATASET_VERSION = "1.0.0"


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
        for name in generator_names(in_build=True) if inputs else []:
            gen = get_generator(name)
            tables.append(gen.generate(inputs).with_uid_prefix(f"{config}/{name}/"))
            versions[name] = gen.version
        if tables:
            configs[config] = InstructionTable.concat(tables)
    return configs, versions


def _scene_environment_splits(scenes: list[Scene]) -> dict[str, list[Scene]]:
    out: dict[str, list[Scene]] = {}
    for s in scenes:
        out.setdefault(s.environment, []).append(s)
    return dict(sorted(out.items()))


def write_dataset(
    inputs: BuildInputs, out: str | Path, version: str = DATASET_VERSION, overwrite: bool = False
) -> Path:
    """Write, validate and atomically move a dataset folder into place; return its path.

    `overwrite`: `out` may hold files vgpi did not write; they are kept (vgpi's files go in
    beside them), and a build that would replace one of them is refused."""
    from tqdm.auto import tqdm

    from vgpi.validate import validate_folder

    out = Path(out)
    foreign = check_target(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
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
                embed = scenes_by_id if hf.config_kind(config) == "test" else None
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
            "fingerprint": hf.fingerprint(files),
        }
        # VGPI-Sim is made by vgpi (MIT); the official release names no license
        license_id = "mit" if inputs.source_kind == "sim" else "other"
        hf.write_card(tmp, shards, f"{inputs.name} {version}", inputs.card_body, license_id)
        manifest["card_sha256"] = hf.sha256_file(tmp / "README.md")
        (tmp / hf.MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        problems = validate_folder(tmp)
        if problems:
            raise ValidationError([_from_temporary(p, tmp, out, inputs) for p in problems])
        if foreign:
            _merge_into_place(tmp, out, foreign)
        else:
            _swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _from_temporary(problem: Problem, tmp: Path, out: Path, inputs: BuildInputs) -> Problem:
    """A problem found in the temporary folder, named by its source file where there is one
    (a corrupt image is the user's file, not a shard they will never see)."""
    import re

    m = re.search(r"\((.+)\)$", str(problem.record or ""))
    if m:
        scene = next((s for s in inputs.scenes if s.image_id == m.group(1)), None)
        if scene is not None and scene.image_path:
            return Problem(scene.image_path, None, problem.message)
    return Problem(problem.file.replace(str(tmp), str(out)), problem.record, problem.message)


VGPI_TOP_LEVEL = {hf.MANIFEST, "README.md"}


def check_target(out: Path, overwrite: bool = False) -> list[str]:
    """Refuse an --out that is a file or a link, or a folder holding files vgpi did not write
    (a build replaces its folder whole, so it never deletes anything of the user's); with
    `overwrite`, return those files instead (they are kept beside the build)."""
    if out.is_symlink():
        raise VgpiError(f"{out}: is a symbolic link; give the real folder as --out")
    if out.exists() and not out.is_dir():
        raise VgpiError(f"{out}: exists and is not a folder; choose another --out")
    if not out.is_dir() or not any(out.iterdir()):
        return []
    listed: set[str] = set()
    if (out / hf.MANIFEST).is_file():
        try:
            listed = set(hf.read_manifest(out).get("files", {})) | VGPI_TOP_LEVEL
        except VgpiError:
            if not overwrite:
                raise VgpiError(
                    f"{out}: its manifest is unreadable; remove the folder or choose another --out"
                ) from None
    elif not overwrite:
        raise VgpiError(
            f"{out}: exists and is not a vgpi dataset folder; choose another --out "
            "(or --overwrite to write the build beside its files)"
        )
    foreign = []
    for p in sorted(out.rglob("*")):
        if p.is_dir() and not p.is_symlink():
            continue
        rel = p.relative_to(out).as_posix()
        if rel not in listed:
            foreign.append(rel)
    if foreign and not overwrite:
        raise VgpiError(
            f"{out}: holds {foreign[0]}, which vgpi did not write; remove it, choose another "
            "--out, or --overwrite to keep it beside the build"
        )
    return foreign


def _merge_into_place(tmp: Path, out: Path, foreign: list[str]) -> None:
    """Move the build's files into `out` beside the user's own, which stay untouched."""
    new = sorted(p.relative_to(tmp).as_posix() for p in tmp.rglob("*") if p.is_file())
    clash = sorted(set(new) & set(foreign))
    if clash:
        raise VgpiError(f"{out}: {clash[0]} is not vgpi's and the build would replace it; refused")
    for rel in new:
        target = out / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / rel, target)
    shutil.rmtree(tmp, ignore_errors=True)


def remove_stale_temporaries(out: Path) -> None:
    """Remove `.OUT.tmp-PID` / `.OUT.old-PID` folders left by builds that were killed."""
    import re

    pattern = re.compile(rf"^\.{re.escape(out.name)}\.(tmp|old)-(\d+)$")
    for p in out.parent.iterdir() if out.parent.is_dir() else []:
        m = pattern.match(p.name)
        if m and p.is_dir() and not p.is_symlink() and not _alive(int(m.group(2))):
            shutil.rmtree(p, ignore_errors=True)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _swap_into_place(tmp: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def build_official(
    source: str | Path,
    out: str | Path | None = None,
    version: str = DATASET_VERSION,
    log: Callable[[str], None] | None = None,
    overwrite: bool = False,
) -> Path:
    """`vgpi build --source DIR`: read, report every problem of the source, write and validate."""
    problems: list[Problem] = []
    inputs = read_official_source(source, problems, log)
    if problems:
        raise ValidationError(problems)
    target = Path(out) if out is not None else default_home() / f"vgpi-{version}"
    return write_dataset(inputs, target, version, overwrite)
