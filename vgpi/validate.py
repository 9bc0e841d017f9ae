"""`vgpi validate`: check a built folder (or an official source folder) and report every problem."""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from PIL import Image

from vgpi.boxes import box_problems
from vgpi.errors import Problem, VgpiError
from vgpi.formats import hf
from vgpi.source import read_official_source


def validate_path(path: str | Path) -> list[Problem]:
    """Every problem of a built dataset folder, or of an official release folder."""
    path = Path(path)
    if (path / hf.MANIFEST).is_file():
        return validate_folder(path)
    problems: list[Problem] = []
    try:
        read_official_source(path, problems)
    except VgpiError as exc:
        problems.append(getattr(exc, "problem", Problem(str(path), None, str(exc))))
    return problems


def _check_image(data: bytes | None, width: int, height: int) -> str | None:
    if not data:
        return "image bytes are missing"
    try:
        with Image.open(io.BytesIO(data)) as im:
            im.load()
            size = im.size
    except Exception as exc:
        return f"image does not decode ({type(exc).__name__})"
    if size != (width, height):
        return f"image is {size[0]} x {size[1]} but the row says {width} x {height}"
    return None


def validate_folder(folder: str | Path) -> list[Problem]:
    """Schema, checksums, row counts, boxes, images, texts, ids and train/test separation."""
    folder = Path(folder)
    problems: list[Problem] = []
    try:
        manifest = hf.read_manifest(folder)
    except VgpiError as exc:
        return [Problem(str(folder / hf.MANIFEST), None, str(exc))]

    for rel, meta in sorted(manifest.get("files", {}).items()):
        p = folder / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            problems.append(Problem(str(folder / hf.MANIFEST), rel, "a file outside the folder"))
            continue
        if not isinstance(meta, dict) or not {"sha256", "rows"} <= set(meta):
            problems.append(Problem(str(folder / hf.MANIFEST), rel, "needs sha256 and rows"))
            continue
        if not p.is_file():
            problems.append(Problem(str(p), None, "listed in the manifest but missing"))
            continue
        if hf.sha256_file(p) != meta["sha256"]:
            problems.append(
                Problem(str(p), None, "sha256 differs from the manifest (file changed?)")
            )
        try:
            rows = pq.ParquetFile(p).metadata.num_rows
        except Exception as exc:
            problems.append(Problem(str(p), None, f"not a readable parquet file ({exc})"))
            continue
        if rows != meta["rows"]:
            problems.append(Problem(str(p), None, f"{rows} rows, the manifest says {meta['rows']}"))
    problems += _check_card(folder, manifest)
    if problems:
        return problems  # content checks on changed files would only repeat the same news

    scene_sizes: dict[str, tuple[int, int]] = {}
    train_hashes: dict[str, str] = {}
    test_hashes: dict[str, str] = {}
    for config, splits in manifest["configs"].items():
        kind = hf.config_kind(config)
        expected = list(hf.features(kind))
        for split in splits:
            p = folder / hf.shard_path(config, split)
            fname = str(p)
            names = pq.ParquetFile(p).schema_arrow.names
            if names != expected:
                missing = sorted(set(expected) - set(names))
                extra = sorted(set(names) - set(expected))
                problems.append(
                    Problem(fname, None, f"schema differs: missing {missing}, unexpected {extra}")
                )
                continue
            if kind == "scenes":
                problems += _check_scenes(p, scene_sizes, train_hashes, test_hashes)
            else:
                problems += _check_instructions(p, config, kind, scene_sizes)
    for sha in sorted(set(train_hashes) & set(test_hashes)):
        problems.append(
            Problem(
                str(folder / hf.SCENES),
                test_hashes[sha],
                f"test image is also in a train split as {train_hashes[sha]} (same content)",
            )
        )
    return problems


def _check_card(folder: Path, manifest: dict) -> list[Problem]:
    """The card's configs and features against the shards `load_dataset` will read with them,
    and the manifest's fingerprint against its file list."""
    import fnmatch

    from datasets.info import DatasetInfosDict
    from huggingface_hub import DatasetCard

    readme = folder / "README.md"
    if not readme.is_file():
        return [Problem(str(readme), None, "missing: load_dataset needs the card's configs")]
    try:
        card = DatasetCard.load(readme)
        infos = DatasetInfosDict.from_dataset_card_data(card.data)
    except Exception as exc:
        return [Problem(str(readme), None, f"the card does not parse ({type(exc).__name__})")]
    problems: list[Problem] = []
    configs = {c["config_name"]: c for c in card.data.get("configs") or []}
    if sorted(configs) != sorted(manifest.get("configs", {})):
        problems.append(
            Problem(
                str(readme),
                None,
                f"card configs {sorted(configs)} differ from the manifest's {sorted(manifest.get('configs', {}))}",
            )
        )
    listed = set(manifest.get("files", {}))
    on_disk = sorted(
        str(p.relative_to(folder)).replace("\\", "/") for p in folder.rglob("*") if p.is_file()
    )
    for name, entry in configs.items():
        for data_file in entry.get("data_files", []):
            for rel in fnmatch.filter(on_disk, data_file["path"]):
                if rel not in listed:
                    problems.append(
                        Problem(
                            str(folder / rel),
                            None,
                            f"not in the manifest, but load_dataset would read it as config {name!r}",
                        )
                    )
        info = infos.get(name)
        if info is None or info.features is None:
            problems.append(Problem(str(readme), f"config {name}", "no features in dataset_info"))
            continue
        expected = info.features.arrow_schema.remove_metadata()
        for split in manifest.get("configs", {}).get(name, {}):
            p = folder / hf.shard_path(name, split)
            if not p.is_file():
                continue
            try:
                actual = pq.ParquetFile(p).schema_arrow.remove_metadata()
            except Exception:
                continue  # reported with the manifest's checks
            if not actual.equals(expected):
                problems.append(
                    Problem(
                        str(p),
                        None,
                        f"schema differs from the card's features for config {name!r} "
                        f"(columns {actual.names} vs {expected.names})",
                    )
                )
    if "card_sha256" in manifest and hf.sha256_file(readme) != manifest["card_sha256"]:
        problems.append(
            Problem(str(readme), None, "sha256 differs from the manifest (card changed?)")
        )
    files = manifest.get("files", {})
    if manifest.get("fingerprint") != hf.fingerprint(files):
        problems.append(
            Problem(str(folder / hf.MANIFEST), None, "fingerprint does not match its file list")
        )
    return problems


def _check_scenes(
    path: Path,
    sizes: dict[str, tuple[int, int]],
    train_hashes: dict[str, str],
    test_hashes: dict[str, str],
) -> list[Problem]:
    from concurrent.futures import ThreadPoolExecutor

    problems: list[Problem] = []
    columns = ["image_id", "subset", "width", "height", "image", "image_sha256", "detections"]
    i = -1
    # decoding and hashing release the GIL: two images at a time
    with ThreadPoolExecutor(2) as pool:
        for batch in pq.ParquetFile(path).iter_batches(hf.IMAGE_ROW_GROUP, columns=columns):
            ids = batch.column("image_id").to_pylist()
            subsets = batch.column("subset").to_pylist()
            widths = batch.column("width").to_pylist()
            heights = batch.column("height").to_pylist()
            images = batch.column("image").field("bytes").to_pylist()
            shas = batch.column("image_sha256").to_pylist()
            checks = list(pool.map(_check_and_hash, images, widths, heights))
            bad_boxes = _rows_with_nonfinite_boxes(batch.column("detections"))
            for k, image_id in enumerate(ids):
                i += 1
                rec = f"row {i} ({image_id})"
                if image_id in sizes:
                    problems.append(Problem(str(path), rec, "duplicate image id"))
                    continue
                sizes[image_id] = (widths[k], heights[k])
                msg, sha = checks[k]
                if msg:
                    problems.append(Problem(str(path), rec, msg))
                    continue
                if sha != shas[k]:
                    problems.append(
                        Problem(str(path), rec, "image_sha256 does not match the image bytes")
                    )
                (train_hashes if "train" in subsets[k] else test_hashes).setdefault(sha, image_id)
                if bad_boxes[k]:
                    problems.append(Problem(str(path), rec, "a detection box is not finite"))
    return problems


def _check_and_hash(data: bytes | None, width: int, height: int) -> tuple[str | None, str]:
    msg = _check_image(data, width, height)
    return msg, "" if msg else hashlib.sha256(data).hexdigest()  # type: ignore[arg-type]


def _rows_with_nonfinite_boxes(detections) -> np.ndarray:
    """Per scene row: does any of its detection boxes hold a NaN or an infinity?"""
    boxes = detections.field("boxes")  # list<fixed_size_list<float, 4>> per row
    n = len(boxes)
    flat = boxes.flatten().flatten().to_numpy(zero_copy_only=False).reshape(-1, 4)
    per_box = ~np.isfinite(flat).all(1)
    starts = np.frombuffer(boxes.offsets.buffers()[1], np.int32)[boxes.offset :][: n + 1]
    starts = starts - starts[0]
    counts = np.add.reduceat(np.r_[per_box, False].astype(np.int64), starts[:-1]) if n else []
    return (np.asarray(counts) > 0) & (np.diff(starts) > 0)


def _check_instructions(
    path: Path, config: str, kind: str, sizes: dict[str, tuple[int, int]]
) -> list[Problem]:
    """Every row of an instruction shard, a batch at a time (memory: a batch, not the shard)."""
    from collections import Counter

    import pyarrow as pa

    fname = str(path)
    shard = pq.ParquetFile(path)
    step = hf.IMAGE_ROW_GROUP if kind == "test" else hf.TEXT_ROW_GROUP
    uid_counts: Counter[str] = Counter()
    problems: list[Problem] = []
    checked: dict[str, str | None] = {}  # test images by content: each is decoded once
    offset = 0
    for batch in shard.iter_batches(step):
        table = pa.Table.from_batches([batch])
        instr = hf.instructions_from_arrow(table)
        uid_counts.update(instr.uid.astype(str).tolist())
        problems += _check_rows(fname, instr, table, kind, sizes, offset, checked)
        offset += len(instr)
    duplicates = [
        Problem(fname, f"uid {u}", f"unique id appears {c} times")
        for u, c in sorted(uid_counts.items())
        if c > 1
    ]
    return duplicates + problems


def _check_rows(
    fname: str,
    instr,
    table,
    kind: str,
    sizes: dict[str, tuple[int, int]],
    offset: int,
    checked: dict[str, str | None],
) -> list[Problem]:
    problems: list[Problem] = []
    uids = instr.uid

    def at(i: int) -> str:
        return f"row {offset + i} (uid {uids[i]})"

    for i in np.flatnonzero([not str(t).strip() for t in instr.text]):
        problems.append(Problem(fname, at(i), "instruction is empty"))
    if kind == "test":
        w = np.asarray(table.column("width").to_numpy(), np.float64)
        h = np.asarray(table.column("height").to_numpy(), np.float64)
        images = table.column("image").combine_chunks().field("bytes").to_pylist()
        for i, data in enumerate(images):
            key = hashlib.sha256(data or b"").hexdigest() + f":{w[i]}x{h[i]}"
            if key not in checked:
                checked[key] = _check_image(data, int(w[i]), int(h[i]))
            if checked[key]:
                problems.append(Problem(fname, at(i), checked[key]))  # type: ignore[arg-type]
    else:
        known = np.array([image_id in sizes for image_id in instr.image_id])
        for i in np.flatnonzero(~known):
            problems.append(
                Problem(fname, at(i), f"image id {instr.image_id[i]} is not in the scenes config")
            )
        wh = np.array([sizes.get(k, (np.inf, np.inf)) for k in instr.image_id], np.float64).reshape(
            -1, 2
        )
        w, h = wh[:, 0], wh[:, 1]
    for i, msg in box_problems(instr.box, w, h):
        problems.append(Problem(fname, at(i), msg))
    ref_ok = ~np.isnan(instr.reference_box).any(1)
    for i, msg in box_problems(instr.reference_box[ref_ok], w[ref_ok], h[ref_ok]):
        problems.append(Problem(fname, at(int(np.flatnonzero(ref_ok)[i])), f"reference {msg}"))
    return problems
