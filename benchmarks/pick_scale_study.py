"""The tight-box study of the replay: pick manipulation with ground-truth boxes scaled about their
centre, ideal vs noisy depth, whole-scene vs per-box table removal (docs/benchmarks.md).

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
print("| box scale | ideal, scene fit | noisy, scene fit | ideal, per box | noisy, per box |")
print("| --- | --- | --- | --- | --- |")
for s in (0.5, 0.6, 0.8, 1.0, 1.2, 1.4):
    row = []
    for mode in ("scene", "box"):
        for depth in ("ideal", "noisy"):
            r = rates(
                replay(
                    gt,
                    GroundTruthPlacer(t),
                    t,
                    sc,
                    ReplayConfig(box_scale=s, depth=depth, table_mode=mode),
                )
            )
            row.append(100 * r["pick_manipulation"])
    print(f"| x{s} | {row[0]:.1f} | {row[1]:.1f} | {row[2]:.1f} | {row[3]:.1f} |")
