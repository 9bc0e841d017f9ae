"""Write a small (or full-size) release in the official VGPI formats, for tests and benchmarks."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np

WIDTH, HEIGHT = 372, 216
CLASSES = ("cup", "can", "bottle", "ball", "bear", "box", "bowl", "banana")


def _image(rng: np.random.Generator, width: int = WIDTH, height: int = HEIGHT) -> bytes:
    import cv2

    img = np.full((height, width, 3), rng.integers(180, 255, 3), np.uint8)
    for _ in range(6):
        x, y = int(rng.integers(0, width - 40)), int(rng.integers(0, height - 40))
        cv2.rectangle(img, (x, y), (x + 30, y + 30), [int(v) for v in rng.integers(0, 255, 3)], -1)
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


def _box(rng: np.random.Generator, width: int = WIDTH, height: int = HEIGHT) -> list[float]:
    x1 = float(rng.uniform(0, width - 60))
    y1 = float(rng.uniform(0, height - 60))
    return [x1, y1, x1 + float(rng.uniform(10, 55)), y1 + float(rng.uniform(10, 55))]


def _save_pth(obj: object, path: Path) -> None:
    import torch

    torch.save(obj, path, _use_new_zipfile_serialization=False)  # the release's legacy format


def _spread(total: int, n: int) -> list[int]:
    """`total` items over `n` images as evenly as possible."""
    return [total // n + (i < total % n) for i in range(n)]


def write_release(
    root: str | Path,
    seed: int = 0,
    test_images: tuple[int, int, int] = (3, 3, 2),
    test_instructions: tuple[int, int, int] = (6, 6, 2),
    train_images: tuple[int, int] = (4, 2),
    generated: tuple[int, int] = (20, 10),
) -> Path:
    """Write Test-H/R TSVs, Test-E.pth + PNGs, train folders, generated samples and detections.

    `test_instructions` counts Test-E's pick instructions; each gets a place instruction too.
    The defaults make a tiny release; `benchmarks/bench_build.py` asks for the paper's sizes.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    uid = 0
    for name, n_img, n_instr in zip(
        ("Test-H.tsv", "Test-R.tsv"), test_images[:2], test_instructions[:2]
    ):
        lines = []
        for i, k in enumerate(_spread(n_instr, n_img)):
            b64 = base64.b64encode(_image(rng)).decode()
            for _ in range(k):
                box = ",".join(f"{v}" for v in _box(rng))
                cls = CLASSES[int(rng.integers(len(CLASSES)))]
                image_key = 1000 * (name == "Test-R.tsv") + i
                lines.append(f"{uid}\t{image_key}\tpick the {cls} on the left\t{box}\t{b64}")
                uid += 1
        (root / name).write_text("\n".join(lines) + "\n", encoding="utf-8")

    (root / "Test-E").mkdir(exist_ok=True)
    records = []
    for i, k in enumerate(_spread(test_instructions[2], test_images[2])):
        fname = f"{i:04d}.png"
        (root / "Test-E" / fname).write_bytes(_image(rng))
        for _ in range(k):
            records.append([fname, "", _box(rng), "pick up the red cup", ""])
            records.append([fname, "", _box(rng), "place it in front of the bowl", ""])
    _save_pth(records, root / "Test-E.pth")

    for env, n_img, n_gen in zip(("ENV1", "ENV2"), train_images, generated):
        folder = root / f"{env}_train"
        folder.mkdir(exist_ok=True)
        samples = []
        detections = {}
        for i, k_gen in enumerate(_spread(n_gen, n_img)):
            fname = f"{i:04d}.png"
            (folder / fname).write_bytes(_image(rng))
            dets = []
            for _ in range(int(rng.integers(10, 20))):
                cls = CLASSES[int(rng.integers(len(CLASSES)))]
                dets.append([cls, [*_box(rng), float(rng.uniform(0.2, 1.0))]])
            detections[fname] = dets
            for k in range(k_gen):
                cls, box = dets[k % len(dets)][0], dets[k % len(dets)][1][:4]
                text = f"pick the leftmost {cls}" if k % 2 else f"place it next to the {cls}"
                name = fname + "\n" if k == 0 else fname  # the release keeps some newlines
                samples.append([name, "useless placeholder", box, text, "useless placeholder"])
        _save_pth(samples, root / f"{env}_generated_samples.pth")
        det_dir = root / "detection_results" / f"{env}_train"
        det_dir.mkdir(parents=True, exist_ok=True)
        _save_pth(detections, det_dir / f"{env}_train_train_pseudo_split0_detection_results.pth")
    return root


if __name__ == "__main__":
    import sys

    print(write_release(sys.argv[1] if len(sys.argv) > 1 else "vgpi-data/demo-release"))


def engine_square(x: int) -> int:
    """A job for the engine tests (functions sent to Ray workers must be importable there)."""
    return x * x


def engine_die_once(args: tuple[str, int]) -> int:
    """Kill this worker's process the first time job 3 runs (a lost machine), then succeed."""
    import os
    from pathlib import Path

    marker, x = args
    if x == 3 and not os.path.exists(marker):
        Path(marker).write_text("killed once")
        os._exit(1)
    return x + 100


def engine_mark(args: tuple[str, int]) -> int:
    """A job that leaves a file when it starts (how many jobs ran before a result was taken)."""
    import time
    from pathlib import Path

    folder, x = args
    Path(folder, f"{x}").write_text("started")
    time.sleep(0.05)
    return x
