"""Benchmark: GVCCI and PseudoQ generation over the 540 real ENV1 detection sets.

In-process: the best of 5 runs of `generate` (detections already read), pick-only (the work the
official script does: expressions x 4 command variants) and pick + place (what vgpi makes).
Whole process: `vgpi generate ... --out FILE` end to end (imports, read, generate, write).
Usage: python benchmarks/bench_generate.py [DETECTION_FILE]
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

DEFAULT = (
    Path(__file__).resolve().parents[2]
    / "shared/vgpi-real/env1/ENV1_train_train_pseudo_split0_detection_results.pth"
)


def best_of(fn, n: int = 5) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    from vgpi.formats.official import read_detections
    from vgpi.generators import gvcci, pseudoq
    from vgpi.generators.preprocess import SceneInput

    path = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT
    dets = read_detections(path)
    scenes = [SceneInput(k, 372, 216, d) for k, d in sorted(dets.items())]
    pick_only = gvcci.GvcciConfig(place=None)
    rows = {
        "gvcci pick only": len(gvcci.generate(scenes, pick_only)),
        "gvcci pick + place": len(gvcci.generate(scenes)),
    }
    print(f"{len(scenes)} images, {sum(len(d) for d in dets.values())} detections")
    print(
        f"gvcci pick only   : {best_of(lambda: gvcci.generate(scenes, pick_only)):.3f} s ({rows['gvcci pick only']} rows)"
    )
    print(
        f"gvcci pick + place: {best_of(lambda: gvcci.generate(scenes)):.3f} s ({rows['gvcci pick + place']} rows)"
    )
    print(
        f"pseudoq           : {best_of(lambda: pseudoq.generate(scenes)):.3f} s ({len(pseudoq.generate(scenes))} rows)"
    )
    out = Path(tempfile.mkdtemp()) / "gvcci.parquet"
    cmd = [
        sys.executable,
        "-m",
        "vgpi.cli",
        "generate",
        "--method",
        "gvcci",
        "--detections",
        str(path),
        "--image-size",
        "372x216",
        "--out",
        str(out),
    ]
    wall = best_of(lambda: subprocess.run(cmd, check=True, capture_output=True), 3)
    print(f"vgpi generate (whole process, parquet out): {wall:.2f} s")


if __name__ == "__main__":
    main()
