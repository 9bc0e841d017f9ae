"""The official instruction records as a protocol-2 pickle, assembled a column at a time.

`pickle.dump` of 400k `[file_name, 'useless placeholder', box, instruction, 'useless
placeholder']` lists costs ~0.7 s with building the lists. Here each opcode field of a record is a
numpy or Arrow column and Arrow joins them row by row. The bytes are those `pickle.dumps(records,
protocol=2)` writes when every instruction is its own string object and each file name one shared
object, as `official_records` makes them (tests compare the two byte for byte).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pyarrow as pa

PLACEHOLDER = "useless placeholder"
BATCH = 1000  # the C pickler's APPENDS batch
CHUNK = 50_000  # rows joined at a time: Arrow binary offsets stay 32-bit
_PUT = (0x71, 0x72)  # BINPUT, LONG_BINPUT
_GET = (0x68, 0x6A)  # BINGET, LONG_BINGET


def _bytes_array(data: np.ndarray | bytes, lengths: np.ndarray) -> pa.Array:
    """A binary column whose row i is the next `lengths[i]` bytes of `data`."""
    offsets = np.zeros(len(lengths) + 1, np.int32)
    np.cumsum(lengths, out=offsets[1:])
    buffers = [None, pa.py_buffer(offsets), pa.py_buffer(data)]
    return pa.Array.from_buffers(pa.binary(), len(lengths), buffers)


def _python_bytes(values: list[bytes]) -> pa.Array:
    return _bytes_array(b"".join(values), np.array([len(v) for v in values], np.int64))


def _memo_op(idx: np.ndarray, op: tuple[int, int]) -> pa.Array:
    """A PUT or GET of memo index `idx` per row: the one-byte form below 256, else the 4-byte form."""
    idx = np.ascontiguousarray(idx, "<u4")
    small = idx < 256
    ops = np.empty((len(idx), 5), np.uint8)
    ops[:, 0] = np.where(small, op[0], op[1])
    ops[:, 1:] = idx.view(np.uint8).reshape(-1, 4)
    lengths = np.where(small, 2, 5)
    return _bytes_array(ops[np.arange(5) < lengths[:, None]], lengths)


def _memo_bytes(idx: int, op: tuple[int, int]) -> bytes:
    return bytes([op[0], idx]) if idx < 256 else bytes([op[1]]) + idx.to_bytes(4, "little")


def _unicode(text: str, memo: int) -> bytes:
    data = text.encode("utf-8")
    return b"X" + len(data).to_bytes(4, "little") + data + _memo_bytes(memo, _PUT)


def _constant(value: bytes, n: int) -> pa.Array:
    return _bytes_array(value * n, np.full(n, len(value), np.int64))


def records_pickle(
    names: list[str], name_code: np.ndarray, boxes: np.ndarray, texts: np.ndarray
) -> Iterator[bytes]:
    """The pickle of `[[names[name_code[i]], PLACEHOLDER, boxes[i], texts[i], PLACEHOLDER], ...]`,
    in pieces; `names` in the order of their first row (each one string object), `boxes` (n, 4)
    taken as float64, `texts` the instructions (made into Arrow a chunk at a time)."""
    import pyarrow.compute as pc

    from vgpi.engine import thread_imap
    from vgpi.formats.hf import _np_array, array_bytes, str_array

    n = len(name_code)
    yield b"\x80\x02]q\x00"  # PROTO 2, EMPTY_LIST, BINPUT 0
    if n == 0:
        yield b"."
        return
    code = np.asarray(name_code, np.int64)
    seen = np.maximum.accumulate(code)
    is_first = np.empty(n, bool)
    is_first[0] = True
    is_first[1:] = seen[1:] > seen[:-1]
    if not np.array_equal(code[is_first], np.arange(len(names))):
        raise ValueError("names must be listed in the order of their first row")
    # memo order in a row: the row list, its name (first time), the placeholder (row 0), the box
    # list, the instruction
    per_row = 3 + is_first.astype(np.int64)
    per_row[0] += 1
    start = np.ones(n, np.int64)
    np.cumsum(per_row[:-1], out=start[1:])
    start[1:] += 1
    name_memo = start[is_first] + 1  # each name's memo index
    box_memo = start + 1 + is_first + (np.arange(n) == 0)
    name_field = _python_bytes(
        [_unicode(s, int(m)) for s, m in zip(names, name_memo.tolist())]
        + [_memo_bytes(int(m), _GET) for m in name_memo.tolist()]
    )
    field_code = code + len(names) * ~is_first  # into name_field: the first time, or a get
    # row 0 memoizes its list (1), its name (2), then the placeholder: always index 3
    placeholder_field = _python_bytes([_unicode(PLACEHOLDER, 3), _memo_bytes(3, _GET)])
    floats = np.empty((n, 38), np.uint8)
    floats[:, 0] = ord("(")
    floats[:, 37] = ord("e")
    floats[:, 1:37].reshape(n, 4, 9)[:, :, 0] = ord("G")
    floats[:, 1:37].reshape(n, 4, 9)[:, :, 1:] = (
        np.ascontiguousarray(boxes, ">f8").view(np.uint8).reshape(n, 4, 8)
    )
    opens = np.zeros(n, np.int64)  # MARK before each batch of rows
    closes = np.zeros(n, np.int64)  # APPENDS after it (APPEND after a lone row)
    if n > 1:
        opens[::BATCH] = 1
        closes[BATCH - 1 :: BATCH] = 1
        closes[-1] = 1

    def chunk(job: tuple[slice, pa.Array]) -> memoryview:
        rows, text_bytes = job
        m = rows.stop - rows.start
        close = b"a" if n == 1 else b"e" * int(closes[rows].sum())
        offsets = np.frombuffer(text_bytes.buffers()[1], np.int32)  # not to_numpy: imports pandas
        text_header = np.empty((m, 5), np.uint8)
        text_header[:, 0] = ord("X")  # BINUNICODE and its byte length
        text_header[:, 1:] = np.diff(offsets[: m + 1]).astype("<u4").view(np.uint8).reshape(m, 4)
        pieces = [
            _bytes_array(b"(" * int(opens[rows].sum()), opens[rows]),
            _constant(b"]", m),
            _memo_op(start[rows], _PUT),
            _constant(b"(", m),
            pc.take(name_field, _np_array(field_code[rows], pa.int64())),
            pc.take(placeholder_field, _np_array(np.arange(rows.start, rows.stop) > 0, pa.int64())),
            _constant(b"]", m),
            _memo_op(box_memo[rows], _PUT),
            _bytes_array(floats[rows].reshape(-1), np.full(m, 38, np.int64)),
            _bytes_array(text_header.reshape(-1), np.full(m, 5, np.int64)),
            text_bytes,
            _memo_op(box_memo[rows] + 1, _PUT),
            _constant(b"h\x03e", m),
            _bytes_array(close, closes[rows] if n > 1 else np.ones(m, np.int64)),
        ]
        return array_bytes(pc.binary_join_element_wise(*pieces, _constant(b"", m)))

    def jobs() -> Iterator[tuple[slice, pa.Array]]:  # the Python part, on this thread
        for k in range(0, n, CHUNK):
            rows = slice(k, min(n, k + CHUNK))
            yield rows, str_array(texts[rows].tolist()).cast(pa.binary())

    yield from thread_imap(chunk, jobs())
    yield b"."
