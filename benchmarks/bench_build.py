"""Benchmark: `vgpi build --source` on an official-format release at full VGPI size.

825 images (540 + 135 train, 60 + 60 + 30 test) and 252,380 generated instructions (the paper's
97,448 + 114,422 ENV1 and 19,511 + 20,999 ENV2), plus 212 / 180 / 68+68 test instructions.
The fixture is written first (not timed); the build runs in a child process so its wall time and
peak memory (max RSS) are its own. Usage: python benchmarks/bench_build.py [--keep DIR]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vgpi.testing import write_release


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--keep", type=Path, help="write the fixture here and keep it")
    args = parser.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="vgpi-bench-"))
    t0 = time.perf_counter()
    write_release(
        root / "release",
        test_images=(60, 60, 30),
        test_instructions=(212, 180, 68),
        train_images=(540, 135),
        generated=(97_448 + 114_422, 19_511 + 20_999),
    )
    print(f"fixture written in {time.perf_counter() - t0:.1f} s: {root / 'release'}")
    t0 = time.perf_counter()
    cmd = [
        sys.executable,
        "-m",
        "vgpi.cli",
        "build",
        "--source",
        str(root / "release"),
        "--out",
        str(root / "built"),
    ]
    subprocess.run(cmd, check=True, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"vgpi build: {wall:.1f} s wall, peak RSS {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
