"""Peak memory of `vgpi build` (VGPI-Sim) at several scales: the driver (the process that writes
the shards) and the largest worker, with the wall time; a build whose memory grows with its
pixels shows it here.

    python benchmarks/bench_build_memory.py [SCALE ...]    # default: 0.5 1 2 4
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def child(scale: float, out: str) -> None:
    from vgpi.sim import build_sim

    t0 = time.perf_counter()
    build_sim(out, scale=scale)
    seconds = time.perf_counter() - t0
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    workers = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(json.dumps({"driver_kb": me, "worker_kb": workers, "seconds": seconds}))


def main() -> None:
    scales = [float(s) for s in sys.argv[1:]] or [0.5, 1.0, 2.0, 4.0]
    from vgpi.sim.dataset import SPLITS, scaled

    rows = []
    for scale in scales:
        with tempfile.TemporaryDirectory() as tmp:
            out = subprocess.run(
                [sys.executable, __file__, "--child", str(scale), str(Path(tmp) / "sim")],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            m = json.loads(out.strip().splitlines()[-1])
        scenes = sum(scaled(s, scale).images for s in SPLITS)
        rows.append((scale, scenes, m))
        print(f"scale {scale}: {m}", file=sys.stderr)
    print(f"`vgpi build --scale S`, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    print("| scale | scenes | driver peak RSS | largest worker peak RSS | wall time |")
    print("| --- | --- | --- | --- | --- |")
    for scale, scenes, m in rows:
        print(
            f"| {scale:g} | {scenes:,} | {m['driver_kb'] / 1024:,.0f} MB | "
            f"{m['worker_kb'] / 1024:,.0f} MB | {m['seconds']:.1f} s |"
        )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(float(sys.argv[2]), sys.argv[3])
    else:
        main()
