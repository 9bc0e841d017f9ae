"""Evaluation: metrics against a reference and hand cases, scoring modes, models, size bias, tables."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from vgpi.cli import main
from vgpi.eval.metrics import Precision, exact_ci, is_correct, precision, sample_iou
from vgpi.eval.size_bias import kde, scaled_wasserstein
from vgpi.eval.tables import make_table, offline_table

sys.path.insert(0, str(Path(__file__).parent / "plugins"))


def test_iou_exactly_half_and_modes() -> None:
    gt = np.array([[0, 0, 10, 10]], np.float64)
    half = np.array([[0, 0, 10, 5]], np.float64)  # IoU exactly 0.5 without +1
    iou = sample_iou(half, gt, "paper")
    assert iou[0] == pytest.approx(0.5)
    assert not is_correct(iou, "paper")[0]  # strict >
    assert is_correct(iou, "ofa")[0]  # >=
    official = sample_iou(half, gt, "official")[0]  # +1 areas: 66 / 121
    assert official == pytest.approx(66 / 121)


def test_official_divides_by_n_minus_one() -> None:
    hits = np.array([1, 1, 0, 0], bool)
    assert precision(hits, "paper") == 0.5
    assert precision(hits, "official") == pytest.approx(2 / 3)


def test_touching_zero_area_and_missing_predictions() -> None:
    gt = np.array([[0, 0, 1, 1], [0, 0, 0, 0], [0, 0, 2, 2]], np.float64)
    pred = np.array([[1, 0, 2, 1], [0, 0, 0, 0], [np.nan] * 4])
    assert sample_iou(pred, gt).tolist() == [0.0, 0.0, 0.0]
    assert sample_iou(np.zeros((0, 4)), np.zeros((0, 4))).shape == (0,)
    assert np.isnan(Precision().compute().precision[0.5])


@pytest.mark.parametrize("k, n", [(0, 68), (1, 68), (34, 68), (68, 68), (150, 500)])
def test_exact_interval_equals_scipys_clopper_pearson(k: int, n: int) -> None:
    from scipy.stats import binomtest

    hits = np.zeros(n, bool)
    hits[:k] = True
    ref = binomtest(k, n).proportion_ci(0.95, method="exact")
    lo, hi = exact_ci(hits)
    assert lo == pytest.approx(ref.low, abs=1e-12) and hi == pytest.approx(ref.high, abs=1e-12)
    assert hi > 0  # 0/68 no longer collapses to [0, 0]


def test_streaming_precision() -> None:
    m = Precision(thresholds=(0.5, 0.75))
    gt = np.array([[0, 0, 10, 10], [0, 0, 10, 10]])
    m.update(np.array([[0, 0, 10, 10], [0, 0, 10, 6]]), gt)
    r = m.compute()
    assert r.n == 2 and r.precision == {0.5: 1.0, 0.75: 0.5}
    assert "P@0.5 100.0" in str(r) and r.to_dict()["precision@0.75"] == 0.5


def test_kde_and_wasserstein_analytic() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(0.3, 0.02, 20000), rng.normal(0.5, 0.02, 20000)
    # W1 of two Gaussians with equal spread is the distance of their means
    assert scaled_wasserstein(a, b) == pytest.approx(0.2 / b.max(), rel=0.02)
    grid = np.linspace(0, 1, 2001)
    density = kde(a, grid, adjust=1.0)
    assert np.trapezoid(density, grid) == pytest.approx(1.0, abs=1e-3)
    assert grid[np.argmax(density)] == pytest.approx(0.3, abs=0.005)
    # a wider bandwidth (the paper's factor of 3) flattens the peak
    assert kde(a, grid).max() < density.max()


@pytest.fixture(scope="module")
def baseline_results(sim_built: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("results")
    for m in ("largest-box", "lexical", "random-proposal"):
        assert main(["eval", "--model", m, "--data", str(sim_built), "--out", str(out / m)]) == 0
    return out


def test_eval_largest_box_writes_json_and_parquet(baseline_results: Path) -> None:
    import pandas as pd

    res = json.loads((baseline_results / "largest-box" / "results.json").read_text())
    assert res["schema"] == "vgpi.eval/2" and res["dataset"]["fingerprint"]
    assert set(res["splits"]) == {"test-h", "test-r", "test-e"}
    assert set(res["splits"]["test-e"]) == {"pick", "place", "all"}
    samples = pd.read_parquet(baseline_results / "largest-box" / "samples_test-h.parquet")
    assert {"uid", "instruction", "pred_box", "iou", "correct"} <= set(samples.columns)
    assert len(samples) == res["splits"]["test-h"]["pick"]["n"]


def test_lexical_beats_random(baseline_results: Path) -> None:
    p = {
        m: json.loads((baseline_results / m / "results.json").read_text())["splits"]["test-h"][
            "pick"
        ]["precision@0.5"]
        for m in ("lexical", "random-proposal")
    }
    assert p["lexical"] > p["random-proposal"]


def test_torchscript_and_entry_point_models_go_through_the_same_path(
    sim_built: Path, tmp_path: Path
) -> None:
    from toy_models import write_torchscript

    ts = tmp_path / "first.pt"
    write_torchscript(str(ts))
    for spec, out in ((str(ts), "ts"), ("toy_models:make_first_detection", "ep")):
        assert (
            main(
                [
                    "eval",
                    "--model",
                    spec,
                    "--data",
                    str(sim_built),
                    "--split",
                    "test-r",
                    "--out",
                    str(tmp_path / out),
                ]
            )
            == 0
        )
    a = json.loads((tmp_path / "ts" / "results.json").read_text())
    b = json.loads((tmp_path / "ep" / "results.json").read_text())
    assert (
        a["splits"] == b["splits"]
        and a["model"]["kind"] == "torchscript"
        and b["model"]["kind"] == "entry-point"
    )


def test_predictions_file_round_trip_and_errors(
    baseline_results: Path, sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import pandas as pd

    samples = pd.read_parquet(baseline_results / "lexical" / "samples_test-r.parquet")
    lines = [
        json.dumps({"uid": u, "box": [float(v) for v in b]})
        for u, b in zip(samples.uid, samples.pred_box)
    ]
    good = tmp_path / "pred.jsonl"
    good.write_text("\n".join(lines) + "\n")
    assert (
        main(
            [
                "eval",
                "--predictions",
                str(good),
                "--data",
                str(sim_built),
                "--split",
                "test-r",
                "--out",
                str(tmp_path / "p"),
            ]
        )
        == 0
    )
    again = json.loads((tmp_path / "p" / "results.json").read_text())["splits"]["test-r"]["pick"][
        "precision@0.5"
    ]
    original = json.loads((baseline_results / "lexical" / "results.json").read_text())["splits"][
        "test-r"
    ]["pick"]["precision@0.5"]
    assert again == original
    capsys.readouterr()
    missing = tmp_path / "missing.jsonl"
    missing.write_text("\n".join(lines[1:]) + "\n")
    assert (
        main(["eval", "--predictions", str(missing), "--data", str(sim_built), "--split", "test-r"])
        == 2
    )
    assert "1 uid(s) have no prediction" in capsys.readouterr().err
    extra = tmp_path / "extra.jsonl"
    extra.write_text("\n".join([*lines, json.dumps({"uid": "nope", "box": [0, 0, 1, 1]})]) + "\n")
    assert (
        main(["eval", "--predictions", str(extra), "--data", str(sim_built), "--split", "test-r"])
        == 2
    )
    assert f"line {len(lines) + 1}: uid 'nope' is not in this dataset" in capsys.readouterr().err


def test_unknown_model_gets_did_you_mean(
    sim_built: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval", "--model", "largest-bx", "--data", str(sim_built)]) == 2
    assert "Did you mean 'largest-box'" in capsys.readouterr().err


def test_size_bias_writes_png_and_json(sim_built: Path, tmp_path: Path) -> None:
    assert (
        main(
            [
                "analyze",
                "size-bias",
                "--model",
                "largest-box",
                "--data",
                str(sim_built),
                "--split",
                "test-h",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    d = json.loads((tmp_path / "size_bias.json").read_text())[0]
    assert d["with_instruction"]["scaled_wasserstein"] > 0
    assert (tmp_path / "size_bias.png").read_bytes()[:4] == b"\x89PNG"


def test_offline_table_from_result_files(baseline_results: Path) -> None:
    from vgpi.eval.tables import load_results

    results = load_results(sorted(baseline_results.glob("*/results.json")))
    fake = json.loads(json.dumps(results[1]))  # lexical, re-tagged as a GVCCI step to check gains
    fake["model"].update({"backbone": "toy", "method": "gvcci", "step": 8})
    md = offline_table([*results, fake])
    assert "| toy | Test-H |" in md and "GVCCI 8" in md and "(+0.0)" in md and "**" in md
    assert "\\toprule" in offline_table([*results, fake], "latex")


def test_make_table_bold() -> None:
    md = make_table(["a", "b"], [["1", "2"]], bold=[(0, 1)])
    assert "| 1 | **2** |" in md
