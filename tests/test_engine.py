"""The engines: a local Ray (2 CPUs) gives the same results, in the same order and to the byte,
as this machine's processes; a killed task is run again; an unreachable cluster is one line."""

from __future__ import annotations

import filecmp
from pathlib import Path

import pytest

from vgpi.engine import Engine, imap_ordered, map_ordered
from vgpi.errors import VgpiError
from vgpi.testing import engine_die_once as _die_once
from vgpi.testing import engine_mark as _mark
from vgpi.testing import engine_square as _square

ray = pytest.importorskip("ray", reason="the Ray engine needs vgpi[ray]")


@pytest.fixture(scope="module")
def local_ray():
    from vgpi.engine import ray_session

    session = ray_session(Engine("ray", workers=2))
    yield session
    session.shutdown()


def test_results_come_back_in_the_jobs_order(local_ray) -> None:
    jobs = list(range(40))
    assert map_ordered(_square, jobs, Engine("ray", 2), progress=False) == [x * x for x in jobs]
    assert map_ordered(_square, jobs, Engine("local", 2), progress=False) == [x * x for x in jobs]


@pytest.mark.parametrize("name", ["ray", "local"])
def test_results_stream_in_order_before_the_stage_ends(
    local_ray, tmp_path: Path, name: str
) -> None:
    """A writer gets the first result while most jobs have not started (bounded memory)."""
    jobs = [(str(tmp_path), x) for x in range(60)]
    results = imap_ordered(_mark, jobs, Engine(name, 2), progress=False)
    assert next(results) == 0
    assert len(list(tmp_path.iterdir())) < 30
    assert list(results) == list(range(1, 60))


def test_a_killed_task_is_retried_and_the_output_is_complete(local_ray, tmp_path: Path) -> None:
    marker = str(tmp_path / "killed")
    out = map_ordered(_die_once, [(marker, x) for x in range(8)], Engine("ray", 2), progress=False)
    assert Path(marker).exists()  # the worker really died once
    assert out == [x + 100 for x in range(8)]


def _same_tree(a: Path, b: Path) -> None:
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    _, mismatch, errors = filecmp.cmpfiles(a, b, [str(f) for f in files_a], shallow=False)
    assert not mismatch and not errors


@pytest.mark.parametrize("workers", [1, 2])
def test_a_ray_build_is_byte_identical_to_the_local_build(
    local_ray, sim_built: Path, tmp_path: Path, workers: int
) -> None:
    from vgpi.sim import build_sim

    out = build_sim(tmp_path / "vgpi-sim", seed=0, scale=0.05, engine=Engine("ray", workers))
    _same_tree(sim_built, out)


def test_an_unreachable_cluster_is_one_clear_error() -> None:
    from vgpi.engine import _reachable

    with pytest.raises(VgpiError, match=r"cannot reach the Ray cluster at 127\.0\.0\.1:1"):
        _reachable("127.0.0.1:1", timeout=1.0)


def test_an_unknown_engine_is_refused() -> None:
    from vgpi.engine import check_engine

    with pytest.raises(VgpiError, match="--engine spark"):
        check_engine(Engine("spark"))


def test_vgpi_detect_on_ray_writes_the_same_files(
    local_ray, tiny_gdino: Path, sim_built: Path, real_dir: Path, tmp_path: Path
) -> None:
    from vgpi.cli import main

    vocab = str(real_dir / "attributes_vocab.txt")
    base = ["detect", "--detector", f"hf:{tiny_gdino}", "--data", str(sim_built)]
    base += ["--subset", "env1-val", "--attribute-vocab", vocab]
    for name, extra in (("local", []), ("ray", ["--engine", "ray", "--workers", "2"])):
        out = [
            "--out",
            str(tmp_path / f"{name}.pth"),
            "--attributes-out",
            str(tmp_path / f"{name}_attr.pth"),
        ]
        assert main([*base, *out, *extra]) == 0
    assert (tmp_path / "local.pth").read_bytes() == (tmp_path / "ray.pth").read_bytes()
    assert (tmp_path / "local_attr.pth").read_bytes() == (tmp_path / "ray_attr.pth").read_bytes()


def test_vgpi_eval_on_ray_gives_the_same_predictions(
    local_ray, sim_built: Path, tmp_path: Path
) -> None:
    import pandas as pd

    from vgpi.cli import main

    base = ["eval", "--model", "lexical", "--data", str(sim_built), "--split", "test-h,test-e"]
    assert main([*base, "--out", str(tmp_path / "local")]) == 0
    assert main([*base, "--out", str(tmp_path / "ray"), "--engine", "ray", "--workers", "2"]) == 0
    for split in ("test-h", "test-e"):
        a = pd.read_parquet(tmp_path / "local" / f"samples_{split}.parquet")
        b = pd.read_parquet(tmp_path / "ray" / f"samples_{split}.parquet")
        pd.testing.assert_frame_equal(a, b)


def test_generate_over_a_folder_of_detection_files_on_ray(
    local_ray, real_dir: Path, tmp_path: Path
) -> None:
    import shutil

    import pyarrow.parquet as pq

    from vgpi.cli import main

    src = real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    folder = tmp_path / "days"
    folder.mkdir()
    for day in ("day1", "day2"):
        shutil.copy(src, folder / f"{day}_detection_results.pth")
    base = ["generate", "--detections", str(folder), "--image-size", "372x216"]
    assert main([*base, "--out", str(tmp_path / "one.parquet"), "--workers", "1"]) == 0
    assert main([*base, "--out", str(tmp_path / "ray.parquet"), "--engine", "ray"]) == 0
    assert (tmp_path / "one.parquet").read_bytes() == (tmp_path / "ray.parquet").read_bytes()
    assert main(["generate", "--detections", str(src), "--image-size", "372x216",
                 "--out", str(tmp_path / "single.parquet")]) == 0  # fmt: skip
    both = pq.read_table(tmp_path / "ray.parquet")
    single = pq.read_table(tmp_path / "single.parquet")
    assert both.num_rows == 2 * single.num_rows
    ids = both.column("image_id").to_pylist()
    assert ids[0].startswith("day1_detection_results/") and ids[-1].startswith("day2_")
