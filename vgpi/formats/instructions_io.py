"""Write an instruction table as parquet, JSON lines or the official `.pth` list format."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vgpi.atomic import atomic_path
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


def write_instructions(
    table: InstructionTable, path: str | Path, uid_prefix: str = ""
) -> list[Path]:
    """Write by the file's suffix (.parquet, .jsonl, .pth); atomic; return the files written.

    `.pth` writes the official list format as two files, `NAME_get.pth` (pick rows, for GET)
    and `NAME_set.pth` (place rows, for SET), since the official pipeline trains the two models
    from separate files; a table without place rows writes `NAME_get.pth` only."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise VgpiError(
            f"{path}: unknown output format {suffix!r}; use one of {', '.join(FORMATS)}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".pth":
        from vgpi.formats.pth import save_pth

        written = []
        for role, action in (("get", "pick"), ("set", "place")):
            part = table.select(table.action == action)
            if len(part) or role == "get":
                target = path.with_name(f"{path.stem}_{role}.pth")
                written.append(save_pth(official_records(part), target))
        return written
    with atomic_path(path) as tmp:
        if suffix == ".parquet":
            import pyarrow.parquet as pq

            from vgpi.formats.hf import instruction_arrow

            pq.write_table(
                instruction_arrow(table, uid_prefix=uid_prefix, hf_metadata=False),
                tmp,
                compression="zstd",
            )
        else:
            _write_jsonl(table, tmp, uid_prefix)
    return [path]


def _write_jsonl(table: InstructionTable, path: Path, uid_prefix: str) -> None:
    """One JSON object a line, written by pandas' vectorised JSON encoder (not row by row)."""
    import pandas as pd

    ref = np.round(table.reference_box.astype(np.float64), 3)
    no_ref = np.isnan(ref).any(1)
    refs = [None if n else r for n, r in zip(no_ref.tolist(), ref.tolist())]
    frame = pd.DataFrame(
        {
            "uid": [f"{uid_prefix}{u}" for u in table.uid.tolist()],
            "image_id": table.image_id.astype(str),
            "action": table.action.astype(str),
            "instruction": table.text.astype(str),
            "box": np.round(table.box.astype(np.float64), 3).tolist(),
            "reference_box": refs,
            "preposition": table.preposition.astype(str),
            "generator": table.generator.astype(str),
            "generator_version": table.generator_version.astype(str),
            "template": table.template.astype(str),
        }
    )
    frame.to_json(path, orient="records", lines=True, force_ascii=False, double_precision=3)
