"""The generators on the 540 real ENV1 detection sets: row counts, ambiguous texts, the effect of
each documented choice, and `vgpi generate` whole-process time with an attribute file per format.

The release has no attribute file; the timing run writes one the official extractor's way
(`torch.save` of `[class, [x1, y1, x2, y2, conf], float32 scores over 400 attributes]`, seeded
random scores over the real detections), so the cost of reading numpy rows is measured. Each
format runs 5 times; the wall times count the steal time of this VM, the CPU times do not.
With `--baseline DIR` (a checkout of another commit, e.g. `git worktree add DIR COMMIT`) each run
of this checkout alternates with one of DIR's, so the machine's drift hits both alike.
Usage: python benchmarks/generators_real.py [SHARED_REAL_DIR] [--baseline DIR]
       [--pseudoq-class-dir PSEUDO_Q/data/statistic]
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
    import argparse

    parser = argparse.ArgumentParser()
    parser.add_argument("real", nargs="?", type=Path, default=REAL)
    parser.add_argument("--baseline", type=Path, help="a checkout of another commit to time too")
    parser.add_argument(
        "--pseudoq-class-dir",
        type=Path,
        help="Pseudo-Q's data/statistic folder (its people and clothes classes): adds pseudoq-official",
    )
    args = parser.parse_args()
    real = args.real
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
    if args.pseudoq_class_dir is not None:
        from vgpi.generators import pseudoq_official

        people, clothes = pseudoq_official.read_class_dir(args.pseudoq_class_dir)
        config = pseudoq_official.PseudoqOfficialConfig(people=people, clothes=clothes)
        runs["pseudoq-official"] = lambda: pseudoq_official.generate(scenes, config)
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
    phases(det_file, attr_file, vocab, tmp)
    checkouts = {"this checkout": Path(__file__).resolve().parents[1]}
    if args.baseline is not None:
        checkouts = {
            f"baseline ({args.baseline.name})": importable(args.baseline, tmp),
            **checkouts,
        }
    print()
    print(
        "| `vgpi generate` whole process, with the attribute file | code | best wall | median wall "
        "| best CPU (user + sys) | steal during the runs |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for suffix in ("parquet", "pth", "jsonl"):
        cmd = [sys.executable, "-m", "vgpi.cli", "generate", "--detections", str(det_file),
               "--attributes", str(attr_file), "--attribute-vocab", str(real / "attributes_vocab.txt"),
               "--image-size", "372x216", "--out", str(tmp / f"out.{suffix}")]  # fmt: skip
        runs, steal = whole_process(cmd, list(checkouts.values()), RUNS)
        for name, (walls, cpus) in zip(checkouts, runs):
            print(
                f"| .{suffix} | {name} | {min(walls):.2f} s | {statistics.median(walls):.2f} s "
                f"| {min(cpus):.2f} s | {steal:.0%} |"
            )


def phases(det_file: Path, attr_file: Path, vocab: list[str], tmp: Path) -> None:
    """In-process cost of each step of `vgpi generate` with the attribute file, best of 3."""
    import zipfile

    from bench_generate import best_of  # this folder is on the path of a script run from it

    from vgpi.formats.instructions_io import write_instructions
    from vgpi.formats.official import read_detections
    from vgpi.formats.pickle_guard import scan
    from vgpi.generators import gvcci
    from vgpi.generators.preprocess import SceneInput

    with zipfile.ZipFile(attr_file) as zf:
        inner = zf.read(next(n for n in zf.namelist() if n.endswith("data.pkl")))
    dets = read_detections(det_file)
    attrs = read_detections(attr_file, vocab)
    scenes = [SceneInput(k, 372, 216, d, attrs.get(k)) for k, d in sorted(dets.items())]
    table = gvcci.generate(scenes)
    steps = {
        "pickle guard's pre-scan of the attribute pickle": lambda: scan(inner),
        "read the attribute file (pre-scan, unpickle, parse)": lambda: read_detections(
            attr_file, vocab
        ),
        f"generate ({len(table):,} rows)": lambda: gvcci.generate(scenes),
        **{
            f"write .{suffix}": lambda suffix=suffix: write_instructions(
                table, tmp / f"phase.{suffix}", uid_prefix="gvcci/"
            )
            for suffix in ("parquet", "pth", "jsonl")
        },
    }
    print()
    print(
        f"Machine speed now: `sum(range(10**7))` in {best_of(lambda: sum(range(10**7)), 5):.3f} s"
    )
    print()
    print("| step, in-process | best of 3 |")
    print("| --- | --- |")
    for name, fn in steps.items():
        print(f"| {name} | {best_of(fn, 3):.3f} s |")


def importable(checkout: Path, tmp: Path) -> Path:
    """A folder where `python -m vgpi.cli` imports that checkout's code: its packages laid out
    as pyproject's package-dir maps them (the editable install would map them to this one)."""
    root = tmp / f"baseline-{checkout.name}"
    (root / "vgpi").mkdir(parents=True)
    for item in (checkout / "vgpi").iterdir():
        (root / "vgpi" / item.name).symlink_to(item.resolve())
    for package in ("generators", "eval", "robot_eval", "cards"):
        (root / "vgpi" / package).symlink_to((checkout / package).resolve())
    for tree in (checkout, root):  # as setup does here: same start-up cost for both
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree)], capture_output=True)
    return root


def steal_jiffies() -> tuple[int, int]:
    """(steal, all) CPU jiffies so far: time the hypervisor gave to other machines."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    return fields[7], sum(fields)


def whole_process(
    cmd: list[str], cwds: list[Path], runs: int
) -> tuple[list[tuple[list[float], list[float]]], float]:
    """Wall and CPU seconds of each run in each folder (alternating), and the share of CPU time
    stolen while they ran."""
    out: list[tuple[list[float], list[float]]] = [([], []) for _ in cwds]
    steal0, all0 = steal_jiffies()
    for _ in range(runs):
        for cwd, (walls, cpus) in zip(cwds, out):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, cwd=cwd)
            walls.append(time.perf_counter() - t0)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    steal1, all1 = steal_jiffies()
    return out, (steal1 - steal0) / max(1, all1 - all0)


if __name__ == "__main__":
    main()
