"""The probabilistic volatile buffer of GVCCI (eq. 1): old images are forgotten at random.

An image that arrived at step tau has been forgotten by step t with probability

    p_forget(tau, t) = min((exp(-gamma (tau - t)) - 1) / (exp(gamma M) - 1), 1)

so it is never forgotten on arrival (tau = t), always once it is M steps old, and in between
with a probability that grows with its age (linearly as gamma -> 0; as gamma grows the buffer
keeps images longer and then drops them, first in first out). p_forget is read as the
probability of being gone by step t, not a fresh coin every step (which would forget far sooner
than eq. (1) says): each image draws u ~ U(0, 1) on arrival and is dropped at the first step
where p_forget(tau, t) > u. With one image a step the buffer never holds more than M images.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vgpi.errors import VgpiError
from vgpi.model import InstructionTable


def p_forget(tau: np.ndarray | float, t: float, gamma: float, max_images: int) -> np.ndarray:
    """Eq. (1); at gamma = 0 its limit, min((t - tau) / M, 1)."""
    age = t - np.asarray(tau, dtype=np.float64)
    p = age / max_images if gamma == 0 else np.expm1(gamma * age) / np.expm1(gamma * max_images)
    return np.clip(p, 0.0, 1.0)


@dataclass
class VolatileBuffer:
    """Image ids with their instructions, and the step each arrived at; seeded forgetting."""

    max_images: int
    gamma: float = 0.0
    seed: int = 0
    t: int = -1
    arrived: dict[str, int] = field(default_factory=dict)
    thresholds: dict[str, float] = field(default_factory=dict)
    instructions: dict[str, InstructionTable] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.max_images < 1 or self.gamma < 0:
            raise VgpiError(
                f"buffer needs max_images >= 1 and gamma >= 0, got {self.max_images}, {self.gamma}"
            )
        self._rng = np.random.default_rng(self.seed)

    def step(self, image_id: str, instructions: InstructionTable) -> list[str]:
        """Advance one step: forget by eq. (1), then add the new image; return what was forgotten."""
        self.t += 1
        ids = list(self.arrived)
        forgotten: list[str] = []
        if ids:
            p = p_forget(
                np.array([self.arrived[i] for i in ids]), self.t, self.gamma, self.max_images
            )
            drop = p > np.array([self.thresholds[i] for i in ids])
            forgotten = [i for i, d in zip(ids, drop) if d]
            for i in forgotten:
                del self.arrived[i], self.thresholds[i], self.instructions[i]
        self.arrived[image_id] = self.t
        self.thresholds[image_id] = float(self._rng.random())
        self.instructions[image_id] = instructions
        return forgotten

    def __len__(self) -> int:
        return len(self.arrived)

    def ages(self) -> np.ndarray:
        return self.t - np.array(list(self.arrived.values()), dtype=np.int64)

    def training_set(self) -> InstructionTable:
        """Every held image's instructions, oldest first."""
        return InstructionTable.concat([self.instructions[i] for i in self.arrived])
