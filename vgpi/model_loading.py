"""Turn `--model M` into a grounding model: a baseline name, a TorchScript file, a torch.export
program (`.pt2`), a vgpi checkpoint, a `module:object` entry point, or a plug-in of the
entry-point group `vgpi.models`. Every model comes with its identity for results.json."""

from __future__ import annotations

import importlib
import io
import sys
import zipfile
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np

from vgpi.errors import UnknownNameError, VgpiError
from vgpi.eval.baselines import BASELINES, GroundingModel
from vgpi.formats.hf import sha256_file
from vgpi.model import Scene

PLUGIN_GROUP = "vgpi.models"


def _image_tensor(scene: Scene):
    import torch
    from PIL import Image

    with Image.open(io.BytesIO(scene.read_image_bytes())) as im:
        rgb = np.asarray(im.convert("RGB"), np.float32) / 255.0
    return torch.from_numpy(rgb).permute(2, 0, 1).contiguous()


def utf8_tensor(texts: list[str]):
    """Instructions as a zero-padded [T, L] uint8 tensor of UTF-8 bytes: how a torch.export
    program, which cannot take strings, receives them."""
    import torch

    data = [t.encode("utf-8") for t in texts]
    out = torch.zeros((len(data), max(1, *(len(d) for d in data))), dtype=torch.uint8)
    for i, d in enumerate(data):
        if d:
            out[i, : len(d)] = torch.frombuffer(bytearray(d), dtype=torch.uint8)
    return out


class TorchScriptModel:
    """A TorchScript module with `forward(image: Tensor[3, H, W] in [0, 1], proposals: Tensor[N, 4],
    texts: List[str]) -> Tensor[len(texts), 4]`."""

    needs_proposals = False

    def __init__(self, path: Path) -> None:
        import torch

        self.module = torch.jit.load(str(path), map_location="cpu").eval()
        self.name = path.name

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        import torch

        with torch.no_grad():
            out = self.module(
                _image_tensor(scene), torch.from_numpy(scene.detections.boxes.copy()), list(texts)
            )
        return out.detach().cpu().numpy() if hasattr(out, "detach") else out


class ExportedModel:
    """A torch.export program (`torch.export.save`, `.pt2`) with `forward(image: [3, H, W] float in
    [0, 1], proposals: [N, 4] float, texts: [T, L] uint8 UTF-8 bytes, zero-padded) -> [T, 4]`."""

    needs_proposals = False

    def __init__(self, path: Path) -> None:
        import torch

        try:
            self.module = torch.export.load(str(path)).module()
        except Exception as exc:
            raise VgpiError(
                f"{path}: not a readable torch.export program ({type(exc).__name__})"
            ) from None
        self.name = path.name

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        import torch

        with torch.no_grad():
            out = self.module(
                _image_tensor(scene),
                torch.from_numpy(scene.detections.boxes.astype(np.float32)),
                utf8_tensor(texts),
            )
        return out.detach().cpu().numpy() if hasattr(out, "detach") else out


def _plugins() -> dict:
    return {ep.name: ep for ep in entry_points(group=PLUGIN_GROUP)}


def _as_model(obj: object, where: str) -> GroundingModel:
    """The object itself when it is a model; an instance when it is a class or a factory."""
    model = obj
    if isinstance(obj, type) or (callable(obj) and not hasattr(obj, "predict")):
        try:
            model = obj()  # type: ignore[operator]
        except TypeError as exc:
            raise VgpiError(f"{where}: cannot be built without arguments ({exc})") from None
    if not isinstance(model, GroundingModel) or not callable(getattr(model, "predict", None)):
        raise VgpiError(
            f"{where}: not a grounding model (needs a `name` and `predict(scene, texts)`)"
        )
    return model


def _module_identity(module_name: str) -> dict:
    """sha256 of the module's file and the version of the distribution that ships it, if any."""
    from importlib.metadata import packages_distributions, version

    module = sys.modules.get(module_name)
    out: dict = {}
    path = getattr(module, "__file__", None)
    if path and Path(path).is_file():
        out["sha256"] = sha256_file(Path(path))
        out["file"] = str(path)
    top = module_name.split(".")[0]
    dists = packages_distributions().get(top, [])
    if dists:
        out["package"] = dists[0]
        out["version"] = version(dists[0])
    return out


def load_model(
    spec: str,
    seed: int = 0,
    device: str = "cpu",
    snap: bool = False,
    trust_remote_code: bool = False,
) -> tuple[GroundingModel, dict]:
    """The model and its identity (name, label, kind, sha256 of its file, version, tags).
    `hf:<folder or id>` is a `transformers` grounding model (`vgpi.models.hf`)."""
    if spec.startswith("hf:"):
        from vgpi.models.hf import HFGrounder

        model = HFGrounder(spec[3:], device, snap, trust_remote_code)
        return model, dict(model.identity)
    if spec in BASELINES:
        cls = BASELINES[spec]
        model = cls(seed) if spec == "random-proposal" else cls()
        return model, {
            "name": spec,
            "label": spec,
            "kind": "baseline",
            "method": "zero-shot",
            "backbone": spec,
        }
    path = Path(spec)
    if path.is_dir():
        raise VgpiError(f"--model {spec}: is a folder; give a model file, a name or module:object")
    if path.is_file():
        digest = sha256_file(path)
        ident = {"name": path.name, "label": path.name, "sha256": digest}
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as zf:
                names = zf.namelist()
            if any(n.endswith("archive_format") for n in names) or path.suffix == ".pt2":
                return ExportedModel(path), {**ident, "kind": "torch.export"}
            if any(n.endswith("constants.pkl") for n in names):
                return TorchScriptModel(path), {**ident, "kind": "torchscript"}
        from vgpi.models import load_checkpoint

        model, tags = load_checkpoint(path)
        if "method" in tags and "env" in tags:
            role = "SET" if tags.get("role") == "place" else "GET"
            ident["label"] = f"{role} {tags['method']}-{tags['env']} ({path.stem})"
        return model, {**ident, "kind": "checkpoint", **tags}  # type: ignore[return-value]
    if ":" in spec:
        module, _, attr = spec.partition(":")
        if "" not in sys.path and str(Path.cwd()) not in sys.path:
            sys.path.insert(0, str(Path.cwd()))  # the console script does not; `python -m` does
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise VgpiError(f"--model {spec}: cannot load ({exc})") from None
        return _as_model(obj, spec), {
            "name": spec,
            "label": spec,
            "kind": "entry-point",
            **_module_identity(module),
        }
    plugins = _plugins()
    if spec in plugins:
        ep = plugins[spec]
        ident = {"name": spec, "label": spec, "kind": "plugin", "entry_point": ep.value}
        if ep.dist is not None:
            ident.update(package=ep.dist.name, version=ep.dist.version)
        ident.update(
            {k: v for k, v in _module_identity(ep.module).items() if k not in ident}
            if ep.module in sys.modules or _try_import(ep.module)
            else {}
        )
        return _as_model(ep.load(), spec), ident
    raise UnknownNameError("model", spec, [*BASELINES, *plugins, "<file.pt>", "<module:object>"])


def _try_import(module: str) -> bool:
    try:
        importlib.import_module(module)
    except Exception:
        return False
    return True
