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
