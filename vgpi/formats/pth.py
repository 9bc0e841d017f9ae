"""Safe, fast reading of `.pth` files that hold only lists, dicts, strings and numbers.

Files from the official release come from strangers, and a plain unpickle runs their code. This
reader refuses every import and persistent id, so nothing but plain data can come out of it. It
reads torch's legacy format (five pickles in a row) and the zip format (`data.pkl` inside) in a
few milliseconds without importing torch; a file that holds tensors falls back to
`torch.load(weights_only=True)`, torch's own restricted loader.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path
from typing import Any

from vgpi.errors import FormatError, UnsafeFileError

_LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
_TORCH_MODULES = ("torch", "collections", "numpy")  # what torch itself may need for tensors


class _RefusedGlobal(pickle.UnpicklingError):
    def __init__(self, module: str, name: str) -> None:
        self.module, self.name = module, name
        super().__init__(f"{module}.{name}")


class _PlainDataUnpickler(pickle.Unpickler):
    """An unpickler that builds only built-in containers and scalars."""

    def find_class(self, module: str, name: str) -> Any:
        raise _RefusedGlobal(module, name)

    def persistent_load(self, pid: Any) -> Any:
        raise _RefusedGlobal("torch", "persistent storage")


def _load_plain(stream: io.BufferedIOBase, count: int) -> list[Any]:
    unpickler = _PlainDataUnpickler(stream)
    return [unpickler.load() for _ in range(count)]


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
                names = [n for n in zf.namelist() if n.endswith("/data.pkl") or n == "data.pkl"]
                if not names:
                    raise FormatError(
                        str(path), None, "zip archive without data.pkl: not a torch file"
                    )
                return _load_plain(io.BytesIO(zf.read(names[0])), 1)[0]
        stream = io.BytesIO(data)
        first = _load_plain(stream, 1)[0]
        if first != _LEGACY_MAGIC:
            return first  # a plain pickle (pickle.dump), not torch's legacy layout
        _protocol, _sys_info, obj, _keys = _load_plain(stream, 4)
        return obj
    except _RefusedGlobal as refused:
        if refused.module.split(".")[0] in _TORCH_MODULES:
            return _load_with_torch(path)
        raise UnsafeFileError(
            str(path),
            None,
            f"refused: the pickle asks to import {refused.module}.{refused.name}; "
            "only plain lists, dicts, strings and numbers are read (nothing was run)",
        ) from None
    except FormatError:
        raise
    except Exception as exc:  # any unpickling failure means the file is not a pickle we can read
        raise FormatError(
            str(path), None, f"not a readable pickle/.pth file ({type(exc).__name__}: {exc})"
        ) from None


def _load_with_torch(path: Path) -> Any:
    import torch

    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise UnsafeFileError(
            str(path), None, f"torch.load(weights_only=True) refused the file: {exc}"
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


def save_pth(obj: Any, path: str | Path) -> Path:
    """Write plain data in torch's legacy `.pth` layout (what `torch.load` and the official
    scripts read), without importing torch; atomic."""
    import os

    path = Path(path)
    buf = io.BytesIO()
    sys_info = {
        "protocol_version": 1001,
        "little_endian": True,
        "type_sizes": {"short": 2, "int": 4, "long": 4},
    }
    for part in (_LEGACY_MAGIC, 1001, sys_info, obj, []):
        pickle.dump(part, buf, protocol=2)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)
    return path
