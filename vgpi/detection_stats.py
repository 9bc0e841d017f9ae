"""Summary statistics of a detector's output, to set a simulated detector beside a real one."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from vgpi.model import Detections

SCENE_PART_CLASSES = ("table", "wall", "floor", "ceiling", "desk", "rug", "carpet")


def detection_stats(detections: Iterable[Detections]) -> dict:
    """Per-image counts, score percentiles and the share of scene-part classes (for calibration)."""
    dets = list(detections)
    counts = np.array([len(d) for d in dets])
    scores = np.concatenate([d.scores for d in dets]) if dets else np.zeros(0)
    labels = [lab for d in dets for lab in d.labels]
    if not len(scores):
        return {"images": len(dets)}
    pct = np.percentile(scores, [5, 25, 50, 75, 95])
    return {
        "images": len(dets),
        "detections_per_image": {
            "min": int(counts.min()),
            "median": float(np.median(counts)),
            "max": int(counts.max()),
        },
        "score_percentiles": {
            f"p{q}": round(float(v), 3) for q, v in zip((5, 25, 50, 75, 95), pct)
        },
        "scene_part_share": round(
            sum(lab in SCENE_PART_CLASSES for lab in labels) / max(len(labels), 1), 3
        ),
    }
