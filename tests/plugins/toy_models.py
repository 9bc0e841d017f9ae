"""Toy models for the harness tests: an entry-point model and a TorchScript one."""

from __future__ import annotations

import numpy as np

from vgpi.model import Scene


class FirstDetection:
    """Always the scene's first detection."""

    name = "first-detection"

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        return np.tile(scene.detections.boxes[0], (len(texts), 1))


def make_first_detection() -> FirstDetection:
    return FirstDetection()


def write_torchscript(path: str) -> None:
    """A scripted module returning the first proposal for every text."""

    import torch

    class First(torch.nn.Module):
        def forward(
            self, image: torch.Tensor, proposals: torch.Tensor, texts: list[str]
        ) -> torch.Tensor:
            return proposals[:1].repeat(len(texts), 1)

    torch.jit.script(First()).save(path)


class Transposed(FirstDetection):
    """Answers [4, T] instead of [T, 4]."""

    name = "transposed"

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        return super().predict(scene, texts).T


class Flat(FirstDetection):
    """Answers a flat [4T] vector."""

    name = "flat"

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        return super().predict(scene, texts).reshape(-1)


class Infinite(FirstDetection):
    """Answers inf boxes for every text."""

    name = "infinite"

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        return np.full((len(texts), 4), np.inf)


class Normalised(FirstDetection):
    """The first detection in [0, 1] coordinates."""

    name = "normalised"

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        return super().predict(scene, texts) / np.tile([scene.width, scene.height], 2)


def write_raising_torchscript(path: str) -> None:
    """A scripted module that raises inside forward."""

    import torch

    class Raises(torch.nn.Module):
        def forward(
            self, image: torch.Tensor, proposals: torch.Tensor, texts: list[str]
        ) -> torch.Tensor:
            if len(texts) > 0:
                raise RuntimeError("boom inside the model")
            return proposals[:1]

    torch.jit.script(Raises()).save(path)


def first_proposal_module():
    """An nn.Module answering the first proposal for every instruction (torch.export style)."""
    import torch

    class FirstProposal(torch.nn.Module):
        def forward(self, image, proposals, texts):
            return proposals[:1].expand(texts.shape[0], 4) + 0 * texts[:, :1].float()

    return FirstProposal()


try:
    import torch as _torch

    class PickledModule(_torch.nn.Module):
        """A module users pickle whole with torch.save(model)."""

        def forward(self, image, proposals, texts):
            return proposals[:1]
except ImportError:  # pragma: no cover
    pass
