"""The Hugging Face dataset folder: parquet shards per config and split, a dataset card, a manifest.

Shards are written with pyarrow directly (deterministic bytes, fast) and carry the `datasets`
features in their schema metadata, so `datasets.load_dataset(folder, config)` decodes images and
boxes offline. The readers here go back to the shared data model without importing `datasets`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from functools import cache
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vgpi.model import Detections, GroundTruthObjects, InstructionTable, Scene

MANIFEST = "manifest.json"
SCENES = "scenes"
TEST_CONFIGS = ("test-h", "test-r", "test-e")
TRAIN_CONFIGS = ("train-env1", "train-env2")
VAL_CONFIG = "val"
DEFAULT_CONFIG = "test-h"


def split_name(config: str) -> str:
    """The one split of an instruction config (split names may not contain hyphens)."""
    if config in TEST_CONFIGS:
        return "test"
    if config == VAL_CONFIG:
        return "validation"
    return "train"


# the column names of `features("train")` and `features("scenes")`, without importing datasets
INSTRUCTION_COLUMNS = (
    "uid", "image_id", "action", "instruction", "box", "reference_box", "preposition",
    "generator", "generator_version", "template", "target_instance", "place_region",
)  # fmt: skip
SCENE_COLUMNS = (
    "image_id", "environment", "subset", "width", "height", "image", "image_sha256",
    "detections", "attribute_detections", "depth_png", "instance_png", "intrinsics",
    "camera_pose", "objects",
)  # fmt: skip


def config_kind(config: str) -> str:
    """The table kind of a config: `scenes`, `test` (images embedded: test-* and val) or `train`."""
    if config == SCENES:
        return "scenes"
    if config in TEST_CONFIGS or config == VAL_CONFIG:
        return "test"
    return "train"


def shard_path(config: str, split: str) -> str:
    return f"{config}/{split}-00000-of-00001.parquet"


@cache
def features(kind: str):  # -> datasets.Features
    """`datasets` features of a `scenes`, `train` or `test` table."""
    from datasets import Features, Image, List, Value

    box = List(Value("float32"), length=4)
    instr = {
        "uid": Value("string"),
        "image_id": Value("string"),
        "action": Value("string"),
        "instruction": Value("string"),
        "box": box,
        "reference_box": box,
        "preposition": Value("string"),
        "generator": Value("string"),
        "generator_version": Value("string"),
        "template": Value("string"),
        "target_instance": Value("int32"),
        "place_region": box,
    }
    if kind == "train":
        return Features(instr)
    if kind == "test":
        return Features(
            {
                "uid": instr["uid"],
                "image_id": instr["image_id"],
                "image": Image(),
                "width": Value("int32"),
                "height": Value("int32"),
                **{k: v for k, v in instr.items() if k not in ("uid", "image_id")},
            }
        )
    if kind == "scenes":
        vec3 = List(Value("float32"), length=3)
        return Features(
            {
                "image_id": Value("string"),
                "environment": Value("string"),
                "subset": Value("string"),
                "width": Value("int32"),
                "height": Value("int32"),
                "image": Image(),
                "image_sha256": Value("string"),
                "detections": {
                    "boxes": List(box),
                    "labels": List(Value("string")),
                    "scores": List(Value("float32")),
                    "attributes": List(Value("string")),
                    "attribute_scores": List(Value("float32")),
                },
                "attribute_detections": {
                    "boxes": List(box),
                    "labels": List(Value("string")),
                    "scores": List(Value("float32")),
                    "attributes": List(Value("string")),
                    "attribute_scores": List(Value("float32")),
                },
                "depth_png": Value("binary"),
                "instance_png": Value("binary"),
                "intrinsics": List(Value("float64"), length=9),
                "camera_pose": List(Value("float64"), length=16),
                "objects": {
                    "instance_id": List(Value("int32")),
                    "category": List(Value("string")),
                    "attribute": List(Value("string")),
                    "box": List(box),
                    "center": List(vec3),
                    "extent": List(vec3),
                },
            }
        )
    raise ValueError(f"unknown table kind {kind!r}")


# Arrays are built from numpy buffers where it matters: `pa.array` imports pandas on its first
# call (0.2 s), which `vgpi generate` does not otherwise need.
def _np_array(values: np.ndarray, kind: pa.DataType) -> pa.Array:
    """A null-free numeric Arrow array over a numpy vector's memory."""
    values = np.ascontiguousarray(values, kind.to_pandas_dtype())
    return pa.Array.from_buffers(kind, len(values), [None, pa.py_buffer(values)])


def str_array(values) -> pa.Array:
    """A null-free string array from Python strings, without `pa.array`: one join and one
    encode for the whole column when it is ASCII (byte lengths = string lengths)."""
    try:
        joined = "".join(values)  # raises on a non-string: then convert (rare: numbers as ids)
    except TypeError:
        values = [v if isinstance(v, str) else str(v) for v in values]
        joined = "".join(values)
    if joined.isascii():
        data = joined.encode("ascii")
        lengths = np.fromiter(map(len, values), np.int64, len(values))
    else:
        encoded = [v.encode("utf-8") for v in values]
        data = b"".join(encoded)
        lengths = np.fromiter(map(len, encoded), np.int64, len(encoded))
    offsets = np.zeros(len(values) + 1, np.int64)
    np.cumsum(lengths, out=offsets[1:])
    return pa.Array.from_buffers(
        pa.large_string(), len(values), [None, pa.py_buffer(offsets), pa.py_buffer(data)]
    ).cast(pa.string())


def repeated_str(value: str, n: int) -> pa.Array:
    """`value` n times as a string array, from buffers: a Python string handed to an Arrow
    compute function becomes a scalar, and making a scalar imports pandas (0.2 s)."""
    data = value.encode("utf-8")
    offsets = np.arange(n + 1, dtype=np.int32) * len(data)
    return pa.Array.from_buffers(
        pa.string(), n, [None, pa.py_buffer(offsets), pa.py_buffer(data * n)]
    )


def array_bytes(values: pa.Array) -> memoryview:
    """The bytes of a string or binary array's rows end to end, a view of its Arrow buffer."""
    _, offsets, data = values.buffers()
    if data is None or not len(values):
        return memoryview(b"")
    large = pa.types.is_large_string(values.type) or pa.types.is_large_binary(values.type)
    ends = np.frombuffer(offsets, np.int64 if large else np.int32)
    return memoryview(data)[int(ends[values.offset]) : int(ends[values.offset + len(values)])]


def join_str(*parts: str | pa.Array) -> pa.Array:
    """Element-wise concatenation of string arrays; a text part repeats on every row."""
    import pyarrow.compute as pc

    n = next(len(p) for p in parts if not isinstance(p, str))
    arrays = [repeated_str(p, n) if isinstance(p, str) else p for p in parts]
    return pc.binary_join_element_wise(*arrays, repeated_str("", n))


def _box_array(boxes: np.ndarray) -> pa.Array:
    """Boxes as a fixed-size list column; a row without a box is four NaNs, never null, so that
    `ds.with_format("torch")` batches with the default collate."""
    boxes = np.ascontiguousarray(boxes, np.float32).reshape(-1, 4)
    return pa.FixedSizeListArray.from_arrays(_np_array(boxes.reshape(-1), pa.float32()), 4)


def uid_array(uid: np.ndarray, prefix: str) -> pa.Array:
    """`prefix + uid` as strings; integer uids (straight from a generator) are formatted by Arrow."""
    if uid.dtype.kind in "iu":
        import pyarrow.compute as pc

        text = pc.cast(_np_array(uid.astype(np.int64), pa.int64()), pa.string())
        return join_str(prefix, text) if prefix else text
    return str_array([prefix + str(u) for u in uid.tolist()] if prefix else uid.tolist())


def instruction_arrow(
    table: InstructionTable,
    scenes: dict[str, Scene] | None = None,
    uid_prefix: str = "",
    hf_metadata: bool = True,
) -> pa.Table:
    """Arrow table of instructions; with `scenes`, each row also embeds its image (test configs).

    Without `hf_metadata` the schema carries no `datasets` features (and `datasets` is not
    imported): `vgpi generate` stays fast, and `datasets` infers the same features anyway.
    """
    cols: dict[str, pa.Array] = {
        "uid": uid_array(table.uid, uid_prefix),
        "image_id": str_array(table.image_id.tolist()),
    }
    if scenes is not None:
        rows = [scenes[i] for i in table.image_id]
        cols["image"] = pa.array(
            [{"bytes": s.read_image_bytes(), "path": f"{s.image_id}.png"} for s in rows],
            pa.struct([("bytes", pa.binary()), ("path", pa.string())]),
        )
        cols["width"] = pa.array([s.width for s in rows], pa.int32())
        cols["height"] = pa.array([s.height for s in rows], pa.int32())
    cols.update(
        {
            "action": str_array(table.action.tolist()),
            "instruction": str_array(table.text.tolist()),
            "box": _box_array(table.box),
            "reference_box": _box_array(table.reference_box),
            "preposition": str_array(table.preposition.tolist()),
            "generator": str_array(table.generator.tolist()),
            "generator_version": str_array(table.generator_version.tolist()),
            "template": str_array(table.template.tolist()),
            "target_instance": _np_array(table.target_instance, pa.int32()),
            "place_region": _box_array(table.place_region),
        }
    )
    out = pa.Table.from_arrays(list(cols.values()), names=list(cols))  # pa.table() imports pandas
    if hf_metadata:
        out = out.cast(features("test" if scenes is not None else "train").arrow_schema)
    return out


def encode_depth_png(depth_m: np.ndarray) -> bytes:
    """Metric depth as a 16-bit PNG in millimetres (0 = no depth)."""
    import cv2

    mm = np.clip(np.nan_to_num(depth_m, nan=0.0) * 1000.0, 0, 65535).round().astype(np.uint16)
    ok, buf = cv2.imencode(".png", mm)
    if not ok:
        raise RuntimeError("could not encode depth as PNG")
    return buf.tobytes()


def encode_uint16_png(values: np.ndarray) -> bytes:
    """A 16-bit single-channel PNG (instance ids)."""
    import cv2

    ok, buf = cv2.imencode(".png", np.asarray(values).astype(np.uint16))
    if not ok:
        raise RuntimeError("could not encode a 16-bit PNG")
    return buf.tobytes()


def decode_uint16_png(data: bytes) -> np.ndarray:
    import cv2

    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED).astype(np.int32)


def decode_depth_png(data: bytes) -> np.ndarray:
    """Metric depth (float32 metres, NaN where missing) from a 16-bit millimetre PNG."""
    import cv2

    mm = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    depth = mm.astype(np.float32) / 1000.0
    depth[mm == 0] = np.nan
    return depth


def _detections_row(d: Detections) -> dict:
    return {
        "boxes": d.boxes.tolist(),
        "labels": list(d.labels),
        "scores": d.scores.tolist(),
        "attributes": list(d.attributes),
        "attribute_scores": d.attribute_scores.tolist(),
    }


def _detections_from_row(d: dict) -> Detections:
    return Detections(
        np.array(d["boxes"], np.float32).reshape(-1, 4),
        tuple(d["labels"]),
        np.array(d["scores"], np.float32),
        tuple(d["attributes"]),
        np.array(d["attribute_scores"], np.float32),
    )


def scene_arrow(scenes: list[Scene]) -> pa.Table:
    """Arrow table of scenes: one row an image, with bytes, detections and (sim) depth and ground truth."""
    images, objs = [], []
    for s in scenes:
        data = s.read_image_bytes()
        images.append({"bytes": data, "path": f"{s.image_id}.png"})
        o = s.objects
        objs.append(
            None
            if o is None
            else {
                "instance_id": o.instance_ids.tolist(),
                "category": list(o.categories),
                "attribute": list(o.attributes),
                "box": o.boxes.tolist(),
                "center": o.centers.tolist(),
                "extent": o.extents.tolist(),
            }
        )
    schema = features("scenes").arrow_schema
    cols = {
        "image_id": [s.image_id for s in scenes],
        "environment": [s.environment for s in scenes],
        "subset": [s.subset for s in scenes],
        "width": [s.width for s in scenes],
        "height": [s.height for s in scenes],
        "image": images,
        "image_sha256": [hashlib.sha256(i["bytes"]).hexdigest() for i in images],
        "detections": [_detections_row(s.detections) for s in scenes],
        "attribute_detections": [
            None if s.attribute_detections is None else _detections_row(s.attribute_detections)
            for s in scenes
        ],
        "depth_png": [None if s.depth is None else encode_depth_png(s.depth) for s in scenes],
        "instance_png": [
            None if s.instance_map is None else encode_uint16_png(s.instance_map) for s in scenes
        ],
        "camera_pose": [
            None if s.camera_pose is None else s.camera_pose.reshape(-1).tolist() for s in scenes
        ],
        "intrinsics": [
            None if s.intrinsics is None else s.intrinsics.reshape(-1).tolist() for s in scenes
        ],
        "objects": objs,
    }
    return pa.Table.from_pydict(cols, schema=schema)


IMAGE_ROW_GROUP = 100  # rows a row group where rows hold images (as `datasets` writes them)
TEXT_ROW_GROUP = 50_000


# columns whose values repeat: dictionary pages pay off there; on unique ones (uids, instructions,
# images) the writer's attempt only costs (a 580k-row train shard: 0.43 -> 0.30 s, 9.2 -> 8.1 MB)
DICTIONARY_COLUMNS = (
    "image_id",
    "environment",
    "subset",
    "action",
    "preposition",
    "generator",
    "generator_version",
    "template",
)


class ShardWriter:
    """One parquet shard written a row group at a time as rows arrive, so memory is bounded by a
    row group, not by the shard; the same rows give the same bytes however they are chunked."""

    def __init__(self, path: Path, schema: pa.Schema, row_group: int | None = None) -> None:
        self.path = Path(path)
        self.schema = schema
        self.row_group = row_group or (
            IMAGE_ROW_GROUP if "image" in schema.names else TEXT_ROW_GROUP
        )
        self.rows = 0
        self._pending: list[pa.Table] = []
        self._pending_rows = 0
        self._writer: pq.ParquetWriter | None = None

    def write(self, table: pa.Table) -> None:
        self._pending.append(table)
        self._pending_rows += table.num_rows
        while self._pending_rows >= self.row_group:
            self._flush(self.row_group)

    def _open(self) -> pq.ParquetWriter:
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = pq.ParquetWriter(
                self.path,
                self.schema,
                compression="zstd",
                write_statistics=False,
                use_dictionary=[c for c in DICTIONARY_COLUMNS if c in self.schema.names],
            )
        return self._writer

    def _flush(self, n: int) -> None:
        pending = pa.concat_tables(self._pending)
        rest = pending.slice(n)
        self._open().write_table(pending.slice(0, n).combine_chunks(), row_group_size=n)
        self._pending = [rest] if rest.num_rows else []
        self._pending_rows = rest.num_rows
        self.rows += n

    def close(self) -> int:
        """Write what is left; return the shard's row count."""
        if self._pending_rows:
            self._flush(self._pending_rows)
        self._open().close()
        return self.rows


def write_parquet(table: pa.Table, path: Path) -> None:
    """Write one shard; the same table gives the same bytes."""
    writer = ShardWriter(path, table.schema)
    writer.write(table)
    writer.close()


def fingerprint(files: dict[str, dict]) -> str:
    """The dataset's identity: a sha256 over every shard's path and sha256."""
    h = hashlib.sha256()
    for rel in sorted(files):
        h.update(f"{rel}:{files[rel]['sha256']}\n".encode())
    return h.hexdigest()


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


CITATION = """@inproceedings{kim2023gvcci,
  title     = {{GVCCI}: Lifelong Learning of Visual Grounding for Language-Guided Robotic Manipulation},
  author    = {Kim, Junghyun and Kang, Gi-Cheon and Kim, Jaein and Shin, Suyeon and Zhang, Byoung-Tak},
  booktitle = {IEEE/RSJ International Conference on Intelligent Robots and Systems (IROS)},
  year      = {2023}
}"""

CONFIG_DESCRIPTIONS = {
    SCENES: "one row an image: bytes, detections (and, for simulated data, depth, intrinsics, ground truth)",
    "test-h": "human pick instructions on hard ENV1 scenes (many look-alike objects)",
    "test-r": "human pick instructions on random ENV1 scenes",
    "test-e": "human pick and place pairs in ENV2",
    VAL_CONFIG: "held-out train-distribution scenes with annotated instructions, for model selection",
    "train-env1": "generated instructions on the ENV1 training scenes (image_id refers to scenes)",
    "train-env2": "generated instructions on the ENV2 training scenes (image_id refers to scenes)",
}


def size_category(n: int) -> str:
    """The Hub's `size_categories` bucket of `n` rows."""
    for limit, name in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K")):
        if n < limit:
            return name
    return "100K<n<1M" if n < 1_000_000 else "1M<n<10M"


def write_card(
    folder: Path,
    shards: dict[str, dict[str, int]],
    title: str,
    body: str,
    license_id: str = "other",
) -> None:
    """README.md dataset card the Hub accepts: metadata (license, task, language, size), YAML
    `configs:` (one split per config) and `dataset_info` with byte and row counts, then `body`."""
    from datasets import SplitDict, SplitInfo
    from datasets.info import DatasetInfo, DatasetInfosDict
    from huggingface_hub import DatasetCardData

    card = DatasetCardData(
        pretty_name=title,
        license=license_id,
        language=["en"],
        task_categories=["zero-shot-object-detection", "object-detection"],
        tags=[
            "visual-grounding",
            "referring-expression-comprehension",
            "robotics",
            "pick-and-place",
        ],
        size_categories=[size_category(sum(n for c in shards.values() for n in c.values()))],
    )
    infos = {}
    configs = []
    for config, splits in shards.items():
        nbytes = {s: (folder / shard_path(config, s)).stat().st_size for s in splits}
        split_dict = SplitDict(
            {s: SplitInfo(s, num_bytes=nbytes[s], num_examples=n) for s, n in splits.items()}
        )
        infos[config] = DatasetInfo(
            features=features(config_kind(config)),
            config_name=config,
            splits=split_dict,
            download_size=sum(nbytes.values()),
            dataset_size=sum(nbytes.values()),
        )
        entry: dict = {
            "config_name": config,
            "data_files": [{"split": s, "path": f"{config}/{s}-*.parquet"} for s in splits],
        }
        if config == DEFAULT_CONFIG:
            entry["default"] = True
        configs.append(entry)
    DatasetInfosDict(infos).to_dataset_card_data(card)
    card.configs = configs
    described = "\n".join(f"- `{c}`: {CONFIG_DESCRIPTIONS.get(c, 'instructions')}" for c in shards)
    text = (
        f"---\n{card.to_yaml()}\n---\n\n# {title}\n\n{body.rstrip()}\n\n"
        f"## Configs in this folder\n\n{described}\n\n## Citation\n\n```bibtex\n{CITATION}\n```\n"
    )
    (folder / "README.md").write_text(text, encoding="utf-8")


def read_manifest(folder: str | Path) -> dict:
    """The manifest of a built folder; one clear error when it is missing or malformed."""
    from vgpi.errors import VgpiError

    path = Path(folder) / MANIFEST
    if not Path(folder).is_dir():
        raise VgpiError(f"{folder}: no such folder")
    try:
        with open(path, encoding="utf-8") as f:
            manifest = json.load(f)
    except FileNotFoundError:
        raise VgpiError(
            f"{folder}: not a built dataset folder (no {MANIFEST}); run vgpi build"
        ) from None
    except (OSError, ValueError) as exc:
        raise VgpiError(f"{path}: unreadable manifest ({type(exc).__name__})") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("configs"), dict):
        raise VgpiError(f"{path}: malformed manifest (no `configs` mapping)")
    if not isinstance(manifest.get("files", {}), dict):
        raise VgpiError(f"{path}: malformed manifest (`files` is not a mapping)")
    return manifest


def _boxes_from_column(col: pa.ChunkedArray | pa.Array) -> np.ndarray:
    col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    values = col.flatten().to_numpy(zero_copy_only=False).astype(np.float32).reshape(-1, 4)
    if col.null_count:
        out = np.full((len(col), 4), np.nan, np.float32)
        valid = ~np.asarray(col.is_null().to_numpy(zero_copy_only=False))
        # flatten() drops null slots of a FixedSizeList
        if len(values) == len(col):
            out[valid] = values[valid]
        else:
            out[valid] = values
        return out
    return values


def instructions_from_arrow(table: pa.Table) -> InstructionTable:
    """An InstructionTable from a train/test/val shard (images, if embedded, are left out)."""

    def text(name: str) -> np.ndarray:
        return np.asarray(table.column(name).to_pylist(), dtype=object)

    return InstructionTable(
        uid=text("uid"),
        image_id=text("image_id"),
        action=text("action"),
        text=text("instruction"),
        box=_boxes_from_column(table.column("box")),
        reference_box=_boxes_from_column(table.column("reference_box")),
        preposition=text("preposition"),
        generator=text("generator"),
        generator_version=text("generator_version"),
        template=text("template"),
        target_instance=table.column("target_instance").to_numpy(),
        place_region=_boxes_from_column(table.column("place_region")),
    )


def read_instructions(folder: str | Path, config: str) -> InstructionTable:
    """The instructions of one config of a built folder."""
    from vgpi.errors import VgpiError

    known = read_manifest(folder)["configs"]
    if config not in known or config == SCENES:
        names = ", ".join(sorted(c for c in known if c != SCENES))
        raise VgpiError(f"{folder}: no instruction config {config!r}; it has {names}")
    split = split_name(config)
    columns = list(INSTRUCTION_COLUMNS)
    return instructions_from_arrow(
        pq.read_table(Path(folder) / shard_path(config, split), columns=columns)
    )


def scenes_from_arrow(table: pa.Table, with_images: bool = True) -> list[Scene]:
    """Scenes of a `scenes` shard (depth decoded lazily by the caller from `depth_png`)."""
    out = []
    rows = table.to_pylist()
    for r in rows:
        o = r.get("objects")
        objects = (
            None
            if o is None
            else GroundTruthObjects(
                np.array(o["instance_id"], np.int32),
                tuple(o["category"]),
                tuple(o["attribute"]),
                np.array(o["box"], np.float32).reshape(-1, 4),
                np.array(o["center"], np.float32).reshape(-1, 3),
                np.array(o["extent"], np.float32).reshape(-1, 3),
            )
        )
        out.append(
            Scene(
                image_id=r["image_id"],
                environment=r["environment"],
                width=r["width"],
                height=r["height"],
                image=r["image"]["bytes"] if with_images and r.get("image") else None,
                subset=r["subset"],
                detections=_detections_from_row(r["detections"]),
                attribute_detections=None
                if r.get("attribute_detections") is None
                else _detections_from_row(r["attribute_detections"]),
                depth=None if r.get("depth_png") is None else decode_depth_png(r["depth_png"]),
                instance_map=None
                if r.get("instance_png") is None
                else decode_uint16_png(r["instance_png"]),
                intrinsics=None
                if r.get("intrinsics") is None
                else np.array(r["intrinsics"]).reshape(3, 3),
                camera_pose=None
                if r.get("camera_pose") is None
                else np.array(r["camera_pose"]).reshape(4, 4),
                objects=objects,
            )
        )
    return out


def scene_ids(folder: str | Path, subset: str) -> list[str]:
    """The image ids of one subset (`env1-train`, ...) of a built folder, without reading images."""
    folder = Path(folder)
    out: list[str] = []
    for split in read_manifest(folder)["configs"][SCENES]:
        t = pq.read_table(
            folder / shard_path(SCENES, split), columns=["image_id", "subset"]
        ).to_pydict()
        out += [i for i, s in zip(t["image_id"], t["subset"]) if s == subset]
    return sorted(out)


def read_scenes(
    folder: str | Path,
    with_images: bool = True,
    with_depth: bool = True,
    image_ids: Iterable[str] | None = None,
) -> dict[str, Scene]:
    """Scenes of a built folder by image id (all, or only `image_ids`)."""
    import pyarrow.compute as pc

    folder = Path(folder)
    manifest = read_manifest(folder)
    columns = [
        c
        for c in SCENE_COLUMNS
        if (with_images or c != "image") and (with_depth or c not in ("depth_png", "instance_png"))
    ]
    wanted = None if image_ids is None else pa.array(sorted(set(image_ids)), pa.string())
    scenes: dict[str, Scene] = {}
    for split in manifest["configs"][SCENES]:
        table = pq.read_table(folder / shard_path(SCENES, split), columns=columns)
        if wanted is not None:
            table = table.filter(pc.is_in(table.column("image_id"), value_set=wanted))
        for s in scenes_from_arrow(table, with_images):
            scenes[s.image_id] = s
    return scenes
