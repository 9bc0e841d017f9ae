"""Reference grounding models (GET for pick, SET for place) and their checkpoints.

A checkpoint is a plain dict saved with `torch.save`: `architecture`, `config`, `vocabulary`,
`state_dict`, `dataset_fingerprint`, `seed` and free `tags`; it loads with
`torch.load(weights_only=True)`. `load_checkpoint` dispatches on `architecture`.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from pathlib import Path

from vgpi.errors import UnknownNameError, VgpiError

TRAINABLE_PROTOCOL = """What the lifelong loop needs of a model it fine-tunes (`vgpi train`):

- `name: str`, `needs_proposals: bool`, `predict(scene, texts) -> (len(texts), 4) boxes`;
- `train_epoch(table, scenes, config, step) -> dict`: one pass over the buffer's instructions
  (`config` a `vgpi.models.train.TrainConfig`; stats: loss, samples, images, seconds);
- `save_checkpoint(path, **meta) -> Path`: what `vgpi eval --model` reads back.

The reference GET / SET (`vgpi.models.get.Grounder`) and the Hugging Face Grounding DINO adapter
(`vgpi.models.hf.HFGrounder`, `vgpi train --model hf:...`) implement it."""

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
    except pickle.UnpicklingError as exc:
        if "weights_only" in str(exc) or "Unsupported global" in str(exc):
            raise VgpiError(
                f"{path}: a pickled Python object (torch.save(model)); vgpi never unpickles code. "
                "Save torch.jit.script(model).save(path), a torch.export program (.pt2), or a "
                "vgpi checkpoint"
            ) from None
        raise VgpiError(f"{path}: not a model file vgpi reads (unpickling failed)") from None
    except Exception as exc:
        raise VgpiError(
            f"{path}: not a vgpi checkpoint, TorchScript or torch.export file ({type(exc).__name__})"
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
