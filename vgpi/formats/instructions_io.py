"""Write an instruction table as parquet, JSON lines or the official `.pth` list format."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from vgpi.errors import VgpiError
from vgpi.model import InstructionTable

FORMATS = (".parquet", ".jsonl", ".pth")


def official_records(table: InstructionTable) -> list[list]:
    """`[file_name, 'useless placeholder', [x1, y1, x2, y2], instruction, 'useless placeholder']`."""
    names = [str(i).rsplit("/", 1)[-1] for i in table.image_id.tolist()]
    names = [n if n.lower().endswith((".png", ".jpg", ".jpeg")) else n + ".png" for n in names]
    boxes = table.box.astype(np.float64).tolist()
    return [
        [n, "useless placeholder", b, t, "useless placeholder"]
        for n, b, t in zip(names, boxes, table.text.tolist())
    ]


def write_instructions(table: InstructionTable, path: str | Path, uid_prefix: str = "") -> Path:
    """Write by the file's suffix (.parquet, .jsonl, .pth); atomic."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise VgpiError(
            f"{path}: unknown output format {suffix!r}; use one of {', '.join(FORMATS)}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".pth":
        from vgpi.formats.pth import save_pth

        return save_pth(official_records(table), path)
    tmp = path.with_name(path.name + ".tmp")
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        from vgpi.formats.hf import instruction_arrow

        pq.write_table(
            instruction_arrow(table, uid_prefix=uid_prefix, hf_metadata=False),
            tmp,
            compression="zstd",
        )
    else:
        with open(tmp, "w", encoding="utf-8") as f:
            ref = table.reference_box
            for i in range(len(table)):
                row = {
                    "uid": f"{uid_prefix}{table.uid[i]}",
                    "image_id": str(table.image_id[i]),
                    "action": str(table.action[i]),
                    "instruction": str(table.text[i]),
                    "box": [round(float(v), 3) for v in table.box[i]],
                    "reference_box": None
                    if np.isnan(ref[i]).any()
                    else [round(float(v), 3) for v in ref[i]],
                    "preposition": str(table.preposition[i]),
                    "generator": str(table.generator[i]),
                    "generator_version": str(table.generator_version[i]),
                    "template": str(table.template[i]),
                }
                f.write(json.dumps(row) + "\n")
    os.replace(tmp, path)
    return path
