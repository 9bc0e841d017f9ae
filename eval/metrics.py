"""precision@k for visual grounding, with documented scoring modes and bootstrap intervals.

Scoring modes:

- `paper` (default): continuous coordinates, box areas without +1, correct when IoU > 0.5,
  precision = correct / N (the GVCCI paper's definition).
- `official`: what the official GVCCI evaluation script computes, so numbers compare with the
  published ones: box areas with +1 pixel (`(x2 - x1 + 1) * (y2 - y1 + 1)`, also for the
  intersection), correct when IoU > 0.5, and the mean divided by N - 1 instead of N.
- `ofa`: IoU >= 0.5, as OFA's and MDETR's evaluations count a hit (no +1, divided by N).

The 95% interval is a seeded bootstrap over samples. For 0/1 correctness the bootstrap
distribution of the mean is exactly Binomial(N, p) / N, so it is drawn as such: exact, and
O(resamples) instead of O(N x resamples).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vgpi.boxes import paired_iou
from vgpi.errors import VgpiError

ScoringMode = Literal["paper", "official", "ofa"]
SCORING_MODES: tuple[str, ...] = ("paper", "official", "ofa")


def _check_mode(mode: str) -> None:
    if mode not in SCORING_MODES:
        raise VgpiError(f"unknown scoring mode {mode!r}; use one of {', '.join(SCORING_MODES)}")


def sample_iou(pred: np.ndarray, gt: np.ndarray, mode: str = "paper") -> np.ndarray:
    """IoU of each prediction with its ground truth under `mode`; NaN predictions score 0."""
    _check_mode(mode)
    pred = np.asarray(pred, np.float64).reshape(-1, 4)
    gt = np.asarray(gt, np.float64).reshape(-1, 4)
    iou = paired_iou(np.nan_to_num(pred, nan=0.0), gt, plus_one=mode == "official")
    iou[np.isnan(pred).any(1)] = 0.0
    return iou


def is_correct(iou: np.ndarray, mode: str = "paper", threshold: float = 0.5) -> np.ndarray:
    """Hits at `threshold`: strict (>) for `paper` and `official`, >= for `ofa`."""
    _check_mode(mode)
    return iou >= threshold if mode == "ofa" else iou > threshold


def precision(correct: np.ndarray, mode: str = "paper") -> float:
    """Share of hits; `official` divides by N - 1, as the official script does."""
    n = len(correct)
    if n == 0:
        return float("nan")
    denominator = n - 1 if mode == "official" and n > 1 else n
    return float(np.sum(correct) / denominator)


def bootstrap_ci(
    correct: np.ndarray,
    mode: str = "paper",
    seed: int = 0,
    resamples: int = 2000,
    level: float = 0.95,
) -> tuple[float, float]:
    """Seeded bootstrap interval of `precision` (exact Binomial resampling of 0/1 hits)."""
    n = len(correct)
    if n == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    p = float(np.mean(correct))
    counts = rng.binomial(n, p, size=resamples)
    denominator = n - 1 if mode == "official" and n > 1 else n
    lo, hi = np.quantile(counts / denominator, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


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
    seed: int = 0
    _ious: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        _check_mode(self.mode)

    def update(self, pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
        """Add a batch; return its per-sample IoU."""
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
            ci[k] = bootstrap_ci(hits, self.mode, self.seed)
        return PrecisionResult(len(iou), self.mode, prec, ci)
