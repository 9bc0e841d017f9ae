"""The tight-box study of the replay: pick manipulation with ground-truth boxes scaled about their
centre, ideal vs noisy depth, whole-scene vs per-box table removal, the geometric check vs the
MuJoCo grasp (docs/benchmarks.md).

    python benchmarks/pick_scale_study.py vgpi-data/vgpi-sim
"""

from __future__ import annotations

import sys

from vgpi.formats import hf
from vgpi.robot_eval.replay import GroundTruthPicker, GroundTruthPlacer, ReplayConfig, rates, replay

data = sys.argv[1]
t = hf.read_instructions(data, "test-e")
sc = hf.read_scenes(data, image_ids=set(t.image_id.tolist()))
gt = GroundTruthPicker(t)
COLUMNS = [
    ("geometric, ideal, scene fit", dict(depth="ideal", table_mode="scene")),
    ("geometric, noisy, scene fit", dict(depth="noisy", table_mode="scene")),
    ("geometric, ideal, per box", dict(depth="ideal", table_mode="box")),
    ("geometric, noisy, per box", dict(depth="noisy", table_mode="box")),
    ("MuJoCo, ideal, scene fit", dict(depth="ideal", table_mode="scene", engine="mujoco")),
    ("MuJoCo, noisy, scene fit", dict(depth="noisy", table_mode="scene", engine="mujoco")),
]
print("| box scale | " + " | ".join(name for name, _ in COLUMNS) + " |")
print("| --- " * (len(COLUMNS) + 1) + "|")
for s in (0.5, 0.6, 0.8, 1.0, 1.2, 1.4):
    row = []
    for _, options in COLUMNS:
        place = None if options.get("engine") == "mujoco" else GroundTruthPlacer(t)
        r = rates(replay(gt, place, t, sc, ReplayConfig(box_scale=s, **options)))
        row.append(f"{100 * r['pick_manipulation']:.1f}")
    print(f"| x{s} | " + " | ".join(row) + " |", flush=True)
