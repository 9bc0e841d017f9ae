"""The scoring audit: every defect a user hit has a test here, checked against formulas written
independently from the official GVCCI script and MDETR's evaluator."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from vgpi.cli import main, make_parser
from vgpi.eval.metrics import SCORING_MODES, is_correct, paired_bootstrap, precision, sample_iou
from vgpi.formats import hf

sys.path.insert(0, str(Path(__file__).parent / "plugins"))


def official_iou(b1: list[float], b2: list[float]) -> float:
    """The official evaluation.py's IoU, transcribed loop-for-loop (+1 areas and intersection)."""
    a1 = (b1[2] - b1[0] + 1) * (b1[3] - b1[1] + 1)
    a2 = (b2[2] - b2[0] + 1) * (b2[3] - b2[1] + 1)
    w = max(0, min(b1[2], b2[2]) - max(b1[0], b2[0]) + 1)
    h = max(0, min(b1[3], b2[3]) - max(b1[1], b2[1]) + 1)
    return w * h / (a1 + a2 - w * h)


def official_script_number(preds: list, gts: list) -> float:
    """What the official script prints: hits over the whole file divided by the last index."""
    yes = 0
    for i, (p, g) in enumerate(zip(preds, gts)):  # noqa: B007 - `i` is the script's denominator
        if official_iou(p, g) > 0.5:
            yes += 1
    return yes / i


def reference_giou(a: list[float], b: list[float]) -> float:
    """GIoU from its definition (Rezatofighi et al. 2019), box by box."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    hull = (max(a[2], b[2]) - min(a[0], b[0])) * (max(a[3], b[3]) - min(a[1], b[1]))
    return inter / union - (hull - union) / hull


def _error_lines(err: str) -> list[str]:
    """stderr without the progress bars."""
    return [
        line
        for line in err.replace("\r", "\n").splitlines()
        if line and "it/s]" not in line and "image/s]" not in line
    ]


def _eval(data: Path, out: Path, *extra: str) -> int:
    return main(["eval", "--data", str(data), "--out", str(out), *extra])


def _res(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


# 5. help pages -------------------------------------------------------------------------------


def test_every_help_page_renders(capsys: pytest.CaptureFixture[str]) -> None:
    parser = make_parser()
    verbs = next(a for a in parser._actions if a.dest == "command").choices
    for argv in (["--help"], ["-h"], *([v, "--help"] for v in verbs)):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0, argv
    out = capsys.readouterr().out
    assert "95%" in out and "GIoU" in out


# 2. classes as models --------------------------------------------------------------------------


def test_a_class_given_as_module_object_or_entry_point_is_instantiated(
    sim_built: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from importlib.metadata import EntryPoint

    from vgpi import model_loading

    assert (
        _eval(
            sim_built, tmp_path / "a", "--model", "toy_models:FirstDetection", "--split", "test-r"
        )
        == 0
    )
    meta = _res(tmp_path / "a")["model"]
    assert meta["kind"] == "entry-point" and len(meta["sha256"]) == 64  # identity recorded
    ep = EntryPoint(name="toy", value="toy_models:FirstDetection", group="vgpi.models")
    monkeypatch.setattr(model_loading, "_plugins", lambda: {"toy": ep})
    assert _eval(sim_built, tmp_path / "b", "--model", "toy", "--split", "test-r") == 0
    assert _res(tmp_path / "b")["model"]["sha256"] == meta["sha256"]


def test_module_object_is_found_in_the_current_folder(
    sim_built: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "here_model.py").write_text(
        "import numpy as np\n"
        "class Here:\n"
        "    name = 'here'\n"
        "    def predict(self, scene, texts):\n"
        "        return np.tile(scene.detections.boxes[0], (len(texts), 1))\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    assert _eval(sim_built, tmp_path / "r", "--model", "here_model:Here", "--split", "test-r") == 0


# 3. answer shapes ------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["toy_models:Transposed", "toy_models:Flat"])
def test_a_wrongly_shaped_answer_is_one_clear_error(
    sim_built: Path, tmp_path: Path, model: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _eval(sim_built, tmp_path, "--model", model, "--split", "test-h") == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err) == 1 and "expected [" in err[0] and ", 4]" in err[0] and "test-h" in err[0]


# 4. invalid and normalised boxes ------------------------------------------------------------


def test_infinite_boxes_are_counted_and_warned_without_numpy_noise(
    sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert (
            _eval(sim_built, tmp_path, "--model", "toy_models:Infinite", "--split", "test-h") == 0
        )
    entry = _res(tmp_path)["splits"]["test-h"]["pick"]
    assert entry["invalid_boxes"] == entry["n"] and entry["precision@0.5"] == 0.0
    err = capsys.readouterr().err
    assert f"{entry['n']} of {entry['n']} predicted boxes are not finite" in err


def test_normalised_boxes_get_a_warning(
    sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _eval(sim_built, tmp_path, "--model", "toy_models:Normalised", "--split", "test-h") == 0
    assert "normalised coordinates?" in capsys.readouterr().err
    assert any("normalised" in w for w in _res(tmp_path)["warnings"])


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_a_predictions_file_with_non_numbers_is_refused(
    sim_built: Path, tmp_path: Path, token: str, capsys: pytest.CaptureFixture[str]
) -> None:
    uid = hf.read_instructions(sim_built, "test-r").uid[0]
    bad = tmp_path / "p.jsonl"
    bad.write_text(f'{{"uid": "{uid}", "box": [{token}, 0, 1, 1]}}\n')
    assert _eval(sim_built, tmp_path / "o", "--predictions", str(bad), "--split", "test-r") == 2
    err = capsys.readouterr().err
    assert "line 1" in err and f"{token} is not a number" in err


# 6. a model that raises --------------------------------------------------------------------


def test_an_exception_inside_a_torchscript_model_is_one_line(
    sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from toy_models import write_raising_torchscript

    ts = tmp_path / "raises.pt"
    write_raising_torchscript(str(ts))
    assert _eval(sim_built, tmp_path / "o", "--model", str(ts), "--split", "test-r") == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err) == 1
    assert "raises.pt" in err[0] and "test-r" in err[0] and "uid test-r/" in err[0]
    assert "boom inside the model" in err[0]
    assert (
        main(
            [
                "--debug",
                "eval",
                "--data",
                str(sim_built),
                "--model",
                str(ts),
                "--split",
                "test-r",
                "--out",
                str(tmp_path / "d"),
            ]
        )
        == 2
    )
    assert "Traceback" in capsys.readouterr().err


# 7. the official script's number ---------------------------------------------------------------


def test_official_mode_equals_the_official_script_on_test_e(
    sim_built: Path, tmp_path: Path
) -> None:
    assert (
        _eval(
            sim_built, tmp_path, "--model", "lexical", "--split", "test-e", "--scoring", "official"
        )
        == 0
    )
    import pandas as pd

    s = pd.read_parquet(tmp_path / "samples_test-e.parquet")
    expected = official_script_number([list(b) for b in s.pred_box], [list(b) for b in s.gt_box])
    got = _res(tmp_path)["splits"]["test-e"]
    assert got["all"]["precision@0.5"] == pytest.approx(expected, abs=1e-12)
    assert set(got) == {"pick", "place", "all"}  # the per-action breakdown stays beside it


def test_official_mode_says_when_it_exceeds_100_percent(
    sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table = hf.read_instructions(sim_built, "test-h")
    p = tmp_path / "perfect.jsonl"
    p.write_text(
        "".join(
            json.dumps({"uid": u, "box": b.tolist()}) + "\n" for u, b in zip(table.uid, table.box)
        )
    )
    assert (
        _eval(
            sim_built,
            tmp_path / "o",
            "--predictions",
            str(p),
            "--split",
            "test-h",
            "--scoring",
            "official",
        )
        == 0
    )
    entry = _res(tmp_path / "o")["splits"]["test-h"]["pick"]
    assert entry["precision@0.5"] == pytest.approx(len(table) / (len(table) - 1))
    assert "over 100%" in entry["note"] and "over 100%" in capsys.readouterr().out


# smaller defects ---------------------------------------------------------------------------


def test_mdetr_mode_is_giou_at_least_half() -> None:
    rng = np.random.default_rng(0)
    gt = np.c_[rng.uniform(0, 50, (500, 2)), rng.uniform(60, 120, (500, 2))]
    pred = gt + rng.normal(0, 12, gt.shape)
    pred[:, 2:] = np.maximum(pred[:, 2:], pred[:, :2] + 1)
    got = sample_iou(pred, gt, "mdetr")
    ref = np.array([reference_giou(list(p), list(g)) for p, g in zip(pred, gt)])
    np.testing.assert_allclose(got, ref, atol=1e-12)
    hits = is_correct(got, "mdetr")
    assert (hits == (ref >= 0.5)).all()
    assert precision(hits, "mdetr") < precision(
        is_correct(sample_iou(pred, gt, "ofa"), "ofa"), "ofa"
    )
    assert set(SCORING_MODES) == {"paper", "official", "ofa", "mdetr"}


def test_scoring_is_float64_at_the_threshold(sim_built: Path, tmp_path: Path) -> None:
    """A box at IoU 0.5 + 1e-9 is a hit in paper mode; float32 rounding would flip it."""
    table = hf.read_instructions(sim_built, "test-r")
    lines = []
    for u, b in zip(table.uid, table.box.astype(np.float64)):
        w = b[2] - b[0]
        lines.append(json.dumps({"uid": u, "box": [b[0], b[1], b[0] + w * (0.5 + 1e-9), b[3]]}))
    p = tmp_path / "edge.jsonl"
    p.write_text("\n".join(lines) + "\n")
    assert _eval(sim_built, tmp_path / "o", "--predictions", str(p), "--split", "test-r") == 0
    assert _res(tmp_path / "o")["splits"]["test-r"]["pick"]["precision@0.5"] == 1.0


def test_box_formats_normalised_boxes_and_iou_thresholds(sim_built: Path, tmp_path: Path) -> None:
    table = hf.read_instructions(sim_built, "test-r")
    scenes = hf.read_scenes(sim_built, with_images=False, with_depth=False)
    rows = []
    for u, i, b in zip(table.uid, table.image_id, table.box.astype(np.float64)):
        w, h = scenes[i].width, scenes[i].height
        cx, cy, bw, bh = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2, b[2] - b[0], b[3] - b[1]
        rows.append(json.dumps({"uid": u, "box": [cx / w, cy / h, bw / w, bh / h]}))
    p = tmp_path / "cxcywh.jsonl"
    p.write_text("\n".join(rows) + "\n")
    args = ["--predictions", str(p), "--split", "test-r", "--box-format", "cxcywh", "--normalized"]
    assert _eval(sim_built, tmp_path / "o", *args, "--iou", "0.5,0.7,0.9") == 0
    entry = _res(tmp_path / "o")["splits"]["test-r"]["pick"]
    assert entry["precision@0.5"] == entry["precision@0.9"] == 1.0
    assert _res(tmp_path / "o")["iou_thresholds"] == [0.5, 0.7, 0.9]


def test_a_predictions_file_may_cover_other_splits_but_not_unknown_uids(
    sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = []
    for config in ("test-h", "test-r"):
        t = hf.read_instructions(sim_built, config)
        lines += [json.dumps({"uid": u, "box": b.tolist()}) for u, b in zip(t.uid, t.box)]
    p = tmp_path / "both.jsonl"
    p.write_text("\n".join(lines) + "\n")
    assert _eval(sim_built, tmp_path / "o", "--predictions", str(p), "--split", "test-r") == 0
    p.write_text(
        "\n".join([*lines, json.dumps({"uid": "elsewhere/1", "box": [0, 0, 1, 1]})]) + "\n"
    )
    assert _eval(sim_built, tmp_path / "o2", "--predictions", str(p), "--split", "test-r") == 2
    assert "'elsewhere/1' is not in this dataset" in capsys.readouterr().err


def test_paired_bootstrap_detects_a_real_gain_and_not_noise() -> None:
    rng = np.random.default_rng(1)
    a = rng.random(400) < 0.4
    b = a.copy()
    b[rng.choice(np.flatnonzero(~a), 60, replace=False)] = True  # +15 points, all discordant
    gain, (lo, _hi), p = paired_bootstrap(a, b)
    assert gain == pytest.approx(0.15) and lo > 0 and p < 0.01
    c = a.copy()
    flip = rng.choice(400, 10, replace=False)
    c[flip] = ~c[flip]
    assert paired_bootstrap(a, c)[2] > 0.05


def test_tables_add_up_as_printed_bold_ties_and_fit_a_paper() -> None:
    from vgpi.eval.tables import offline_table, online_table

    def res(method: str, step: int | None, value: float) -> dict:
        model = {"name": "m", "backbone": "GET", "method": method}
        if step is not None:
            model["step"] = step
        return {"model": model, "splits": {"test-h": {"pick": {"precision@0.5": value}}}}

    # 0.12345 -> 12.3 and 0.45678 -> 45.7: the printed gain must be 33.4, not 33.3
    md = offline_table(
        [res("zero-shot", None, 0.12345), res("gvcci", 8, 0.45678), res("gvcci", 33, 0.45679)]
    )
    assert "45.7 (+33.4)" in md
    assert md.count("**45.7 (+33.4)**") == 2  # the tie is bold twice
    tex = offline_table([res("zero-shot", None, 0.1), res("gvcci", 8, 0.2)], "latex")
    assert "\\begin{table*}" in tex and "\\resizebox{\\textwidth}{!}" in tex
    rows = [
        {"pick_model": "zs", "place_model": "rule", "zero_shot": True, "pick_inference": 0.5},
        {
            "pick_model": "GET gvcci-env2 (get_step135)",
            "place_model": "rule",
            "pick_inference": 0.5,
        },
    ]
    assert online_table(rows).count("**50.0") == 2


def test_table_marks_significant_gains_from_the_samples(tmp_path: Path) -> None:
    import pandas as pd

    from vgpi.eval.tables import load_results, offline_table

    uids = [f"test-h/{i}" for i in range(100)]

    def write(name: str, hits: int, method: str, step: int | None) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        correct = [i < hits for i in range(100)]
        pd.DataFrame({"uid": uids, "action": ["pick"] * 100, "correct": correct}).to_parquet(
            folder / "samples_test-h.parquet"
        )
        model = {
            "name": name,
            "backbone": "GET",
            "method": method,
            **({"step": step} if step else {}),
        }
        res = {"model": model, "splits": {"test-h": {"pick": {"precision@0.5": hits / 100}}}}
        (folder / "results.json").write_text(json.dumps(res))
        return folder / "results.json"

    paths = [
        write("zs", 30, "zero-shot", None),
        write("big", 60, "gvcci", 8),
        write("tiny", 31, "gvcci", 33),
    ]
    md = offline_table(load_results(paths))
    assert "60.0 (+30.0*)" in md and "31.0 (+1.0)" in md and "paired bootstrap" in md


def test_model_files_pt2_and_pickled_modules(
    sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import torch
    from toy_models import PickledModule, first_proposal_module

    dims = (
        {1: torch.export.Dim("H", min=2), 2: torch.export.Dim("W", min=2)},
        {0: torch.export.Dim("N", min=2)},
        {0: torch.export.Dim("T", min=2), 1: torch.export.Dim("L", min=2)},
    )
    ex = torch.export.export(
        first_proposal_module(),
        (torch.rand(3, 20, 30), torch.rand(3, 4), torch.ones(2, 5, dtype=torch.uint8)),
        dynamic_shapes=dims,
    )
    pt2 = tmp_path / "first.pt2"
    torch.export.save(ex, str(pt2))
    assert _eval(sim_built, tmp_path / "o", "--model", str(pt2), "--split", "test-r") == 0
    assert _res(tmp_path / "o")["model"]["kind"] == "torch.export"
    pickled = tmp_path / "pickled.pt"
    torch.save(PickledModule(), str(pickled))
    assert _eval(sim_built, tmp_path / "o2", "--model", str(pickled), "--split", "test-r") == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err) == 1 and "torch.save(model)" in err[0] and "weights_only=False" not in err[0]


def test_seeds_are_shown_as_mean_and_sd_with_a_pooled_paired_test(tmp_path: Path) -> None:
    import pandas as pd

    from vgpi.eval.tables import load_results, offline_table

    uids = [f"test-h/{i}" for i in range(100)]

    def write(name: str, hits: int, method: str, step: int | None, seed: int) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        correct = [(i + seed) % 100 < hits for i in range(100)]
        pd.DataFrame({"uid": uids, "action": ["pick"] * 100, "correct": correct}).to_parquet(
            folder / "samples_test-h.parquet"
        )
        model = {
            "name": name,
            "backbone": "GET",
            "method": method,
            **({"step": step} if step else {}),
        }
        res = {
            "model": model,
            "seed": seed,
            "splits": {"test-h": {"pick": {"precision@0.5": sum(correct) / 100}}},
        }
        (folder / "results.json").write_text(json.dumps(res))
        return folder / "results.json"

    paths = [write("zs", 30, "zero-shot", None, 0)]
    paths += [write(f"g{s}", h, "gvcci", 8, s) for s, h in ((0, 58), (1, 60), (2, 62))]
    md = offline_table(load_results(paths))
    assert "60.0 ± 2.0 (+30.0*)" in md and "mean ± sd over seeds" in md


def test_reproduce_takes_a_seed_list(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from vgpi import reproduce as rep

    called: list[int] = []

    def fake(out, quick, seed, data, log=print, text_encoder="minilm", backbones=()):
        called.append(seed)
        Path(out).mkdir(parents=True)
        return {"table2_results": [], "seed": seed}

    monkeypatch.setattr(rep, "reproduce", fake)
    summary = rep.reproduce_seeds(tmp_path / "r", [0, 1, 2], quick=True)
    assert called == [0, 1, 2] and summary["seed"] == "0,1,2"
    assert (tmp_path / "r" / "tables" / "table2.md").is_file()


def test_env1_and_env2_runs_at_the_same_step_are_different_cells() -> None:
    """ENV1's and ENV2's loops both have a step 8: two cells of Table II, never two seeds."""
    from vgpi.eval.tables import merge_seeds, offline_table

    def result(env: str, split: str, p: float) -> dict:
        model = {
            "name": "get_step8.pt",
            "backbone": "GET",
            "method": "gvcci",
            "env": env,
            "step": 8,
        }
        return {"model": model, "splits": {split: {"pick": {"precision@0.5": p}}}}

    merged = merge_seeds([result("env1", "test-h", 0.4), result("env2", "test-e", 0.2)])
    assert len(merged) == 2 and all(
        "sd" not in r["splits"][s]["pick"] for r in merged for s in r["splits"]
    )
    md = offline_table([result("env1", "test-h", 0.4), result("env2", "test-e", 0.2)])
    assert "| GET | Test-H | - | **40.0** |" in md and "| GET | Test-E | - | **20.0** |" in md
