"""The place protocol on Test-E (docs/findings.md): the parser, the judges' rule on the
annotator's destinations, the rule-based place from ground-truth references (metric and official
offsets, k = 1 / 1.5 / 2), a poor model, and the generators' B~ of the ground-truth references.

    python benchmarks/place_protocol.py vgpi-data/vgpi-sim
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main(data: str) -> None:
    from vgpi.eval.baselines import LargestBox
    from vgpi.formats import hf
    from vgpi.place import judge_place, parse_place, shift_box_by_size
    from vgpi.robot_eval.geometry import organized_points, scene_table_plane
    from vgpi.robot_eval.replay import (
        GroundTruthPicker,
        ReplayConfig,
        footprint,
        on_table,
        rates,
        replay,
    )

    t = hf.read_instructions(data, "test-e")
    scenes = hf.read_scenes(data, image_ids=set(t.image_id.tolist()))
    place = np.flatnonzero(t.action == "place")
    parsed = sum(
        (p := parse_place(str(t.text[i]))) is not None
        and p.side == json.loads(t.template[i])["side"]
        for i in place
    )
    annot = gen = 0
    planes = {}
    for i in place:
        d = json.loads(t.template[i])
        s = scenes[t.image_id[i]]
        o, picked = s.objects, int(t.target_instance[i - 1])
        args = (
            d["side"],
            d["reference_id"],
            picked,
            o.instance_ids,
            o.centers,
            o.extents,
            s.camera_pose,
        )
        annot += judge_place(np.r_[d["destination"], 0.0], *args).ok
        if s.image_id not in planes:
            planes[s.image_id] = scene_table_plane(organized_points(s.depth, s.intrinsics))
        moved = shift_box_by_size(t.reference_box[i], d["side"])[0]
        fp = footprint(moved, s.intrinsics, planes[s.image_id], s.camera_pose)
        point = None if fp is None else fp[0]
        gen += judge_place(point, *args, on_table=point is not None and on_table(point, s)).ok
    n = len(place)
    print(f"Test-E place instructions: {n}")
    print(f"parser (first relation term = the annotator's side): {parsed}/{n}")
    print(
        f"annotator destinations accepted by the judges' rule: {annot}/{n} ({100 * annot / n:.1f}%)"
    )
    print(
        f"generators' B~ (size shift) of the ground-truth references: {gen}/{n} ({100 * gen / n:.1f}%)"
    )
    gt = GroundTruthPicker(t)
    print()
    print(
        "| pick / reference | place | place inference k=1 / 1.5 / 2 | place IoU > 0.5 | pick & place |"
    )
    print("| --- | --- | --- | --- | --- |")
    for name, model, cfg in (
        ("ground truth", gt, ReplayConfig()),
        ("ground truth", gt, ReplayConfig(place_rule="official")),
        ("largest-box", LargestBox(), ReplayConfig()),
    ):
        r = rates(replay(model, None, t, scenes, cfg))
        at = " / ".join(f"{100 * r['place_inference_at_k'][k]:.1f}" for k in ("1.0", "1.5", "2.0"))
        print(
            f"| {name} | rule ({cfg.place_rule}) | {at} | {100 * r['place_iou']:.1f} | {100 * r['pick_and_place']:.1f} |"
        )


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "vgpi-data/vgpi-sim")
