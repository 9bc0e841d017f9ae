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


def detect_images(
    images: Iterable[tuple[str, bytes]],
    detector: GroundingDinoDetector,
    vocabulary: list[str] | None = None,
    progress: bool = True,
    total: int | None = None,
) -> tuple[dict[str, list], dict[str, list] | None]:
    """(detections, attribute detections) in the official formats, keyed by file name."""
    from PIL import Image
    from tqdm.auto import tqdm

    from vgpi.colour import attribute_scores, classify_colours

    dets: dict[str, list] = {}
    attrs: dict[str, list] | None = {} if vocabulary is not None else None
    for name, data in tqdm(images, total=total, desc="detect", unit="image", disable=not progress):
        try:
            with Image.open(io.BytesIO(data), formats=("PNG", "JPEG")) as im:
                image = im.convert("RGB")
        except Exception:
            raise VgpiError(f"{name}: not a decodable PNG or JPEG") from None
        boxes, scores, labels = detector(image)
        keep = class_agnostic_nms(boxes, scores)
        keep = keep[official_selection(scores[keep])]
        rows = [
            [labels[k], [*(float(v) for v in boxes[k]), float(scores[k])]] for k in keep.tolist()
        ]
        dets[name] = rows
        if attrs is not None and vocabulary is not None:
            colours, conf = classify_colours(np.asarray(image), boxes[keep])
            table = attribute_scores(colours, conf, vocabulary)
            attrs[name] = [[r[0], list(r[1]), table[j]] for j, r in enumerate(rows)]
    return dets, attrs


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
