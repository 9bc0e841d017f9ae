"""Robot replay: point clouds, table removal, pick / place rules, edge cases, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vgpi.robot_eval.geometry import (
    organized_points,
    pick_point,
    plane_distance,
    ray_plane,
    segment_plane,
)
from vgpi.robot_eval.replay import (
    GroundTruthPicker,
    GroundTruthPlacer,
    ReplayConfig,
    rates,
    replay,
)

K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])


def test_organized_points_deproject() -> None:
    depth = np.full((80, 100), 2.0, np.float32)
    depth[0, 0] = np.nan
    p = organized_points(depth, K)
    assert np.isnan(p[0, 0]).all()
    np.testing.assert_allclose(p[40, 50], [0, 0, 2])
    np.testing.assert_allclose(p[40, 60], [0.2, 0, 2])


def test_segment_plane_is_reproducible_and_faces_the_camera() -> None:
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-1, 1, (2000, 2)), np.full(2000, 3.0)] + rng.normal(0, 0.002, (2000, 3))
    a, ma = segment_plane(pts, seed=5)
    b, mb = segment_plane(pts, seed=5)
    np.testing.assert_array_equal(a, b)
    assert (ma == mb).all() and ma.mean() > 0.95
    assert plane_distance(np.zeros((1, 3)), a)[0] > 0  # the camera is on the positive side
    hit = ray_plane((50, 40), K, a)
    assert hit is not None and hit[2] == pytest.approx(3.0, abs=0.01)


@pytest.mark.parametrize(
    ("box", "depth_value", "reason"),
    [
        ([10, 10, 12, 11], np.nan, "fewer than 3 points"),
        ([200, 200, 220, 220], 1.0, "box outside the image"),
        ([10, 10, 5, 20], 1.0, "invalid box"),
        ([0, 0, 30, 30], np.nan, "fewer than 3 points"),  # empty depth
    ],
)
def test_pick_point_failures_have_reasons(box: list, depth_value: float, reason: str) -> None:
    depth = np.full((80, 100), depth_value, np.float32)
    points = organized_points(depth, K)
    r = pick_point(points, np.array(box, np.float32), "scene", np.array([0, 0, -1, 1.5]))
    assert r.point is None and reason in r.reason


def test_ground_truth_boxes_pick_the_target(sim_built: Path) -> None:
    from vgpi.formats import hf

    table = hf.read_instructions(sim_built, "test-e")
    scenes = hf.read_scenes(sim_built, image_ids=set(table.image_id.tolist()))
    gt = GroundTruthPicker(table)
    results = replay(gt, GroundTruthPlacer(table), table, scenes, ReplayConfig(table_mode="scene"))
    r = rates(results)
    assert r["episodes"] == len(results) > 0
    assert r["pick_inference"] == 1.0 and r["place_inference"] >= 0.6
    assert r["pick_manipulation"] >= 0.75 and r["pick_and_place"] >= 0.5
    again = replay(gt, gt, table, scenes, ReplayConfig(table_mode="box"))
    assert [a.pick_point is None for a in again] == [
        a.pick_point is None for a in replay(gt, gt, table, scenes, ReplayConfig(table_mode="box"))
    ]


def test_replay_cli_writes_table_results_and_figures(
    sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from vgpi.cli import main

    assert (
        main(
            [
                "replay",
                "--pick-model",
                "lexical",
                "--place-model",
                "rule",
                "--data",
                str(sim_built),
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    assert "| largest-box | rule |" in capsys.readouterr().out
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["rows"][0]["zero_shot"] and res["rows"][1]["pick_model"] == "lexical"
    assert len(res["episodes"]) == res["rows"][1]["episodes"]
    for png in res["failure_figures"]:
        assert Path(png).read_bytes()[:4] == b"\x89PNG"
    assert main(["table", "online", str(tmp_path / "results.json")]) == 0


def test_the_sensor_model_follows_its_sources() -> None:
    from vgpi.robot_eval.sensor import DepthNoise, noisy_depth

    depth = np.full((200, 200), 1.0, np.float32)
    depth[:, 100:] = 0.6  # a step: an edge between two surfaces
    out = noisy_depth(depth, seed=3)
    again = noisy_depth(depth, seed=3)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(again))  # seeded
    far = out[:, 10:90][np.isfinite(out[:, 10:90])]
    n = DepthNoise()
    expected = n.sigma0 + n.sigma2 * (1.0 - n.z0) ** 2
    assert np.std(far - 1.0) == pytest.approx(expected, rel=0.15)  # sigma(z) grows with z^2
    assert np.allclose(far * 1000, np.round(far * 1000), atol=1e-3)  # 1 mm steps
    assert 0.005 < np.isnan(out[:, 10:90]).mean() < 0.02  # random holes
    edge = out[:, 98:102]
    assert np.isnan(edge).mean() > np.isnan(out[:, 10:90]).mean()  # shadow at the edge
    dark = noisy_depth(depth, 3, rgb=np.zeros((200, 200, 3), np.uint8))
    assert np.isnan(dark).mean() > 0.4  # the pattern is lost on dark surfaces


def test_the_pick_test_refuses_bare_table_inside_the_footprint(sim_built: Path) -> None:
    from vgpi.formats import hf
    from vgpi.robot_eval.replay import pick_on_surface, pick_succeeds, surface_points

    table = hf.read_instructions(sim_built, "test-e")
    scenes = hf.read_scenes(sim_built, image_ids=set(table.image_id.tolist()))
    i = int(np.flatnonzero(table.action == "pick")[0])
    scene = scenes[str(table.image_id[i])]
    target = int(table.target_instance[i])
    k = int(np.flatnonzero(scene.objects.instance_ids == target)[0])
    c, e = scene.objects.centers[k].astype(np.float64), scene.objects.extents[k].astype(np.float64)
    corner = np.array([c[0] + e[0] / 2, c[1] - e[1] / 2, 0.0])  # a table point at the box corner
    surfaces = surface_points(scene)
    assert pick_succeeds(corner, target, scene, 0.015)  # the old test accepted it
    assert not pick_on_surface(corner, target, surfaces)  # the table's surface is nearer
    centre = surfaces[target].mean(0)  # the centroid of the target's own points passes
    assert pick_on_surface(centre, target, surfaces)
