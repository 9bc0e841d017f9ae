"""Benchmark: scoring 1M prediction / ground-truth pairs (IoU, hits, precision, bootstrap CI)."""

from __future__ import annotations

import time

import numpy as np

from vgpi.eval.metrics import Precision


def main() -> None:
    rng = np.random.default_rng(0)
    n = 1_000_000
    xy = rng.uniform(0, 300, (n, 2))
    gt = np.concatenate([xy, xy + rng.uniform(5, 60, (n, 2))], 1)
    pred = gt + rng.normal(0, 5, gt.shape)
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        m = Precision(thresholds=(0.5,))
        m.update(pred, gt)
        r = m.compute()
        best = min(best, time.perf_counter() - t0)
    print(f"scoring {n:,} pairs: {best:.3f} s ({r})")


if __name__ == "__main__":
    main()
