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
