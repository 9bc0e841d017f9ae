"""`vgpi eval` and `vgpi analyze size-bias`: load a split, run a model on it, write the results."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from vgpi.errors import VgpiError
from vgpi.eval.baselines import GroundingModel
from vgpi.eval.harness import Results, SplitScores, predict_split, read_predictions, score_split
from vgpi.eval.metrics import invalid_boxes
from vgpi.formats import hf
from vgpi.model import InstructionTable, Scene


def load_splits(
    data: str | Path, splits: list[str], with_depth: bool = False, verify: bool = True
) -> tuple[dict[str, InstructionTable], dict[str, Scene], dict]:
    """The instructions of each split, the scenes they use (with depth if asked), and the dataset's
    identity; with `verify`, the shards read are checked against the manifest's sha256 first."""
    data = Path(data)
    manifest = hf.read_manifest(data)
    for split in splits:
        if split not in manifest["configs"] or split == hf.SCENES:
            known = sorted(c for c in manifest["configs"] if c != hf.SCENES)
            raise VgpiError(f"{data}: no split {split!r}; it has {', '.join(known)}")
    if verify:
        wanted = {hf.shard_path(c, s) for c in [*splits, hf.SCENES] for s in manifest["configs"][c]}
        for rel in sorted(wanted):
            meta = manifest["files"].get(rel)
            if meta is None or hf.sha256_file(data / rel) != meta["sha256"]:
                raise VgpiError(
                    f"{data / rel}: sha256 differs from the manifest; the shard changed since "
                    "the build (vgpi validate lists every problem)"
                )
    tables = {split: hf.read_instructions(data, split) for split in splits}
    for split, table in tables.items():
        if len(table) == 0:
            raise VgpiError(f"{data}: split {split!r} has no rows")
    ids = {str(i) for t in tables.values() for i in t.image_id.tolist()}
    scenes = hf.read_scenes(data, with_images=True, with_depth=with_depth, image_ids=ids)
    dataset = {
        "path": str(data),
        "name": manifest["name"],
        "version": manifest["dataset_version"],
        "fingerprint": manifest["fingerprint"],
    }
    return tables, scenes, dataset


def _other_uids(data: Path, splits: list[str]) -> set[str]:
    """Uids of the dataset's other instruction configs (a predictions file may cover them)."""
    import pyarrow.parquet as pq

    manifest = hf.read_manifest(data)
    out: set[str] = set()
    for config, parts in manifest["configs"].items():
        if config == hf.SCENES or config in splits:
            continue
        for s in parts:
            col = pq.read_table(data / hf.shard_path(config, s), columns=["uid"]).column("uid")
            out.update(col.to_pylist())
    return out


def prediction_warnings(pred: np.ndarray, split: str) -> list[str]:
    """One line each for invalid boxes and for boxes that look normalised to [0, 1]."""
    out = []
    bad = invalid_boxes(pred)
    if bad.any():
        out.append(
            f"{split}: {int(bad.sum())} of {len(pred)} predicted boxes are not finite (NaN/inf); they score as misses"
        )
    ok = pred[~bad]
    if len(ok) and np.all((ok >= 0) & (ok <= 1.5)):
        out.append(
            f"{split}: every predicted box lies inside [0, 1.5]: normalised coordinates? "
            "(pass --normalized, or give pixels)"
        )
    return out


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
    thresholds: tuple[float, ...] = (0.5,),
    box_format: str = "xyxy",
    normalized: bool = False,
    warn: Callable[[str], None] | None = None,
    timeout: float | None = None,
    engine=None,
    model_spec: tuple | None = None,
) -> tuple[Results, list[SplitScores]]:
    """Predict (or read predictions), score each split, and write results.json + samples parquet.

    `engine` / `model_spec`: answer the images on Ray workers (see `predict_split`)."""
    tables, scenes, dataset = load_splits(data, splits)
    given = None
    if predictions is not None:
        sizes = {
            name: np.array([(scenes[i].width, scenes[i].height) for i in t.image_id], np.float64)
            for name, t in tables.items()
        }
        given = read_predictions(
            predictions, tables, _other_uids(Path(data), splits), box_format, normalized, sizes
        )
    elif model is not None:
        _require_proposals(model, tables, scenes)
    results = Results(
        dataset=dataset, model=model_meta, scoring=scoring, seed=seed, thresholds=thresholds
    )
    scored = []
    for split, table in tables.items():
        if given is not None:
            pred = given[split]
        else:
            if model is None:
                raise VgpiError("give a model or a predictions file")
            pred = predict_split(
                model,
                table,
                scenes,
                progress=f"{model.name} on {split}" if progress else None,
                split=split,
                timeout=timeout,
                engine=engine,
                model_spec=model_spec,
            )
        for line in prediction_warnings(pred, split):
            results.warnings.append(line)
            if warn is not None:
                warn(line)
        s = score_split(split, table, pred, scoring, thresholds)
        results.splits[split] = s.summary()
        scored.append(s)
    if out is not None:
        results.write(out, scored)
    return results, scored


def _require_proposals(
    model: GroundingModel, tables: dict[str, InstructionTable], scenes: dict[str, Scene]
) -> None:
    """A model that chooses among detections cannot score on scenes that have none."""
    if not getattr(model, "needs_proposals", False):
        return
    for split, table in tables.items():
        ids = sorted({str(i) for i in table.image_id.tolist()})
        empty = [i for i in ids if len(scenes[i].detections) == 0]
        if len(empty) == len(ids):
            raise VgpiError(
                f"split {split}: no scene has detections, and model {model.name} chooses among "
                "them; run vgpi detect, or rebuild with a detection file beside the release"
            )


def size_bias_runs(model: GroundingModel, data: str | Path, splits: list[str]):
    """Size-bias samples of a model on each split: all objects, instructed and empty-instruction areas."""
    from vgpi.boxes import box_area
    from vgpi.eval.size_bias import SizeBias, object_areas

    tables, scenes, _ = load_splits(data, splits)
    out = []
    for split, table in tables.items():
        pick = table.select(table.action == "pick")
        pred = predict_split(model, pick, scenes, progress=f"{model.name} on {split}", split=split)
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
    from vgpi.eval.metrics import SCORING_HELP

    lines = [
        f"{results.model['name']} on {results.dataset['name']} {results.dataset['version']} "
        f"(scoring: {results.scoring}: {SCORING_HELP[results.scoring]})"
    ]
    for split, entry in results.splits.items():
        for action, e in entry.items():
            lo, hi = e["ci95"]
            extra = "".join(
                f"  P@{k[len('precision@') :]} {100 * v:5.1f}"
                for k, v in e.items()
                if k.startswith("precision@") and k != "precision@0.5"
            )
            note = f"  ({e['note']})" if "note" in e else ""
            lines.append(
                f"  {split:<8} {action:<6} n={e['n']:<5} precision@0.5 {100 * e['precision@0.5']:5.1f}  "
                f"[95% CI {100 * lo:.1f}, {100 * hi:.1f}]{extra}{note}"
            )
    return "\n".join(lines)
