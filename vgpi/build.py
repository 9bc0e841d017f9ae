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

import numpy as np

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


class SceneShards:
    """The `scenes` config written as scenes arrive (one shard an environment, environments in
    order), so a build's memory does not grow with its pixels: `add` returns the scene without
    them (a test scene's image, which its test config embeds, waits in a file in the build's
    temporary folder)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.spill = tmp / ".spill"
        self.rows: dict[str, int] = {}
        self._env: str | None = None
        self._writer: hf.ShardWriter | None = None
        self._spilled = 0

    def add(self, scene: Scene, row=None) -> Scene:
        """Write one scene (`row`: its `hf.scene_arrow` row when a worker already encoded it)."""
        import dataclasses

        if scene.environment != self._env:
            if scene.environment in self.rows or (
                self._env is not None and scene.environment < self._env
            ):
                raise VgpiError(
                    f"scene {scene.image_id}: environment {scene.environment} arrived out of order"
                )
            self._close_env()
            self._env = scene.environment
            self._writer = hf.ShardWriter(
                self.tmp / hf.shard_path(hf.SCENES, scene.environment),
                hf.features("scenes").arrow_schema,
            )
        row = row if row is not None else hf.scene_arrow([scene])
        self._writer.write(row)  # type: ignore[union-attr]
        light = dataclasses.replace(scene, image=None, depth=None, instance_map=None)
        if "train" not in scene.subset and scene.image_path is None:
            self.spill.mkdir(parents=True, exist_ok=True)
            self._spilled += 1
            path = self.spill / f"{self._spilled}.png"
            path.write_bytes(row.column("image")[0]["bytes"].as_py())
            light = dataclasses.replace(light, image_path=str(path))
        return light

    def _close_env(self) -> None:
        if self._writer is not None and self._env is not None:
            self.rows[self._env] = self._writer.close()
            self._writer = None

    def close(self) -> dict[str, int]:
        """Finish the last shard; the rows of each environment's shard."""
        self._close_env()
        return self.rows


Inputs = BuildInputs | Callable[[SceneShards], BuildInputs]


def write_dataset(
    inputs: Inputs, out: str | Path, version: str = DATASET_VERSION, overwrite: bool = False
) -> Path:
    """Write, validate and atomically move a dataset folder into place; return its path.

    `inputs`: everything at once, or a function that renders its scenes into the given
    `SceneShards` as they come (VGPI-Sim) and returns the rest.
    `overwrite`: `out` may hold files vgpi did not write; they are kept (vgpi's files go in
    beside them), and a build that would replace one of them is refused."""
    import dataclasses

    from tqdm.auto import tqdm

    from vgpi.validate import validate_folder

    out = Path(out)
    foreign = check_target(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        scene_shards = SceneShards(tmp)
        if callable(inputs):
            inputs = inputs(scene_shards)
        else:
            groups = _scene_environment_splits(inputs.scenes).values()
            light = [scene_shards.add(s) for group in groups for s in group]
            inputs = dataclasses.replace(inputs, scenes=light)
        shards: dict[str, dict[str, int]] = {}
        files: dict[str, dict] = {}

        def record(config: str, split: str, rows: int) -> None:
            rel = hf.shard_path(config, split)
            shards.setdefault(config, {})[split] = rows
            files[rel] = {"sha256": hf.sha256_file(tmp / rel), "rows": rows}

        for env, rows in scene_shards.close().items():
            record(hf.SCENES, env, rows)
        scenes_by_id = {s.image_id: s for s in inputs.scenes}
        for config, table in tqdm(inputs.configs.items(), desc="writing shards", unit="shard"):
            split = hf.split_name(config)
            rows = _write_config(tmp / hf.shard_path(config, split), config, table, scenes_by_id)
            record(config, split, rows)
        shutil.rmtree(scene_shards.spill, ignore_errors=True)
        inputs = dataclasses.replace(inputs, configs={})  # written: free them before validating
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


def _write_config(
    path: Path, config: str, table: InstructionTable, scenes: dict[str, Scene]
) -> int:
    """One instruction shard, a row group at a time (test configs embed their images)."""
    test = hf.config_kind(config) == "test"
    writer = hf.ShardWriter(path, hf.features("test" if test else "train").arrow_schema)
    for start in range(0, len(table), writer.row_group):
        chunk = table.select(np.arange(start, min(start + writer.row_group, len(table))))
        writer.write(hf.instruction_arrow(chunk, scenes if test else None))
    return writer.close()


def _from_temporary(problem: Problem, tmp: Path, out: Path, inputs: BuildInputs) -> Problem:
    """A problem found in the temporary folder, named by its source file where there is one
    (a corrupt image is the user's file, not a shard they will never see)."""
    import re

    m = re.search(r"\((.+)\)$", str(problem.record or ""))
    if m:
        scene = next((s for s in inputs.scenes if s.image_id == m.group(1)), None)
        if scene is not None and scene.image_path and not scene.image_path.startswith(str(tmp)):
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
