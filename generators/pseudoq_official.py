"""`pseudoq-official`: Pseudo-Q's published generator exactly, as a reference point users can cite
(LeapLabTHU/Pseudo-Q `pseudo_sample_generation/pseudo_query_generation.py`).

Written from the script's behaviour (not its code), one image at a time, in plain Python. What it
reproduces, each as the script does:

- every class is kept; people and clothes classes come from Pseudo-Q's own lists
  (`data/statistic/detect_{people,hat,shirt,pants,shoes}_classes.txt`, each line minus its last
  character), passed in as a folder: vgpi does not ship them;
- a box whose x1 or y1 is 0 becomes 1, a box with x1 > x2 or y1 > y2 is dropped; people and things
  under 1/64 of the image are dropped (clothes are not); overlapping boxes (IoU > 0.4) are removed
  within people, clothes and things separately (the lower score goes, ties the later one);
- attributes: the best attribute of an attribute detection when its score exceeds 0.3 (cut out of
  the class name when the class contains it), overlaps removed the same way, the last match with
  IoU > 0.5 of the same class wins;
- clothes go to every person who holds over 75% of their box (hats in the top quarter, pants in
  the lower half);
- spatial words per class among all its objects (people and things): left / right when the centres
  span over 50 px (middle / center for the third of three; for more, by the image's quarters),
  top / bottom likewise (the "top" test compares y with a quarter of the WIDTH, as the script
  does), behind / front from area ratios (< 0.4, > 0.8 for the others of four or more);
- the targets: the top 3 by score, people first (only people when there are more than 3);
- templates in the script's order, people's clothing templates included; no command words; with
  `sample_per_image=10` the script's `random.sample` (seed 20211024, images in the given order);
  by default every expression.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vgpi.generators.official import _drop_overlaps, _fix, _iou
from vgpi.generators.preprocess import SceneInput
from vgpi.model import InstructionTable

VERSION = "official-08b7e1f"  # the commit of pseudo_query_generation.py it follows
CLOTHES = ("hat", "shirt", "pants", "shoes")


@dataclass(frozen=True)
class PseudoqOfficialConfig:
    """The script's settings (its argparse defaults) and Pseudo-Q's class lists."""

    people: frozenset[str]
    clothes: dict[str, frozenset[str]]  # hat / shirt / pants / shoes -> classes
    min_area_fraction: float = 0.015625
    overlap_iou: float = 0.4
    attribute_iou: float = 0.5
    attribute_score: float = 0.3
    topn: int = 3
    sample_per_image: int | None = None
    seed: int = 20211024


def read_class_dir(folder: str | Path) -> tuple[frozenset[str], dict[str, frozenset[str]]]:
    """Pseudo-Q's people and clothes lists from its `data/statistic` folder, read as it reads them."""
    folder = Path(folder)

    def read(name: str) -> frozenset[str]:
        with open(folder / f"detect_{name}_classes.txt", encoding="utf-8") as f:
            return frozenset(line[:-1] for line in f)

    return read("people"), {c: read(c) for c in CLOTHES}


def _group_of(cls: str, config: PseudoqOfficialConfig) -> str:
    if cls in config.people:
        return "people"
    if any(cls in v for v in config.clothes.values()):
        return "clothes"
    return "things"


def _items(det, config: PseudoqOfficialConfig, with_attr: bool) -> dict[str, list[dict]]:
    groups: dict[str, list[dict]] = {"people": [], "clothes": [], "things": []}
    for k in range(len(det)):
        cls, attr = det.labels[k], None
        if with_attr and float(det.attribute_scores[k]) > config.attribute_score:
            attr = det.attributes[k]
            if attr in cls:
                cls = cls.replace(f"{attr} ", "")
        box = _fix([float(v) for v in det.boxes[k]])
        if box is not None:
            item = {
                "class": cls,
                "box": box,
                "score": float(det.scores[k]),
                "attr": attr,
                "spatial": [],
            }
            g = _group_of(cls, config)
            if g == "people":
                item["clothes"] = {c: None for c in CLOTHES}
            groups[g].append(item)
    return groups


def _inside_share(a: list[float], b: list[float]) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    inter = 0.0 if w < 0 or h < 0 else w * h
    return inter / ((a[2] - a[0]) * (a[3] - a[1]))


def _spatial(groups: dict[str, list[dict]], width: int, height: int) -> None:
    for objs in groups.values():
        n = len(objs)
        if n < 2:
            continue
        c = np.array(
            [((o["box"][0] + o["box"][2]) / 2, (o["box"][1] + o["box"][3]) / 2) for o in objs]
        )
        xmin, xmax = int(np.argmin(c[:, 0])), int(np.argmax(c[:, 0]))
        ymin, ymax = int(np.argmin(c[:, 1])), int(np.argmax(c[:, 1]))
        if c[xmax, 0] - c[xmin, 0] > 50:
            objs[xmin]["spatial"].append("left")
            objs[xmax]["spatial"].append("right")
            for k in range(n):
                if k in (xmin, xmax) or n < 3:
                    continue
                if n == 3:
                    objs[k]["spatial"] += ["middle", "center"]
                elif c[k, 0] > width * 3 / 4:
                    objs[k]["spatial"].append("right")
                elif c[k, 0] < width / 4:
                    objs[k]["spatial"].append("left")
                else:
                    objs[k]["spatial"] += ["middle", "center"]
        if c[ymax, 1] - c[ymin, 1] > 50:
            objs[ymax]["spatial"].append("bottom")
            objs[ymin]["spatial"].append("top")
            for k in range(n):
                if k in (ymin, ymax):
                    continue
                if c[k, 1] > height * 3 / 4:
                    objs[k]["spatial"].append("bottom")
                elif c[k, 1] < width / 4:  # the script's quarter of the width
                    objs[k]["spatial"].append("top")
        area = np.array([(o["box"][2] - o["box"][0]) * (o["box"][3] - o["box"][1]) for o in objs])
        amin, amax = int(np.argmin(area)), int(np.argmax(area))
        if area[amin] / area[amax] < 0.4:
            objs[amin]["spatial"].append("behind")
            objs[amax]["spatial"].append("front")
            if n > 3:
                for k in range(n):
                    if k in (amin, amax):
                        continue
                    ratio = area[k] / area[amax]
                    if ratio < 0.4:
                        objs[k]["spatial"].append("behind")
                    elif ratio > 0.8:
                        objs[k]["spatial"].append("front")


def _dress(
    people: dict[str, list[dict]], clothes: list[dict], config: PseudoqOfficialConfig
) -> None:
    for cloth in clothes:
        for persons in people.values():
            for person in persons:
                if _inside_share(cloth["box"], person["box"]) <= 0.75:
                    continue
                p, cb = person["box"], cloth["box"]
                height = p[3] - p[1]
                kind = next((k for k in CLOTHES if cloth["class"] in config.clothes[k]), None)
                if kind == "hat" and not (p[3] - (cb[3] + cb[1]) / 2) / height > 0.75:
                    continue
                if kind == "pants" and not (p[3] - (cb[3] + cb[1]) / 2) / height < 0.5:
                    continue
                if kind is not None:
                    person["clothes"][kind] = (person["clothes"][kind] or []) + [cloth]


def _topn(descriptor: dict[str, list[dict]], config: PseudoqOfficialConfig) -> list[dict]:
    def keep(items: list[dict], n: int) -> list[dict]:
        if len(items) <= n:
            return items
        drop = set(np.argsort([o["score"] for o in items])[: len(items) - n].tolist())
        return [o for k, o in enumerate(items) if k not in drop]

    people = [o for cls, objs in descriptor.items() if cls in config.people for o in objs]
    if len(people) > config.topn:
        return keep(people, config.topn)
    things = [o for cls, objs in descriptor.items() if cls not in config.people for o in objs]
    return people + keep(things, config.topn - len(people))


def _noun(o: dict) -> str:
    return f"{o['attr']} {o['class']}" if o["attr"] is not None else o["class"]


def _expressions(objs: list[dict], config: PseudoqOfficialConfig) -> list[tuple[list[float], str]]:
    out: list[tuple[list[float], str]] = []
    for o in objs:
        box, noun = o["box"], _noun(o)
        out.append((box, noun))
        for s in o["spatial"]:
            out.append((box, f"{noun} {s}"))
            if s in ("left", "right"):
                out.append((box, f"{noun} on the {s}"))
            if s in ("front", "behind", "middle", "center"):
                out.append((box, f"{noun} in the {s}"))
            out.append((box, f"{s} {noun}"))
        if o["class"] not in config.people:
            continue
        clothes = [_noun(c) for kind in CLOTHES for c in (o["clothes"][kind] or [])]
        for c in clothes:
            out += [(box, f"{noun} {c}"), (box, f"{c} {noun}")]
        for s in o["spatial"]:
            for c in clothes:
                out += [
                    (box, f"{noun} {c} {s}"), (box, f"{noun} {s} {c}"), (box, f"{c} {noun} {s}"),
                    (box, f"{c} {s} {noun}"), (box, f"{s} {noun} {c}"), (box, f"{s} {c} {noun}"),
                ]  # fmt: skip
                if s in ("left", "right"):
                    out += [(box, f"{noun} {c} on the {s}"), (box, f"{noun} on the {s} {c}"), (box, f"{c} {noun} on the {s}")]  # fmt: skip
                if s in ("front", "behind", "center", "middle"):
                    out += [(box, f"{noun} {c} in the {s}"), (box, f"{noun} in the {s} {c}"), (box, f"{c} {noun} in the {s}")]  # fmt: skip
    return out


def _scene_rows(scene: SceneInput, config: PseudoqOfficialConfig) -> list[tuple[list[float], str]]:
    area = scene.width * scene.height
    groups = _items(scene.detections, config, with_attr=False)
    for g in ("people", "things"):
        groups[g] = [
            o for o in groups[g]
            if (o["box"][2] - o["box"][0]) * (o["box"][3] - o["box"][1]) / area >= config.min_area_fraction
        ]  # fmt: skip
    people = _drop_overlaps(groups["people"], config.overlap_iou)
    clothes = _drop_overlaps(groups["clothes"], config.overlap_iou)
    things = _drop_overlaps(groups["things"], config.overlap_iou)
    if scene.attribute_detections is not None:
        attr = _items(scene.attribute_detections, config, with_attr=True)
        for target, key in ((people, "people"), (clothes, "clothes"), (things, "things")):
            cands = _drop_overlaps(attr[key], config.overlap_iou)
            for cls, objs in target.items():
                for obj in objs:
                    for cand in cands.get(cls, []):
                        if (
                            cand["attr"] is not None
                            and _iou(obj["box"], cand["box"]) > config.attribute_iou
                        ):
                            obj["attr"] = cand["attr"]
    _dress(people, [c for objs in clothes.values() for c in objs], config)
    descriptor = {**people, **things}
    _spatial(descriptor, scene.width, scene.height)
    return _expressions(_topn(descriptor, config), config)


def generate(scenes: Sequence[SceneInput], config: PseudoqOfficialConfig) -> InstructionTable:
    """Pseudo-Q's published samples for `scenes`, in their order (expressions, no commands)."""
    rng = random.Random(config.seed)
    image_ids, texts, boxes = [], [], []
    for scene in scenes:
        rows = _scene_rows(scene, config)
        if config.sample_per_image is not None and len(rows) >= config.sample_per_image:
            rows = rng.sample(rows, config.sample_per_image)
        for box, text in rows:
            image_ids.append(scene.image_id)
            texts.append(text)
            boxes.append(box[:4])
    n = len(texts)
    return InstructionTable.from_columns(
        uid=np.arange(n),
        image_id=image_ids,
        action=["pick"] * n,
        text=texts,
        box=np.array(boxes, np.float32).reshape(-1, 4),
        template=["pseudoq-official"] * n,
        generator="pseudoq-official",
        generator_version=VERSION,
    )
