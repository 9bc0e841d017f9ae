"""precision@k for visual grounding, with documented scoring modes and exact intervals.

Scoring modes (what each computes, and whose definition it follows):

- `paper` (default): continuous coordinates, box areas without +1, a hit when IoU > 0.5,
  precision = hits / N. The GVCCI paper's definition.
- `official`: what the official GVCCI evaluation script prints (JHKim-snu/GVCCI,
  `visual_grounding/OFA/evaluation.py`): areas and intersections with +1 pixel
  (`(x2 - x1 + 1) * (y2 - y1 + 1)`), a hit when IoU > 0.5, and the hit count divided by the
  loop's last index, N - 1, over the whole file (Test-E's pick and place rows together). With
  every sample a hit it reads N / (N - 1) > 100%.
- `ofa`: a hit when IoU >= 0.5, no +1, / N (OFA-Sys/OFA `tasks/mm_tasks/refcoco.py`,
  `_calculate_ap_score`).
- `mdetr`: a hit when the generalized IoU >= 0.5, / N (ashkamath/mdetr `datasets/refexp.py`,
  `RefExpEvaluator.summarize`). GIoU <= IoU, so it is the strictest mode.

Everything is computed in float64. A prediction that is not four finite numbers is never a hit.
Intervals are exact (Clopper-Pearson) binomial intervals of the hit rate; the significance of a
gain between two models on the same instructions is a paired bootstrap (`paired_bootstrap`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vgpi.boxes import paired_giou, paired_iou
from vgpi.errors import VgpiError

ScoringMode = Literal["paper", "official", "ofa", "mdetr"]
SCORING_MODES: tuple[str, ...] = ("paper", "official", "ofa", "mdetr")
SCORING_HELP = {
    "paper": "IoU > 0.5, no +1, / N (the GVCCI paper)",
    "official": "+1-pixel areas, IoU > 0.5, / (N - 1) over the whole file (the official GVCCI evaluation.py)",
    "ofa": "IoU >= 0.5, / N (OFA's refcoco task)",
    "mdetr": "GIoU >= 0.5, / N (MDETR's RefExpEvaluator)",
}


def _check_mode(mode: str) -> None:
    if mode not in SCORING_MODES:
        raise VgpiError(f"unknown scoring mode {mode!r}; use one of {', '.join(SCORING_MODES)}")


def invalid_boxes(pred: np.ndarray) -> np.ndarray:
    """Rows that are not four finite numbers (NaN, inf): never a hit, counted in results."""
    pred = np.asarray(pred, np.float64).reshape(-1, 4)
    return ~np.isfinite(pred).all(1)


def sample_iou(pred: np.ndarray, gt: np.ndarray, mode: str = "paper") -> np.ndarray:
    """The overlap of each prediction with its ground truth under `mode` (GIoU for `mdetr`, IoU
    otherwise); invalid predictions get the lowest value (0, or -1 for GIoU)."""
    _check_mode(mode)
    pred = np.asarray(pred, np.float64).reshape(-1, 4)
    gt = np.asarray(gt, np.float64).reshape(-1, 4)
    bad = invalid_boxes(pred)
    safe = np.where(bad[:, None], 0.0, pred)
    if mode == "mdetr":
        out = paired_giou(safe, gt)
        out[bad] = -1.0
        return out
    out = paired_iou(safe, gt, plus_one=mode == "official")
    out[bad] = 0.0
    return out


def is_correct(iou: np.ndarray, mode: str = "paper", threshold: float = 0.5) -> np.ndarray:
    """Hits at `threshold`: strict (>) for `paper` and `official`, >= for `ofa` and `mdetr`."""
    _check_mode(mode)
    return iou >= threshold if mode in ("ofa", "mdetr") else iou > threshold


def _denominator(n: int, mode: str) -> int:
    return n - 1 if mode == "official" and n > 1 else n


def precision(correct: np.ndarray, mode: str = "paper") -> float:
    """Share of hits; `official` divides by N - 1, as the official script does."""
    n = len(correct)
    if n == 0:
        return float("nan")
    return float(np.sum(correct) / _denominator(n, mode))


def exact_ci(correct: np.ndarray, mode: str = "paper", level: float = 0.95) -> tuple[float, float]:
    """Clopper-Pearson interval of the hit rate (valid at 0 and N hits, unlike a percentile
    bootstrap), on the scale of `precision` (x N / (N - 1) for `official`)."""
    from scipy.special import betaincinv  # the Beta quantile; scipy.stats costs 2 s to import

    n, k = len(correct), int(np.sum(correct))
    if n == 0:
        return (float("nan"), float("nan"))
    a = 1 - level
    lo = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a / 2))
    hi = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1 - a / 2))
    scale = n / _denominator(n, mode)
    return lo * scale, hi * scale


def paired_bootstrap(
    correct_a: np.ndarray, correct_b: np.ndarray, seed: int = 0, resamples: int = 10_000
) -> tuple[float, tuple[float, float], float]:
    """Gain of model b over model a on the same instructions: (gain, its 95% interval, two-sided
    p-value that the gain is 0), resampling instructions with both models' answers together."""
    a = np.asarray(correct_a, np.float64)
    b = np.asarray(correct_b, np.float64)
    if a.shape != b.shape:
        raise VgpiError(f"paired bootstrap needs the same instructions: {a.shape} vs {b.shape}")
    n = len(a)
    if n == 0:
        return float("nan"), (float("nan"), float("nan")), float("nan")
    d = b - a
    rng = np.random.default_rng(seed)
    # only discordant pairs move the mean: resample the counts of (+1, -1, 0) as a multinomial
    counts = np.array([(d > 0).sum(), (d < 0).sum(), (d == 0).sum()])
    draws = rng.multinomial(n, counts / n, size=resamples)
    gains = (draws[:, 0] - draws[:, 1]) / n
    gain = float(d.mean())
    lo, hi = np.quantile(gains, [0.025, 0.975])
    centred = gains - gain
    p = float(np.mean(np.abs(centred) >= abs(gain) - 1e-12)) if gain != 0 else 1.0
    return gain, (float(lo), float(hi)), p


@dataclass(frozen=True)
class PrecisionResult:
    """precision@k of one split: n, the precision at each threshold and its 95% interval."""

    n: int
    mode: str
    precision: dict[float, float]
    ci95: dict[float, tuple[float, float]]

    def __str__(self) -> str:
        parts = [
            f"P@{k:g} {100 * v:.1f} [{100 * self.ci95[k][0]:.1f}, {100 * self.ci95[k][1]:.1f}]"
            for k, v in self.precision.items()
        ]
        return f"n={self.n} ({self.mode}): " + ", ".join(parts)

    def to_dict(self) -> dict:
        return {
            "n": self.n,
            "scoring": self.mode,
            **{f"precision@{k:g}": v for k, v in self.precision.items()},
            **{f"ci95@{k:g}": list(v) for k, v in self.ci95.items()},
        }

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(
            {
                "threshold": list(self.precision),
                "precision": list(self.precision.values()),
                "ci_low": [c[0] for c in self.ci95.values()],
                "ci_high": [c[1] for c in self.ci95.values()],
            }
        )


@dataclass
class Precision:
    """Streaming precision@k: `update` with batches of predictions and ground truth, then `compute`."""

    mode: str = "paper"
    thresholds: tuple[float, ...] = (0.5,)
    _ious: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        _check_mode(self.mode)

    def update(self, pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
        """Add a batch; return its per-sample overlap."""
        iou = sample_iou(pred, gt, self.mode)
        self._ious.append(iou)
        return iou

    def reset(self) -> None:
        self._ious.clear()

    def compute(self) -> PrecisionResult:
        iou = np.concatenate(self._ious) if self._ious else np.zeros(0)
        prec, ci = {}, {}
        for k in self.thresholds:
            hits = is_correct(iou, self.mode, k)
            prec[k] = precision(hits, self.mode)
            ci[k] = exact_ci(hits, self.mode)
        return PrecisionResult(len(iou), self.mode, prec, ci)
