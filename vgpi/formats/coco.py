"""Referring expressions in the layout of the `refer` API (lichengunc/refer) and MDETR's RefCOCO
loaders: `instances.json` (COCO images, annotations, categories), `refs.json` (the refs, as
`refs(unc).p` holds them, in JSON) and the images beside them in `images/`.

A ref is one instruction: ref_id, ann_id, image_id, file_name, split, category_id, sent_ids and
sentences (`sent_id`, `sent` (lower-cased, tokens joined), `raw`, `tokens`), plus vgpi's `uid`
and `action`. One annotation per distinct (image, target box). A place instruction's target is a
destination on the table, not an object: its category is `place destination` (or place rows
are left out with `include_place=False`).
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np

from vgpi.boxes import box_area, box_iou
from vgpi.model import InstructionTable, Scene

PLACE_CATEGORY = "place destination"
_TOKEN = re.compile(r"[a-z0-9]+(?:'[a-z]+)?")


def tokens(text: str) -> list[str]:
    """Lower-cased word tokens, as refer's `sentences[].tokens`."""
    return _TOKEN.findall(text.lower())


def file_name(image_id: str) -> str:
    """The image's file name in `images/` (namespaced ids keep names unique)."""
    return image_id.replace("/", "_") + ".png"


def refer_dicts(
    table: InstructionTable, scenes: dict[str, Scene], split: str, include_place: bool = True
) -> tuple[dict, list[dict]]:
    """(instances, refs) of one config."""
    keep = np.array([include_place or a != "place" for a in table.action], bool)
    rows = np.flatnonzero(keep)
    image_ids = sorted({str(table.image_id[i]) for i in rows})
    img_index = {k: i + 1 for i, k in enumerate(image_ids)}
    images = [
        {
            "id": img_index[k],
            "file_name": file_name(k),
            "width": scenes[k].width,
            "height": scenes[k].height,
        }
        for k in image_ids
    ]
    categories: dict[str, int] = {}
    anns: dict[tuple[str, tuple[float, ...]], dict] = {}
    refs = []
    for sent_id, i in enumerate(rows, 1):
        image_id = str(table.image_id[i])
        key = (image_id, tuple(float(v) for v in table.box[i]))
        ann = anns.get(key)
        if ann is None:
            x1, y1, x2, y2 = key[1]
            name = (
                PLACE_CATEGORY
                if table.action[i] == "place"
                else _category(scenes[image_id], table.box[i])
            )
            cat = categories.setdefault(name, len(categories) + 1)
            ann = anns[key] = {
                "id": len(anns) + 1,
                "image_id": img_index[image_id],
                "bbox": [x1, y1, x2 - x1, y2 - y1],
                "area": float(box_area(table.box[i][None])[0]),
                "category_id": cat,
                "iscrowd": 0,
            }
        raw = str(table.text[i])
        toks = tokens(raw)
        refs.append(
            {
                "ref_id": sent_id,
                "ann_id": ann["id"],
                "image_id": ann["image_id"],
                "file_name": file_name(image_id),
                "split": split,
                "category_id": ann["category_id"],
                "sent_ids": [sent_id],
                "sentences": [
                    {"sent_id": sent_id, "sent": " ".join(toks), "raw": raw, "tokens": toks}
                ],
                "uid": str(table.uid[i]),
                "action": str(table.action[i]),
            }
        )
    instances = {
        "info": {"description": "VGPI referring expressions (vgpi)"},
        "images": images,
        "annotations": list(anns.values()),
        "categories": [{"id": v, "name": k, "supercategory": k} for k, v in categories.items()],
    }
    return instances, refs


def _category(scene: Scene, box: np.ndarray) -> str:
    det = scene.detections
    if scene.objects is not None and len(scene.objects.boxes):
        iou = box_iou(box[None], scene.objects.boxes)[0]
        j = int(np.argmax(iou))
        if iou[j] > 0.5:
            return scene.objects.categories[j]
    if len(det) == 0:
        return "object"
    iou = box_iou(box[None], det.boxes)[0]
    j = int(np.argmax(iou))
    return det.labels[j] if iou[j] > 0.5 else "object"


def write_refer(
    out_dir: str | Path,
    table: InstructionTable,
    scenes: dict[str, Scene],
    split: str,
    include_place: bool = True,
) -> Path:
    """Write instances.json, refs.json and images/ into `out_dir`, built aside and renamed."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not (out_dir / "refs.json").is_file() and any(out_dir.iterdir()):
        from vgpi.errors import VgpiError

        raise VgpiError(f"{out_dir}: exists and is not a vgpi COCO export; choose another --out")
    instances, refs = refer_dicts(table, scenes, split, include_place)
    tmp = out_dir.parent / f".{out_dir.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        (tmp / "images").mkdir(parents=True)
        by_name = {file_name(k): k for k in {str(i) for i in table.image_id}}
        for img in instances["images"]:
            (tmp / "images" / img["file_name"]).write_bytes(
                scenes[by_name[img["file_name"]]].read_image_bytes()
            )
        (tmp / "instances.json").write_text(json.dumps(instances), encoding="utf-8")
        (tmp / "refs.json").write_text(json.dumps(refs), encoding="utf-8")
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
