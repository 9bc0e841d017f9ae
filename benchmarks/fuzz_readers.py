"""The reliability fuzz run of docs/reliability.md: 500 seeded mutations of each official reader's
input, counting clean reads, clean refusals (VgpiError) and tracebacks (anything else).

    python benchmarks/fuzz_readers.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main(cases: int = 500) -> None:
    from test_reliability import _mutations

    from vgpi.errors import VgpiError
    from vgpi.formats.official import read_detections, read_refexp_tsv, read_sample_list
    from vgpi.testing import write_release

    tmp = Path(tempfile.mkdtemp())
    rel = write_release(tmp / "release")
    det = next((rel / "detection_results").rglob("*.pth"))
    readers = [
        ("Test-H.tsv", rel / "Test-H.tsv", lambda p: read_refexp_tsv(p, "test-h")),
        (
            "Test-E.pth",
            rel / "Test-E.pth",
            lambda p: read_sample_list(p, rel / "Test-E", "test-e", "env2"),
        ),
        ("detection .pth", det, read_detections),
    ]
    for name, src, read in readers:
        data = src.read_bytes()
        counts = {"read": 0, "refused": 0, "traceback": 0}
        for seed in range(cases):
            target = tmp / "mutated"
            target.write_bytes(_mutations(data, seed, n=seed % 7 + 1))
            try:
                read(target)
                counts["read"] += 1
            except VgpiError:
                counts["refused"] += 1
            except Exception as exc:  # the defect this run looks for
                counts["traceback"] += 1
                print(f"{name} seed {seed}: {type(exc).__name__}: {exc}")
        print(f"{name}: {counts}")


if __name__ == "__main__":
    main()
