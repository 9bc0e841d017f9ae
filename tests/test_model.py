import numpy as np
import pytest

from vgpi.errors import DataError
from vgpi.model import Detections, Instruction, InstructionTable, Scene


def test_detections_validate_lengths() -> None:
    with pytest.raises(DataError, match="expected 2 values"):
        Detections(np.zeros((2, 4)), ("a", "b"), np.zeros(3))
    with pytest.raises(DataError, match="expected 2 labels"):
        Detections(np.zeros((2, 4)), ("a",), np.zeros(2))


def test_detections_mask_and_empty() -> None:
    d = Detections(np.array([[0, 0, 1, 1], [0, 0, 2, 2]]), ("cup", "can"), [0.9, 0.4])
    sub = d[d.scores > 0.5]
    assert sub.labels == ("cup",) and len(sub) == 1 and sub.attributes == ("",)
    assert len(Detections.empty()) == 0
    np.testing.assert_allclose(d.areas, [1, 4])


def test_instruction_rejects_bad_values() -> None:
    with pytest.raises(DataError, match="empty"):
        Instruction("u", "img", "pick", "  ", np.zeros(4))
    with pytest.raises(DataError, match="pick or place"):
        Instruction("u", "img", "push", "x", np.zeros(4))  # type: ignore[arg-type]
    with pytest.raises(DataError, match="4 numbers"):
        Instruction("u", "img", "pick", "x", np.zeros(3))


def test_scene_checks_depth_shape() -> None:
    with pytest.raises(DataError, match=r"depth must be \(2, 3\)"):
        Scene("s", "env1", 3, 2, depth=np.zeros((3, 2)))


def test_instruction_table_round_trip() -> None:
    rows = [
        Instruction("a", "i", "pick", "pick the cup", np.array([0, 0, 1, 1])),
        Instruction(
            "b",
            "i",
            "place",
            "place it left of the can",
            np.array([1, 1, 2, 2]),
            np.array([3, 3, 4, 4]),
            "left",
        ),
    ]
    table = InstructionTable.from_instructions(rows)
    assert len(table) == 2
    assert table[0].reference_box is None
    assert table[1].reference_box.tolist() == [3, 3, 4, 4]
    assert len(InstructionTable.concat([table, table]).select(np.array([0, 3]))) == 2


def test_attribute_detections_reach_the_detections() -> None:
    import numpy as np

    from vgpi.model import Detections

    det = Detections(
        np.array([[0, 0, 10, 10], [50, 50, 60, 60]], np.float32),
        ("cup", "ball"),
        np.array([0.9, 0.8]),
    )
    attr = Detections(
        np.array([[1, 1, 10, 10], [50, 50, 60, 60], [0, 0, 10, 10]], np.float32),
        ("cup", "bowl", "cup"),
        np.array([0.7, 0.7, 0.7]),
        ("red", "blue", "white"),
        np.array([0.9, 0.9, 0.3]),
    )
    merged = det.with_attributes_from(attr)
    # the cup takes "red" (the same class, score over 0.4; "white" scores too low); the ball
    # gets nothing from a bowl
    assert merged.attributes == ("red", "") and merged.attribute_scores[0] == np.float32(0.9)


def test_group_features_rank_proposals_within_their_category_and_colour() -> None:
    from vgpi.models.get import group_features, pair_features

    boxes = np.array(
        [[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10], [5, 20, 15, 30]], np.float32
    )
    labels, colours = ["cup", "cup", "cup", "bowl"], ["red", "blue", "red", ""]
    g = group_features(boxes, labels, colours)
    # category group: ranks from the left 0, 1, 2 (/4), from the right 2, 1, 0; the bowl alone
    assert np.allclose(g[:3, 0], [0, 0.25, 0.5]) and np.allclose(g[:3, 1], [0.5, 0.25, 0])
    assert np.allclose(g[3, :4], 0) and g[3, 4] == 0
    # colour + category group: the two red cups are first and second from the left
    assert np.allclose(g[[0, 2], 6], [0, 0.25]) and g[1, 10] == 0
    p = pair_features(boxes, labels, colours, 100, 100)
    assert p.shape == (4, 4, 9) and p[0, 2, 6] == 1 and p[0, 3, 6] == 0 and p[0, 2, 7] == 1
    assert np.isclose(p[0, 1, 0], 0.8)  # 20 px to the right of a 100 px image, x4


def test_selecting_rows_keeps_every_column() -> None:
    """`select` once dropped the ground-truth target and the place region (they came back -1 /
    NaN): a build that wrote a test config in chunks lost its targets."""
    table = InstructionTable.from_columns(
        uid=["a", "b", "c"],
        image_id=["i", "i", "j"],
        action=["pick", "place", "pick"],
        text=["x", "y", "z"],
        box=np.arange(12, dtype=np.float32).reshape(3, 4),
        generator="g",
        target_instance=np.array([4, -1, 7], np.int32),
        place_region=np.array([[np.nan] * 4, [1, 2, 3, 4], [np.nan] * 4], np.float32),
    )
    part = table.select(np.array([1, 2]))
    assert part.target_instance.tolist() == [-1, 7]
    assert part.place_region[0].tolist() == [1, 2, 3, 4] and np.isnan(part.place_region[1]).all()
