"""Grounding DINO answers for one split, one forward pass an instruction against batches of the
instructions of an image (the same answers): in-process, best of 3, after one warm-up image.

    python benchmarks/bench_hf_batch.py HF_FOLDER BUILT [SPLIT]
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np


def main() -> None:
    from vgpi.commands.evaluate import load_splits
    from vgpi.models.hf import HFGrounder

    folder, data = sys.argv[1], sys.argv[2]
    split = sys.argv[3] if len(sys.argv) > 3 else "test-r"
    tables, scenes, _ = load_splits(data, [split])
    table = tables[split]
    rows = table.rows_by_image()
    model = HFGrounder(folder)
    model.predict(scenes[next(iter(rows))], ["warm up"])
    answers, seconds = {}, {}
    for batch in (1, 8):
        model.batch_size = batch
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            out = [
                model.predict(scenes[i], [str(t) for t in table.text[r]]) for i, r in rows.items()
            ]
            best = min(best, time.perf_counter() - t0)
        answers[batch], seconds[batch] = np.concatenate(out), best
    diff = float(np.abs(answers[1] - answers[8]).max())
    print(
        f"{split}: {len(table)} instructions on {len(rows)} images, {os.cpu_count()} CPUs, "
        f"load {os.getloadavg()[0]:.2f}"
    )
    print("| prompts a forward pass | seconds | instructions/s |")
    print("| --- | --- | --- |")
    for batch in (1, 8):
        print(f"| {batch} | {seconds[batch]:.2f} | {len(table) / seconds[batch]:.0f} |")
    print(f"largest difference between the two: {diff:.2e} px")


if __name__ == "__main__":
    main()
