"""Reference grounding models (GET for pick, SET for place) and their checkpoints.

A checkpoint is a plain dict saved with `torch.save`: `architecture`, `config`, `vocabulary`,
`state_dict`, `dataset_fingerprint`, `seed` and free `tags`; it loads with
`torch.load(weights_only=True)`. `load_checkpoint` dispatches on `architecture`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from vgpi.errors import UnknownNameError, VgpiError

ARCHITECTURES: dict[str, Callable[[dict], object]] = {}


def register_architecture(name: str, build: Callable[[dict], object]) -> None:
    """Make `load_checkpoint` able to rebuild checkpoints of `name` (`build(checkpoint) -> model`)."""
    if name in ARCHITECTURES:
        raise VgpiError(f"architecture {name!r} is already registered")
    ARCHITECTURES[name] = build


def load_checkpoint(path: str | Path) -> tuple[object, dict]:
    """The model stored in a vgpi checkpoint, and its tags (method, step, backbone, ...)."""
    import torch

    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise VgpiError(
            f"{path}: not a vgpi checkpoint or TorchScript file ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(ckpt, dict) or "architecture" not in ckpt:
        raise VgpiError(f"{path}: not a vgpi checkpoint (no `architecture` key)")
    _load_builtins()
    build = ARCHITECTURES.get(ckpt["architecture"])
    if build is None:
        raise UnknownNameError("checkpoint architecture", str(ckpt["architecture"]), ARCHITECTURES)
    return build(ckpt), dict(ckpt.get("tags", {}))


def _load_builtins() -> None:
    """Import the modules that register the built-in architectures."""
    import importlib

    for module in ("vgpi.models.get",):
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
