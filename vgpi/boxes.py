"""Box geometry shared by every part of vgpi: xyxy float pixels, continuous coordinates, no +1."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgpi.errors import DataError


def as_xyxy(boxes: object, name: str = "boxes") -> np.ndarray:
    """Return `boxes` as a C-contiguous (N, 4) float32 array; raise DataError on any other shape."""
    arr = np.asarray(boxes, dtype=np.float32)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 4)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise DataError(f"{name}: expected shape (N, 4), got {tuple(arr.shape)}")
    return np.ascontiguousarray(arr)


def box_area(xyxy: np.ndarray, plus_one: bool = False) -> np.ndarray:
    """Areas of (N, 4) boxes; `plus_one` counts pixels inclusively as old detection code does."""
    xyxy = np.asarray(xyxy, dtype=np.float64)
    one = 1.0 if plus_one else 0.0
    w = np.clip(xyxy[..., 2] - xyxy[..., 0] + one, 0.0, None)
    h = np.clip(xyxy[..., 3] - xyxy[..., 1] + one, 0.0, None)
    return w * h


def box_iou(a: np.ndarray, b: np.ndarray, plus_one: bool = False) -> np.ndarray:
    """(N, M) IoU matrix of two box sets; 0 where the union is empty; safe on N or M = 0."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    one = 1.0 if plus_one else 0.0
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt + one, 0.0, None)
    inter = wh[..., 0] * wh[..., 1]
    union = box_area(a, plus_one)[:, None] + box_area(b, plus_one)[None, :] - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def paired_iou(a: np.ndarray, b: np.ndarray, plus_one: bool = False) -> np.ndarray:
    """IoU of a[i] with b[i] for two (N, 4) arrays: the diagonal of box_iou without the N x N cost."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    if a.shape != b.shape:
        raise DataError(f"paired_iou: shapes differ, {a.shape} vs {b.shape}")
    one = 1.0 if plus_one else 0.0
    w = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]) + one, 0.0, None)
    h = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]) + one, 0.0, None)
    inter = w * h
    union = box_area(a, plus_one) + box_area(b, plus_one) - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def paired_giou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Generalized IoU of a[i] with b[i] (Rezatofighi et al. 2019): IoU minus the share of the
    smallest enclosing box that the union leaves empty; in [-1, 1]."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    iou = paired_iou(a, b)
    w = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0.0, None)
    h = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0.0, None)
    union = box_area(a) + box_area(b) - w * h
    hull = (np.maximum(a[:, 2], b[:, 2]) - np.minimum(a[:, 0], b[:, 0])) * (
        np.maximum(a[:, 3], b[:, 3]) - np.minimum(a[:, 1], b[:, 1])
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(hull > 0, iou - (hull - union) / np.where(hull > 0, hull, 1.0), iou)


BOX_FORMATS = ("xyxy", "xywh", "cxcywh")


def to_xyxy(boxes: np.ndarray, fmt: str = "xyxy") -> np.ndarray:
    """(N, 4) boxes in `fmt` (xyxy corners, xywh COCO corner + size, cxcywh centre + size) as
    float64 xyxy."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    if fmt == "xyxy":
        return b.copy()
    if fmt == "xywh":
        return np.concatenate([b[:, :2], b[:, :2] + b[:, 2:]], 1)
    if fmt == "cxcywh":
        return np.concatenate([b[:, :2] - b[:, 2:] / 2, b[:, :2] + b[:, 2:] / 2], 1)
    raise DataError(f"unknown box format {fmt!r}; use one of {', '.join(BOX_FORMATS)}")


def box_centers(xyxy: np.ndarray) -> np.ndarray:
    """(N, 2) centres of (N, 4) boxes."""
    xyxy = np.asarray(xyxy, dtype=np.float64)
    return np.stack([(xyxy[..., 0] + xyxy[..., 2]) / 2, (xyxy[..., 1] + xyxy[..., 3]) / 2], -1)


def shift_boxes(xyxy: np.ndarray, dx: np.ndarray | float, dy: np.ndarray | float) -> np.ndarray:
    """Boxes translated by (dx, dy) pixels, x to the right and y down; the caller's array is untouched."""
    out = np.array(xyxy, dtype=np.float32, copy=True).reshape(-1, 4)
    dx = np.asarray(dx, dtype=np.float32)
    dy = np.asarray(dy, dtype=np.float32)
    out[:, [0, 2]] += dx.reshape(-1, 1) if dx.ndim else dx
    out[:, [1, 3]] += dy.reshape(-1, 1) if dy.ndim else dy
    return out


def clip_boxes(
    xyxy: np.ndarray, width: np.ndarray | float, height: np.ndarray | float
) -> np.ndarray:
    """Boxes clipped to their image rectangle [0, width] x [0, height] (one size, or one a box)."""
    out = np.array(xyxy, dtype=np.float32, copy=True).reshape(-1, 4)
    w = np.asarray(width, np.float32).reshape(-1, 1)
    h = np.asarray(height, np.float32).reshape(-1, 1)
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, w)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, h)
    return out


def box_problems(
    xyxy: np.ndarray, width: np.ndarray | float, height: np.ndarray | float, tol: float = 1e-3
) -> list[tuple[int, str]]:
    """(index, message) for every box that is not finite, inverted, empty or outside its image."""
    xyxy = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    width = np.broadcast_to(np.asarray(width, dtype=np.float64), (len(xyxy),))
    height = np.broadcast_to(np.asarray(height, dtype=np.float64), (len(xyxy),))
    finite = np.isfinite(xyxy).all(1)
    x1, y1, x2, y2 = xyxy.T
    with np.errstate(invalid="ignore"):
        inverted = finite & ((x1 >= x2) | (y1 >= y2))
        outside = (
            finite
            & ~inverted
            & ((x1 < -tol) | (y1 < -tol) | (x2 > width + tol) | (y2 > height + tol))
        )
    out: list[tuple[int, str]] = []
    for i in np.flatnonzero(~finite | inverted | outside):
        box = ",".join(f"{v:g}" for v in xyxy[i])
        if not finite[i]:
            out.append((int(i), f"box [{box}] is not finite"))
        elif inverted[i]:
            out.append((int(i), f"box [{box}] is inverted or empty (needs x1 < x2 and y1 < y2)"))
        else:
            out.append((int(i), f"box [{box}] lies outside the {width[i]:g} x {height[i]:g} image"))
    return out


@dataclass(frozen=True)
class Boxes:
    """An (N, 4) float32 set of xyxy pixel boxes, validated on construction."""

    xyxy: np.ndarray

    def __post_init__(self) -> None:
        arr = as_xyxy(self.xyxy)
        if not np.isfinite(arr).all():
            raise DataError("boxes: every coordinate must be finite")
        arr.setflags(write=False)
        object.__setattr__(self, "xyxy", arr)

    @classmethod
    def empty(cls) -> Boxes:
        return cls(np.zeros((0, 4), np.float32))

    def __len__(self) -> int:
        return len(self.xyxy)

    def __getitem__(self, index: object) -> Boxes:
        return Boxes(self.xyxy[index].reshape(-1, 4))

    @property
    def area(self) -> np.ndarray:
        return box_area(self.xyxy)

    @property
    def centers(self) -> np.ndarray:
        return box_centers(self.xyxy)

    def iou(self, other: Boxes) -> np.ndarray:
        return box_iou(self.xyxy, other.xyxy)
