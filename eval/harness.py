"""Score a grounding model on test splits: per-sample records and a documented results file.

`results.json` (schema `vgpi.eval/2`): vgpi version, dataset (path, name, version, fingerprint),
model (name, label, kind, sha256 of its file or module, version, free tags such as method and
step), scoring mode and its definition, IoU thresholds, seed, and per split and action (pick,
place, and `all` where a split holds both): n, hits, precision@0.5 (and at every other
threshold asked for), its exact 95% interval (Clopper-Pearson), the number of invalid predicted
boxes, and precision by description kind (`by_kind`, from the annotator's `template`).
`samples_<split>.parquet`: uid, image_id, action, instruction, the ground-truth and predicted
boxes, IoU and correct.
"""

from __future__ import annotations

import itertools
import json
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vgpi import __version__
from vgpi.atomic import atomic_path, write_text
from vgpi.errors import ModelError, VgpiError
from vgpi.eval.baselines import GroundingModel
from vgpi.eval.metrics import exact_ci, invalid_boxes, is_correct, precision, sample_iou
from vgpi.model import InstructionTable, Scene

SCHEMA = "vgpi.eval/2"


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
    mode: str = "paper"
    thresholds: tuple[float, ...] = (0.5,)

    def _entry(self, m: np.ndarray, with_kinds: bool = True) -> dict:
        mode = self.mode
        hits = self.correct[m]
        lo, hi = exact_ci(hits, mode)
        entry: dict = {
            "n": int(m.sum()),
            "hits": int(hits.sum()),
            "precision@0.5": precision(hits, mode),
            "ci95": [lo, hi],
            "invalid_boxes": int(invalid_boxes(self.pred[m]).sum()),
        }
        for k in self.thresholds:
            if k != 0.5:
                entry[f"precision@{k:g}"] = precision(is_correct(self.iou[m], mode, k), mode)
        if mode == "official" and entry["precision@0.5"] > 1.0:
            entry["note"] = "over 100%: the official script divides by N - 1"
        kinds = np.array([_kind(t) for t in self.template[m]], dtype=object)
        if with_kinds and (kinds != "").any():
            entry["by_kind"] = {
                str(k): {
                    "n": int((kinds == k).sum()),
                    "precision@0.5": precision(hits[kinds == k], mode),
                }
                for k in sorted(set(kinds.tolist()))
            }
        return entry

    def summary(self) -> dict:
        """Per action (pick, place), and `all` over the whole split when it holds both: the
        number the official script prints for Test-E (pick and place rows in one loop)."""
        out: dict = {}
        actions = [a for a in ("pick", "place") if (self.action == a).any()]
        for action in actions:
            out[action] = self._entry(self.action == action)
        if len(actions) > 1:
            out["all"] = self._entry(np.ones(len(self.action), bool), with_kinds=False)
        return out

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(
            {
                "uid": self.uid.astype(str),
                "image_id": self.image_id.astype(str),
                "action": self.action.astype(str),
                "instruction": self.text.astype(str),
                "gt_box": list(self.gt.astype(np.float64)),
                "pred_box": list(self.pred.astype(np.float64)),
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


def check_answer(out: object, n_texts: int, where: str) -> np.ndarray:
    """A model's answer as a float64 (n_texts, 4) array; anything else (a scalar, [4, T], a flat
    [4T] vector) is one clear error rather than a silent reshape."""
    try:
        arr = np.asarray(out.detach().cpu().numpy() if hasattr(out, "detach") else out, np.float64)
    except (TypeError, ValueError) as exc:
        raise VgpiError(f"{where}: the answer is not an array of boxes ({exc})") from None
    if arr.shape != (n_texts, 4):
        raise VgpiError(
            f"{where}: the answer has shape {list(arr.shape)}; expected [{n_texts}, 4] "
            "(one x1, y1, x2, y2 box per instruction)"
        )
    return arr


class _Timeout(Exception):
    pass


@contextmanager
def _deadline(seconds: float | None, where: str):
    """Raise ModelError when the block runs past `seconds` (SIGALRM: Unix, main thread)."""
    import signal
    import threading

    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expire(signum: int, frame: object) -> None:
        raise _Timeout

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    except _Timeout:
        raise ModelError(f"{where}: no answer within {seconds:g} s (--timeout)") from None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


_WORKER_MODELS: dict = {}


def predict_image_job(job: tuple) -> np.ndarray:
    """One image's answers on an engine worker: the model is loaded once per worker process from
    its spec (what `vgpi eval --model` takes), then reused."""
    (spec, seed, device, snap, trust), threads, split_texts, scene, texts, where = job
    key = (spec, seed, device, snap, trust)
    import torch

    torch.set_num_threads(threads)  # the driver's: the same sums, the same answers
    if key not in _WORKER_MODELS:
        from vgpi.model_loading import load_model

        _WORKER_MODELS[key] = [load_model(spec, seed, device, snap, trust)[0], None]
    model, prepared = _WORKER_MODELS[key]
    prepare = getattr(model, "prepare", None)
    if (
        callable(prepare) and prepared != split_texts[0]
    ):  # as the local run: the whole split at once
        prepare(split_texts[1])
        _WORKER_MODELS[key][1] = split_texts[0]
    try:
        return np.asarray(model.predict(scene, texts), np.float64)
    except VgpiError:
        raise
    except Exception as exc:
        msg = str(exc).strip().splitlines()
        raise ModelError(f"{where}: {type(exc).__name__}: {msg[-1] if msg else ''}") from exc


def predict_split(
    model: GroundingModel,
    table: InstructionTable,
    scenes: dict[str, Scene],
    progress: str | None = None,
    split: str = "",
    timeout: float | None = None,
    engine=None,
    model_spec: tuple | None = None,
) -> np.ndarray:
    """The model's box for every row, one `predict` call per image (float64, NaN where none);
    with `timeout`, an image whose answer takes longer is one clear error. With a Ray `engine`
    and the model's `model_spec` (spec, seed, device, snap, trust_remote_code), images are
    answered on the engine's workers and scored here."""
    from tqdm.auto import tqdm

    pred = np.full((len(table), 4), np.nan, np.float64)
    order = np.argsort(table.image_id.astype(str), kind="stable")
    ids = table.image_id[order].astype(str)
    bounds = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1], True])
    if engine is not None and engine.name == "ray" and model_spec is not None:
        import hashlib

        import torch

        from vgpi.engine import map_ordered

        groups = list(itertools.pairwise(bounds))
        texts = [str(t) for t in table.text]
        split_texts = (hashlib.sha256("\n".join(texts).encode()).hexdigest(), texts)
        jobs = [
            (
                model_spec,
                torch.get_num_threads(),
                split_texts,
                scenes[ids[a]],
                [str(t) for t in table.text[order[a:b]]],
                f"model {model.name}, split {split or '?'}, image {ids[a]} (uid {table.uid[order[a]]})",
            )
            for a, b in groups
        ]
        answers = map_ordered(
            predict_image_job, jobs, engine, desc=progress or model.name, unit="image",
            progress=progress is not None,
        )  # fmt: skip
        for (a, b), out, job in zip(groups, answers, jobs):
            pred[order[a:b]] = check_answer(out, b - a, job[-1])
        return pred
    prepare = getattr(model, "prepare", None)
    if callable(prepare):  # e.g. encode every distinct instruction in large batches
        prepare([str(t) for t in table.text])
    for a, b in tqdm(
        list(itertools.pairwise(bounds)),
        desc=progress or model.name,
        unit="image",
        disable=progress is None,
    ):
        rows = order[a:b]
        scene = scenes[ids[a]]
        where = (
            f"model {model.name}, split {split or '?'}, image {ids[a]} (uid {table.uid[rows[0]]})"
        )
        try:
            with _deadline(timeout, where):
                out = model.predict(scene, [str(t) for t in table.text[rows]])
        except VgpiError:
            raise
        except Exception as exc:
            msg = str(exc).strip().splitlines()
            raise ModelError(f"{where}: {type(exc).__name__}: {msg[-1] if msg else ''}") from exc
        pred[rows] = check_answer(out, len(rows), where)
    return pred


def score_split(
    split: str,
    table: InstructionTable,
    pred: np.ndarray,
    mode: str = "paper",
    thresholds: tuple[float, ...] = (0.5,),
) -> SplitScores:
    """Overlap and hits of predictions against a split's boxes."""
    pred = np.asarray(pred, np.float64)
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
        mode,
        tuple(thresholds),
    )


@dataclass
class Results:
    """A results file in the making: metadata plus one summary per split."""

    dataset: dict
    model: dict
    scoring: str = "paper"
    seed: int = 0
    splits: dict = field(default_factory=dict)
    thresholds: tuple[float, ...] = (0.5,)
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        from vgpi.eval.metrics import SCORING_HELP

        return {
            "schema": SCHEMA,
            "vgpi_version": __version__,
            "dataset": self.dataset,
            "model": self.model,
            "scoring": self.scoring,
            "scoring_definition": SCORING_HELP[self.scoring],
            "iou_thresholds": list(self.thresholds),
            "seed": self.seed,
            "splits": self.splits,
            "warnings": self.warnings,
        }

    def write(self, out_dir: str | Path, samples: list[SplitScores] | None = None) -> Path:
        """`results.json` and `samples_<split>.parquet` in `out_dir`, each written atomically."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        for s in samples or []:
            path = out_dir / f"samples_{s.split}.parquet"
            with atomic_path(path) as tmp:
                s.to_pandas().to_parquet(tmp, index=False)
        return write_text(out_dir / "results.json", json.dumps(self.to_dict(), indent=2) + "\n")


MAX_LINE = 1 << 20  # a prediction line is ~100 bytes; refuse anything over 1 MiB


def _no_constants(name: str) -> float:
    raise ValueError(f"{name} is not a number")


def _records(path: Path):
    """(line number, record) of a JSONL file of `{"uid", "box"}`, or of OFA's results JSON (one
    list of `{"uniq_id", "box"}`)."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except IsADirectoryError:
        raise VgpiError(f"{path}: is a folder, not a predictions file") from None
    except OSError as exc:
        raise VgpiError(f"{path}: cannot read ({exc.strerror})") from None
    with f:
        head = f.read(64).lstrip()
        f.seek(0)
        if head.startswith(b"["):
            data = f.read(256 << 20)
            if f.read(1):
                raise VgpiError(f"{path}: over 256 MiB; write JSONL, one prediction a line")
            try:
                records = json.loads(data.decode("utf-8"), parse_constant=_no_constants)
            except (ValueError, RecursionError) as exc:
                raise VgpiError(f"{path}: not a JSON list of predictions ({_short(exc)})") from None
            if not isinstance(records, list):
                raise VgpiError(f"{path}: expected a JSON list of predictions")
            yield from ((f"item {i}", r) for i, r in enumerate(records))
            return
        lineno = 0
        while True:
            raw = f.readline(MAX_LINE + 1)
            if not raw:
                return
            lineno += 1
            if len(raw) > MAX_LINE:
                raise VgpiError(f"{path}: line {lineno}: longer than {MAX_LINE} bytes")
            if not raw.strip():
                continue
            try:
                yield (
                    f"line {lineno}",
                    json.loads(raw.decode("utf-8"), parse_constant=_no_constants),
                )
            except (ValueError, RecursionError) as exc:
                raise VgpiError(
                    f'{path}: line {lineno}: expected {{"uid": ..., "box": [x1, y1, x2, y2]}} ({_short(exc)})'
                ) from None


def _short(exc: BaseException) -> str:
    if isinstance(exc, RecursionError):
        return "nested too deeply"
    if isinstance(exc, UnicodeDecodeError):
        return "not UTF-8 text"
    return str(exc).splitlines()[0][:200]


def read_predictions(
    path: str | Path,
    splits: dict[str, InstructionTable],
    other_uids: set[str] | frozenset[str] = frozenset(),
    box_format: str = "xyxy",
    normalized: bool = False,
    sizes: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Boxes for the given splits from a JSONL file of `{"uid", "box"}` (or OFA's results JSON,
    `{"uniq_id", "box"}`); every uid of the splits exactly once. Uids in `other_uids` (other
    splits of the same dataset) are skipped; any other uid is an error. Boxes in `box_format`,
    in pixels or (`normalized`) as fractions of the image's (width, height) from `sizes`."""
    from vgpi.boxes import to_xyxy

    path = Path(path)
    wanted = {str(u): (name, i) for name, t in splits.items() for i, u in enumerate(t.uid.tolist())}
    out = {name: np.full((len(t), 4), np.nan, np.float64) for name, t in splits.items()}
    seen: set[str] = set()
    for where, rec in _records(path):
        try:
            uid = str(rec["uid"] if "uid" in rec else rec["uniq_id"])
            box = np.asarray(rec["box"], np.float64).reshape(4)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise VgpiError(
                f'{path}: {where}: expected {{"uid": ..., "box": [4 numbers]}} ({type(exc).__name__})'
            ) from None
        if uid not in wanted:
            if uid in other_uids:
                continue
            raise VgpiError(f"{path}: {where}: uid {uid[:80]!r} is not in this dataset")
        if uid in seen:
            raise VgpiError(f"{path}: {where}: uid {uid!r} appears twice")
        seen.add(uid)
        name, i = wanted[uid]
        out[name][i] = box
    missing = [u for u in wanted if u not in seen]
    if missing:
        raise VgpiError(f"{path}: {len(missing)} uid(s) have no prediction, e.g. {missing[0]!r}")
    for name, boxes in out.items():
        boxes = to_xyxy(boxes, box_format)
        if normalized:
            if sizes is None:
                raise VgpiError("normalized predictions need the image sizes")
            wh = np.tile(sizes[name], 2)
            boxes = boxes * wh
        out[name] = boxes
    return out
