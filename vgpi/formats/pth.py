"""Safe, fast reading of `.pth` files that hold lists, dicts, strings, numbers and numpy arrays
(returned as numpy arrays).

Files from the official release come from strangers, and a plain unpickle runs their code. This
reader refuses every import but numpy's array reconstruction (`numpy.core.multiarray._reconstruct`,
`numpy.ndarray`, `numpy.dtype`, `numpy.core.multiarray.scalar`: what the official attribute
extractor's float32 score rows need, the same entries torch's own weights_only allowlist has) and
`_codecs.encode`, which protocol 2 uses for their raw bytes) and
every persistent id, so nothing but plain data can come out of it. Before unpickling, a pre-scan
(`pickle_guard`) bounds what the pickle may build (objects, nesting, memo, text) and a zip's
inflated size, so inert bombs fail fast too. It reads torch's legacy format (five pickles in a
row) and the zip format (`data.pkl` inside) without importing torch; a file that holds tensors
falls back to `torch.load(weights_only=True)`, torch's own restricted loader.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from vgpi.errors import FormatError, UnsafeFileError
from vgpi.formats.pickle_guard import PickleLimitError, scan

_LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
_TORCH_MODULES = ("torch", "collections")  # what torch itself may need for tensors
MAX_INFLATED = 256 << 20  # the largest official pickle is ~20 MB
# numpy's array and scalar reconstruction: builds arrays from bytes, calls nothing else
_NUMPY_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("_codecs", "encode"),  # protocol 2 stores an array's raw bytes as encode(text, "latin1")
}


class _RefusedGlobal(pickle.UnpicklingError):
    def __init__(self, module: str, name: str) -> None:
        self.module, self.name = module, name
        super().__init__(f"{module}.{name}")


class _PlainDataUnpickler(pickle.Unpickler):
    """An unpickler that builds only built-in containers and scalars."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _NUMPY_ALLOWED:
            import numpy as np

            if module == "_codecs":
                import codecs

                return codecs.encode
            if name == "ndarray":
                return np.ndarray
            if name == "dtype":
                return np.dtype
            core = getattr(np, "_core", None) or np.core
            return getattr(core.multiarray, name)
        raise _RefusedGlobal(module, name)

    def persistent_load(self, pid: Any) -> Any:
        raise _RefusedGlobal("torch", "persistent storage")


def _load_plain(data: bytes, pos: int, count: int) -> tuple[list[Any], int]:
    """`count` pickles from `pos`, each scanned for limits first; and the offset after them."""
    out = []
    for _ in range(count):
        end = scan(data, pos)
        stream = io.BytesIO(data)
        stream.seek(pos)
        out.append(_plain(_PlainDataUnpickler(stream).load()))
        pos = end
    return out, pos


def _plain(obj: Any) -> Any:
    """numpy scalars as Python numbers; numpy arrays stay arrays (the readers take them as they
    are, and a list of 400 floats per object costs a second on an attribute file)."""
    return obj


def load_pth(path: str | Path) -> Any:
    """The object stored in a `.pth` file; FormatError if it is not one, UnsafeFileError if it asks for code."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(str(path), None, f"cannot read file: {exc.strerror}") from None
    try:
        if zipfile.is_zipfile(io.BytesIO(data)):
            with zipfile.ZipFile(io.BytesIO(data)) as zf:
                infos = [
                    i
                    for i in zf.infolist()
                    if i.filename.endswith("/data.pkl") or i.filename == "data.pkl"
                ]
                if not infos:
                    raise FormatError(
                        str(path), None, "zip archive without data.pkl: not a torch file"
                    )
                if infos[0].file_size > MAX_INFLATED:
                    raise FormatError(
                        str(path),
                        None,
                        f"data.pkl inflates to {infos[0].file_size >> 20} MiB; refused (limit {MAX_INFLATED >> 20} MiB)",
                    )
                with zf.open(infos[0]) as f:
                    inner = f.read(MAX_INFLATED + 1)
                if len(inner) > MAX_INFLATED:
                    raise FormatError(str(path), None, "data.pkl inflates past the limit; refused")
                return _load_plain(inner, 0, 1)[0][0]
        (first,), pos = _load_plain(data, 0, 1)
        if first != _LEGACY_MAGIC:
            return first  # a plain pickle (pickle.dump), not torch's legacy layout
        (_protocol, _sys_info, obj, _keys), _ = _load_plain(data, pos, 4)
        return obj
    except _RefusedGlobal as refused:
        if refused.module.split(".")[0] in _TORCH_MODULES:
            return _load_with_torch(path)
        raise UnsafeFileError(
            str(path),
            None,
            f"refused: the pickle asks to import {refused.module}.{refused.name}; "
            "only plain lists, dicts, strings, numbers and numpy arrays are read (nothing was run)",
        ) from None
    except PickleLimitError as exc:
        if str(exc).startswith(("malformed", "unknown opcode")):
            raise FormatError(str(path), None, f"not a readable pickle/.pth file ({exc})") from None
        raise FormatError(str(path), None, f"refused: {exc}") from None
    except FormatError:
        raise
    except (RecursionError, MemoryError) as exc:
        raise FormatError(str(path), None, f"refused: {type(exc).__name__} while reading") from None
    except Exception as exc:  # any unpickling failure means the file is not a pickle we can read
        raise FormatError(
            str(path), None, f"not a readable pickle/.pth file ({type(exc).__name__})"
        ) from None


def _load_with_torch(path: Path) -> Any:
    import torch

    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        first = str(exc).strip().splitlines()[-1][:200] if str(exc).strip() else type(exc).__name__
        raise UnsafeFileError(
            str(path), None, f"refused by torch's restricted loader (nothing was run): {first}"
        ) from None
    return _tensors_to_lists(obj)


def _tensors_to_lists(obj: Any) -> Any:
    if hasattr(obj, "tolist") and callable(obj.tolist):
        return obj.tolist()
    if isinstance(obj, dict):
        return {k: _tensors_to_lists(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_tensors_to_lists(v) for v in obj)
    return obj


_SYS_INFO = {
    "protocol_version": 1001,
    "little_endian": True,
    "type_sizes": {"short": 2, "int": 4, "long": 4},
}


def save_pth(obj: Any, path: str | Path) -> Path:
    """Write plain data in torch's legacy `.pth` layout (what `torch.load` and the official
    scripts read), without importing torch; atomic."""
    return write_legacy_pth([pickle.dumps(obj, protocol=2)], path)


def write_legacy_pth(pickled: Iterable[bytes | memoryview], path: str | Path) -> Path:
    """Write an object already pickled (protocol 2, given in pieces) in torch's legacy layout:
    magic number, protocol version, system info, the object, no storages; atomic."""
    from vgpi.atomic import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        for part in (_LEGACY_MAGIC, 1001, _SYS_INFO):
            pickle.dump(part, f, protocol=2)
        for piece in pickled:
            f.write(piece)
        pickle.dump([], f, protocol=2)
    return path
