"""The probabilistic volatile buffer: eq. (1) and its behaviour over a run."""

from __future__ import annotations

import numpy as np
import pytest

from vgpi.errors import VgpiError
from vgpi.lifelong.buffer import VolatileBuffer, p_forget
from vgpi.model import InstructionTable


@pytest.mark.parametrize("gamma", [0.0, 0.01, 0.1, 1.0])
def test_eq1_properties(gamma: float) -> None:
    M, t = 20, 100
    taus = np.arange(0, t + 1)
    p = p_forget(taus, t, gamma, M)
    assert (p[taus <= t - M] == 1).all()
    assert p[-1] == 0
    assert (np.diff(p) <= 1e-12).all()  # older images (smaller tau) are forgotten more


def test_gamma_zero_is_the_limit() -> None:
    taus = np.arange(80, 101)
    np.testing.assert_allclose(
        p_forget(taus, 100, 1e-9, 20), p_forget(taus, 100, 0.0, 20), atol=1e-6
    )
    np.testing.assert_allclose(p_forget(taus, 100, 0.0, 20), (100 - taus) / 20)


def test_bad_settings() -> None:
    with pytest.raises(VgpiError, match="max_images >= 1"):
        VolatileBuffer(0)


def _empty() -> InstructionTable:
    return InstructionTable.empty()


@pytest.mark.parametrize("gamma", [0.0, 0.2])
def test_run_holds_at_most_m_and_ages_follow_eq1(gamma: float) -> None:
    M = 12
    buf = VolatileBuffer(M, gamma, seed=0)
    ages: list[int] = []
    for t in range(3000):
        buf.step(f"img{t}", _empty())
        assert len(buf) <= M
        if t >= 2 * M:
            ages += buf.ages().tolist()
    # an image is still held at age a with probability 1 - p_forget(a): in steady state the share
    # of held images of age a is proportional to that
    a = np.arange(M + 1)
    survival = 1 - p_forget(-a, 0, gamma, M)
    expected = survival / survival.sum()
    observed = np.bincount(ages, minlength=M + 1) / len(ages)
    np.testing.assert_allclose(observed, expected, atol=0.02)


def test_seeded_and_returns_forgotten() -> None:
    a, b = VolatileBuffer(5, 0.1, seed=3), VolatileBuffer(5, 0.1, seed=3)
    fa = [a.step(f"i{t}", _empty()) for t in range(50)]
    fb = [b.step(f"i{t}", _empty()) for t in range(50)]
    assert fa == fb and any(fa)
    assert len(a.training_set()) == 0
