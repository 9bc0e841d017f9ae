import numpy as np
import pytest
import torch

from vgpi.boxes import Boxes, box_area, box_iou, box_problems, paired_iou, shift_boxes
from vgpi.errors import DataError


def reference_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The textbook formula in torch (what torchvision.ops.box_iou computes)."""
    a, b = torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    lt = torch.max(a[:, None, :2], b[None, :, :2])
    rb = torch.min(a[:, None, 2:], b[None, :, 2:])
    wh = (rb - lt).clamp(min=0)
    inter = wh[..., 0] * wh[..., 1]
    return (inter / (area_a[:, None] + area_b[None, :] - inter)).numpy()


def random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    xy = rng.uniform(0, 300, (n, 2))
    wh = rng.uniform(1, 80, (n, 2))
    return np.concatenate([xy, xy + wh], 1)


def test_iou_matches_reference_on_random_boxes() -> None:
    rng = np.random.default_rng(0)
    a, b = random_boxes(rng, 50), random_boxes(rng, 70)
    np.testing.assert_allclose(box_iou(a, b), reference_iou(a, b), atol=1e-6)
    np.testing.assert_allclose(paired_iou(a, b[:50]), np.diag(reference_iou(a, b[:50])), atol=1e-6)


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        ([0, 0, 2, 1], [1, 0, 3, 1], 1 / 3),  # half overlap of equal boxes
        ([0, 0, 2, 2], [0, 0, 2, 1], 0.5),  # exactly 0.5
        ([0, 0, 1, 1], [1, 0, 2, 1], 0.0),  # touching edges
        ([0, 0, 0, 0], [0, 0, 0, 0], 0.0),  # zero-area boxes: no union, IoU 0 (not NaN)
        ([0, 0, 1, 1], [0, 0, 1, 1], 1.0),
    ],
)
def test_iou_hand_computed(a: list, b: list, expected: float) -> None:
    assert box_iou(np.array([a]), np.array([b]))[0, 0] == pytest.approx(expected)


def test_iou_empty_shapes_and_symmetry() -> None:
    a = random_boxes(np.random.default_rng(1), 5)
    assert box_iou(np.zeros((0, 4)), a).shape == (0, 5)
    assert box_iou(a, np.zeros((0, 4))).shape == (5, 0)
    np.testing.assert_allclose(box_iou(a, a[::-1]), box_iou(a[::-1], a).T)


def test_plus_one_area() -> None:
    assert box_area(np.array([[0, 0, 9, 9]]))[0] == 81
    assert box_area(np.array([[0, 0, 9, 9]]), plus_one=True)[0] == 100


def test_boxes_dataclass_validates_shape() -> None:
    with pytest.raises(DataError, match=r"expected shape \(N, 4\), got \(3, 3\)"):
        Boxes(np.zeros((3, 3)))
    with pytest.raises(DataError, match="finite"):
        Boxes(np.array([[0, 0, np.nan, 1]]))
    b = Boxes(np.array([[0, 0, 2, 2], [1, 1, 3, 5]]))
    assert len(b[np.array([False, True])]) == 1
    assert len(Boxes.empty()) == 0
    assert not b.xyxy.flags.writeable


def test_box_problems_names_each_kind() -> None:
    boxes = np.array([[0, 0, 10, 10], [5, 5, 4, 8], [0, 0, np.nan, 1], [300, 0, 400, 10]])
    found = dict(box_problems(boxes, 372, 216))
    assert set(found) == {1, 2, 3}
    assert "inverted" in found[1] and "not finite" in found[2] and "outside" in found[3]


def test_shift_leaves_input_untouched() -> None:
    a = np.array([[0, 0, 1, 1]], np.float32)
    out = shift_boxes(a, 2, -1)
    assert out.tolist() == [[2, -1, 3, 0]] and a.tolist() == [[0, 0, 1, 1]]


def test_iou_matches_pycocotools_on_random_boxes() -> None:
    mask = pytest.importorskip("pycocotools.mask", reason="pycocotools is a dev dependency")
    rng = np.random.default_rng(2)
    a, b = random_boxes(rng, 40), random_boxes(rng, 60)
    xywh = lambda x: np.concatenate([x[:, :2], x[:, 2:] - x[:, :2]], 1)  # noqa: E731
    expected = mask.iou(xywh(a), xywh(b), [0] * len(b))
    np.testing.assert_allclose(box_iou(a, b), expected, atol=1e-6)
