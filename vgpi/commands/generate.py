"""`vgpi generate --detections FOLDER`: one official detection file per shard (a robot's day, a
camera), each generated on the engine's workers, the tables joined in the files' name order."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vgpi.errors import VgpiError
from vgpi.model import InstructionTable

ATTR_SUFFIX = "_attr_detection_results.pth"
DET_SUFFIX = "_detection_results.pth"


def detection_files(folder: Path) -> list[Path]:
    """The folder's detection files (.pth), without the attribute files beside them."""
    files = sorted(
        p for p in folder.iterdir() if p.suffix == ".pth" and not p.name.endswith(ATTR_SUFFIX)
    )
    if not files:
        raise VgpiError(f"{folder}: no detection files (.pth)")
    return files


def attribute_file_of(det: Path, folder: Path | None) -> Path | None:
    """`X_attr_detection_results.pth` for `X_detection_results.pth`, when the folder has it."""
    if folder is None:
        return None
    stem = det.name[: -len(DET_SUFFIX)] if det.name.endswith(DET_SUFFIX) else det.stem
    cand = folder / f"{stem}{ATTR_SUFFIX}"
    return cand if cand.is_file() else None


def generate_file(job: tuple) -> InstructionTable:
    """One shard: read its detections (and attributes), generate, image ids prefixed by the file."""
    from dataclasses import replace

    from vgpi.formats.official import read_attribute_vocab, read_detections
    from vgpi.generators.preprocess import SceneInput
    from vgpi.generators.registry import get_generator

    method, det, attr, vocab, (w, h), prefix, options = job
    dets = read_detections(det)
    attrs = read_detections(attr, read_attribute_vocab(vocab)) if attr is not None else {}
    inputs = [SceneInput(k, w, h, d, attrs.get(k)) for k, d in sorted(dets.items())]
    table = get_generator(method).generate(inputs, **options)
    if prefix:
        ids = np.asarray([f"{prefix}/{i}" for i in table.image_id.tolist()], dtype=object)
        table = replace(table, image_id=ids)
    return table


def generate_folder(
    method: str,
    folder: Path,
    size: tuple[int, int],
    attributes: Path | None = None,
    vocab: Path | None = None,
    engine=None,
    options: dict | None = None,
    check=None,
) -> InstructionTable:
    """Every detection file of `folder` on the engine; image ids become `FILE_STEM/IMAGE`."""
    from dataclasses import replace

    from vgpi.engine import Engine, map_ordered

    files = detection_files(folder)
    if check is not None:
        from vgpi.formats.official import read_detections

        for f in files:
            check(read_detections(f), f)
    jobs = [
        (method, f, attribute_file_of(f, attributes), vocab, size, f.stem, options or {})
        for f in files
    ]
    tables = map_ordered(generate_file, jobs, engine or Engine(), desc="generate", unit="file")
    table = InstructionTable.concat(tables)
    return replace(table, uid=np.arange(len(table), dtype=np.int64))
