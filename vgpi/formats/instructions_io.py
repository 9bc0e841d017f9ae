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

    def file_name(image_id: str) -> str:
        name = image_id.rsplit("/", 1)[-1]
        return name if name.lower().endswith((".png", ".jpg", ".jpeg")) else name + ".png"

    ids, inverse = np.unique(table.image_id.astype(str), return_inverse=True)
    by_id = [file_name(i) for i in ids.tolist()]
    names = [by_id[k] for k in inverse.tolist()]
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
    """One JSON object a line, assembled column-wise with Arrow's string kernels: each distinct
    string is JSON-quoted once (the standard library's C encoder), each distinct box formatted once,
    and the lines' bytes go to the file straight from Arrow's buffer."""
    from json.encoder import encode_basestring

    import pyarrow as pa
    import pyarrow.compute as pc

    from vgpi.formats.hf import _np_array, join_str, repeated_str, str_array, uid_array

    def quoted(values) -> pa.Array:
        encoded = str_array(values).dictionary_encode()
        words = str_array([encode_basestring(v) for v in encoded.dictionary.to_pylist()])
        return pc.take(words, encoded.indices)

    def numbers(boxes: np.ndarray) -> pa.Array:
        rows = np.ascontiguousarray(boxes, np.float32).reshape(-1, 4)
        distinct, inverse = np.unique(rows.view(np.complex128).ravel(), return_inverse=True)
        values = np.round(distinct.view(np.float32).reshape(-1).astype(np.float64), 3)
        flat = pc.cast(_np_array(values, pa.float64()), pa.string())
        corner = [_np_array(np.arange(k, len(values), 4), pa.int64()) for k in range(4)]
        parts = [pc.take(flat, c) for c in corner]  # x1, y1, x2, y2 of every distinct box
        text = join_str("[", parts[0], ", ", parts[1], ", ", parts[2], ", ", parts[3], "]")
        return pc.take(text, _np_array(inverse.reshape(-1), pa.int64()))

    n = len(table)
    ref = table.reference_box
    missing = np.packbits(np.isnan(ref).any(1), bitorder="little")
    ref_text = pc.if_else(
        pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(missing)]),
        repeated_str("null", n),
        numbers(np.nan_to_num(ref)),
    )
    if table.uid.dtype.kind in "iu":  # digits after a prefix: quote the prefix once
        digits = uid_array(table.uid, "")
        uid_text = join_str(encode_basestring(uid_prefix)[:-1], digits, '"')
    else:
        uid_text = quoted([f"{uid_prefix}{u}" for u in table.uid.tolist()])
    pieces = [
        '{"uid": ', uid_text,
        ', "image_id": ', quoted(table.image_id.tolist()),
        ', "action": ', quoted(table.action.tolist()),
        ', "instruction": ', quoted(table.text.tolist()),
        ', "box": ', numbers(table.box),
        ', "reference_box": ', ref_text,
        ', "preposition": ', quoted(table.preposition.tolist()),
        ', "generator": ', quoted(table.generator.tolist()),
        ', "generator_version": ', quoted(table.generator_version.tolist()),
        ', "template": ', quoted(table.template.tolist()),
        "}\n",
    ]  # fmt: skip
    lines = join_str(*pieces) if n else repeated_str("", 0)
    with open(path, "wb") as f:
        for k in range(0, n, 100_000):
            chunk = lines[k : k + 100_000]
            _, offsets, data = chunk.buffers()
            width = np.int64 if pa.types.is_large_string(chunk.type) else np.int32
            ends = np.frombuffer(offsets, width)[[chunk.offset, chunk.offset + len(chunk)]]
            f.write(memoryview(data)[int(ends[0]) : int(ends[1])])
