"""Score a grounding model on test splits: per-sample records and a documented results file.

`results.json` (schema `vgpi.eval/1`): vgpi version, dataset (path, name, version, fingerprint),
model (name, kind, sha256 of its file, free tags such as method and step), scoring mode, seed,
and per split and action (pick / place): n, precision@0.5, its 95% bootstrap interval, and
precision by description kind (`by_kind`, from the annotator's `template`, when present).
`samples_<split>.parquet`: uid, image_id, action, instruction, the ground-truth and predicted
boxes, IoU and correct.
"""

from __future__ import annotations

import itertools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vgpi import __version__
from vgpi.errors import VgpiError
from vgpi.eval.baselines import GroundingModel
from vgpi.eval.metrics import bootstrap_ci, is_correct, precision, sample_iou
from vgpi.model import InstructionTable, Scene

SCHEMA = "vgpi.eval/1"


@dataclass(frozen=True)
class SplitScores:
    """Everything measured on one split."""

    split: str
    uid: np.ndarray
    image_id: np.ndarray
    action: np.ndarray
    text: np.ndarray
    template: np.ndarray
    gt: np.ndarray
    pred: np.ndarray
    iou: np.ndarray
    correct: np.ndarray

    def summary(self, mode: str, seed: int) -> dict:
        out: dict = {}
        for action in ("pick", "place"):
            m = self.action == action
            if not m.any():
                continue
            hits = self.correct[m]
            lo, hi = bootstrap_ci(hits, mode, seed)
            entry = {"n": int(m.sum()), "precision@0.5": precision(hits, mode), "ci95": [lo, hi]}
            kinds = np.array([_kind(t) for t in self.template[m]], dtype=object)
            if (kinds != "").any():
                entry["by_kind"] = {
                    str(k): {
                        "n": int((kinds == k).sum()),
                        "precision@0.5": precision(hits[kinds == k], mode),
                    }
                    for k in sorted(set(kinds.tolist()))
                }
            out[action] = entry
        return out

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(
            {
                "uid": self.uid.astype(str),
                "image_id": self.image_id.astype(str),
                "action": self.action.astype(str),
                "instruction": self.text.astype(str),
                "gt_box": list(self.gt.astype(np.float32)),
                "pred_box": list(self.pred.astype(np.float32)),
                "iou": self.iou,
                "correct": self.correct,
            }
        )


def _kind(template: str) -> str:
    if template.startswith("{"):
        try:
            return str(json.loads(template).get("kind", ""))
        except ValueError:
            return ""
    return template.split("/")[0] if template else ""


def predict_split(
    model: GroundingModel,
    table: InstructionTable,
    scenes: dict[str, Scene],
    progress: str | None = None,
) -> np.ndarray:
    """The model's box for every row, one `predict` call per image."""
    from tqdm.auto import tqdm

    pred = np.full((len(table), 4), np.nan, np.float32)
    order = np.argsort(table.image_id.astype(str), kind="stable")
    ids = table.image_id[order].astype(str)
    bounds = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1], True])
    for a, b in tqdm(
        list(itertools.pairwise(bounds)),
        desc=progress or model.name,
        unit="image",
        disable=progress is None,
    ):
        rows = order[a:b]
        scene = scenes[ids[a]]
        boxes = np.asarray(
            model.predict(scene, [str(t) for t in table.text[rows]]), np.float32
        ).reshape(-1, 4)
        if len(boxes) != len(rows):
            raise VgpiError(
                f"model {model.name} answered {len(boxes)} boxes for {len(rows)} instructions on {ids[a]}"
            )
        pred[rows] = boxes
    return pred


def score_split(
    split: str, table: InstructionTable, pred: np.ndarray, mode: str = "paper"
) -> SplitScores:
    """IoU and hits of predictions against a split's boxes."""
    iou = sample_iou(pred, table.box, mode)
    return SplitScores(
        split,
        table.uid,
        table.image_id,
        table.action,
        table.text,
        table.template,
        table.box,
        pred,
        iou,
        is_correct(iou, mode),
    )


@dataclass
class Results:
    """A results file in the making: metadata plus one summary per split."""

    dataset: dict
    model: dict
    scoring: str = "paper"
    seed: int = 0
    splits: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA,
            "vgpi_version": __version__,
            "dataset": self.dataset,
            "model": self.model,
            "scoring": self.scoring,
            "seed": self.seed,
            "splits": self.splits,
        }

    def write(self, out_dir: str | Path, samples: list[SplitScores] | None = None) -> Path:
        """`results.json` and `samples_<split>.parquet` in `out_dir`, each written atomically."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        for s in samples or []:
            path = out_dir / f"samples_{s.split}.parquet"
            tmp = path.with_name(path.name + ".tmp")
            s.to_pandas().to_parquet(tmp, index=False)
            os.replace(tmp, path)
        path = out_dir / "results.json"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)
        return path


def read_predictions(
    path: str | Path, splits: dict[str, InstructionTable]
) -> dict[str, np.ndarray]:
    """Boxes from a JSONL file of `{"uid", "box"}` for the given splits; every uid exactly once."""
    path = Path(path)
    wanted = {str(u): (name, i) for name, t in splits.items() for i, u in enumerate(t.uid.tolist())}
    out = {name: np.full((len(t), 4), np.nan, np.float32) for name, t in splits.items()}
    seen: set[str] = set()
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                uid, box = str(rec["uid"]), np.asarray(rec["box"], np.float32).reshape(4)
            except (ValueError, KeyError, TypeError) as exc:
                raise VgpiError(
                    f'{path}: line {lineno}: expected {{"uid": ..., "box": [x1, y1, x2, y2]}} ({exc})'
                ) from None
            if uid not in wanted:
                raise VgpiError(f"{path}: line {lineno}: uid {uid!r} is not in {', '.join(splits)}")
            if uid in seen:
                raise VgpiError(f"{path}: line {lineno}: uid {uid!r} appears twice")
            seen.add(uid)
            name, i = wanted[uid]
            out[name][i] = box
    missing = [u for u in wanted if u not in seen]
    if missing:
        raise VgpiError(f"{path}: {len(missing)} uid(s) have no prediction, e.g. {missing[0]!r}")
    return out
