"""Benchmark: `vgpi eval` of a GET checkpoint on the three test splits, whole process, best of 3.

python benchmarks/bench_eval_model.py runs/gvcci-env1/get_step540.pt vgpi-data/vgpi-sim
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time


def main(model: str, data: str) -> None:
    out = tempfile.mkdtemp()
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "vgpi.cli", "eval", "--model", model, "--data", data, "--split",
             "test-h,test-r,test-e", "--out", out],
            check=True, capture_output=True,
        )  # fmt: skip
        times.append(time.perf_counter() - t0)
    print(
        f"vgpi eval {model} on test-h, test-r, test-e: best {min(times):.1f} s, all {[round(t, 1) for t in times]}"
    )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
