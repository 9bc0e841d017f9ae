"""Benchmark: `vgpi validate` of a built folder, whole process (imports, every shard's checksum,
every scene image decoded, every instruction row checked), 3 runs.

With `--baseline DIR` (a checkout of another commit) its runs alternate with this checkout's.
Usage: python benchmarks/bench_validate.py [FOLDER] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from generators_real import importable, whole_process  # this folder is on a script's path

RUNS = 3


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folder", nargs="?", type=Path, default=Path("vgpi-data/vgpi-sim"))
    parser.add_argument("--baseline", type=Path, help="a checkout of another commit to time too")
    args = parser.parse_args()
    folder = args.folder.resolve()
    checkouts = {"this checkout": Path(__file__).resolve().parents[1]}
    if args.baseline is not None:
        tmp = Path(tempfile.mkdtemp())
        checkouts = {
            f"baseline ({args.baseline.name})": importable(args.baseline, tmp),
            **checkouts,
        }
    cmd = [sys.executable, "-m", "vgpi.cli", "validate", str(folder)]
    runs, steal = whole_process(cmd, list(checkouts.values()), RUNS)
    print(f"`vgpi validate {args.folder}`, {RUNS} runs each, alternating")
    print()
    print("| code | best wall | median wall | best CPU (user + sys) | steal during the runs |")
    print("| --- | --- | --- | --- | --- |")
    for name, (walls, cpus) in zip(checkouts, runs):
        print(
            f"| {name} | {min(walls):.2f} s | {statistics.median(walls):.2f} s "
            f"| {min(cpus):.2f} s | {steal:.0%} |"
        )


if __name__ == "__main__":
    main()
