"""Benchmark: per-box table removal and pick point, against a re-implementation (for this
benchmark only) of the official robot code's method: a numpy loop over 10,000 random
near-horizontal planes from 3 sampled points, 1 cm inlier threshold, no refit.

On VGPI-Sim Test-E with ground-truth pick boxes: time per box and pick-manipulation success of
(a) that baseline, (b) vgpi per box (Open3D `segment_plane`), (c) vgpi with the whole-scene table
fit (plane fitted once per scene, its time counted per scene); then the whole 68-episode replay.
Usage: python benchmarks/bench_replay.py DATA_FOLDER
"""

from __future__ import annotations

import sys
import time

import numpy as np

from vgpi.formats import hf
from vgpi.robot_eval.geometry import organized_points, pick_point, points_in_box, scene_table_plane
from vgpi.robot_eval.replay import (
    GroundTruthPicker,
    GroundTruthPlacer,
    ReplayConfig,
    episodes,
    pick_on_surface,
    pick_succeeds,
    rates,
    replay,
    surface_points,
)


def official_style_pick(
    points: np.ndarray,
    box: np.ndarray,
    up: np.ndarray,
    rng: np.random.Generator,
    iterations: int = 10_000,
) -> np.ndarray | None:
    """Best of `iterations` random planes whose normal is within 10 degrees of `up`; inliers < 1 cm removed."""
    p = points_in_box(points, box)
    if len(p) < 3:
        return None
    best, best_count = None, -1
    for _ in range(iterations):
        a, b, c = p[rng.choice(len(p), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm == 0:
            continue
        n = n / norm
        if abs(n @ up) < np.cos(np.radians(10)):
            continue
        inliers = np.abs((p - a) @ n) < 0.01
        count = int(inliers.sum())
        if count > best_count:
            best, best_count = inliers, count
    rest = p if best is None else p[~best]
    return rest.mean(0) if len(rest) else None


def main() -> None:
    data = sys.argv[1]
    table = hf.read_instructions(data, "test-e")
    scenes = hf.read_scenes(data, image_ids=set(table.image_id.tolist()))
    pairs = episodes(table)
    rng = np.random.default_rng(0)
    timings = {"official-style loop": 0.0, "vgpi per box": 0.0, "vgpi scene fit": 0.0}
    success = dict.fromkeys(timings, 0)
    plane_cache = {}
    surface_cache = {}
    for i, _ in pairs:
        s = scenes[str(table.image_id[i])]
        pts = organized_points(s.depth, s.intrinsics)
        box = table.box[i]
        up = np.linalg.inv(s.camera_pose[:3, :3]) @ np.array([0, 0, 1.0])
        target = int(table.target_instance[i])

        def world(p, pose=s.camera_pose):
            return None if p is None else pose[:3, :3] @ p + pose[:3, 3]

        t0 = time.perf_counter()
        p = official_style_pick(pts, box, up, rng)
        timings["official-style loop"] += time.perf_counter() - t0
        if s.image_id not in surface_cache:
            surface_cache[s.image_id] = surface_points(s)

        def ok(point, s=s, target=target):
            q = world(point)
            return pick_succeeds(q, target, s, 0.015) and pick_on_surface(
                q, target, surface_cache[s.image_id]
            )

        success["official-style loop"] += ok(p)
        t0 = time.perf_counter()
        if s.image_id not in plane_cache:  # once per scene, charged to both rows that use it
            plane_cache[s.image_id] = scene_table_plane(pts)
            fit = time.perf_counter() - t0
            timings["vgpi per box"] += fit
            timings["vgpi scene fit"] += fit
            t0 = time.perf_counter()
        r = pick_point(pts, box, "scene", plane_cache[s.image_id])
        timings["vgpi scene fit"] += time.perf_counter() - t0
        success["vgpi scene fit"] += ok(r.point)
        t0 = time.perf_counter()  # per box: the table's orientation (not its position) as prior
        r = pick_point(pts, box, "box", plane_cache[s.image_id])
        timings["vgpi per box"] += time.perf_counter() - t0
        success["vgpi per box"] += ok(r.point)
    n = len(pairs)
    base = timings["official-style loop"] / n
    for k in timings:
        per = timings[k] / n
        print(
            f"{k:<22} {1000 * per:8.2f} ms / box ({base / per:6.1f}x)  pick manipulation {100 * success[k] / n:5.1f}%"
        )
    gt = GroundTruthPicker(table)
    t0 = time.perf_counter()
    r = rates(replay(gt, GroundTruthPlacer(table), table, scenes, ReplayConfig()))
    print(
        f"whole Test-E replay ({n} episodes, ground-truth boxes, scene fit): {time.perf_counter() - t0:.2f} s, {r}"
    )


if __name__ == "__main__":
    main()
