"""The model protocol of the harness, and the zero-shot baselines.

A grounding model answers, for one scene (image and detections) and several instructions on it,
one box per instruction: `predict(scene, texts) -> (len(texts), 4)` xyxy pixels. The harness
calls it once per image, so a model does its visual work once for all of an image's texts.
"""

from __future__ import annotations

import re
from typing import Protocol, runtime_checkable

import numpy as np

from vgpi.boxes import box_area
from vgpi.model import Scene

MAX_PROPOSAL_FRACTION = 0.25  # proposals over a quarter of the image are scene parts (table, wall)


@runtime_checkable
class GroundingModel(Protocol):
    """What `vgpi eval` scores: a name and a per-image `predict`."""

    name: str

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray: ...


def proposals(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Indices and boxes of the scene's detections that could be objects (not scene parts)."""
    det = scene.detections
    frac = box_area(det.boxes) / (scene.width * scene.height)
    keep = np.flatnonzero(frac <= MAX_PROPOSAL_FRACTION)
    return keep, det.boxes[keep]


def _whole_image(scene: Scene, n: int) -> np.ndarray:
    return np.tile(np.array([0, 0, scene.width, scene.height], np.float32), (n, 1))


class RandomProposal:
    """A proposal drawn at random for each instruction (seeded)."""

    name = "random-proposal"
    needs_proposals = True

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        _, boxes = proposals(scene)
        if len(boxes) == 0:
            return _whole_image(scene, len(texts))
        return boxes[self.rng.integers(len(boxes), size=len(texts))]


class LargestBox:
    """The largest proposal whatever the instruction: the size prior the paper finds in OFA."""

    name = "largest-box"
    needs_proposals = True

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        _, boxes = proposals(scene)
        if len(boxes) == 0:
            return _whole_image(scene, len(texts))
        return np.tile(boxes[np.argmax(box_area(boxes))], (len(texts), 1))


def _words(text: str) -> set[str]:
    return set(re.findall(r"[a-z]+", text.lower()))


class Lexical:
    """The proposal whose detected category (2 points) and attribute (1 point) words occur in the
    instruction; ties go to the higher detection score."""

    name = "lexical"
    needs_proposals = True

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        keep, boxes = proposals(scene)
        if len(boxes) == 0:
            return _whole_image(scene, len(texts))
        det = scene.detections
        labels = [_words(det.labels[i]) for i in keep]
        attrs = [_words(det.attributes[i]) for i in keep]
        scores = det.scores[keep]
        out = np.empty((len(texts), 4), np.float32)
        for t, text in enumerate(texts):
            words = _words(text)
            points = np.array(
                [
                    2.0 * bool(lab and lab <= words) + 1.0 * bool(a and a <= words)
                    for lab, a in zip(labels, attrs)
                ]
            )
            out[t] = boxes[np.lexsort((-scores, -points))[0]]
        return out


BASELINES = {"random-proposal": RandomProposal, "largest-box": LargestBox, "lexical": Lexical}
