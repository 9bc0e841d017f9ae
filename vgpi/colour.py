"""An attribute classifier without weights: the colour of an object from its pixels' HSV
statistics, named with the Visual Genome attribute vocabulary (the paper's module 1 predicts
attributes with a Visual Genome attribute head; on a tabletop the attributes it says are mostly
colours). Each pixel of the box's centre votes for a colour; the most voted wins, its share of
the votes is the score.
"""

from __future__ import annotations

import numpy as np

COLOURS = (
    "red", "orange", "yellow", "green", "blue", "purple", "pink", "brown", "white", "gray", "black",
)  # fmt: skip
CENTRE = 0.5  # the share of the box (each side) whose pixels vote: the rim holds background


def pixel_colours(hsv: np.ndarray) -> np.ndarray:
    """Colour index (into COLOURS) of each HSV pixel (OpenCV ranges: H 0-179, S and V 0-255)."""
    h = hsv[..., 0].astype(np.int32)
    s = hsv[..., 1].astype(np.float32) / 255
    v = hsv[..., 2].astype(np.float32) / 255
    out = np.full(h.shape, COLOURS.index("gray"), np.int64)
    hue = np.select(
        [(h < 8) | (h >= 172), h < 20, h < 35, h < 85, h < 130, h < 155],
        [0, 1, 2, 3, 4, 5],
        6,
    )  # red, orange, yellow, green, blue, purple, else (155-171) pink
    chroma = s >= 0.25
    out = np.where(chroma, hue, out)
    # light, weakly saturated reds are pink; dark oranges are brown
    out = np.where(chroma & (hue == 0) & (s < 0.6), COLOURS.index("pink"), out)
    out = np.where(chroma & (hue == 1) & (v < 0.62), COLOURS.index("brown"), out)
    out = np.where(~chroma & (v > 0.62), COLOURS.index("white"), out)
    out = np.where(v < 0.2, COLOURS.index("black"), out)
    return out


def classify_colours(rgb: np.ndarray, boxes: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The colour name and its vote share of each box (xyxy pixels) of an RGB uint8 image."""
    import cv2

    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    height, width = rgb.shape[:2]

    names, scores = [], np.zeros(len(boxes), np.float32)
    for k, (x1, y1, x2, y2) in enumerate(np.asarray(boxes, np.float64).reshape(-1, 4)):
        cx, cy, hw, hh = (
            (x1 + x2) / 2,
            (y1 + y2) / 2,
            (x2 - x1) * CENTRE / 2,
            (y2 - y1) * CENTRE / 2,
        )
        xa, xb = (
            int(np.clip(np.floor(cx - hw), 0, width - 1)),
            int(np.clip(np.ceil(cx + hw), 1, width)),
        )
        ya, yb = (
            int(np.clip(np.floor(cy - hh), 0, height - 1)),
            int(np.clip(np.ceil(cy + hh), 1, height)),
        )
        votes = np.bincount(pixel_colours(hsv[ya:yb, xa:xb]).ravel(), minlength=len(COLOURS))
        best = int(np.argmax(votes))
        names.append(COLOURS[best])
        scores[k] = votes[best] / max(votes.sum(), 1)
    return names, scores


def attribute_scores(names: list[str], scores: np.ndarray, vocabulary: list[str]) -> np.ndarray:
    """(N, len(vocabulary)) float32 rows as the official attribute extractor writes them: the
    colour's score at its vocabulary index, 0 elsewhere (so `vgpi generate` reads them back)."""
    out = np.zeros((len(names), len(vocabulary)), np.float32)
    index = {v: i for i, v in enumerate(vocabulary)}
    for k, name in enumerate(names):
        if name in index:
            out[k, index[name]] = scores[k]
    return out
