"""Benchmark: the full-scale VGPI-Sim build (`vgpi build`, 880 scenes rendered, detected, annotated).

Runs the build in a child process so its wall time and peak memory are its own.
Usage: python benchmarks/bench_sim.py [--scale 1.0] [--seed 0]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    out = Path(tempfile.mkdtemp(prefix="vgpi-sim-bench-")) / "vgpi-sim"
    cmd = [
        sys.executable,
        "-m",
        "vgpi.cli",
        "build",
        "--out",
        str(out),
        "--seed",
        str(args.seed),
        "--scale",
        str(args.scale),
    ]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    size_mb = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / 1e6
    print(
        f"vgpi build (VGPI-Sim, scale {args.scale}): {wall:.1f} s wall, peak RSS {peak_mb:.0f} MB, {size_mb:.0f} MB on disk"
    )


if __name__ == "__main__":
    main()
