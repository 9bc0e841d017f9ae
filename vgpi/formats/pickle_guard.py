"""A pre-scan that bounds what a pickle may build before the fast C unpickler builds it.

An inert pickle (no imports at all) can still exhaust the reader: a few hundred bytes of shared
tuples make a graph whose hashing never ends, a deep nesting crashes the interpreter, a huge memo
index allocates gigabytes. The scan reads the opcodes (nothing is built) with an abstract stack
and refuses, naming the limit, a pickle that would build more than `MAX_OBJECTS` objects, nest
deeper than `MAX_DEPTH`, hold more than `MAX_BYTES` of text, use a memo index out of line, or
share or re-open a container (VGPI files never do: only strings, numbers and reconstructed numpy
objects repeat through the memo). ~0.3 us an opcode: the real detection file scans in ~25 ms.
"""

from __future__ import annotations

import struct

MAX_OBJECTS = 20_000_000  # the largest official file (170k generated samples) needs ~2M
MAX_DEPTH = 64  # VGPI data nests 4-8 deep (torch's numpy reconstruction included)
MAX_BYTES = 1 << 30  # text and bytes, counted each time they are referenced
MAX_MEMO = 20_000_000


_LEAF = (1, 0, False, False)  # every scalar: never changed, so one shared node


class PickleLimitError(ValueError):
    """The pickle would build more than a VGPI file ever needs, or is malformed."""


# opcode -> (kind, fixed argument bytes, length-prefix bytes)
# kinds: s scalar, e empty container, t empty tuple, m mark, a append, i setitem, A appends/setitems
# from mark, T tuple from mark, L list/dict/frozenset from mark, 1/2/3 tupleN, r reduce-like (2 pops),
# x newobj_ex (3 pops), g stack_global (2 pops -> scalar), p put, P memoize, G get, o pop, O pop_mark,
# d dup, n no-op, q persid/binpersid, z stop, l text line(s) then scalar, L2 two lines (global)
_OPS: dict[int, tuple[str, int, int]] = {}


def _op(chars: str, kind: str, fixed: int = 0, prefix: int = 0) -> None:
    for c in chars:
        _OPS[ord(c) if isinstance(c, str) else c] = (kind, fixed, prefix)


_op("N\x88\x89\x97\x98", "s")
_op("K", "s", 1)
_op("M", "s", 2)
_op("J", "s", 4)
_op("G", "s", 8)
_op("\x8a", "s", 0, 1)  # LONG1
_op("\x8b", "s", 0, 4)  # LONG4
_op("U\x8cC", "s", 0, 1)  # SHORT_BINSTRING, SHORT_BINUNICODE, SHORT_BINBYTES
_op("TXB", "s", 0, 4)  # BINSTRING, BINUNICODE, BINBYTES
_op("\x8d\x8e\x96", "s", 0, 8)  # BINUNICODE8, BINBYTES8, BYTEARRAY8
_op("ILFSV", "l")  # text-mode scalars: one newline-terminated line
_op("c", "L2")  # GLOBAL: two lines
_op("]}\x8f", "e")
_op(")", "t")
_op("(", "m")
_op("a", "a")
_op("s", "i")
_op("eu\x90", "A")
_op("t", "T")
_op("ld\x91", "Lm")
_op("\x85", "1")
_op("\x86", "2")
_op("\x87", "3")
_op("Rb\x81", "r")
_op("\x92", "x")
_op("\x93", "g")
_op("q", "p", 1)
_op("r", "p", 4)
_op("p", "pl")  # PUT: text index
_op("\x94", "P")
_op("h", "G", 1)
_op("j", "G", 4)
_op("g", "Gl")  # GET: text index
_op("0", "o")
_op("1", "O")
_op("2", "d")
_op("\x80", "n", 1)  # PROTO
_op("\x95", "n", 8)  # FRAME
_op("P", "ql")  # PERSID: a line
_op("Q", "q")  # BINPERSID
_op("io", "Lm")  # INST / OBJ: treated as building from the mark (INST also reads two lines)
_op(".", "z")

u32 = struct.Struct("<I").unpack_from
_UNPACK = {1: lambda b: b[0], 2: lambda b: struct.unpack("<H", b)[0], 4: lambda b: struct.unpack("<i", b)[0], 8: lambda b: struct.unpack("<q", b)[0]}  # fmt: skip


def scan(data: bytes | memoryview, pos: int = 0) -> int:
    """Check one pickle starting at `pos`; return the offset just after its STOP.
    Nodes are lists [size, depth, is_container, sealed]."""
    if not isinstance(data, bytes):
        data = bytes(data)
    end = len(data)
    stack: list = []
    marks: list[int] = []
    memo: dict[int, list] = {}
    objects = 0
    text = 0
    ops = _OPS

    def fail(msg: str) -> PickleLimitError:
        return PickleLimitError(f"{msg} (at byte {pos})")

    def seal(children) -> tuple[int, int]:
        size, depth = 1, 0
        for c in children:
            if c[2]:
                if c[3]:
                    raise fail("a container is shared (never in a VGPI file)")
                c[3] = True
            size += c[0]
            if c[1] > depth:
                depth = c[1]
        return size, depth + 1

    def from_mark() -> list:
        if not marks:
            raise fail("malformed pickle: no mark")
        k = marks.pop()
        items = stack[k:]
        del stack[k:]
        return items

    def top() -> list:
        if not stack or (marks and len(stack) == marks[-1]):
            raise fail("malformed pickle: stack underflow")
        return stack[-1]

    def pop() -> list:
        if not stack or (marks and len(stack) == marks[-1]):
            raise fail("malformed pickle: stack underflow")
        return stack.pop()

    def add(parent: list, children) -> None:
        if not parent[2] or parent[3]:
            raise fail("a container is changed after use (never in a VGPI file)")
        size, depth = seal(children)
        parent[0] += size - 1
        if depth > parent[1]:
            parent[1] = depth

    def line() -> bytes:
        nonlocal pos
        nl = data.find(b"\n", pos, min(end, pos + (1 << 16)))
        if nl < 0:
            raise fail("malformed pickle: unterminated text argument")
        out = data[pos:nl]
        pos = nl + 1
        return out

    while True:
        if pos >= end:
            raise fail("malformed pickle: no STOP")
        code = data[pos]
        pos += 1
        # fast paths for the opcodes that make up nearly all of a VGPI file
        if code == 0x72:  # LONG_BINPUT
            if pos + 4 > end:
                raise fail("malformed pickle: truncated")
            idx = u32(data, pos)[0]
            pos += 4
            if idx > 2 * len(memo) + 1024 or not stack:
                raise fail(f"memo index {idx} out of line")
            memo[idx] = stack[-1]
            continue
        if code == 0x68:  # BINGET
            if pos >= end:
                raise fail("malformed pickle: truncated")
            node = memo.get(data[pos])
            pos += 1
            if node is None:
                raise fail("memo index was never stored")
            if node[2]:
                raise fail("a container is referenced twice (never in a VGPI file)")
            objects += node[0]
            if objects > MAX_OBJECTS:
                raise fail(f"over {MAX_OBJECTS:,} objects")
            stack.append(node)
            continue
        if code == 0x47:  # BINFLOAT
            pos += 8
            objects += 1
            stack.append(_LEAF)
            continue
        if code == 0x28:  # MARK
            marks.append(len(stack))
            continue
        if code == 0x5D:  # EMPTY_LIST
            objects += 1
            stack.append([1, 1, True, False])
            continue
        if code == 0x65 and marks:  # APPENDS
            k = marks.pop()
            items = stack[k:]
            del stack[k:]
            if not stack:
                raise fail("malformed pickle: nothing to append to")
            add(stack[-1], items)
            if objects > MAX_OBJECTS:
                raise fail(f"over {MAX_OBJECTS:,} objects")
            if stack[-1][1] > MAX_DEPTH:
                raise fail(f"nested deeper than {MAX_DEPTH} levels")
            continue
        if code == 0x4B:  # BININT1
            pos += 1
            objects += 1
            stack.append(_LEAF)
            continue
        if code == 0x52 or code == 0x62:  # REDUCE, BUILD
            if len(stack) < 2 or (marks and len(stack) - 2 < marks[-1]):
                raise fail("malformed pickle: stack underflow")
            b = stack.pop()
            a = stack.pop()
            size, depth = seal((a, b))
            objects += 1
            stack.append((size, depth, False, False))
            if depth > MAX_DEPTH:
                raise fail(f"nested deeper than {MAX_DEPTH} levels")
            continue
        if code == 0x85 or code == 0x86 or code == 0x87 or code == 0x74:  # TUPLE1-3, TUPLE
            if code == 0x74:
                if not marks:
                    raise fail("malformed pickle: no mark")
                k = marks.pop()
            else:
                k = len(stack) - (code - 0x84)
                if k < 0 or (marks and k < marks[-1]):
                    raise fail("malformed pickle: stack underflow")
            items = stack[k:]
            del stack[k:]
            size, depth = seal(items)
            objects += 1
            stack.append([size, depth, code != 0x74, False])
            if depth > MAX_DEPTH:
                raise fail(f"nested deeper than {MAX_DEPTH} levels")
            continue
        if code == 0x4D:  # BININT2
            pos += 2
            objects += 1
            stack.append(_LEAF)
            continue
        if code == 0x58:  # BINUNICODE
            if pos + 4 > end:
                raise fail("malformed pickle: truncated")
            n = u32(data, pos)[0]
            pos += 4 + n
            text += n
            objects += 1
            stack.append(_LEAF)
            continue
        if code == 0x8C or code == 0x55 or code == 0x43:  # short strings / bytes
            if pos >= end:
                raise fail("malformed pickle: truncated")
            n = data[pos]
            pos += 1 + n
            text += n
            objects += 1
            stack.append(_LEAF)
            continue
        if code == 0x71:  # BINPUT
            if pos >= end or not stack:
                raise fail("malformed pickle: truncated")
            memo[data[pos]] = stack[-1]
            pos += 1
            continue
        if code == 0x4E or code == 0x88 or code == 0x89:  # NONE, NEWTRUE, NEWFALSE
            objects += 1
            stack.append(_LEAF)
            continue
        if code == 0x6A:  # LONG_BINGET
            if pos + 4 > end:
                raise fail("malformed pickle: truncated")
            node = memo.get(u32(data, pos)[0])
            pos += 4
            if node is None:
                raise fail("memo index was never stored")
            if node[2]:
                raise fail("a container is referenced twice (never in a VGPI file)")
            objects += node[0]
            if objects > MAX_OBJECTS:
                raise fail(f"over {MAX_OBJECTS:,} objects")
            stack.append(node)
            continue
        spec = ops.get(code)
        if spec is None:
            raise fail(f"unknown opcode 0x{code:02x}")
        kind, fixed, prefix = spec
        arg = 0
        if fixed:
            if pos + fixed > end:
                raise fail("malformed pickle: truncated")
            arg = _UNPACK[fixed](data[pos : pos + fixed])
            pos += fixed
        if prefix:
            if pos + prefix > end:
                raise fail("malformed pickle: truncated")
            n = _UNPACK[prefix](data[pos : pos + prefix])
            pos += prefix
            if n < 0 or pos + n > end:
                raise fail("malformed pickle: bad length")
            pos += n
            text += n
            if text > MAX_BYTES:
                raise fail(f"over {MAX_BYTES >> 20} MiB of text")
        objects += 1
        if kind == "s":
            stack.append(_LEAF)
        elif kind == "p":
            if arg < 0 or arg > MAX_MEMO or arg > 2 * len(memo) + 1024:
                raise fail(f"memo index {arg} out of line")
            memo[arg] = top()
        elif kind == "G":
            node = memo.get(arg)
            if node is None:
                raise fail(f"memo index {arg} was never stored")
            if node[2]:
                raise fail("a container is referenced twice (never in a VGPI file)")
            objects += node[0]
            stack.append(node)
        elif kind == "m":
            marks.append(len(stack))
        elif kind == "A":
            items = from_mark()
            add(top(), items)
        elif kind == "e":
            stack.append([1, 1, True, False])
        elif kind == "t":
            stack.append([1, 1, False, False])
        elif kind == "a":
            child = pop()
            add(top(), [child])
        elif kind == "i":
            v = pop()
            k = pop()
            add(top(), [k, v])
        elif kind in ("1", "2", "3"):
            items = [pop() for _ in range(int(kind))]
            size, depth = seal(items)
            stack.append([size, depth, True, False])
        elif kind == "T" or kind == "Lm":
            if code in (ord("i"),):
                line(), line()
            items = from_mark()
            size, depth = seal(items)
            stack.append(
                [size, depth, kind == "Lm" and code != ord("i") and code != ord("o"), False]
            )
        elif kind == "r":
            b = pop()
            a = pop()
            size, depth = seal([a, b])
            stack.append([size, depth, False, False])
        elif kind == "x":
            items = [pop(), pop(), pop()]
            size, depth = seal(items)
            stack.append([size, depth, False, False])
        elif kind == "g":
            pop(), pop()
            stack.append(_LEAF)
        elif kind == "P":
            memo[len(memo)] = top()
        elif kind == "o":
            pop()
        elif kind == "O":
            from_mark()
        elif kind == "d":
            stack.append(top())
        elif kind == "l":
            text += len(line())
            stack.append(_LEAF)
        elif kind == "L2":
            line(), line()
            stack.append(_LEAF)
        elif kind == "pl" or kind == "Gl":
            try:
                idx = int(line())
            except ValueError:
                raise fail("malformed pickle: bad memo index") from None
            if kind == "pl":
                if idx < 0 or idx > MAX_MEMO or idx > 2 * len(memo) + 1024:
                    raise fail(f"memo index {idx} out of line")
                memo[idx] = top()
            else:
                node = memo.get(idx)
                if node is None or node[2]:
                    raise fail(f"memo index {idx} is not a plain value")
                stack.append(node)
        elif kind == "q":
            if code == ord("Q"):
                pop()
            else:
                line()
            stack.append(_LEAF)
        elif kind == "z":
            return pos
        # kind "n": PROTO / FRAME, nothing to do
        if objects > MAX_OBJECTS:
            raise fail(f"over {MAX_OBJECTS:,} objects")
        if stack and stack[-1][1] > MAX_DEPTH:
            raise fail(f"nested deeper than {MAX_DEPTH} levels")
