"""The generators on the 540 real ENV1 detection sets: row counts, ambiguous texts, the effect of
each documented choice, and `vgpi generate` whole-process time with an attribute file per format.

The release has no attribute file; the timing run writes one the official extractor's way
(`torch.save` of `[class, [x1, y1, x2, y2, conf], float32 scores over 400 attributes]`, seeded
random scores over the real detections), so the cost of reading numpy rows is measured. Each
format runs 5 times; the wall times count the steal time of this VM, the CPU times do not.
Usage: python benchmarks/generators_real.py [SHARED_REAL_DIR]
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

RUNS = 5
REAL = Path(__file__).resolve().parents[2] / "shared" / "vgpi-real"


def ambiguous_share(table) -> float:
    """Share of distinct (image, text) pick texts that name more than one box."""
    import pandas as pd

    pick = table.select(table.action == "pick")
    frame = pd.DataFrame(
        {"i": pick.image_id, "t": pick.text, "b": [tuple(b) for b in pick.box.tolist()]}
    )
    n = frame.groupby(["i", "t"])["b"].nunique()
    return float((n > 1).mean())


def main() -> None:
    real = Path(sys.argv[1]) if len(sys.argv) > 1 else REAL
    det_file = real / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    from vgpi.formats.official import read_detections
    from vgpi.generators import gvcci, official, pseudoq
    from vgpi.generators.preprocess import SceneInput

    dets = read_detections(det_file)
    scenes = [SceneInput(k, 372, 216, d) for k, d in sorted(dets.items())]
    official_classes = official.read_official_class_list(real / "non_filtering_classes.txt")
    g = gvcci.GvcciConfig()
    runs = {
        "gvcci (default)": lambda: gvcci.generate(scenes),
        "gvcci --drop-ambiguous": lambda: gvcci.generate(scenes, replace(g, drop_ambiguous=True)),
        "gvcci, official class list": lambda: gvcci.generate(
            scenes, replace(g, preprocess=replace(g.preprocess, classes=official_classes))
        ),
        "gvcci, no place rows": lambda: gvcci.generate(scenes, replace(g, place=None)),
        "gvcci-official": lambda: official.generate(
            scenes, official.OfficialConfig(classes=official_classes)
        ),
        "pseudoq (default)": lambda: pseudoq.generate(scenes),
        "pseudoq --drop-ambiguous": lambda: pseudoq.generate(
            scenes, replace(pseudoq.PseudoqConfig(), drop_ambiguous=True)
        ),
    }
    print("| generator | pick rows | place rows | ambiguous pick texts |")
    print("| --- | --- | --- | --- |")
    for name, fn in runs.items():
        t = fn()
        pick = int((t.action == "pick").sum())
        print(f"| {name} | {pick:,} | {len(t) - pick:,} | {100 * ambiguous_share(t):.1f}% |")

    import torch

    from vgpi.formats.official import read_attribute_vocab

    vocab = read_attribute_vocab(real / "attributes_vocab.txt")
    rng = np.random.default_rng(0)
    raw = torch.load(det_file, weights_only=True)
    attr = {
        k: [
            [c, list(b), (rng.random(len(vocab)) * rng.choice([0.3, 0.6])).astype(np.float32)]
            for c, b in v
        ]
        for k, v in raw.items()
    }
    tmp = Path(tempfile.mkdtemp())
    attr_file = tmp / "ENV1_train_train_pseudo_split0_attr_detection_results.pth"
    torch.save(attr, attr_file)
    print()
    print(
        "| `vgpi generate` whole process, with the attribute file | best wall | median wall "
        "| best CPU (user + sys) | steal during the runs |"
    )
    print("| --- | --- | --- | --- | --- |")
    for suffix in ("parquet", "pth", "jsonl"):
        cmd = [sys.executable, "-m", "vgpi.cli", "generate", "--detections", str(det_file),
               "--attributes", str(attr_file), "--attribute-vocab", str(real / "attributes_vocab.txt"),
               "--image-size", "372x216", "--out", str(tmp / f"out.{suffix}")]  # fmt: skip
        walls, cpus, steal = whole_process(cmd, RUNS)
        print(
            f"| .{suffix} | {min(walls):.2f} s | {statistics.median(walls):.2f} s "
            f"| {min(cpus):.2f} s | {steal:.0%} |"
        )


def steal_jiffies() -> tuple[int, int]:
    """(steal, all) CPU jiffies so far: time the hypervisor gave to other machines."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    return fields[7], sum(fields)


def whole_process(cmd: list[str], runs: int) -> tuple[list[float], list[float], float]:
    """Wall and CPU seconds of each run, and the share of CPU time stolen while they ran."""
    walls, cpus = [], []
    steal0, all0 = steal_jiffies()
    for _ in range(runs):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        walls.append(time.perf_counter() - t0)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    steal1, all1 = steal_jiffies()
    return walls, cpus, (steal1 - steal0) / max(1, all1 - all0)


if __name__ == "__main__":
    main()
