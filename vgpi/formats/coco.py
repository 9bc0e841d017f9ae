"""COCO-style referring-expression JSON (images, annotations, refs, categories) for pycocotools users."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from vgpi.boxes import box_area
from vgpi.model import InstructionTable, Scene


def coco_dict(table: InstructionTable, scenes: dict[str, Scene], split: str) -> dict:
    """One annotation per distinct (image, target box); one ref per instruction, pointing at it.

    Boxes become COCO `[x, y, w, h]`. Categories come from the best-overlapping detection label
    when the scene has detections, else `object`.
    """
    image_ids = sorted(set(table.image_id.tolist()))
    img_index = {k: i + 1 for i, k in enumerate(image_ids)}
    images = [
        {
            "id": img_index[k],
            "file_name": f"{k}.png",
            "width": scenes[k].width,
            "height": scenes[k].height,
        }
        for k in image_ids
    ]
    categories: dict[str, int] = {}
    anns: dict[tuple[str, tuple[float, ...]], dict] = {}
    refs = []
    for i in range(len(table)):
        key = (table.image_id[i], tuple(float(v) for v in table.box[i]))
        ann = anns.get(key)
        if ann is None:
            x1, y1, x2, y2 = key[1]
            name = _category(scenes[key[0]], table.box[i])
            cat = categories.setdefault(name, len(categories) + 1)
            ann = anns[key] = {
                "id": len(anns) + 1,
                "image_id": img_index[key[0]],
                "bbox": [x1, y1, x2 - x1, y2 - y1],
                "area": float(box_area(table.box[i][None])[0]),
                "category_id": cat,
                "iscrowd": 0,
            }
        refs.append(
            {
                "ref_id": i + 1,
                "ann_id": ann["id"],
                "image_id": ann["image_id"],
                "category_id": ann["category_id"],
                "split": split,
                "action": table.action[i],
                "uid": table.uid[i],
                "sentences": [
                    {"raw": table.text[i], "sent": " ".join(table.text[i].lower().split())}
                ],
            }
        )
    return {
        "info": {"description": "VGPI referring expressions (vgpi)"},
        "images": images,
        "annotations": list(anns.values()),
        "refs": refs,
        "categories": [{"id": v, "name": k} for k, v in categories.items()],
    }


def _category(scene: Scene, box: np.ndarray) -> str:
    det = scene.detections
    if len(det) == 0:
        return "object"
    from vgpi.boxes import box_iou

    iou = box_iou(box[None], det.boxes)[0]
    j = int(np.argmax(iou))
    return det.labels[j] if iou[j] > 0.5 else "object"


def write_coco_json(
    path: str | Path, table: InstructionTable, scenes: dict[str, Scene], split: str
) -> Path:
    """Write `coco_dict` to `path` atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(coco_dict(table, scenes, split)), encoding="utf-8")
    os.replace(tmp, path)
    return path
