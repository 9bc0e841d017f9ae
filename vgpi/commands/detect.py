"""`vgpi detect`: images -> the official detection format (and its attribute variant), so a
user's own robot images enter `vgpi generate` and the lifelong loop (the paper's module 1).

An open-vocabulary detector from `transformers` (`hf:<folder or id>`, Grounding DINO) is prompted
with the manipulable Visual Genome classes; boxes of every class are merged by class-agnostic
NMS and kept as the official extractor keeps them (score >= 0.4, at least 10 and at most 36 a
image). Attributes come from `vgpi.colour` (colour names from HSV statistics, no weights),
written as the official extractor's float32 score rows over the attribute vocabulary.
"""

from __future__ import annotations

import io
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from vgpi.boxes import box_iou
from vgpi.errors import VgpiError

CONF_THRESH, MIN_BOXES, MAX_BOXES = 0.4, 10, 36  # the official extractor's settings
NMS_IOU = 0.5


def class_agnostic_nms(boxes: np.ndarray, scores: np.ndarray, iou: float = NMS_IOU) -> np.ndarray:
    """Indices kept, best score first: a box goes when a better one overlaps it over `iou`."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    overlaps = box_iou(boxes, boxes) if len(boxes) else np.zeros((0, 0))
    suppressed = np.zeros(len(boxes), bool)
    for i in order:
        if suppressed[i]:
            continue
        keep.append(int(i))
        suppressed |= overlaps[i] > iou
    return np.array(keep, np.int64)


def official_selection(scores: np.ndarray) -> np.ndarray:
    """The extractor's rule on NMS-sorted scores: every box >= 0.4, at least 10, at most 36."""
    n = int((scores >= CONF_THRESH).sum())
    return np.arange(min(max(n, MIN_BOXES), MAX_BOXES, len(scores)))


class GroundingDinoDetector:
    """Grounding DINO prompted with class names: boxes, scores and class labels of an image."""

    def __init__(self, spec: str, classes: list[str], device: str = "cpu") -> None:
        from vgpi.models.hf import HFGrounder

        self.grounder = HFGrounder(spec, device)
        self.classes = classes
        self.prompt = ". ".join(classes) + "."
        self.identity = self.grounder.identity

    def __call__(self, image) -> tuple[np.ndarray, np.ndarray, list[str]]:
        res = self.grounder.grounding_dino(image, self.prompt)
        labels = res["text_labels"] if "text_labels" in res else res["labels"]
        names = [self._class_of(str(lab)) for lab in labels]
        return res["boxes"].cpu().numpy().astype(np.float64), res["scores"].cpu().numpy(), names

    def _class_of(self, text: str) -> str:
        """The prompt class a predicted phrase names (phrases can be empty or partial)."""
        t = text.strip().lower()
        if t in self.classes:
            return t
        hit = next((c for c in self.classes if t and (t in c or c in t)), None)
        return hit or (self.classes[0] if self.classes else "object")


def detect_one(
    name: str,
    data: bytes,
    detector: GroundingDinoDetector,
    vocabulary: list[str] | None = None,
) -> tuple[list, list | None]:
    """One image's detection rows (and attribute rows with `vocabulary`), the official formats."""
    from PIL import Image

    from vgpi.colour import attribute_scores, classify_colours

    try:
        with Image.open(io.BytesIO(data), formats=("PNG", "JPEG")) as im:
            image = im.convert("RGB")
    except Exception:
        raise VgpiError(f"{name}: not a decodable PNG or JPEG") from None
    boxes, scores, labels = detector(image)
    keep = class_agnostic_nms(boxes, scores)
    keep = keep[official_selection(scores[keep])]
    rows = [[labels[k], [*(float(v) for v in boxes[k]), float(scores[k])]] for k in keep.tolist()]
    if vocabulary is None:
        return rows, None
    colours, conf = classify_colours(np.asarray(image), boxes[keep])
    table = attribute_scores(colours, conf, vocabulary)
    return rows, [[r[0], list(r[1]), table[j]] for j, r in enumerate(rows)]


class _DetectActor:
    """A Ray Data actor: the detector is built once per actor (per GPU when there are GPUs)."""

    def __init__(self, spec: str, classes: list[str], device: str, vocabulary) -> None:
        self.detector = GroundingDinoDetector(spec, classes, device)
        self.vocabulary = vocabulary

    def __call__(self, batch: dict) -> dict:
        import pickle

        out = [
            pickle.dumps(detect_one(str(n), bytes(d), self.detector, self.vocabulary))
            for n, d in zip(batch["name"], batch["data"])
        ]
        return {"index": batch["index"], "result": out}


def detect_images(
    images: Iterable[tuple[str, bytes]],
    detector: GroundingDinoDetector,
    vocabulary: list[str] | None = None,
    progress: bool = True,
    total: int | None = None,
    engine=None,
    detector_args: tuple[str, list[str], str] | None = None,
) -> tuple[dict[str, list], dict[str, list] | None]:
    """(detections, attribute detections) in the official formats, keyed by file name.

    With a Ray `engine` and `detector_args` (spec, classes, device), images go through a Ray Data
    `map_batches` over detector actors (one GPU each when the cluster has GPUs); the results
    are put back in the images' order, so the files are the same as a local run's."""
    from tqdm.auto import tqdm

    dets: dict[str, list] = {}
    attrs: dict[str, list] | None = {} if vocabulary is not None else None
    if engine is not None and engine.name == "ray" and detector_args is not None:
        results = _detect_on_ray(list(images), vocabulary, engine, detector_args)
    else:
        results = (
            (name, detect_one(name, data, detector, vocabulary))
            for name, data in tqdm(
                images, total=total, desc="detect", unit="image", disable=not progress
            )
        )
    for name, (rows, attr_rows) in results:
        dets[name] = rows
        if attrs is not None:
            attrs[name] = attr_rows
    return dets, attrs


def _detect_on_ray(images: list[tuple[str, bytes]], vocabulary, engine, detector_args):
    import pickle

    from vgpi.engine import ray_session

    ray = ray_session(engine)
    spec, classes, device = detector_args
    gpus = int(ray.cluster_resources().get("GPU", 0))
    actors = engine.workers or max(gpus, 1)
    ds = ray.data.from_items(
        [{"index": k, "name": n, "data": d} for k, (n, d) in enumerate(images)]
    )
    out = ds.map_batches(
        _DetectActor,
        fn_constructor_args=(spec, classes, "cuda" if gpus else device, vocabulary),
        batch_size=8,
        concurrency=actors,
        num_gpus=1 if gpus else 0,
    )
    results: list = [None] * len(images)
    canon = {c: c for c in classes}  # one string object per class, as a local run shares them
    for row in out.iter_rows():
        rows, attr_rows = pickle.loads(row["result"])
        for r in rows + (attr_rows or []):
            r[0] = canon.get(r[0], r[0])
        for r in attr_rows or []:  # numpy's own dtype object (unpickled arrays carry copies)
            r[2] = r[2].astype(r[2].dtype.type) if isinstance(r[2], np.ndarray) else r[2]
        results[int(row["index"])] = (rows, attr_rows)
    return [(name, r) for (name, _), r in zip(images, results)]


def image_inputs(
    images: Path | None, data: Path | None, subset: str | None
) -> tuple[list[tuple[str, bytes]], int]:
    """(file name, bytes) of a folder's PNG / JPEG files, or of a built folder's scenes."""
    if images is not None:
        if not images.is_dir():
            raise VgpiError(f"{images}: not a folder of images")
        files = sorted(
            p
            for p in images.iterdir()
            if p.suffix.lower() in (".png", ".jpg", ".jpeg") and p.is_file()
        )
        if not files:
            raise VgpiError(f"{images}: no .png or .jpg images")
        return [(p.name, p.read_bytes()) for p in files], len(files)
    if data is None:
        raise VgpiError("give --images FOLDER or --data BUILT")
    from vgpi.formats import hf

    scenes = hf.read_scenes(data, with_depth=False)
    chosen = [s for s in scenes.values() if subset is None or s.subset == subset]
    if not chosen:
        raise VgpiError(f"{data}: no scenes of subset {subset!r}")
    return [(s.image_id.rsplit("/", 1)[-1] + ".png", s.read_image_bytes()) for s in chosen], len(
        chosen
    )
