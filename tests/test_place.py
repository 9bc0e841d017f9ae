"""The place protocol (vgpi.place): the paper's parser, the judges' rule checked both ways (the
annotator's destinations pass, wrong sides, far points and occupied spots fail), the rule-based
place with ground-truth references, and split sizes for every seed."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from vgpi.place import (
    judge_place,
    official_shift,
    parse_place,
    rule_destination,
    shift_box_by_size,
    side_vectors,
)
from vgpi.robot_eval.replay import GroundTruthPicker, rates, replay

# a camera looking along world y: camera-to-world columns x right = (1, 0, 0), y down = (0, 0, -1),
# z forward = (0, 1, 0)
POSE = np.eye(4)
POSE[:3, :3] = np.stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]], 1)


@pytest.mark.parametrize(
    "text, side, expression",
    [
        ("put it to the right of the left cup", "right", "the left cup"),
        ("place it in behind the yellow cup", "behind", "the yellow cup"),
        (
            "then place it on the left side of the cup on the right, please",
            "left",
            "the cup on the right",
        ),
        (
            "Leave it in front of the second bowl from the left",
            "front",
            "the second bowl from the left",
        ),
        ("drop it behind of the box", "behind", "the box"),
    ],
)
def test_the_first_relation_term_splits_the_instruction(
    text: str, side: str, expression: str
) -> None:
    p = parse_place(text)
    assert p is not None and p.side == side and p.expression == expression


@pytest.mark.parametrize("text", ["drop it", "put it down", "place it on the left"])
def test_no_relation_term_or_no_expression_is_none(text: str) -> None:
    assert parse_place(text) is None


def test_side_vectors_follow_the_camera() -> None:
    v = side_vectors(POSE)
    np.testing.assert_allclose(v["right"], [1, 0])
    np.testing.assert_allclose(v["behind"], [0, 1])
    np.testing.assert_allclose(v["front"], [0, -1])


def _judge(point, side="right", k=1.5, strict=False):
    ids = np.array([1, 2, 3])
    centers = np.array(
        [[0.0, 0.0, 0.05], [0.3, 0.0, 0.05], [0.0, 0.13, 0.05]]
    )  # ref, picked, other
    extents = np.full((3, 3), 0.08)
    p = None if point is None else np.array(point)
    return judge_place(p, side, 1, 2, ids, centers, extents, POSE, k=k, strict=strict)


def test_the_judges_rule_both_ways() -> None:
    assert _judge([0.10, 0.0]).ok  # right of the reference, 6 cm from its footprint
    assert not _judge([-0.10, 0.0]).ok  # the wrong side
    assert _judge([-0.10, 0.0]).reason == "not right of the reference"
    assert not _judge([0.25, 0.0]).ok  # 21 cm away: over 1.5 x 8 cm
    assert _judge([0.25, 0.0], k=3).ok
    assert not _judge([0.0, 0.13], side="behind").ok  # on the other object
    assert _judge([0.0, 0.13], side="behind").reason == "on another object"
    assert not _judge([0.06, 0.07]).ok  # 49 degrees off the side
    assert not _judge(None).ok


def test_the_rule_destination_passes_the_judges() -> None:
    for side in ("left", "right", "front", "behind"):
        xy = rule_destination(np.array([0.0, 0.0]), 0.08, side, POSE)
        ids = np.array([1, 2])
        c = np.array([[0.0, 0.0, 0.05], [0.5, 0.5, 0.05]])
        v = judge_place(np.r_[xy, 0], side, 1, 2, ids, c, np.full((2, 3), 0.08), POSE)
        assert v.ok, (side, v.reason)


def test_generator_and_official_shifts() -> None:
    box = np.array([[100.0, 100.0, 120.0, 130.0]])
    np.testing.assert_allclose(shift_box_by_size(box, "left")[0], [76, 100, 96, 130])
    np.testing.assert_allclose(shift_box_by_size(box, "front")[0], [100, 112, 120, 142])
    s = 372 / 640
    np.testing.assert_allclose(official_shift(box, "right", 372)[0], box[0] + [100 * s, 50 * s] * 2)


def test_every_sim_place_instruction_parses_and_its_destination_passes(sim_built: Path) -> None:
    from vgpi.formats import hf

    n = 0
    for config in ("test-e", "val"):
        t = hf.read_instructions(sim_built, config)
        scenes = hf.read_scenes(sim_built, image_ids=set(t.image_id.tolist()), with_images=False)
        for i in np.flatnonzero(t.action == "place"):
            desc = json.loads(t.template[i])
            p = parse_place(str(t.text[i]))
            assert p is not None and p.side == desc["side"], t.text[i]
            assert str(t.preposition[i]) in {
                "on the left side of",
                "on the right side of",
                "in front of",
                "in behind",
            }
            s = scenes[t.image_id[i]]
            picked = int(t.target_instance[i - 1])
            v = judge_place(
                np.r_[desc["destination"], 0.0], desc["side"], desc["reference_id"], picked,
                s.objects.instance_ids, s.objects.centers, s.objects.extents, s.camera_pose,
            )  # fmt: skip
            assert v.ok, (t.text[i], v.reason)
            # never where the picked object stands
            k = int(np.flatnonzero(s.objects.instance_ids == picked)[0])
            assert np.hypot(*(np.array(desc["destination"]) - s.objects.centers[k, :2])) > 0.03
            n += 1
    assert n > 0


def test_ground_truth_reference_and_rule_pass_and_a_poor_model_fails(sim_built: Path) -> None:
    from vgpi.eval.baselines import LargestBox
    from vgpi.formats import hf

    table = hf.read_instructions(sim_built, "test-e")
    scenes = hf.read_scenes(sim_built, image_ids=set(table.image_id.tolist()))
    gt = GroundTruthPicker(table)
    good = rates(replay(gt, None, table, scenes))
    poor = rates(replay(LargestBox(), None, table, scenes))
    assert good["place_inference"] >= 0.6 > poor["place_inference"]
    assert set(good["place_inference_at_k"]) == {"1.0", "1.5", "2.0"}


def test_a_place_instruction_without_a_relation_is_a_failed_episode(sim_built: Path) -> None:
    from vgpi.formats import hf

    table = hf.read_instructions(sim_built, "test-e")
    place = np.flatnonzero(table.action == "place")
    text = table.text.copy()
    text[place] = "drop it"
    broken = dataclasses.replace(table, text=text)
    scenes = hf.read_scenes(sim_built, image_ids=set(table.image_id.tolist()))
    results = replay(GroundTruthPicker(table), None, broken, scenes)
    assert all(not r.place for r in results)
    assert all("no relation term" in r.reason for r in results)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_test_e_has_its_paper_size_for_every_seed(seed: int) -> None:
    from vgpi.sim.dataset import SPLITS, build_split_scenes

    spec = next(s for s in SPLITS if s.name == "test-e")
    _, table = build_split_scenes(spec, seed)
    assert len({str(i) for i in table.image_id}) == 30
    assert (table.action == "pick").sum() == 68 and (table.action == "place").sum() == 68


def test_the_k_sensitivity_table() -> None:
    from vgpi.eval.tables import place_k_table

    rows = [
        {
            "pick_model": "ground truth",
            "place_model": "rule",
            "place_inference_at_k": {"1.0": 0.5, "1.5": 0.925, "2.0": 0.97},
            "place_iou": 0.2,
        }
    ]
    md = place_k_table(rows)
    assert "| ground truth | rule | 50.0 | 92.5 | 97.0 | 20.0 |" in md


def test_a_reference_that_grounds_to_nothing_is_a_failed_episode(sim_built: Path) -> None:
    from vgpi.formats import hf

    class Nothing:
        name = "nothing"

        def predict(self, scene, texts):
            return np.full((len(texts), 4), np.nan)

    table = hf.read_instructions(sim_built, "test-e")
    scenes = hf.read_scenes(sim_built, image_ids=set(table.image_id.tolist()))
    results = replay(Nothing(), None, table, scenes)
    assert results and all(not r.place for r in results)
    assert all("grounds to nothing" in r.reason for r in results)
