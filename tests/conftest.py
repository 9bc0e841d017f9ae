"""Shared fixtures: a tiny official-format release written once per session, its build, an offline HF cache."""

from __future__ import annotations

from pathlib import Path

import pytest

REAL = Path(__file__).resolve().parents[2] / "shared" / "vgpi-real"


@pytest.fixture(autouse=True)
def _offline_hf(monkeypatch: pytest.MonkeyPatch, tmp_path_factory: pytest.TempPathFactory) -> None:
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_DISABLE_PROGRESS_BARS", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path_factory.getbasetemp() / "hf-home"))
    monkeypatch.setenv("HF_TOKEN", "")


@pytest.fixture(scope="session")
def release(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from vgpi.testing import write_release

    return write_release(tmp_path_factory.mktemp("release"))


@pytest.fixture(scope="session")
def built(release: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from vgpi.build import build_official

    return build_official(release, tmp_path_factory.mktemp("built") / "vgpi")


@pytest.fixture(scope="session")
def real_dir() -> Path:
    if not REAL.is_dir():
        pytest.skip(f"real VGPI material not found at {REAL} (it lives in ../shared/vgpi-real)")
    return REAL


@pytest.fixture(scope="session")
def sim_built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small VGPI-Sim build (5% of every split, at least one image each)."""
    from vgpi.sim import build_sim

    return build_sim(tmp_path_factory.mktemp("sim") / "vgpi-sim", seed=0, scale=0.05)
