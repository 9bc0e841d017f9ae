"""`vgpi eval` and `vgpi analyze size-bias`: load a split, run a model on it, write the results."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vgpi.errors import VgpiError
from vgpi.eval.baselines import GroundingModel
from vgpi.eval.harness import Results, SplitScores, predict_split, read_predictions, score_split
from vgpi.formats import hf
from vgpi.model import InstructionTable, Scene


def load_splits(
    data: str | Path, splits: list[str], with_depth: bool = False
) -> tuple[dict[str, InstructionTable], dict[str, Scene], dict]:
    """The instructions of each split, the scenes they use (with depth if asked), and the dataset's identity."""
    manifest = hf.read_manifest(data)
    tables = {}
    for split in splits:
        if split not in manifest["configs"]:
            raise VgpiError(
                f"{data}: no split {split!r}; it has {', '.join(sorted(manifest['configs']))}"
            )
        tables[split] = hf.read_instructions(data, split)
    ids = {str(i) for t in tables.values() for i in t.image_id.tolist()}
    scenes = hf.read_scenes(data, with_images=True, with_depth=with_depth, image_ids=ids)
    dataset = {
        "path": str(data),
        "name": manifest["name"],
        "version": manifest["dataset_version"],
        "fingerprint": manifest["fingerprint"],
    }
    return tables, scenes, dataset


def run_eval(
    model: GroundingModel | None,
    model_meta: dict,
    data: str | Path,
    splits: list[str],
    scoring: str = "paper",
    seed: int = 0,
    out: str | Path | None = None,
    predictions: str | Path | None = None,
    progress: bool = True,
) -> tuple[Results, list[SplitScores]]:
    """Predict (or read predictions), score each split, and write results.json + samples parquet."""
    tables, scenes, dataset = load_splits(data, splits)
    given = read_predictions(predictions, tables) if predictions is not None else None
    results = Results(dataset=dataset, model=model_meta, scoring=scoring, seed=seed)
    scored = []
    for split, table in tables.items():
        if given is not None:
            pred = given[split]
        else:
            assert model is not None
            pred = predict_split(
                model, table, scenes, progress=f"{model.name} on {split}" if progress else None
            )
        s = score_split(split, table, pred, scoring)
        results.splits[split] = s.summary(scoring, seed)
        scored.append(s)
    if out is not None:
        results.write(out, scored)
    return results, scored


def size_bias_runs(model: GroundingModel, data: str | Path, splits: list[str]):
    """Size-bias samples of a model on each split: all objects, instructed and empty-instruction areas."""
    from vgpi.boxes import box_area
    from vgpi.eval.size_bias import SizeBias, object_areas

    tables, scenes, _ = load_splits(data, splits)
    out = []
    for split, table in tables.items():
        pick = table.select(table.action == "pick")
        pred = predict_split(model, pick, scenes, progress=f"{model.name} on {split}")
        wh = np.array(
            [(scenes[i].width, scenes[i].height) for i in pick.image_id], np.float64
        ).reshape(-1, 2)
        ids = sorted({str(i) for i in pick.image_id.tolist()})
        empty = np.concatenate(
            [np.asarray(model.predict(scenes[i], [""]), np.float32).reshape(-1, 4) for i in ids]
        )
        ewh = np.array([(scenes[i].width, scenes[i].height) for i in ids], np.float64).reshape(
            -1, 2
        )
        out.append(
            SizeBias(
                split,
                model.name,
                object_areas([scenes[i] for i in ids]),
                box_area(pred) / (wh[:, 0] * wh[:, 1]),
                box_area(empty) / (ewh[:, 0] * ewh[:, 1]),
            )
        )
    return out


def format_results(results: Results) -> str:
    """A plain-text summary for people."""
    lines = [
        f"{results.model['name']} on {results.dataset['name']} {results.dataset['version']} (scoring: {results.scoring})"
    ]
    for split, entry in results.splits.items():
        for action, e in entry.items():
            lo, hi = e["ci95"]
            lines.append(
                f"  {split:<8} {action:<6} n={e['n']:<5} precision@0.5 {100 * e['precision@0.5']:5.1f}  [95% CI {100 * lo:.1f}, {100 * hi:.1f}]"
            )
    return "\n".join(lines)
