"""Instruction generators: preprocessing, GVCCI on hand-made scenes with worked-out answers, PseudoQ, registry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vgpi.errors import UnknownNameError
from vgpi.generators import gvcci, pseudoq
from vgpi.generators.preprocess import PreprocessConfig, SceneInput, load_class_list, preprocess
from vgpi.generators.registry import get_generator
from vgpi.model import Detections

W, H = 372, 216


def scene(
    objects: list[tuple[str, str, float, float]], size: float = 30.0, attribute_score: float = 0.9
) -> SceneInput:
    """Objects given as (class, attribute, x centre, y centre), boxes of `size` x `size` pixels."""
    boxes = np.array(
        [[x - size / 2, y - size / 2, x + size / 2, y + size / 2] for _, _, x, y in objects]
    )
    return SceneInput(
        "img",
        W,
        H,
        Detections(
            boxes,
            [o[0] for o in objects],
            [0.9] * len(objects),
            [o[1] for o in objects],
            [attribute_score] * len(objects),
        ),
    )


def texts_of(table, obj_box) -> set[str]:
    rows = np.flatnonzero((table.action == "pick") & np.all(np.isclose(table.box, obj_box), 1))
    return {table.text[i] for i in rows}


def expressions_of(s: SceneInput, k: int) -> set[str]:
    table = gvcci.generate([s], gvcci.GvcciConfig(pick_commands=("",), place=None))
    return texts_of(table, s.detections.boxes[k])


def test_three_cups_in_a_row() -> None:
    s = scene([("cup", "", 50, 100), ("cup", "", 150, 100), ("cup", "", 250, 100)])
    left, middle, right = (expressions_of(s, k) for k in range(3))
    assert {"leftmost cup", "left cup", "cup on the left side of the table"} <= left
    assert {"middle cup", "center cup", "cup on the middle of the table"} <= middle
    assert {"rightmost cup", "right cup", "cup on the right side of the table"} <= right
    assert not {"leftmost cup", "left cup", "middle cup"} & right
    table = gvcci.generate([s], gvcci.GvcciConfig(pick_commands=("",), place=None))
    assert sum(t == "left cup" for t in table.text) == 1  # once, not three times


def test_same_category_and_attribute() -> None:
    s = scene([("cup", "red", 50, 100), ("cup", "blue", 120, 100), ("cup", "red", 250, 100)])
    red_left, blue, red_right = (expressions_of(s, k) for k in range(3))
    assert {"leftmost red cup", "left red cup", "red cup"} <= red_left
    assert {"rightmost red cup", "right red cup"} <= red_right
    assert "leftmost red cup" not in red_right and "blue cup" in blue
    table = gvcci.generate([s], gvcci.GvcciConfig(pick_commands=("",), place=None))
    assert "III/category+attribute" in set(table.template)


def test_cup_next_to_ball_and_in_front() -> None:
    s = scene([("cup", "", 100, 100), ("ball", "", 160, 110)])
    assert {"cup next to ball", "cup on the left side of ball"} <= expressions_of(s, 0)
    assert {"ball next to cup", "ball on the right side of cup"} <= expressions_of(s, 1)
    s = scene([("cup", "", 100, 100), ("ball", "", 105, 180)])
    assert "cup behind ball" in expressions_of(s, 0)  # "behind", not "behind of"
    assert "ball in front of cup" in expressions_of(s, 1)


def test_place_instruction_and_its_shifted_box() -> None:
    s = scene([("cup", "", 100, 100), ("ball", "", 300, 180)])
    table = gvcci.generate([s], gvcci.GvcciConfig(pick_commands=("pick",)))
    rows = np.flatnonzero(table.text == "place it on the right side of the cup")
    assert len(rows) == 1
    i = rows[0]
    # the reference box moved right by its own width (30) plus 20% of it: dx = 36
    np.testing.assert_allclose(table.box[i], [85 + 36, 85, 115 + 36, 115], atol=1e-4)
    np.testing.assert_allclose(table.reference_box[i], [85, 85, 115, 115])
    assert table.action[i] == "place" and table.preposition[i] == "on the right side of"
    assert "pick the cup" in set(table.text)
    behind = np.flatnonzero(table.text == "place it in behind the cup")[0]
    np.testing.assert_allclose(table.box[behind], [85, 85 - 18, 115, 115 - 18], atol=1e-4)
    # the official robot code's offsets, scaled isotropically by 372 / 640: (+58.125, +29.06)
    official = gvcci.generate(
        [s], gvcci.GvcciConfig(place=gvcci.PlaceConfig(shift="official"), pick_commands=("pick",))
    )
    k = np.flatnonzero(official.text == "place it on the right side of the cup")[0]
    s_ = 372 / 640
    np.testing.assert_allclose(
        official.box[k], [85 + 100 * s_, 85 + 50 * s_, 115 + 100 * s_, 115 + 50 * s_], atol=1e-4
    )


def test_rows_are_unique_and_versioned() -> None:
    s = scene([("cup", "", 100, 100), ("can", "", 160, 100), ("can", "", 200, 100)])
    table = gvcci.generate([s])
    keys = set(zip(table.image_id, map(tuple, table.box.round(3).tolist()), table.text))
    assert len(keys) == len(table)
    assert set(table.generator_version) == {gvcci.VERSION} and set(table.generator) == {"gvcci"}


def test_preprocess_filters() -> None:
    boxes = np.array(
        [
            [0, 0, 30, 30],
            [2, 2, 31, 31],
            [100, 100, 250, 200],
            [200, 10, 230, 40],
            [300, 10, 330, 40],
        ]
    )
    det = Detections(boxes, ["cup", "cup", "cup", "table", "ball"], [0.5, 0.9, 0.9, 0.9, 0.1])
    objs = preprocess(
        [SceneInput("i", W, H, det)], PreprocessConfig(classes=load_class_list(), min_score=0.2)
    )
    # box 0 overlaps the higher-scoring box 1; box 2 covers > 7% of the image; table is not a
    # manipulable class; the ball is under the score threshold
    np.testing.assert_array_equal(objs.boxes, boxes[[1]])


def test_attributes_from_an_attribute_detection() -> None:
    det = Detections(np.array([[10, 10, 40, 40], [100, 10, 130, 40]]), ["cup", "cup"], [0.9, 0.9])
    attr = Detections(
        np.array([[11, 11, 40, 41], [100, 60, 130, 90]]),
        ["cup", "cup"],
        [0.8, 0.8],
        ["red", "blue"],
        [0.6, 0.9],
    )
    objs = preprocess([SceneInput("i", W, H, det, attr)], PreprocessConfig())
    assert list(objs.attributes) == ["red", ""]  # the second attribute box does not overlap


def test_pseudoq_templates() -> None:
    s = scene([("cup", "", 40, 100), ("cup", "", 300, 100)], size=40)
    table = pseudoq.generate([s], pseudoq.PseudoqConfig(pick_commands=("",), place=None))
    texts = set(table.text)
    assert {"cup", "cup left", "cup on the left", "left cup", "cup right", "right cup"} <= texts
    # PseudoQ drops boxes under 1/64 of the image
    tiny = scene([("cup", "", 40, 100)], size=20)
    assert len(pseudoq.generate([tiny])) == 0


def test_registry_did_you_mean() -> None:
    assert get_generator("pseudoq").version == pseudoq.VERSION
    with pytest.raises(UnknownNameError, match="Did you mean 'gvcci'"):
        get_generator("gvci")


def test_both_generators_on_the_real_env1_detections(real_dir: Path) -> None:
    from vgpi.formats.official import read_detections

    dets = read_detections(
        real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    )
    scenes = [SceneInput(k, W, H, d) for k, d in sorted(dets.items())]
    table = gvcci.generate(scenes)
    families = {t.split("/")[0] for t in table.template}
    relations = {t.split("/")[1] for t in table.template}
    # no attribute file was published: the attribute template (III) and relation type 2 need one
    assert families == {"I", "II", "IV", "V"} and relations == {
        "name",
        "category",
        "nearby",
        "location",
    }
    assert len(set(table.image_id)) == 540
    counts = np.unique(table.image_id.astype(str), return_counts=True)[1]
    assert counts.min() > 0
    pq = pseudoq.generate(scenes)
    assert len(pq) > 0 and set(pq.generator) == {"pseudoq"}


def test_gvcci_emits_every_family_on_vgpi_sim(sim_built: Path) -> None:
    from vgpi.formats import hf

    table = hf.read_instructions(sim_built, "train-env1")
    mine = table.select(table.generator == "gvcci")
    assert {t.split("/")[0] for t in mine.template} == {"I", "II", "III", "IV", "V"}
    assert {"category", "category+attribute", "nearby"} <= {t.split("/")[1] for t in mine.template}
    assert {"gvcci", "pseudoq"} == set(table.generator)


def test_generate_cli_writes_every_format(tmp_path: Path, real_dir: Path) -> None:
    import json

    import torch

    from vgpi.cli import main

    det = real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    for suffix in ("parquet", "jsonl", "pth"):
        out = tmp_path / f"g.{suffix}"
        assert (
            main(
                [
                    "generate",
                    "--method",
                    "pseudoq",
                    "--detections",
                    str(det),
                    "--image-size",
                    "372x216",
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
    get_rows = torch.load(tmp_path / "g_get.pth", weights_only=True)
    set_rows = torch.load(tmp_path / "g_set.pth", weights_only=True)
    assert get_rows[0][1] == "useless placeholder" and len(get_rows[0][2]) == 4
    assert not any(r[3].startswith("place it") for r in get_rows)
    assert set_rows and all(r[3].startswith("place it") for r in set_rows)
    assert not (tmp_path / "g.pth").exists()
    first = json.loads((tmp_path / "g.jsonl").read_text().splitlines()[0])
    assert first["generator"] == "pseudoq" and first["uid"].startswith("pseudoq/")


def test_gvcci_plus_ordinals_and_the_robots_view() -> None:
    from dataclasses import replace

    from vgpi.generators import gvcci_plus

    # three cups in a row, the middle one nearest the camera (largest y), and a red ball
    s = scene(
        [("cup", "", 50, 80), ("cup", "", 150, 150), ("cup", "", 250, 80), ("ball", "red", 320, 60)]
    )
    base = gvcci.GvcciConfig(pick_commands=("",), place=None)
    plain = gvcci.generate([s], base)
    plus = gvcci_plus.generate([s], gvcci_plus.GvcciPlusConfig(base=base, frames=()))
    left, middle, right = (texts_of(plus, s.detections.boxes[k]) for k in range(3))
    assert {"first cup from the left", "third cup from the right"} <= left
    assert {"second cup from the left", "second cup from the right"} <= middle
    assert {"cup closest to the robot", "cup at the front"} <= middle
    assert "cup farthest from the robot" in left | right and "cup at the front" not in left
    assert not any("from the left" in t for t in texts_of(plus, s.detections.boxes[3]))  # alone
    assert set(plain.text) <= set(plus.text)  # GVCCI's rows stay
    framed = gvcci_plus.generate([s], gvcci_plus.GvcciPlusConfig(base=base))
    extra = set(framed.text) - set(plus.text)
    assert len(framed) == 2 * len(plus) and extra
    assert all(any(t.startswith(f.split("{}")[0]) for f in gvcci_plus.FRAMES) for t in extra)
    assert (framed.generator == "gvcci+").all() and len(set(framed.uid.tolist())) == len(framed)
    again = gvcci_plus.generate([s], replace(gvcci_plus.GvcciPlusConfig(base=base)))
    assert list(again.text) == list(framed.text)  # seeded
