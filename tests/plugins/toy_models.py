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
