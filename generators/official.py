"""`gvcci-official`: the official GVCCI script's behaviour exactly, bugs included, as a reference
point users can cite (JHKim-snu/GVCCI `instruction_generation/generate_instructions.py`).

Written from the script's behaviour (not its code), one image at a time, on purpose plain Python:
it is a reference, not the fast path (`gvcci` is). What it reproduces, each as the script does:

- the class list is the official `non_filtering_classes.txt` (each line minus its last
  character, as the script reads it), passed in: vgpi does not ship the release's files;
- a box whose x1 or y1 is 0 becomes 1; a box with x1 > x2 or y1 > y2 is dropped;
- boxes over 7% of the image are dropped (objects only, not attribute detections); every pair
  with IoU > 0.4 (no +1) drops its lower-scoring box (ties drop the later one); the score
  threshold 0.4 is defined there and never applied;
- attributes: an attribute detection of a listed class names its best attribute when that
  attribute's score exceeds 0.4 (and the attribute word is cut out of the class name when the
  class contains it); overlapping attribute detections are removed the same way; each object
  then takes the attribute of the LAST attribute detection of its class with IoU > 0.5;
- relations between every two objects (any classes) from centre offsets in pixels: `next to`,
  `on the left/right side of` (|dx| < 120, |dy| < 45, |dx| > |dy|), `behind of` / `in front
  of` (|dx| < 45, |dy| < 120, |dy| > |dx|);
- the table location only for the LAST object of each class (thirds of the width, the top two
  fifths of the height);
- same-class relations: rightmost / leftmost (a 30 px gap to the next), left / right (three
  times each for classes of exactly three), middle / center, in front / in behind (30 px); the
  same-class-and-attribute relations never fire (the script resets its grouping inside the loop);
- `topn` is 100 whatever is asked; no bare-noun template; expressions in the script's order, then
  the same list again with `pick the `, `grasp the `, `fetch the ` in front; duplicates kept;
- `each_image_query`: with `sample_per_image=10` the script's `random.sample` (seed 777, images
  in the given order); by default every expression (the full set the script samples from).

Boxes come in as the reader gives them (float32), so a relation exactly at a threshold may read
differently from the script's float64 values. Pick instructions only: the script writes no place
instructions.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vgpi.generators.preprocess import SceneInput
from vgpi.model import InstructionTable

VERSION = "official-8618e18"  # the commit of generate_instructions.py it follows

COMMANDS = ("pick the ", "grasp the ", "fetch the ")


@dataclass(frozen=True)
class OfficialConfig:
    """The script's settings (its argparse defaults)."""

    classes: frozenset[str]
    max_area_fraction: float = 0.07
    overlap_iou: float = 0.4
    attribute_iou: float = 0.5
    attribute_score: float = 0.4
    align_px: float = 30.0
    sample_per_image: int | None = None
    seed: int = 777


def read_official_class_list(path: str | Path) -> frozenset[str]:
    """`non_filtering_classes.txt` read as the script reads it: each line minus its last character."""
    with open(path, encoding="utf-8") as f:
        return frozenset(line[:-1] for line in f)


def _iou(a: list[float], b: list[float]) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w < 0 or h < 0 or w * h == 0:
        return 0.0
    inter = w * h
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def _fix(box: list[float]) -> list[float] | None:
    box = list(box)
    if box[0] == 0:
        box[0] = 1.0
    if box[1] == 0:
        box[1] = 1.0
    return None if box[0] > box[2] or box[1] > box[3] else box


def _drop_overlaps(items: list[dict], iou_thresh: float) -> dict[str, list[dict]]:
    """Every pair over the threshold drops its lower-scoring member; then group by class."""
    dropped: set[int] = set()
    for i in range(len(items) - 1):
        for j in range(i + 1, len(items)):
            if _iou(items[i]["box"], items[j]["box"]) > iou_thresh:
                dropped.add(i if items[i]["score"] < items[j]["score"] else j)
    groups: dict[str, list[dict]] = {}
    for k, item in enumerate(items):
        if k not in dropped:
            groups.setdefault(item["class"], []).append(item)
    return groups


def _objects(scene: SceneInput, config: OfficialConfig) -> dict[str, list[dict]]:
    items = []
    area = scene.width * scene.height
    det = scene.detections
    for k in range(len(det)):
        if det.labels[k] not in config.classes:
            continue
        box = _fix([float(v) for v in det.boxes[k]])
        if box is None or (box[2] - box[0]) * (box[3] - box[1]) / area > config.max_area_fraction:
            continue
        items.append(
            {"class": det.labels[k], "box": box, "score": float(det.scores[k]), "attr": None}
        )
    groups = _drop_overlaps(items, config.overlap_iou)
    adet = scene.attribute_detections
    if adet is None:
        return groups
    attr_items = []
    for k in range(len(adet)):
        cls = adet.labels[k]
        if cls not in config.classes:
            continue
        attr = (
            adet.attributes[k] if float(adet.attribute_scores[k]) > config.attribute_score else None
        )
        if attr is not None and attr in cls:
            cls = cls.replace(f"{attr} ", "")
        box = _fix([float(v) for v in adet.boxes[k]])
        if box is not None:
            attr_items.append(
                {"class": cls, "box": box, "score": float(adet.scores[k]), "attr": attr}
            )
    attr_groups = _drop_overlaps(attr_items, config.overlap_iou)
    for cls, objs in groups.items():
        for obj in objs:
            for cand in attr_groups.get(cls, []):
                if (
                    cand["attr"] is not None
                    and _iou(obj["box"], cand["box"]) > config.attribute_iou
                ):
                    obj["attr"] = cand["attr"]  # the last match wins
    return groups


def _name(obj: dict) -> str:
    return f"{obj['attr']} {obj['class']}" if obj["attr"] is not None else obj["class"]


def _relations(groups: dict[str, list[dict]], width: int, height: int, align: float) -> None:
    flat = [obj for objs in groups.values() for obj in objs]
    centers = [((o["box"][0] + o["box"][2]) / 2, (o["box"][1] + o["box"][3]) / 2) for o in flat]
    for i, obj in enumerate(flat):
        obj["between"] = []
        for j, other in enumerate(flat):
            if i == j:
                continue
            dx, dy = centers[i][0] - centers[j][0], centers[i][1] - centers[j][1]
            if abs(dx) < 120 and abs(dy) < 45 and abs(dx) > abs(dy):
                obj["between"].append(f"next to {_name(other)}")
                side = "left" if dx < 0 else "right"
                obj["between"].append(f"on the {side} side of {_name(other)}")
            if abs(dx) < 45 and abs(dy) < 120 and abs(dy) > abs(dx):
                obj["between"].append(
                    f"behind of {_name(other)}" if dy < 0 else f"in front of {_name(other)}"
                )
    for objs in groups.values():
        for obj in objs:
            obj["location"], obj["horizontal"], obj["vertical"] = [], [], []
        c = np.array(
            [((o["box"][0] + o["box"][2]) / 2, (o["box"][1] + o["box"][3]) / 2) for o in objs]
        )
        last = objs[-1]  # the script's leftover loop index: only the last object of a class
        cx, cy = c[-1]
        top = cy < height * 2 / 5
        if cx > width * 2 / 3:
            last["location"] += ["right side"] + (["top right"] if top else [])
        elif cx < width / 3:
            last["location"] += ["left side"] + (["top left"] if top else [])
        elif width * 2 / 3 > cx > width / 3:
            last["location"] += ["middle", "center"] + (["top middle", "top center"] if top else [])
        n = len(objs)
        if n < 2:
            continue
        xmin, xmax = int(np.argmin(c[:, 0])), int(np.argmax(c[:, 0]))
        ymin, ymax = int(np.argmin(c[:, 1])), int(np.argmax(c[:, 1]))
        xs, ys = c[:, 0].argsort(), c[:, 1].argsort()
        if c[xs[-1], 0] - c[xs[-2], 0] > align:
            objs[xmax]["horizontal"].append("rightmost")
        if c[xs[1], 0] - c[xs[0], 0] > align:
            objs[xmin]["horizontal"].append("leftmost")
        if n == 3:
            for k in range(3):
                objs[xmin]["horizontal"].append("left")
                objs[xmax]["horizontal"].append("right")
                if k not in (xmin, xmax):
                    objs[k]["horizontal"] += ["middle", "center"]
        elif n == 2:
            objs[xmin]["horizontal"].append("left")
            objs[xmax]["horizontal"].append("right")
        else:
            objs[xmax]["horizontal"].append("right")
            objs[xmin]["horizontal"].append("left")
            objs[int(xs[n // 2])]["horizontal"] += ["middle", "center"]
        if c[ymax, 1] - c[ys[-2], 1] > align:
            objs[ymax]["vertical"].append("in front")
        if c[ys[1], 1] - c[ymin, 1] > align:
            objs[ymin]["vertical"].append("in behind")


def _expressions(flat: list[dict]) -> list[tuple[list[float], str, str]]:
    out: list[tuple[list[float], str, str]] = []
    for o in flat:
        a, c, box = o["attr"], o["class"], o["box"]
        if a is not None:
            out.append((box, f"{a} {c}", "official/attr-noun"))
        for loc in o["location"]:
            out.append((box, f"{_name(o)} on the {loc} of the table", "official/location"))
        for r in o["horizontal"]:
            out.append(
                (box, f"{r} {a} {c}" if a is not None else f"{r} {c}", "official/horizontal")
            )
        for r in o["vertical"]:
            out.append((box, f"{_name(o)} {r}", "official/vertical"))
        for r in o["between"]:
            out.append((box, f"{_name(o)} {r}", "official/between"))
    return out


def generate(scenes: Sequence[SceneInput], config: OfficialConfig) -> InstructionTable:
    """The official script's samples for `scenes`, in their order (pick instructions only)."""
    rng = random.Random(config.seed)
    cols: dict[str, list] = {"image_id": [], "text": [], "box": [], "template": []}
    for scene in scenes:
        groups = _objects(scene, config)
        _relations(groups, scene.width, scene.height, config.align_px)
        flat = [obj for objs in groups.values() for obj in objs]  # topn 100: never binds here
        if len(flat) > 100:
            drop = set(np.argsort([o["score"] for o in flat])[: len(flat) - 100].tolist())
            flat = [o for k, o in enumerate(flat) if k not in drop]
        bare = _expressions(flat)
        rows = bare + [(b, cmd + t, tm) for cmd in COMMANDS for b, t, tm in bare]
        if config.sample_per_image is not None and len(rows) >= config.sample_per_image:
            rows = rng.sample(rows, config.sample_per_image)
        for box, text, tmpl in rows:
            cols["image_id"].append(scene.image_id)
            cols["text"].append(text)
            cols["box"].append(box[:4])
            cols["template"].append(tmpl)
    n = len(cols["text"])
    return InstructionTable.from_columns(
        uid=np.arange(n),
        image_id=cols["image_id"],
        action=["pick"] * n,
        text=cols["text"],
        box=np.array(cols["box"], np.float32).reshape(-1, 4),
        template=cols["template"],
        generator="gvcci-official",
        generator_version=VERSION,
    )
