"""Write an instruction table as parquet, JSON lines or the official `.pth` list format."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from vgpi.atomic import atomic_path
from vgpi.engine import thread_imap
from vgpi.errors import VgpiError
from vgpi.formats.records_pickle import PLACEHOLDER, records_pickle
from vgpi.model import InstructionTable

FORMATS = (".parquet", ".jsonl", ".pth")
_JSON_ESCAPED = r'["\\\x00-\x1f]'  # what json's encoder escapes (ensure_ascii off)
CHUNK = 50_000  # rows made into Arrow columns at a time (a parquet row group, as a build's)


def file_names(image_ids: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The official records' file names (`ENV1/0001` -> `0001.png`), one per image id in the
    order of its first row, and each row's index into them (each image's one string object)."""
    from vgpi.formats.hf import str_array

    def file_name(image_id: str) -> str:
        name = image_id.rsplit("/", 1)[-1]
        return name if name.lower().endswith((".png", ".jpg", ".jpeg")) else name + ".png"

    encoded = str_array(image_ids.tolist()).dictionary_encode()  # ids in the order of first rows
    indices = encoded.indices  # int32; not to_numpy, which imports pandas
    codes = np.frombuffer(indices.buffers()[1], np.int32)[indices.offset :][: len(indices)]
    return [file_name(i) for i in encoded.dictionary.to_pylist()], codes.astype(np.int64)


def official_records(table: InstructionTable) -> list[list]:
    """`[file_name, 'useless placeholder', [x1, y1, x2, y2], instruction, 'useless placeholder']`."""
    names, code = file_names(table.image_id)
    rows = zip(
        [names[k] for k in code.tolist()],
        table.box.astype(np.float64).tolist(),
        table.text.tolist(),
    )
    return [[n, PLACEHOLDER, b, t, PLACEHOLDER] for n, b, t in rows]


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
        from vgpi.formats.pth import write_legacy_pth

        written = []
        for role, action in (("get", "pick"), ("set", "place")):
            rows = np.flatnonzero(table.action == action)
            if len(rows) or role == "get":
                target = path.with_name(f"{path.stem}_{role}.pth")
                pickled = records_pickle(
                    *file_names(table.image_id[rows]),
                    table.box[rows].astype(np.float64),
                    table.text[rows],
                )
                written.append(write_legacy_pth(pickled, target))
        return written
    with atomic_path(path) as tmp:
        if suffix == ".parquet":
            from vgpi.formats.hf import ShardWriter, instruction_arrow

            def arrow(part: InstructionTable):
                return instruction_arrow(part, uid_prefix=uid_prefix, hf_metadata=False)

            writer = None
            for rows in thread_imap(arrow, _chunks(table)):
                writer = writer or ShardWriter(tmp, rows.schema, CHUNK)
                writer.write(rows)
            writer.close()
        else:
            from vgpi.formats.hf import array_bytes

            with open(tmp, "wb") as f:
                for lines in thread_imap(lambda p: _jsonl_lines(p, uid_prefix), _chunks(table)):
                    f.write(array_bytes(lines))
    return [path]


def _chunks(table: InstructionTable) -> Iterator[InstructionTable]:
    """The table `CHUNK` rows at a time (an empty table once): memory stays that of a chunk."""
    for k in range(0, max(len(table), 1), CHUNK):
        yield table.select(slice(k, k + CHUNK))


def _jsonl_lines(table: InstructionTable, uid_prefix: str):
    """One JSON object a row, assembled column-wise with Arrow's string kernels: each distinct
    value is JSON-quoted once (the standard library's C encoder where a character needs escaping),
    each distinct box formatted once, each with its key, so a line joins 10 pieces."""
    from json.encoder import encode_basestring

    import pyarrow as pa
    import pyarrow.compute as pc

    from vgpi.formats.hf import _np_array, join_str, repeated_str, str_array, uid_array

    def quoted(values: np.ndarray, key: str, after: str = "", head: str = ", ") -> pa.Array:
        encoded = str_array(values.tolist()).dictionary_encode()
        words = encoded.dictionary
        head = f'{head}"{key}": '
        if pc.match_substring_regex(words, _JSON_ESCAPED).true_count:
            words = str_array([head + encode_basestring(v) + after for v in words.to_pylist()])
        else:  # nothing to escape: a quote either side is what the encoder would write
            words = join_str(head + '"', words, '"' + after)
        return pc.take(words, encoded.indices)

    def numbers(boxes: np.ndarray, key: str) -> pa.Array:
        rows = np.ascontiguousarray(boxes, np.float32).reshape(-1, 4)
        distinct, inverse = np.unique(rows.view(np.complex128).ravel(), return_inverse=True)
        values = np.round(distinct.view(np.float32).reshape(-1).astype(np.float64), 3)
        flat = pc.cast(_np_array(values, pa.float64()), pa.string())
        corner = [_np_array(np.arange(k, len(values), 4), pa.int64()) for k in range(4)]
        x1, y1, x2, y2 = (pc.take(flat, c) for c in corner)  # the corners of every distinct box
        text = join_str(f', "{key}": [', x1, ", ", y1, ", ", x2, ", ", y2, "]")
        return pc.take(text, _np_array(inverse.reshape(-1), pa.int64()))

    n = len(table)
    if not n:
        return repeated_str("", 0)
    ref = table.reference_box
    missing = np.packbits(np.isnan(ref).any(1), bitorder="little")
    ref_text = pc.if_else(
        pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(missing)]),
        repeated_str(', "reference_box": null', n),
        numbers(np.nan_to_num(ref), "reference_box"),
    )
    if table.uid.dtype.kind in "iu":  # digits after a prefix: quote the prefix once
        uid_text = join_str(
            '{"uid": ' + encode_basestring(uid_prefix)[:-1], uid_array(table.uid, ""), '"'
        )
    else:
        uids = np.array([f"{uid_prefix}{u}" for u in table.uid.tolist()], object)
        uid_text = quoted(uids, "uid", head="{")
    return join_str(
        uid_text,
        quoted(table.image_id, "image_id"),
        quoted(table.action, "action"),
        quoted(table.text, "instruction"),
        numbers(table.box, "box"),
        ref_text,
        quoted(table.preposition, "preposition"),
        quoted(table.generator, "generator"),
        quoted(table.generator_version, "generator_version"),
        quoted(table.template, "template", "}\n"),
    )
