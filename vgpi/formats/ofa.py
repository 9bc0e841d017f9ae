"""OFA TSV in the official five-column format: id, image id, instruction, `x1,y1,x2,y2`, base64 image."""

from __future__ import annotations

import base64
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vgpi.atomic import atomic_path
from vgpi.model import InstructionTable


def format_box(box: np.ndarray) -> str:
    """`x1,y1,x2,y2` with the shortest decimals that read back to the same float32 values."""
    return ",".join(np.format_float_positional(np.float32(v), trim="-") for v in box)


def write_ofa_tsv(
    path: str | Path, table: InstructionTable, image_bytes: Callable[[str], bytes]
) -> Path:
    """Write `table` as an OFA visual-grounding TSV (the columns of the official `pth2tsv.py`); atomic."""
    path = Path(path)
    cache: dict[str, str] = {}
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
        for i in range(len(table)):
            image_id = table.image_id[i]
            b64 = cache.get(image_id)
            if b64 is None:
                b64 = cache[image_id] = base64.b64encode(image_bytes(image_id)).decode("ascii")
            text = " ".join(str(table.text[i]).split())  # no tabs or newlines inside a column
            # column 0 is vgpi's uid, so OFA's results (`uniq_id`) join back with `vgpi eval
            # --predictions`; the image id keeps the build's namespace (test-h/0000)
            f.write(f"{table.uid[i]}\t{image_id}\t{text}\t{format_box(table.box[i])}\t{b64}\n")
    return path
