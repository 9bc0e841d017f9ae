"""Benchmark: `vgpi build` (VGPI-Sim rendering) on the local engine and on a local Ray, 1 and 2
workers, at one scale: whole-process wall time, and whether the folders are byte-identical.

    python benchmarks/bench_engine.py [SCALE] [--two]   # default scale 2; --two: only the
                                                        # 2-process / 2-worker rows
"""

from __future__ import annotations

import filecmp
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def build(out: Path, scale: str, *extra: str) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "vgpi.cli", "build", "--out", str(out), "--scale", scale, *extra],
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0


def same(a: Path, b: Path) -> bool:
    files = sorted(str(p.relative_to(a)) for p in a.rglob("*") if p.is_file())
    other = sorted(str(p.relative_to(b)) for p in b.rglob("*") if p.is_file())
    _, mismatch, errors = filecmp.cmpfiles(a, b, files, shallow=False)
    return files == other and not mismatch and not errors


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    scale = args[0] if args else "2"
    tmp = Path(tempfile.mkdtemp())
    runs = {
        "local, 1 process": ("--engine", "local", "--workers", "1"),
        "local, 2 processes (default)": ("--engine", "local", "--workers", "2"),
        "ray, 1 worker": ("--engine", "ray", "--workers", "1"),
        "ray, 2 workers": ("--engine", "ray", "--workers", "2"),
    }
    if "--two" in sys.argv:
        runs = {k: v for k, v in runs.items() if "2" in k}
    times, folders = {}, {}
    for name, extra in runs.items():
        out = tmp / name.split(",")[0].replace(" ", "") / name.split(", ")[1].replace(" ", "_")
        times[name] = build(out, scale, *extra)
        folders[name] = out
    ref = folders["local, 2 processes (default)"]
    print(f"`vgpi build --scale {scale}`, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    print("| engine | wall time | vs local (2 processes) | bytes identical to local |")
    print("| --- | --- | --- | --- |")
    for name, t in times.items():
        ratio = t / times["local, 2 processes (default)"]
        print(f"| {name} | {t:.1f} s | {ratio:.2f}x | {same(ref, folders[name])} |")
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
