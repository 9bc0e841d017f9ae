"""The MuJoCo replay: an oracle grasps, a poor model does not, outcomes are deterministic, and bad
input is a failed episode with its reason (or one clear error), never a crash."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the physics replay needs vgpi[physics]")

from vgpi.errors import VgpiError
from vgpi.robot_eval.physics import separate, simulate_episode
from vgpi.robot_eval.replay import GroundTruthPicker, ReplayConfig, rates, replay

TABLE = (-0.75, 0.75, -0.15, 0.95)


def _one_box(pick):
    """A 6 x 6 x 10 cm box alone on the table at (0, 0.3)."""
    centres = np.array([[0.0, 0.3, 0.05]])
    extents = np.array([[0.06, 0.06, 0.10]])
    return simulate_episode([1], ["box"], centres, extents, TABLE, 1, pick, None)


def test_a_box_grasped_at_its_centre_is_lifted_and_held() -> None:
    # the planner adds the official 3 cm forward offset: aim 3 cm short, as a camera sees it
    out = _one_box(np.array([0.0, 0.27, 0.06]))
    assert out.picked and out.held_after_lift
    assert out.reason == "no place point"  # picked; the place part had nothing to go to
    lift = [t["target"][2] for t in out.trace]
    assert max(lift) - lift[0] >= 0.05


def test_a_grasp_beside_the_object_misses() -> None:
    out = _one_box(np.array([0.2, 0.27, 0.06]))
    assert not out.picked and out.reason.startswith("missed")


@pytest.mark.parametrize(
    ("pick", "reason"),
    [
        (None, "missed: no pick point"),
        (np.array([np.nan, 0.0, 0.0]), "missed: no pick point"),
        (np.array([2.0, 0.3, 0.05]), "missed: the pick point is outside the table"),
        (np.array([0.0, 0.3, 0.9]), "unreachable"),
    ],
)
def test_bad_pick_points_are_failed_episodes_with_a_reason(pick, reason: str) -> None:
    out = _one_box(pick)
    assert not out.picked and not out.placed and out.reason.startswith(reason)


def test_overlapping_boxes_are_separated_but_spheres_keep_their_size() -> None:
    centres = np.array([[0.0, 0.3, 0.05], [0.07, 0.3, 0.05], [0.3, 0.3, 0.05]])
    extents = np.array([[0.1, 0.1, 0.1], [0.1, 0.1, 0.1], [0.1, 0.1, 0.1]])
    ext = separate(centres, extents, ["box", "box", "sphere"])
    assert (ext[0, 0] + ext[1, 0]) / 2 <= 0.07
    assert np.allclose(ext[2], 0.1)


def _test_e(sim_built: Path):
    from vgpi.formats import hf

    table = hf.read_instructions(sim_built, "test-e")
    scenes = hf.read_scenes(sim_built, image_ids=set(table.image_id.tolist()))
    return table, scenes


def test_the_oracle_picks_in_physics_and_a_poor_model_does_not(sim_built: Path) -> None:
    from vgpi.eval.baselines import LargestBox

    table, scenes = _test_e(sim_built)
    config = ReplayConfig(engine="mujoco")
    good = replay(GroundTruthPicker(table), None, table, scenes, config)
    poor = replay(LargestBox(), None, table, scenes, config)
    assert rates(good)["pick_manipulation"] >= 0.5 > rates(poor)["pick_manipulation"]
    assert all(
        r.physics is not None and r.physics["trace"] for r in good if r.pick_point is not None
    )
    # the same episode twice: the same outcome, the same final poses
    again = replay(GroundTruthPicker(table), None, table, scenes, config)
    assert [r.physics["final_centres"] for r in good] == [r.physics["final_centres"] for r in again]


def test_a_scene_without_3d_ground_truth_is_one_clear_error(sim_built: Path) -> None:
    table, scenes = _test_e(sim_built)
    image_id = str(table.image_id[0])
    scenes = {**scenes, image_id: replace(scenes[image_id], objects=None)}
    with pytest.raises(VgpiError, match=f"scene {image_id}: no 3D ground truth"):
        replay(GroundTruthPicker(table), None, table, scenes, ReplayConfig(engine="mujoco"))
