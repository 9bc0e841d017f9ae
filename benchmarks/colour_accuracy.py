"""The colour classifier (vgpi/colour.py) on VGPI-Sim's ground truth: accuracy per colour, on the
ground-truth boxes of every scene of the given configs.

    python benchmarks/colour_accuracy.py vgpi-data/vgpi-sim [val]
"""

from __future__ import annotations

import sys
from collections import Counter


def main(data: str, subsets: tuple[str, ...]) -> None:
    from vgpi.colour import classify_colours
    from vgpi.formats import hf
    from vgpi.models.get import decode_rgb

    right, total, confused = Counter(), Counter(), Counter()
    for s in hf.read_scenes(data, with_depth=False).values():
        if subsets and s.subset not in subsets:
            continue
        names, _ = classify_colours(decode_rgb(s.read_image_bytes()), s.objects.boxes)
        for truth, got in zip(s.objects.attributes, names):
            total[truth] += 1
            right[truth] += truth == got
            if truth != got:
                confused[(truth, got)] += 1
    print("| colour | objects | accuracy |")
    print("| --- | --- | --- |")
    for c in sorted(total, key=lambda c: -total[c]):
        print(f"| {c} | {total[c]} | {100 * right[c] / total[c]:.1f}% |")
    n = sum(total.values())
    print(f"| all | {n} | {100 * sum(right.values()) / n:.1f}% |")
    print("most confused:", confused.most_common(6))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "vgpi-data/vgpi-sim", tuple(sys.argv[2:]))
