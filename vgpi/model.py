"""The data model every part of vgpi shares: detections, ground-truth objects, scenes, instructions."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vgpi.boxes import as_xyxy, box_area
from vgpi.errors import DataError

Action = Literal["pick", "place"]
ACTIONS: tuple[str, ...] = ("pick", "place")


def _vector(values: object, n: int, name: str, dtype: type = np.float32) -> np.ndarray:
    arr = np.asarray(values, dtype=dtype).reshape(-1)
    if len(arr) != n:
        raise DataError(f"{name}: expected {n} values (one per box), got {len(arr)}")
    arr.setflags(write=False)
    return arr


def _labels(values: object, n: int, name: str) -> tuple[str, ...]:
    out = tuple("" if v is None else str(v) for v in values)  # type: ignore[union-attr]
    if len(out) != n:
        raise DataError(f"{name}: expected {n} labels (one per box), got {len(out)}")
    return out


@dataclass(frozen=True)
class Detections:
    """A detector's output for one image: boxes (N, 4), labels, scores, attributes and their scores."""

    boxes: np.ndarray
    labels: tuple[str, ...]
    scores: np.ndarray
    attributes: tuple[str, ...] = ()
    attribute_scores: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))

    def __post_init__(self) -> None:
        boxes = as_xyxy(self.boxes, "detections.boxes")
        if not np.isfinite(boxes).all():
            raise DataError("detections.boxes: every coordinate must be finite")
        boxes.setflags(write=False)
        n = len(boxes)
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "labels", _labels(self.labels, n, "detections.labels"))
        object.__setattr__(self, "scores", _vector(self.scores, n, "detections.scores"))
        attrs = self.attributes if len(self.attributes) else ("",) * n
        object.__setattr__(self, "attributes", _labels(attrs, n, "detections.attributes"))
        ascores = self.attribute_scores if len(self.attribute_scores) else np.zeros(n)
        object.__setattr__(
            self, "attribute_scores", _vector(ascores, n, "detections.attribute_scores")
        )

    @classmethod
    def empty(cls) -> Detections:
        return cls(np.zeros((0, 4), np.float32), (), np.zeros(0, np.float32))

    def __len__(self) -> int:
        return len(self.boxes)

    def with_attributes_from(
        self, other: Detections, min_iou: float = 0.5, min_score: float = 0.4
    ) -> Detections:
        """These detections, each without an attribute taking the attribute of the most
        overlapping detection of `other` of the same class (IoU > `min_iou`, attribute score >
        `min_score`): how an attribute detector's output reaches the models."""
        from vgpi.boxes import box_iou

        if len(self) == 0 or len(other) == 0:
            return self
        iou = box_iou(self.boxes, other.boxes)
        same = np.array(self.labels, object)[:, None] == np.array(other.labels, object)[None, :]
        iou[~same | (other.attribute_scores[None, :] <= min_score)] = 0.0
        best = iou.argmax(1)
        attrs, scores = list(self.attributes), self.attribute_scores.copy()
        for i, j in enumerate(best.tolist()):
            if not attrs[i] and iou[i, j] > min_iou and other.attributes[j]:
                attrs[i], scores[i] = other.attributes[j], other.attribute_scores[j]
        return Detections(self.boxes, self.labels, self.scores, tuple(attrs), scores)

    def __getitem__(self, index: np.ndarray | slice | list[int]) -> Detections:
        """Select detections by a boolean mask, an index array or a slice."""
        idx = np.arange(len(self))[index]
        return Detections(
            self.boxes[idx].reshape(-1, 4),
            tuple(self.labels[i] for i in idx),
            self.scores[idx],
            tuple(self.attributes[i] for i in idx),
            self.attribute_scores[idx],
        )

    @property
    def areas(self) -> np.ndarray:
        return box_area(self.boxes)


@dataclass(frozen=True)
class GroundTruthObjects:
    """Ground truth of a simulated scene: one entry per object, 2D boxes and 3D poses in camera frame."""

    instance_ids: np.ndarray
    categories: tuple[str, ...]
    attributes: tuple[str, ...]
    boxes: np.ndarray
    centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    extents: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))

    def __post_init__(self) -> None:
        boxes = as_xyxy(self.boxes, "objects.boxes")
        boxes.setflags(write=False)
        n = len(boxes)
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(
            self, "instance_ids", _vector(self.instance_ids, n, "objects.instance_ids", np.int32)
        )
        object.__setattr__(self, "categories", _labels(self.categories, n, "objects.categories"))
        object.__setattr__(self, "attributes", _labels(self.attributes, n, "objects.attributes"))
        for name in ("centers", "extents"):
            arr = np.asarray(getattr(self, name), dtype=np.float32)
            if arr.size == 0:
                arr = np.full((n, 3), np.nan, np.float32)
            if arr.shape != (n, 3):
                raise DataError(f"objects.{name}: expected shape ({n}, 3), got {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.boxes)


@dataclass(frozen=True)
class Scene:
    """One image of an environment with what is known about it; `image_id` is unique in a dataset."""

    image_id: str
    environment: str
    width: int
    height: int
    image: bytes | None = None
    image_path: str | None = None
    subset: str = "train"
    detections: Detections = field(default_factory=Detections.empty)
    attribute_detections: Detections | None = None
    depth: np.ndarray | None = None
    intrinsics: np.ndarray | None = None
    camera_pose: np.ndarray | None = None  # 4 x 4 camera-to-world (simulated scenes)
    instance_map: np.ndarray | None = None  # (H, W) object id of each pixel, 0 for none (simulated)
    objects: GroundTruthObjects | None = None

    def __post_init__(self) -> None:
        if not self.image_id:
            raise DataError("scene.image_id must be a non-empty string")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise DataError(
                f"scene {self.image_id}: width and height must be positive, got {self.width} x {self.height}"
            )
        if self.depth is not None:
            depth = np.asarray(self.depth, dtype=np.float32)
            if depth.shape != (self.height, self.width):
                raise DataError(
                    f"scene {self.image_id}: depth must be ({self.height}, {self.width}), got {depth.shape}"
                )
            object.__setattr__(self, "depth", depth)
        if self.instance_map is not None:
            imap = np.asarray(self.instance_map, dtype=np.int32)
            if imap.shape != (self.height, self.width):
                raise DataError(
                    f"scene {self.image_id}: instance_map must be ({self.height}, {self.width}), got {imap.shape}"
                )
            object.__setattr__(self, "instance_map", imap)
        if self.intrinsics is not None:
            k = np.asarray(self.intrinsics, dtype=np.float64)
            if k.shape != (3, 3):
                raise DataError(f"scene {self.image_id}: intrinsics must be 3 x 3, got {k.shape}")
            object.__setattr__(self, "intrinsics", k)
        if self.camera_pose is not None:
            pose = np.asarray(self.camera_pose, dtype=np.float64)
            if pose.shape != (4, 4):
                raise DataError(
                    f"scene {self.image_id}: camera_pose must be 4 x 4, got {pose.shape}"
                )
            object.__setattr__(self, "camera_pose", pose)

    def read_image_bytes(self) -> bytes:
        """The encoded image, from memory or from its path."""
        if self.image is not None:
            return self.image
        if self.image_path is None:
            raise DataError(f"scene {self.image_id} has neither image bytes nor an image path")
        with open(self.image_path, "rb") as f:
            return f.read()


@dataclass(frozen=True)
class Instruction:
    """One (image, instruction, box) triplet: a pick target, or a place destination with its reference."""

    uid: str
    image_id: str
    action: Action
    text: str
    box: np.ndarray
    reference_box: np.ndarray | None = None
    preposition: str = ""
    generator: str = "human"
    generator_version: str = ""
    template: str = ""
    target_instance: int = -1  # ground-truth object id when known (simulated scenes)
    place_region: np.ndarray | None = None  # table region x1, y1, x2, y2 (world metres) for place

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise DataError(
                f"instruction {self.uid}: action must be pick or place, got {self.action!r}"
            )
        if not str(self.text).strip():
            raise DataError(f"instruction {self.uid}: the instruction text is empty")
        box = np.asarray(self.box, dtype=np.float32).reshape(-1)
        if box.shape != (4,):
            raise DataError(f"instruction {self.uid}: box needs 4 numbers, got {box.size}")
        box.setflags(write=False)
        object.__setattr__(self, "box", box)
        if self.reference_box is not None:
            ref = np.asarray(self.reference_box, dtype=np.float32).reshape(-1)
            if ref.shape != (4,):
                raise DataError(f"instruction {self.uid}: reference box needs 4 numbers")
            ref.setflags(write=False)
            object.__setattr__(self, "reference_box", ref)


_TABLE_TEXT_COLUMNS = (
    "uid",
    "image_id",
    "action",
    "text",
    "preposition",
    "generator",
    "generator_version",
    "template",
)


@dataclass(frozen=True)
class InstructionTable:
    """Many instructions in columns (what builds, generators and scorers pass around in bulk).

    `reference_box` rows are NaN for pick instructions. Row i is `table[i]`, an Instruction.
    `uid` holds strings, or row numbers straight from a generator (hundreds of thousands of rows
    are made in well under a second; the writers turn numbers into `prefix/n` text).
    """

    uid: np.ndarray
    image_id: np.ndarray
    action: np.ndarray
    text: np.ndarray
    box: np.ndarray
    reference_box: np.ndarray
    preposition: np.ndarray
    generator: np.ndarray
    generator_version: np.ndarray
    template: np.ndarray
    target_instance: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    place_region: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))

    def __post_init__(self) -> None:
        box = as_xyxy(self.box, "instructions.box")
        n = len(box)
        ref = np.asarray(self.reference_box, dtype=np.float32)
        if ref.size == 0 and n:
            ref = np.full((n, 4), np.nan, np.float32)
        ref = as_xyxy(ref, "instructions.reference_box")
        if len(ref) != n:
            raise DataError(f"instructions.reference_box: expected {n} rows, got {len(ref)}")
        object.__setattr__(self, "box", box)
        object.__setattr__(self, "reference_box", ref)
        target = np.asarray(self.target_instance, np.int32).reshape(-1)
        if target.size == 0:
            target = np.full(n, -1, np.int32)
        region = np.asarray(self.place_region, np.float32).reshape(-1, 4)
        if len(region) == 0:
            region = np.full((n, 4), np.nan, np.float32)
        if len(target) != n or len(region) != n:
            raise DataError(f"instructions: target_instance / place_region need {n} rows")
        object.__setattr__(self, "target_instance", target)
        object.__setattr__(self, "place_region", region)
        for name in _TABLE_TEXT_COLUMNS:
            col = getattr(self, name)
            if isinstance(col, str):
                col = [col] * n
            if name == "uid" and isinstance(col, np.ndarray) and col.dtype.kind in "iu":
                arr = col.reshape(-1)  # row numbers from a generator; writers turn them into text
            else:
                arr = np.asarray(col, dtype=object).reshape(-1)
            if len(arr) != n:
                raise DataError(f"instructions.{name}: expected {n} values, got {len(arr)}")
            object.__setattr__(self, name, arr)
        if not set(self.action.tolist()) <= set(ACTIONS):
            bad = np.flatnonzero(~np.isin(self.action, ACTIONS))
            raise DataError(
                f"instruction {self.uid[bad[0]]}: action must be pick or place, got {self.action[bad[0]]!r}"
            )

    @classmethod
    def empty(cls) -> InstructionTable:
        return cls.from_columns(uid=[], image_id=[], action=[], text=[], box=np.zeros((0, 4)))

    @classmethod
    def from_columns(cls, **columns: object) -> InstructionTable:
        """Build from columns; missing text columns default to empty strings (`generator`: human)."""
        n = len(np.asarray(columns["box"]).reshape(-1, 4))
        cols = dict(columns)
        for name in _TABLE_TEXT_COLUMNS:
            if name not in cols:
                cols[name] = ["human" if name == "generator" else ""] * n
        if "reference_box" not in cols:
            cols["reference_box"] = np.full((n, 4), np.nan, np.float32)
        return cls(**cols)  # type: ignore[arg-type]

    @classmethod
    def from_instructions(cls, rows: list[Instruction]) -> InstructionTable:
        nan4 = np.full(4, np.nan, np.float32)
        return cls.from_columns(
            **{name: [getattr(r, name) for r in rows] for name in _TABLE_TEXT_COLUMNS},
            box=np.array([r.box for r in rows], np.float32).reshape(-1, 4),
            reference_box=np.array(
                [nan4 if r.reference_box is None else r.reference_box for r in rows], np.float32
            ).reshape(-1, 4),
            target_instance=np.array([r.target_instance for r in rows], np.int32),
            place_region=np.array(
                [nan4 if r.place_region is None else r.place_region for r in rows], np.float32
            ).reshape(-1, 4),
        )

    @classmethod
    def concat(cls, tables: list[InstructionTable]) -> InstructionTable:
        if not tables:
            return cls.empty()
        cols = {
            name: np.concatenate([getattr(t, name) for t in tables]) for name in _TABLE_TEXT_COLUMNS
        }
        return cls(
            **cols,
            box=np.concatenate([t.box for t in tables]),
            reference_box=np.concatenate([t.reference_box for t in tables]),
            target_instance=np.concatenate([t.target_instance for t in tables]),
            place_region=np.concatenate([t.place_region for t in tables]),
        )

    def __len__(self) -> int:
        return len(self.box)

    def __getitem__(self, i: int) -> Instruction:
        ref = self.reference_box[i]
        region = self.place_region[i]
        return Instruction(
            uid=str(self.uid[i]),
            image_id=self.image_id[i],
            action=self.action[i],
            text=self.text[i],
            box=self.box[i],
            reference_box=None if np.isnan(ref).any() else ref,
            preposition=self.preposition[i],
            generator=self.generator[i],
            generator_version=self.generator_version[i],
            template=self.template[i],
            target_instance=int(self.target_instance[i]),
            place_region=None if np.isnan(region).any() else region,
        )

    def rows_by_image(self) -> dict[str, np.ndarray]:
        """Row indices of each image id."""
        if len(self) == 0:
            return {}
        ids = self.image_id.astype(str)
        order = np.argsort(ids, kind="stable")
        s = ids[order]
        bounds = np.flatnonzero(np.r_[True, s[1:] != s[:-1], True])
        return {str(s[a]): order[a:b] for a, b in itertools.pairwise(bounds)}

    def with_uid_prefix(self, prefix: str) -> InstructionTable:
        """The same rows with text uids `prefix + uid` (row numbers become `prefix + n`)."""
        from dataclasses import replace

        return replace(
            self, uid=np.asarray([prefix + str(u) for u in self.uid.tolist()], dtype=object)
        )

    def select(self, index: np.ndarray) -> InstructionTable:
        """Rows by a boolean mask or an index array."""
        cols = {name: getattr(self, name)[index] for name in _TABLE_TEXT_COLUMNS}
        return InstructionTable(
            **cols,
            box=self.box[index],
            reference_box=self.reference_box[index],
            target_instance=self.target_instance[index],
            place_region=self.place_region[index],
        )
