"""One place geometry for everyone: the annotator's destinations, the rule-based place, the
generators' shifted boxes and the success judge (the paper's human judges) all use this module.

Place instructions follow the paper's protocol: command term ("place it"), relation term ("in
behind"), referring expression ("the yellow cup"). Sides live in the camera-aligned table frame:
`right` is the camera's x axis on the table, `behind` its viewing direction on the table.

The success rule models the three people who judged the real robot: a place counts when the
point is on the table, its direction from the reference's centre is within 45 degrees of the
named side, its distance from the reference's footprint is at most `k` times the reference's
size, and it is on free table (outside every other object's footprint; the picked object has
left its own). Why these numbers, from first principles rather than from Test-E:

- 45 degrees: the four sides split the plane into four quadrants; a point nearer to one side's
  axis than to the next one's is "on that side" (a judge asked left or behind picks the nearer).
- k = 1.5: "next to it on the left" stops reading as "next to" once the gap exceeds about one
  to two widths of the reference (so the reference still anchors the place); 1.5 is the middle
  of that range. `vgpi replay` reports k = 1, 1.5 and 2 side by side.
- free table: a judge rejects a place on top of, or into, another object; with `strict`, half
  the picked object's radius around the point must also be clear (it has to fit there).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from vgpi.boxes import shift_boxes

SIDES = ("left", "right", "front", "behind")
SIDE_ANGLE_DEG = 45.0
DISTANCE_K = 1.5
RULE_MARGIN_M = 0.03  # the rule's gap past the reference's footprint: a gripper finger's clearance
PAPER_TERMS = {
    "left": "on the left side of",
    "right": "on the right side of",
    "front": "in front of",
    "behind": "in behind",
}
# relation terms a place instruction may use, longest first so "on the left side of" wins over "left"
_TERMS = {
    "left": ("on the left side of", "to the left of", "on the left of", "left of", "left"),
    "right": ("on the right side of", "to the right of", "on the right of", "right of", "right"),
    "front": ("in front of", "to the front of", "before", "front"),
    "behind": ("in behind of", "in behind", "behind of", "behind", "in back of", "back of"),
}
_TERM_RE = re.compile(
    r"\b("
    + "|".join(
        re.escape(t)
        for t in sorted((t for ts in _TERMS.values() for t in ts), key=len, reverse=True)
    )
    + r")\b",
    re.IGNORECASE,
)
_SIDE_OF = {t: side for side, ts in _TERMS.items() for t in ts}
# the official robot code's place offsets at 640 x 480 (image y down)
OFFICIAL_OFFSETS_640x480 = {
    "right": (100.0, 50.0),
    "left": (-100.0, 50.0),
    "front": (0.0, 100.0),
    "behind": (0.0, -100.0),
}


@dataclass(frozen=True)
class PlaceParse:
    """A place instruction split as the paper's rule-based method splits it."""

    command: str  # "place it"
    relation_term: str  # "in behind"
    side: str  # one of SIDES
    expression: str  # "the yellow cup"


def parse_place(text: str) -> PlaceParse | None:
    """Command, the FIRST relation term, and the referring expression after it; None without a
    relation term (the reference expression itself may hold direction words: "the left cup")."""
    m = _TERM_RE.search(text)
    if m is None:
        return None
    expression = re.sub(r",?\s*please\W*$", "", text[m.end() :].strip(" .,!?"), flags=re.I)
    if not expression:
        return None
    return PlaceParse(
        text[: m.start()].strip(" ,"), m.group(1).lower(), _SIDE_OF[m.group(1).lower()], expression
    )


def side_vectors(camera_pose: np.ndarray) -> dict[str, np.ndarray]:
    """Unit vectors on the table (world x, y) of each side, from a camera-to-world pose."""
    r = np.asarray(camera_pose, np.float64)[:3, :3]
    right = r[:2, 0] / np.linalg.norm(r[:2, 0])
    forward = r[:2, 2] / np.linalg.norm(r[:2, 2])
    return {"left": -right, "right": right, "behind": forward, "front": -forward}


def footprints(centers: np.ndarray, extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of each object's footprint on the table (world x, y)."""
    c = np.asarray(centers, np.float64)[:, :2]
    h = np.asarray(extents, np.float64)[:, :2] / 2
    return c - h, c + h


def distance_to_footprints(point: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Distance (m) from a table point to each footprint rectangle (0 inside)."""
    p = np.asarray(point, np.float64)[:2]
    d = np.clip(np.maximum(lo - p, p - hi), 0, None)
    return np.linalg.norm(d, axis=1)


@dataclass(frozen=True)
class Verdict:
    ok: bool
    reason: str  # "" when ok


def judge_place(
    point: np.ndarray | None,
    side: str,
    reference: int,
    picked: int,
    instance_ids: np.ndarray,
    centers: np.ndarray,
    extents: np.ndarray,
    camera_pose: np.ndarray,
    on_table: bool = True,
    k: float = DISTANCE_K,
    strict: bool = False,
) -> Verdict:
    """Would the judges accept an object placed at `point` (world, on the table) for "place it
    <side> <reference>"? Objects are the scene's ground truth (3D centres and extents)."""
    if point is None or not np.isfinite(point).all():
        return Verdict(False, "no place point")
    if not on_table:
        return Verdict(False, "not on the table")
    ids = np.asarray(instance_ids)
    ref = np.flatnonzero(ids == reference)
    if not len(ref):
        return Verdict(False, "the reference object is not in the scene")
    r = int(ref[0])
    lo, hi = footprints(centers, extents)
    centre = (lo[r] + hi[r]) / 2
    offset = np.asarray(point, np.float64)[:2] - centre
    direction = side_vectors(camera_pose)[side]
    norm = np.linalg.norm(offset)
    if (
        norm == 0
        or np.degrees(np.arccos(np.clip(offset @ direction / norm, -1, 1))) > SIDE_ANGLE_DEG
    ):
        return Verdict(False, f"not {side} of the reference")
    size = float(np.max(hi[r] - lo[r]))
    dist = distance_to_footprints(point, lo, hi)
    if dist[r] > k * size:
        return Verdict(False, "too far from the reference")
    others = ids != picked
    clear = 0.0
    if strict:
        p = np.flatnonzero(ids == picked)
        clear = float(np.max(hi[p[0]] - lo[p[0]])) / 4 if len(p) else 0.0  # half the radius
    if (dist[others] <= clear).any():
        return Verdict(False, "on another object")
    return Verdict(True, "")


def rule_destination(
    ref_centre: np.ndarray,
    ref_size: float,
    side: str,
    camera_pose: np.ndarray,
    margin: float = RULE_MARGIN_M,
) -> np.ndarray:
    """The rule-based place in metres: the reference footprint moved along the named side by its
    own extent plus a margin; the point (world x, y) where the picked object goes."""
    return np.asarray(ref_centre, np.float64)[:2] + side_vectors(camera_pose)[side] * (
        ref_size + margin
    )


FORESHORTENING = 0.5  # image depth of a round footprint per unit of its width (chosen on val)


def shift_box_by_size(
    box: np.ndarray, side: str, margin: float = 0.2, foreshortening: float = FORESHORTENING
) -> np.ndarray:
    """The generators' B~ in the image (detections carry no metric geometry), the image twin of
    `rule_destination`: the reference box moved to the named side by its own footprint size plus
    `margin` of it. The footprint's size is the box width (round objects); across the image
    (left / right) it shows whole, along the viewing direction (front = down, behind = up)
    foreshortened by `foreshortening` (the box height would count the object's height too).
    0.5 was chosen on the val split (generated B~ of its references accepted by the judges'
    rule: 30/34; 0.7: 22/34; 1.0: 17/34), never on Test-E."""
    b = np.asarray(box, np.float64).reshape(-1, 4)
    w = b[:, 2] - b[:, 0]
    dx = {"left": -w, "right": w}.get(side, 0.0 * w) * (1 + margin)
    dy = {"front": w, "behind": -w}.get(side, 0.0 * w) * foreshortening * (1 + margin)
    return shift_boxes(b, dx, dy)


def official_shift(box: np.ndarray, side: str, width: int) -> np.ndarray:
    """The official robot code's pixel offsets, scaled isotropically by width / 640: the robot's
    camera gave 640 x 480 images and an isotropic scale keeps the offsets' direction (a per-axis
    scale to 372 x 216 would turn "left" into "left and toward the robot")."""
    dx, dy = OFFICIAL_OFFSETS_640x480[side]
    s = width / 640.0
    return shift_boxes(np.asarray(box, np.float64).reshape(-1, 4), dx * s, dy * s)
