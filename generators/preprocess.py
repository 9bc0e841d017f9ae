"""Detection preprocessing shared by the generators: every image's detections in one flat table.

All images are processed together (boxes padded per image where pairs are compared), so the
cost is a few numpy calls for the whole dataset instead of a Python loop over boxes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from importlib.resources import files

import numpy as np

from vgpi.boxes import box_area
from vgpi.model import Detections


def load_class_list(name: str = "manipulable_classes.txt") -> frozenset[str]:
    """A class list shipped with vgpi (one class a line; `#` starts a comment)."""
    text = files("vgpi.generators").joinpath(name).read_text(encoding="utf-8")
    return frozenset(
        line.split("#")[0].strip() for line in text.splitlines() if line.split("#")[0].strip()
    )


@dataclass(frozen=True)
class SceneInput:
    """What a generator reads of one image: its size and its detections."""

    image_id: str
    width: int
    height: int
    detections: Detections
    attribute_detections: Detections | None = None


@dataclass(frozen=True)
class PreprocessConfig:
    """The detection filters of the GVCCI pipeline (defaults) or of PseudoQ (see `pseudoq`)."""

    classes: frozenset[str] | None = None  # None keeps every class
    min_score: float = 0.0  # the official GVCCI script defines 0.4 but never applies it
    max_area_fraction: float | None = 0.07
    min_area_fraction: float | None = None
    overlap_iou: float = 0.4
    attribute_iou: float = 0.5
    attribute_score: float = 0.4
    top_n: int | None = None


@dataclass(frozen=True)
class Objects:
    """Kept detections of every image, flat: row k is object k of image `image[k]`."""

    image: np.ndarray  # (K,) int index into `image_ids`
    image_ids: tuple[str, ...]
    sizes: np.ndarray  # (I, 2) width, height per image
    boxes: np.ndarray  # (K, 4)
    scores: np.ndarray
    labels: np.ndarray  # (K,) object str
    attributes: np.ndarray  # (K,) object str, "" when none

    def __len__(self) -> int:
        return len(self.boxes)

    def select(self, keep: np.ndarray) -> Objects:
        """The objects where `keep` is true (a boolean mask or indices), in their order."""
        return Objects(
            self.image[keep],
            self.image_ids,
            self.sizes,
            self.boxes[keep],
            self.scores[keep],
            self.labels[keep],
            self.attributes[keep],
        )


def top_n_per_image(
    image: np.ndarray, scores: np.ndarray, n: int, eligible: np.ndarray | None = None
) -> np.ndarray:
    """Mask of the `n` highest-scoring eligible objects of each image."""
    eligible = np.ones(len(image), bool) if eligible is None else eligible
    out = np.zeros(len(image), bool)
    idx = np.flatnonzero(eligible)
    if len(idx) == 0:
        return out
    order = idx[np.lexsort((-scores[idx], image[idx]))]
    starts = np.searchsorted(image[order], image[order], side="left")
    out[order[np.arange(len(order)) - starts < n]] = True
    return out


def _flatten(scenes: Sequence[SceneInput], attr: bool = False):
    dets = [(s.attribute_detections if attr else s.detections) for s in scenes]
    counts = np.array([0 if d is None else len(d) for d in dets])
    image = np.repeat(np.arange(len(scenes)), counts)
    nonempty = [d for d in dets if d is not None and len(d)]
    if not nonempty:
        z = np.zeros(0)
        return image, np.zeros((0, 4), np.float32), z, np.zeros(0, object), np.zeros(0, object), z
    boxes = np.concatenate([d.boxes for d in nonempty])
    scores = np.concatenate([d.scores for d in nonempty])
    labels = np.array([lab for d in nonempty for lab in d.labels], dtype=object)
    attrs = np.array([a for d in nonempty for a in d.attributes], dtype=object)
    ascores = np.concatenate([d.attribute_scores for d in nonempty])
    return image, boxes, scores, labels, attrs, ascores


def _padded(image: np.ndarray, n_images: int, values: np.ndarray, fill: float):
    """Scatter per-object `values` into an (I, Nmax, ...) array; also return the slot of each object."""
    counts = np.bincount(image, minlength=n_images)
    nmax = int(counts.max()) if len(counts) and counts.max() > 0 else 1
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(len(image)) - starts[image]
    out = np.full((n_images, nmax, *values.shape[1:]), fill, dtype=values.dtype)
    out[image, slot] = values
    return out, slot


def _iou_padded(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    lt = np.maximum(pa[:, :, None, :2], pb[:, None, :, :2])
    rb = np.minimum(pa[:, :, None, 2:], pb[:, None, :, 2:])
    wh = np.clip(rb - lt, 0, None)
    inter = wh[..., 0] * wh[..., 1]
    union = box_area(pa)[:, :, None] + box_area(pb)[:, None, :] - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def pairwise_iou_within_images(
    image: np.ndarray, boxes: np.ndarray, n_images: int
) -> tuple[np.ndarray, np.ndarray]:
    """(I, N, N) IoU of the boxes of each image (padding rows are empty boxes) and each box's slot."""
    pb, slot = _padded(image, n_images, boxes.astype(np.float64), 0.0)
    return _iou_padded(pb, pb), slot


def _drop_overlaps(
    image: np.ndarray, boxes: np.ndarray, scores: np.ndarray, n_images: int, thresh: float
) -> np.ndarray:
    """Keep-mask: a box goes when it overlaps (IoU > thresh) a higher-scoring box of its image.

    This is the official rule (every pair compared, the lower score dropped), not greedy NMS.
    Ties keep the earlier box, as the official loop does.
    """
    if len(boxes) == 0:
        return np.zeros(0, bool)
    iou, slot = pairwise_iou_within_images(image, boxes, n_images)
    ps, _ = _padded(image, n_images, scores.astype(np.float64), -np.inf)
    nmax = ps.shape[1]
    idx = np.arange(nmax)
    earlier = idx[None, :] < idx[:, None]  # [a, b]: b comes before a
    beaten = (ps[:, None, :] > ps[:, :, None]) | (
        (ps[:, None, :] == ps[:, :, None]) & earlier[None]
    )
    dropped = ((iou > thresh) & beaten).any(2)
    return ~dropped[image, slot]


def preprocess(scenes: Sequence[SceneInput], config: PreprocessConfig) -> Objects:
    """Filter every image's detections and attach attributes; vectorised over all images."""
    n = len(scenes)
    sizes = np.array([(s.width, s.height) for s in scenes], np.float64).reshape(-1, 2)
    image, boxes, scores, labels, attrs, ascores = _flatten(scenes)
    keep = np.ones(len(boxes), bool)
    if config.classes is not None:
        classes = config.classes
        keep &= np.fromiter((lab in classes for lab in labels.tolist()), bool, len(labels))
    keep &= scores >= config.min_score
    frac = box_area(boxes) / (sizes[image, 0] * sizes[image, 1]) if len(boxes) else np.zeros(0)
    if config.max_area_fraction is not None:
        keep &= frac <= config.max_area_fraction
    if config.min_area_fraction is not None:
        keep &= frac >= config.min_area_fraction
    image, boxes, scores, labels, attrs, ascores = (
        a[keep] for a in (image, boxes, scores, labels, attrs, ascores)
    )
    keep = _drop_overlaps(image, boxes, scores, n, config.overlap_iou)
    image, boxes, scores, labels, attrs, ascores = (
        a[keep] for a in (image, boxes, scores, labels, attrs, ascores)
    )
    if config.top_n is not None and len(boxes):
        keep = top_n_per_image(image, scores, config.top_n)
        image, boxes, scores, labels, attrs, ascores = (
            a[keep] for a in (image, boxes, scores, labels, attrs, ascores)
        )
    attributes = _attach_attributes(scenes, image, boxes, labels, attrs, ascores, config)
    return Objects(
        image, tuple(s.image_id for s in scenes), sizes, boxes, scores, labels, attributes
    )


def _attach_attributes(
    scenes, image, boxes, labels, attrs, ascores, config: PreprocessConfig
) -> np.ndarray:
    """The attribute of each kept object: from a separate attribute detection of the same class
    with IoU > `attribute_iou` and score > `attribute_score` (the best-overlapping one), or else
    from the detection's own attribute when its score passes."""
    out = np.where(ascores > config.attribute_score, attrs, "").astype(object)
    if not any(s.attribute_detections is not None for s in scenes) or len(boxes) == 0:
        return out
    a_image, a_boxes, _, a_labels, a_attrs, a_scores = _flatten(scenes, attr=True)
    ok = (a_scores > config.attribute_score) & (a_attrs != "")
    a_image, a_boxes, a_labels, a_attrs = a_image[ok], a_boxes[ok], a_labels[ok], a_attrs[ok]
    out = np.full(len(boxes), "", dtype=object)
    if len(a_boxes) == 0:
        return out
    n = len(scenes)
    pa, slot = _padded(image, n, boxes.astype(np.float64), 0.0)
    pb, _ = _padded(a_image, n, a_boxes.astype(np.float64), 0.0)
    pl, _ = _padded(a_image, n, a_labels, None)
    pattr, _ = _padded(a_image, n, a_attrs, "")
    iou = _iou_padded(pa, pb)[
        image, slot
    ]  # (K, M): each object against its image's attribute boxes
    iou[pl[image] != labels[:, None]] = 0.0
    best = iou.argmax(1)
    hit = iou[np.arange(len(boxes)), best] > config.attribute_iou
    out[hit] = pattr[image[hit], best[hit]]
    return out
