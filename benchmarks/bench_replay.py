"""Benchmark: per-box table removal and pick point, against a re-implementation (for this
benchmark only) of the official robot code's method: a numpy loop over 10,000 random
near-horizontal planes from 3 sampled points, 1 cm inlier threshold, no refit.

On VGPI-Sim Test-E with ground-truth pick boxes: time per box and pick-manipulation success of
(a) that baseline at 10,000 planes and at 200 (Open3D's count in vgpi's per-box search), (b) the
same algorithm vectorised in numpy (all planes scored in one matrix product, in chunks), at
10,000 and 200 planes, (c) vgpi per box (Open3D `segment_plane`, 200 planes a round; the
whole-scene fit that gives it the table's orientation charged to it), (d) vgpi with the
whole-scene table fit (counted once per scene); then the whole 68-episode replay, geometric and
in MuJoCo.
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


def vectorised_pick(
    points: np.ndarray,
    box: np.ndarray,
    up: np.ndarray,
    rng: np.random.Generator,
    iterations: int = 10_000,
    chunk: int = 500,
) -> np.ndarray | None:
    """The official loop's algorithm with every candidate plane scored at once (numpy)."""
    p = points_in_box(points, box)
    if len(p) < 3:
        return None
    best, best_count = None, -1
    for start in range(0, iterations, chunk):
        k = min(chunk, iterations - start)
        idx = rng.integers(0, len(p), (k, 3))
        a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n, axis=1)
        ok = norm > 0
        n[ok] /= norm[ok, None]
        ok &= np.abs(n @ up) >= np.cos(np.radians(10))
        if not ok.any():
            continue
        n, a = n[ok], a[ok]
        dist = np.abs(p @ n.T - (a * n).sum(1))  # (points, planes)
        counts = (dist < 0.01).sum(0)
        j = int(np.argmax(counts))
        if counts[j] > best_count:
            best, best_count = dist[:, j] < 0.01, int(counts[j])
    rest = p if best is None else p[~best]
    return rest.mean(0) if len(rest) else None


def main() -> None:
    data = sys.argv[1]
    table = hf.read_instructions(data, "test-e")
    scenes = hf.read_scenes(data, image_ids=set(table.image_id.tolist()))
    pairs = episodes(table)
    rng = np.random.default_rng(0)
    timings = {
        "official-style loop, 10,000 planes": 0.0,
        "official-style loop, 200 planes": 0.0,
        "vectorised numpy, 10,000 planes": 0.0,
        "vectorised numpy, 200 planes": 0.0,
        "vgpi per box": 0.0,
        "vgpi scene fit": 0.0,
    }
    runs = {
        "official-style loop, 10,000 planes": (official_style_pick, 10_000),
        "official-style loop, 200 planes": (official_style_pick, 200),
        "vectorised numpy, 10,000 planes": (vectorised_pick, 10_000),
        "vectorised numpy, 200 planes": (vectorised_pick, 200),
    }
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

        found = {}
        for name, (fn, planes) in runs.items():
            t0 = time.perf_counter()
            found[name] = fn(pts, box, up, rng, planes)
            timings[name] += time.perf_counter() - t0
        if s.image_id not in surface_cache:
            surface_cache[s.image_id] = surface_points(s)

        def ok(point, s=s, target=target):
            q = world(point)
            return pick_succeeds(q, target, s, 0.015) and pick_on_surface(
                q, target, surface_cache[s.image_id]
            )

        for name in runs:
            success[name] += ok(found[name])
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
    base = timings["official-style loop, 10,000 planes"] / n
    print("| method | ms / box | speed-up | pick manipulation |")
    print("| --- | --- | --- | --- |")
    for k in timings:
        per = timings[k] / n
        print(f"| {k} | {1000 * per:.1f} | {base / per:.1f}x | {100 * success[k] / n:.1f}% |")
    gt = GroundTruthPicker(table)
    t0 = time.perf_counter()
    r = rates(replay(gt, GroundTruthPlacer(table), table, scenes, ReplayConfig()))
    print(
        f"whole Test-E replay ({n} episodes, ground-truth boxes, scene fit): {time.perf_counter() - t0:.2f} s, {r}"
    )
    for depth in ("ideal", "noisy"):
        t0 = time.perf_counter()
        res = replay(gt, None, table, scenes, ReplayConfig(engine="mujoco", depth=depth))
        r = rates(res)
        from collections import Counter

        kinds = Counter(x.reason.split(":")[0] or "success" for x in res).most_common()
        print(
            f"MuJoCo Test-E replay ({n} episodes, ground-truth pick boxes, rule place, {depth} depth): "
            f"{time.perf_counter() - t0:.1f} s; pick manipulation {100 * r['pick_manipulation']:.1f}%, "
            f"pick & place {100 * r['pick_and_place']:.1f}%, place inference "
            f"{100 * r['place_inference']:.1f}%; outcomes {kinds}"
        )


if __name__ == "__main__":
    main()
