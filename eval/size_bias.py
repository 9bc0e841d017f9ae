"""Size bias (the GVCCI paper's Fig. 5): do a model's boxes follow the objects' sizes?

Three area distributions over a split: all objects of its scenes (P_all: ground-truth objects
when the scenes have them, else their detections), the model's predictions for the split's
instructions, and its predictions for an empty instruction (one per image). Areas are taken as
a share of the image area.

- KDE: `scipy.stats.gaussian_kde` with Scott's bandwidth times 3. The paper's footnote says
  "smoothness factor of 3"; that is seaborn's `bw_adjust=3`, which multiplies Scott's factor.
- Scaled Wasserstein distance: `scipy.stats.wasserstein_distance` between the model's areas and
  P_all's, both divided by the largest object area in P_all, so 0 means the same distribution
  and 1 the distance between "every box as small as nothing" and "every box as large as the
  largest object".
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vgpi.boxes import box_area
from vgpi.model import Scene

BANDWIDTH_ADJUST = 3.0


def object_areas(scenes: list[Scene]) -> np.ndarray:
    """Area fractions of every object in the scenes (ground truth, else detections)."""
    out = []
    for s in scenes:
        boxes = s.objects.boxes if s.objects is not None else s.detections.boxes
        out.append(box_area(boxes) / (s.width * s.height))
    return np.concatenate(out) if out else np.zeros(0)


def kde(values: np.ndarray, grid: np.ndarray, adjust: float = BANDWIDTH_ADJUST) -> np.ndarray:
    """Gaussian KDE of `values` on `grid`, Scott's bandwidth times `adjust`."""
    from scipy.stats import gaussian_kde

    values = np.asarray(values, np.float64)
    if len(values) < 2 or np.ptp(values) == 0:
        return np.zeros_like(grid)
    k = gaussian_kde(values)
    k.set_bandwidth(k.scotts_factor() * adjust)
    return k(grid)


def scaled_wasserstein(model_areas: np.ndarray, all_areas: np.ndarray) -> float:
    """Wasserstein-1 distance of the two area samples, divided by the largest object area."""
    from scipy.stats import wasserstein_distance

    scale = float(np.max(all_areas)) if len(all_areas) else 1.0
    return float(
        wasserstein_distance(np.asarray(model_areas) / scale, np.asarray(all_areas) / scale)
    )


@dataclass(frozen=True)
class SizeBias:
    split: str
    model: str
    all_areas: np.ndarray
    instructed_areas: np.ndarray
    empty_areas: np.ndarray

    def to_dict(self) -> dict:
        def stats(v: np.ndarray) -> dict:
            return {
                "n": len(v),
                "mean": float(np.mean(v)) if len(v) else None,
                "median": float(np.median(v)) if len(v) else None,
            }

        return {
            "split": self.split,
            "model": self.model,
            "bandwidth": f"scott x {BANDWIDTH_ADJUST:g}",
            "area_unit": "fraction of the image area",
            "all_objects": stats(self.all_areas),
            "with_instruction": {
                **stats(self.instructed_areas),
                "scaled_wasserstein": scaled_wasserstein(self.instructed_areas, self.all_areas),
            },
            "empty_instruction": {
                **stats(self.empty_areas),
                "scaled_wasserstein": scaled_wasserstein(self.empty_areas, self.all_areas),
            },
            "largest_object_area": float(np.max(self.all_areas)) if len(self.all_areas) else None,
        }


def plot(results: list[SizeBias], path: str | Path) -> Path:
    """Two rows (with the instruction, with an empty one), a column per result, P_all beside the
    model, a dotted line at the largest object area; PNG written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        2, len(results), figsize=(4 * len(results), 5.5), squeeze=False, sharex=True
    )
    top = max((float(np.max(r.all_areas)) for r in results if len(r.all_areas)), default=0.1)
    grid = np.linspace(0, top * 1.6, 400)
    for c, r in enumerate(results):
        for row, (areas, label) in enumerate(
            ((r.instructed_areas, "with instruction"), (r.empty_areas, "empty instruction"))
        ):
            ax = axes[row, c]
            ax.fill_between(
                grid, kde(r.all_areas, grid), alpha=0.3, color="gray", label="all objects"
            )
            ax.plot(grid, kde(areas, grid), color="C0" if row == 0 else "C3", label=r.model)
            ax.axvline(float(np.max(r.all_areas)) if len(r.all_areas) else top, ls=":", color="k")
            w = scaled_wasserstein(areas, r.all_areas)
            ax.set_title(f"{r.model} on {r.split}: {label}\nscaled W = {w:.3f}", fontsize=9)
            ax.set_yticks([])
            if row == 1:
                ax.set_xlabel("box area (share of the image)")
            ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def write_json(results: list[SizeBias], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from vgpi.atomic import write_text

    return write_text(path, json.dumps([r.to_dict() for r in results], indent=2) + "\n")
