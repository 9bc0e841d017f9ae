"""A `DataLoader` collate function for the `scenes` config, whose rows hold a variable number of
detections and objects (the instruction configs batch with torch's default collate)."""

from __future__ import annotations

from typing import Any

VARIABLE = ("detections", "attribute_detections", "objects")


def collate_scenes(batch: list[dict[str, Any]]) -> dict[str, Any]:
    """Fixed-size fields stacked by torch's default collate; detections, objects, images and the
    encoded PNGs kept as lists (one entry per scene, None where a scene has none)."""
    from torch.utils.data import default_collate

    out: dict[str, Any] = {}
    for key in batch[0]:
        values = [row[key] for row in batch]
        if key in VARIABLE or key in ("image", "depth_png", "instance_png") or None in values:
            out[key] = values
        else:
            try:
                out[key] = default_collate(values)
            except (TypeError, RuntimeError):  # e.g. images of different sizes
                out[key] = values
    return out
