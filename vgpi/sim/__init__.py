"""VGPI-Sim: the embedded default dataset, two procedurally generated RGB-D tabletop environments."""

from __future__ import annotations

import os
from pathlib import Path

from vgpi.build import BuildInputs, card_body, default_home, generated_train_configs, write_dataset
from vgpi.model import InstructionTable

SIM_VERSION = "1.1.0"  # 1.1: place destinations by the judges' rule, the paper's relation terms


def sim_inputs(
    seed: int = 0, scale: float = 1.0, workers: int | None = None, engine=None, sink=None
) -> BuildInputs:
    """Every VGPI-Sim scene and annotator instruction, ready for the shared writer.

    `sink(scene, row)`: where each scene's row goes as it is made (`build.SceneShards.add`);
    splits are made environment by environment, each scene in image-id order."""
    from vgpi.sim.dataset import ANNOTATOR_VERSION, SPLITS, build_split_scenes, scaled

    workers = workers if workers is not None else min(2, os.cpu_count() or 1)
    extra = {} if sink is None else {"sink": sink}
    scenes = []
    tables: dict[str, InstructionTable] = {}
    for spec in sorted(SPLITS, key=lambda s: (s.env, s.subset)):
        split_scenes, tables[spec.name] = build_split_scenes(
            scaled(spec, scale), seed, workers, engine, **extra
        )
        scenes += split_scenes
    configs: dict[str, InstructionTable] = {
        spec.name: tables[spec.name]
        for spec in SPLITS
        if spec.instructions and not spec.name.startswith("val")
    }
    configs["val"] = InstructionTable.concat(
        [tables[spec.name] for spec in SPLITS if spec.name.startswith("val")]
    )
    scenes = sorted(scenes, key=lambda s: s.image_id)
    train, versions = generated_train_configs(scenes)
    configs.update(train)
    return BuildInputs(
        name="vgpi-sim",
        scenes=scenes,
        configs=configs,
        source_kind="sim",
        source_files={},
        generators={"sim-annotator": ANNOTATOR_VERSION, **versions},
        seed=seed,
        card_body=card_body("vgpi-sim"),
    )


def build_sim(
    out: str | Path | None = None,
    seed: int = 0,
    scale: float = 1.0,
    version: str = SIM_VERSION,
    overwrite: bool = False,
    engine=None,
) -> Path:
    """`vgpi build` with no source: render, detect, annotate, write and validate VGPI-Sim
    (`engine`: where the scenes are rendered, `vgpi.engine.Engine`; local processes by default)."""
    target = Path(out) if out is not None else default_home() / f"vgpi-sim-{version}"

    def render_into(shards) -> BuildInputs:
        return sim_inputs(seed, scale, engine=engine, sink=shards.add)

    return write_dataset(render_into, target, version, overwrite)
