"""Turn `--model M` into a grounding model: a baseline name, a TorchScript file, a vgpi
checkpoint, a `module:object` entry point, or a plug-in of the entry-point group `vgpi.models`."""

from __future__ import annotations

import importlib
import io
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np

from vgpi.errors import UnknownNameError, VgpiError
from vgpi.eval.baselines import BASELINES, GroundingModel
from vgpi.formats.hf import sha256_file
from vgpi.model import Scene

PLUGIN_GROUP = "vgpi.models"


class TorchScriptModel:
    """A TorchScript module with `forward(image: Tensor[3, H, W] in [0, 1], proposals: Tensor[N, 4],
    texts: List[str]) -> Tensor[len(texts), 4]`."""

    def __init__(self, path: Path) -> None:
        import torch

        self.module = torch.jit.load(str(path), map_location="cpu").eval()
        self.name = path.name

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        import torch
        from PIL import Image

        with Image.open(io.BytesIO(scene.read_image_bytes())) as im:
            rgb = np.asarray(im.convert("RGB"), np.float32) / 255.0
        image = torch.from_numpy(rgb).permute(2, 0, 1).contiguous()
        with torch.no_grad():
            out = self.module(image, torch.from_numpy(scene.detections.boxes.copy()), list(texts))
        return out.detach().cpu().numpy().astype(np.float32)


def _plugins() -> dict:
    return {ep.name: ep for ep in entry_points(group=PLUGIN_GROUP)}


def _as_model(obj: object, where: str) -> GroundingModel:
    model = obj() if callable(obj) and not hasattr(obj, "predict") else obj
    if not isinstance(model, GroundingModel):
        raise VgpiError(
            f"{where}: not a grounding model (needs a `name` and `predict(scene, texts)`)"
        )
    return model


def load_model(spec: str, seed: int = 0) -> tuple[GroundingModel, dict]:
    """The model and its identity (name, kind, sha256 of its file, tags from a checkpoint)."""
    if spec in BASELINES:
        cls = BASELINES[spec]
        model = cls(seed) if spec == "random-proposal" else cls()
        return model, {"name": spec, "kind": "baseline", "method": "zero-shot", "backbone": spec}
    path = Path(spec)
    if path.is_file():
        import zipfile

        digest = sha256_file(path)
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as zf:
                scripted = any(n.endswith("constants.pkl") for n in zf.namelist())
            if scripted:
                return TorchScriptModel(path), {
                    "name": path.name,
                    "kind": "torchscript",
                    "sha256": digest,
                }
        from vgpi.models import load_checkpoint

        model, tags = load_checkpoint(path)
        return model, {"name": path.name, "kind": "checkpoint", "sha256": digest, **tags}
    if ":" in spec:
        module, _, attr = spec.partition(":")
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise VgpiError(f"--model {spec}: cannot load ({exc})") from None
        return _as_model(obj, spec), {"name": spec, "kind": "entry-point"}
    plugins = _plugins()
    if spec in plugins:
        return _as_model(plugins[spec].load(), spec), {"name": spec, "kind": "plugin"}
    raise UnknownNameError("model", spec, [*BASELINES, *plugins, "<file.pt>", "<module:object>"])
