"""A simulated object detector with a documented noise model, calibrated to the real ENV1 file.

Noise model, per ground-truth object (visible pixel box b, w x h pixels):

- miss with probability `p_miss` (+ `p_miss_small` when fewer than 150 pixels are visible);
- box jitter: each edge moves by N(0, `jitter` x the side length), clipped to the image;
- category confusion: the Visual Genome label is swapped with the probabilities of `CONFUSIONS`
  (cup -> mug, bear -> teddy bear / toy / stuffed animal, ...);
- attribute: the true colour with `p_attribute_true`, else a similar colour (`SIMILAR_COLOURS`)
  or, rarely, any colour; attribute score from a Beta distribution (lower when wrong);
- score: 0.2 + 0.78 x Beta(2.2, 2.6), lower for small objects.

False positives: scene parts (`table`, `wall`, `floor`) over their visible region, the robot
gripper under a wrong label, object parts (`handle`, `lid`, `ear`, `head`), and background boxes;
then, like the real pipeline (at least 10 boxes an image), low-score boxes are added until there
are `min_boxes`. Calibration targets measured on the real ENV1 file (540 images, 7,281 boxes):
detections per image min 10 / median 13 / max 27, scores 5/25/50/75/95th percentile
0.26 / 0.32 / 0.44 / 0.60 / 0.80, scene-part classes 11.6% of all boxes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgpi.model import Detections
from vgpi.sim.catalog import COLOURS, SIMILAR_COLOURS

CONFUSIONS: dict[str, tuple[tuple[str, float], ...]] = {
    "cup": (("mug", 0.12), ("glass", 0.03)),
    "bear": (("teddy bear", 0.18), ("toy", 0.08), ("stuffed animal", 0.07)),
    "can": (("bottle", 0.05), ("soda can", 0.05)),
    "bottle": (("can", 0.03),),
    "toy": (("toys", 0.10), ("doll", 0.05)),
    "box": (("cardboard box", 0.06),),
    "bowl": (("cup", 0.05), ("plate", 0.03)),
    "ball": (("tennis ball", 0.04), ("apple", 0.03)),
    "apple": (("tomato", 0.08), ("ball", 0.05)),
    "orange": (("ball", 0.08), ("apple", 0.04)),
    "tomato": (("apple", 0.10),),
    "shoe": (("boot", 0.08),),
    "cap": (("hat", 0.20),),
    "flowers": (("flower", 0.15), ("vase", 0.05)),
    "banana": (("bananas", 0.05),),
}
PARTS: dict[str, str] = {
    "cup": "handle",
    "can": "lid",
    "bottle": "lid",
    "bear": "ear",
    "toy": "head",
    "flowers": "flower",
    "box": "tag",
}
ROBOT_LABELS = ("shoe", "engine", "handle", "camera", "headphones")
BACKGROUND_LABELS = ("object", "book", "heart", "board", "cake", "button", "candle", "card")

REAL_ENV1_REFERENCE = {  # measured with `vgpi info --real` on the official detection file
    "detections_per_image": {"min": 10, "median": 13, "max": 27},
    "score_percentiles": {"p5": 0.26, "p25": 0.32, "p50": 0.44, "p75": 0.60, "p95": 0.80},
    "scene_part_share": 0.116,
}


@dataclass(frozen=True)
class NoiseModel:
    """The simulated detector's knobs (defaults calibrated to the real ENV1 detection file)."""

    p_miss: float = 0.05
    p_miss_small: float = 0.20
    jitter: float = 0.06
    p_attribute_true: float = 0.72
    p_attribute_similar: float = 0.20
    p_table: float = 0.92
    p_wall: float = 0.45
    p_floor: float = 0.10
    p_robot: float = 0.60
    p_part: float = 0.18
    background_rate: float = 1.4
    min_boxes: int = 10
    max_boxes: int = 36


def _jitter(box: np.ndarray, scale: float, rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    bw, bh = box[2] - box[0], box[3] - box[1]
    out = box + rng.normal(0.0, scale, 4) * np.array([bw, bh, bw, bh])
    out = np.clip(out, [0, 0, 0, 0], [w, h, w, h])
    if out[2] - out[0] < 2:
        out[2] = min(w, out[0] + 2)
        out[0] = out[2] - 2
    if out[3] - out[1] < 2:
        out[3] = min(h, out[1] + 2)
        out[1] = out[3] - 2
    return out


def _confuse(category: str, rng: np.random.Generator) -> str:
    r = rng.random()
    for label, p in CONFUSIONS.get(category, ()):
        if r < p:
            return label
        r -= p
    return category


def _colour(true: str, rng: np.random.Generator, model: NoiseModel) -> tuple[str, float]:
    r = rng.random()
    if r < model.p_attribute_true:
        return true, float(0.35 + 0.6 * rng.beta(4, 2))
    if r < model.p_attribute_true + model.p_attribute_similar and SIMILAR_COLOURS.get(true):
        options = SIMILAR_COLOURS[true]
        return options[int(rng.integers(len(options)))], float(0.25 + 0.5 * rng.beta(2, 3))
    names = list(COLOURS)
    return names[int(rng.integers(len(names)))], float(0.2 + 0.4 * rng.beta(2, 4))


def detect(
    boxes: np.ndarray,
    categories: list[str],
    colours: list[str],
    pixels: np.ndarray,
    part_boxes: dict[str, np.ndarray],
    width: int,
    height: int,
    rng: np.random.Generator,
    model: NoiseModel = NoiseModel(),
) -> Detections:
    """Simulated detections of one image from its ground truth (see the module docstring)."""
    out_boxes, labels, scores, attrs, ascores = [], [], [], [], []

    def emit(
        box: np.ndarray, label: str, score: float, attr: str = "", ascore: float = 0.0
    ) -> None:
        out_boxes.append(box)
        labels.append(label)
        scores.append(float(np.clip(score, 0.15, 0.98)))
        attrs.append(attr)
        ascores.append(ascore)

    for box, cat, colour, n_pix in zip(boxes, categories, colours, pixels):
        small = n_pix < 150
        if rng.random() < model.p_miss + (model.p_miss_small if small else 0.0):
            continue
        attr, ascore = _colour(colour, rng, model)
        score = 0.2 + 0.78 * rng.beta(2.2, 2.6) * (0.8 if small else 1.0)
        emit(
            _jitter(box, model.jitter, rng, width, height), _confuse(cat, rng), score, attr, ascore
        )
        part = PARTS.get(cat)
        if part and rng.random() < model.p_part:
            x1, y1, x2, y2 = box
            sub = np.array([x1 + 0.5 * (x2 - x1) * rng.random(), y1, x2, y1 + 0.5 * (y2 - y1)])
            emit(_jitter(sub, 0.1, rng, width, height), part, 0.22 + 0.3 * rng.beta(2, 4))
    for name, p in (("table", model.p_table), ("wall", model.p_wall), ("floor", model.p_floor)):
        if name in part_boxes and rng.random() < p:
            emit(
                _jitter(part_boxes[name], 0.02, rng, width, height),
                name,
                0.24 + 0.3 * rng.beta(2, 4),
            )
    if "robot" in part_boxes and rng.random() < model.p_robot:
        label = ROBOT_LABELS[int(rng.integers(len(ROBOT_LABELS)))]
        emit(
            _jitter(part_boxes["robot"], 0.05, rng, width, height),
            label,
            0.25 + 0.4 * rng.beta(2, 3),
        )
    for _ in range(int(rng.poisson(model.background_rate))):
        emit(
            _random_box(rng, width, height),
            BACKGROUND_LABELS[int(rng.integers(len(BACKGROUND_LABELS)))],
            0.24 + 0.25 * rng.beta(1.5, 4),
        )
    while len(out_boxes) < model.min_boxes:
        if len(boxes) and rng.random() < 0.6:  # a loose duplicate of an object, low score
            k = int(rng.integers(len(boxes)))
            emit(
                _jitter(boxes[k], 0.25, rng, width, height),
                _confuse(categories[k], rng),
                0.22 + 0.15 * rng.beta(1.5, 4),
            )
        else:
            emit(
                _random_box(rng, width, height),
                BACKGROUND_LABELS[int(rng.integers(len(BACKGROUND_LABELS)))],
                0.22 + 0.15 * rng.beta(1.5, 4),
            )
    order = np.argsort(-np.asarray(scores), kind="stable")[: model.max_boxes]
    return Detections(
        np.asarray(out_boxes, np.float32)[order].reshape(-1, 4),
        tuple(labels[i] for i in order),
        np.asarray(scores, np.float32)[order],
        tuple(attrs[i] for i in order),
        np.asarray(ascores, np.float32)[order],
    )


def _random_box(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    w, h = rng.uniform(8, 60), rng.uniform(8, 50)
    x, y = rng.uniform(0, width - w), rng.uniform(0, height - h)
    return np.array([x, y, x + w, y + h])
