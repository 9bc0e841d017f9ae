"""Readers for the files of the official VGPI release (layout in DESIGN.md).

Every reader either raises a FormatError at the first bad record or, given a `problems` list,
records every bad record there and skips it, so `vgpi validate` can report all problems at once.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from vgpi.boxes import box_problems
from vgpi.errors import Problem, raise_or_collect
from vgpi.formats.pth import load_pth
from vgpi.model import Detections, InstructionTable, Scene

PLACE_VERBS = ("place", "put", "move", "drop", "set", "release", "leave", "bring it", "position")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def infer_action(text: str) -> str:
    """`place` for an instruction that starts with a placing verb, else `pick` (the release has no action column)."""
    first = text.strip().lower()
    return "place" if first.startswith(PLACE_VERBS) else "pick"


@dataclass(frozen=True)
class DecodedImage:
    data: bytes
    width: int
    height: int
    sha256: str


IMAGE_FORMATS = ("PNG", "JPEG")  # what the release uses; Pillow is never asked to try others
IMAGE_ERRORS = (
    UnidentifiedImageError,
    OSError,
    SyntaxError,
    ValueError,
    Image.DecompressionBombError,
)


def decode_image(data: bytes) -> DecodedImage:
    """Decode a PNG or JPEG fully (so truncation is caught); raise ValueError if it is not one."""
    try:
        with Image.open(io.BytesIO(data), formats=IMAGE_FORMATS) as im:
            im.load()
            width, height = im.size
    except Image.DecompressionBombError:
        raise ValueError("image is too large (a decompression bomb?)") from None
    except IMAGE_ERRORS as exc:
        raise ValueError(f"not a decodable PNG or JPEG ({type(exc).__name__})") from None
    return DecodedImage(data, width, height, hashlib.sha256(data).hexdigest())


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG or JPEG header, without decoding the pixels."""
    with open_regular(path) as f, Image.open(f, formats=IMAGE_FORMATS) as im:
        w, h = im.size
    if w * h > (Image.MAX_IMAGE_PIXELS or 1 << 62):
        raise Image.DecompressionBombError(f"{w} x {h} pixels")
    return w, h


def open_regular(path: Path):
    """Open a regular file for reading; a folder, FIFO or device is refused (a FIFO would hang)."""
    import os
    import stat

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise OSError(f"cannot read ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise IsADirectoryError(f"{path} is not a regular file") from None
    return open(path, "rb")


def safe_child(folder: Path, name: str) -> Path | None:
    """`folder / name` when `name` is a plain relative file name that stays inside `folder`
    (symbolic links included); None for NUL bytes, absolute paths, `..` or links that leave."""
    if not name or "\x00" in name or Path(name).is_absolute() or ".." in Path(name).parts:
        return None
    path = folder / name
    try:
        if not path.resolve().is_relative_to(folder.resolve()):
            return None
    except (OSError, ValueError, RuntimeError):
        return None
    return path


def _parse_box(text: str) -> np.ndarray:
    parts = text.split(",")
    if len(parts) != 4:
        raise ValueError(f"box {text!r} needs 4 comma-separated numbers, got {len(parts)}")
    try:
        return np.array([float(p) for p in parts], np.float32)
    except ValueError:
        raise ValueError(f"box {text!r} is not 4 numbers") from None


def read_refexp_tsv(
    path: str | Path,
    subset: str,
    environment: str = "env1",
    problems: list[Problem] | None = None,
) -> tuple[InstructionTable, list[Scene]]:
    """Read Test-H.tsv / Test-R.tsv: uid, image id, instruction, `x1,y1,x2,y2`, base64 image a line."""
    path = Path(path)
    fname = str(path)
    rows: dict[str, list] = {k: [] for k in ("uid", "image_id", "text", "box")}
    scenes: dict[str, Scene] = {}
    decoded: dict[str, DecodedImage] = {}
    seen: set[str] = set()
    with open_regular(path) as f:
        for lineno, raw in enumerate(f, 1):
            try:
                line = raw.decode("utf-8").rstrip("\r\n")
            except UnicodeDecodeError as exc:
                raise_or_collect(
                    Problem(fname, f"line {lineno}", f"not UTF-8 text (byte {exc.start})"),
                    problems,
                )
                continue
            if not line.strip():
                continue
            cols = line.split("\t")
            if len(cols) != 5:
                raise_or_collect(
                    Problem(
                        fname,
                        f"line {lineno}",
                        f"expected 5 tab-separated columns, got {len(cols)}",
                    ),
                    problems,
                )
                continue
            uid, image_key, text, box_text, b64 = cols
            try:
                box = _parse_box(box_text)
            except ValueError as exc:
                raise_or_collect(Problem(fname, f"line {lineno}", str(exc)), problems)
                continue
            if not text.strip():
                raise_or_collect(Problem(fname, f"line {lineno}", "instruction is empty"), problems)
                continue
            if uid in seen:
                raise_or_collect(
                    Problem(fname, f"line {lineno}", f"duplicate unique id {uid!r}"), problems
                )
                continue
            image_id = f"{subset}/{image_key}"
            image = decoded.get(b64)
            if image is None:
                try:
                    raw = base64.b64decode(b64, validate=True)
                except (binascii.Error, ValueError):
                    raise_or_collect(
                        Problem(fname, f"line {lineno}", "image column is not valid base64"),
                        problems,
                    )
                    continue
                try:
                    image = decode_image(raw)
                except ValueError as exc:
                    raise_or_collect(Problem(fname, f"line {lineno}", f"image: {exc}"), problems)
                    continue
                decoded[b64] = image
            if image_id in scenes and scenes[image_id].image != image.data:
                raise_or_collect(
                    Problem(
                        fname,
                        f"line {lineno}",
                        f"image id {image_key!r} appears with two different images",
                    ),
                    problems,
                )
                continue
            for _, msg in box_problems(box[None], image.width, image.height):
                raise_or_collect(Problem(fname, f"line {lineno}", msg), problems)
                break
            else:
                seen.add(uid)
                rows["uid"].append(f"{subset}/{uid}")
                rows["image_id"].append(image_id)
                rows["text"].append(text)
                rows["box"].append(box)
                scenes.setdefault(
                    image_id,
                    Scene(
                        image_id,
                        environment,
                        image.width,
                        image.height,
                        image=image.data,
                        subset=subset,
                    ),
                )
    table = InstructionTable.from_columns(
        uid=rows["uid"],
        image_id=rows["image_id"],
        action=["pick"] * len(rows["uid"]),
        text=rows["text"],
        box=np.array(rows["box"], np.float32).reshape(-1, 4),
    )
    return table, sorted(scenes.values(), key=lambda s: s.image_id)


def _list_records(obj: object, fname: str) -> list:
    if not isinstance(obj, list):
        raise_or_collect(
            Problem(fname, None, f"expected a list of records, got {type(obj).__name__}"), None
        )
    return obj  # type: ignore[return-value]


def read_sample_list(
    path: str | Path,
    image_dir: str | Path,
    subset: str,
    environment: str,
    generator: str = "human",
    problems: list[Problem] | None = None,
) -> tuple[InstructionTable, list[Scene]]:
    """Read Test-E.pth or ENVx_generated_samples.pth: `[file_name, '', [x1,y1,x2,y2], instruction, '']` records.

    The images are looked up in `image_dir` (file names may carry a trailing newline, as in the release).
    """
    path, image_dir = Path(path), Path(image_dir)
    fname = str(path)
    records = _list_records(load_pth(path), fname)
    sizes: dict[str, tuple[int, int] | None] = {}
    undecodable: set[str] = set()
    inside: dict[str, bool] = {}  # file name -> stays in image_dir (resolved once: 250k records)
    keep: list[int] = []
    files: list[str] = []
    boxes = np.full((len(records), 4), np.nan, np.float32)
    texts: list[str] = []
    for i, rec in enumerate(records):
        if not (isinstance(rec, (list, tuple)) and len(rec) == 5):
            raise_or_collect(
                Problem(fname, i, "expected [file_name, '', [x1, y1, x2, y2], instruction, '']"),
                problems,
            )
            continue
        file_name, _, box, text, _ = rec
        if not isinstance(file_name, str) or not isinstance(text, str):
            raise_or_collect(
                Problem(fname, i, "file name and instruction must be strings"), problems
            )
            continue
        file_name = file_name.strip()
        if file_name not in inside:
            inside[file_name] = safe_child(image_dir, file_name) is not None
        if not inside[file_name]:
            raise_or_collect(
                Problem(
                    fname,
                    i,
                    f"file name {short_repr(file_name)} leaves {image_dir.name}/ "
                    "(absolute, '..', a NUL byte or a link outside); refused",
                ),
                problems,
            )
            continue
        try:
            b = np.asarray(box, np.float32).reshape(4)
        except (ValueError, TypeError, OverflowError, RecursionError):
            raise_or_collect(Problem(fname, i, f"box {short_repr(box)} is not 4 numbers"), problems)
            continue
        if not text.strip():
            raise_or_collect(Problem(fname, i, "instruction is empty"), problems)
            continue
        if file_name not in sizes:
            img = image_dir / file_name
            try:
                sizes[file_name] = image_size(img)
            except FileNotFoundError:
                sizes[file_name] = None
            except IMAGE_ERRORS as exc:
                raise_or_collect(Problem(str(img), None, _image_problem(exc)), problems)
                sizes[file_name] = None
                undecodable.add(file_name)
                continue
        if file_name in undecodable:
            continue  # reported once, for the image file
        if sizes[file_name] is None:
            raise_or_collect(
                Problem(fname, i, f"image file {image_dir / file_name} is missing"), problems
            )
            continue
        boxes[i] = b
        keep.append(i)
        files.append(file_name)
        texts.append(text)
    keep_arr = np.array(keep, dtype=np.int64)
    boxes = boxes[keep_arr]
    wh = np.array([sizes[f] for f in files], np.float64).reshape(-1, 2)
    bad = box_problems(boxes, wh[:, 0], wh[:, 1])
    for j, msg in bad:
        raise_or_collect(Problem(fname, int(keep_arr[j]), msg), problems)
    ok = np.ones(len(keep_arr), bool)
    ok[[j for j, _ in bad]] = False
    stems = [f"{subset}/{Path(f).stem}" for f in files]
    table = InstructionTable.from_columns(
        uid=[f"{subset}/{int(i)}" for i in keep_arr],
        image_id=stems,
        action=[infer_action(t) for t in texts],
        text=texts,
        box=boxes,
        generator=generator,
    ).select(ok)
    scenes = [
        Scene(
            f"{subset}/{Path(f).stem}",
            environment,
            *sizes[f],
            image_path=str(image_dir / f),
            subset=subset,
        )  # type: ignore[misc]
        for f in sorted({f for f, o in zip(files, ok) if o})
    ]
    return table, scenes


def read_detections(
    path: str | Path,
    attribute_vocab: list[str] | None = None,
    problems: list[Problem] | None = None,
) -> dict[str, Detections]:
    """Read a detection `.pth`: `file_name -> [[class, [x1, y1, x2, y2, conf]] (, attribute scores)], ...]`.

    The attribute variant adds a score vector over the 400 Visual Genome attributes to each
    object; the best attribute and its score are kept (naming it needs `attribute_vocab`).
    """
    path = Path(path)
    fname = str(path)
    obj = load_pth(path)
    if not isinstance(obj, dict):
        raise_or_collect(
            Problem(
                fname, None, f"expected a dict file_name -> detections, got {type(obj).__name__}"
            ),
            None,
        )
    out: dict[str, Detections] = {}
    for file_name, dets in obj.items():
        key = short_repr(file_name, 80) if not isinstance(file_name, str) else file_name.strip()
        try:
            if not key.isascii():
                try:
                    key.encode("utf-8")
                except UnicodeEncodeError:
                    key = short_repr(key, 80)
                    raise ValueError("the file name is not valid Unicode text") from None
            if not isinstance(dets, list):
                raise TypeError(f"expected a list of detections, got {type(dets).__name__}")
            out[key] = parse_detections(dets, attribute_vocab)
        except (ValueError, TypeError, IndexError, KeyError, OverflowError, RecursionError) as exc:
            msg = str(exc) if type(exc) in (ValueError, TypeError) else type(exc).__name__
            raise_or_collect(
                Problem(
                    fname,
                    key,
                    f"bad detection list: {msg[:200]} (each is [class, [x1, y1, x2, y2, conf]])",
                ),
                problems,
            )
    return out


def short_repr(value: object, limit: int = 60) -> str:
    """A repr for an error line: never longer than `limit`, never recursing without bound."""
    try:
        text = repr(value)
    except (RecursionError, ValueError):
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _image_problem(exc: BaseException) -> str:
    if isinstance(exc, Image.DecompressionBombError):
        return "image is too large (a decompression bomb?); refused"
    if isinstance(exc, IsADirectoryError):
        return "not a regular file; refused"
    return "not a decodable PNG or JPEG"


def parse_detections(dets: list, attribute_vocab: list[str] | None) -> Detections:
    """One image's official detection rows (with attribute scores: the attribute variant)."""
    if not dets:
        return Detections.empty()
    if not all(isinstance(d, (list, tuple)) and len(d) >= 2 for d in dets):
        raise ValueError("a detection is not a list")
    if not all(isinstance(d[0], str) for d in dets):
        raise ValueError("a class name is not a string")
    labels = [d[0] for d in dets]
    if not "".join(labels).isascii():
        try:  # a lone surrogate survives unpickling but no writer can store it
            "".join(labels).encode("utf-8")
        except UnicodeEncodeError:
            raise ValueError("a class name is not valid Unicode text") from None
    with np.errstate(over="ignore", invalid="ignore"):  # too large for float32: caught below
        arr = np.array([d[1][:5] for d in dets], np.float32)
    if arr.ndim != 2 or arr.shape[1] != 5:
        raise ValueError("each detection needs [class, [x1, y1, x2, y2, conf]]")
    if not np.isfinite(arr).all():
        raise ValueError("a box or score is not finite")
    attrs: tuple[str, ...] = ()
    ascores = np.zeros(0, np.float32)
    if len(dets[0]) >= 3:
        if attribute_vocab is None:
            raise ValueError(
                "attribute scores found: pass the attribute vocabulary (attributes_vocab.txt)"
            )
        rows = [np.asarray(d[2], np.float32).reshape(-1) for d in dets]
        sizes = {len(r) for r in rows}
        if sizes != {len(attribute_vocab)}:
            bad = min(sizes - {len(attribute_vocab)})
            raise ValueError(f"{bad} attribute scores for a vocabulary of {len(attribute_vocab)}")
        scores = np.stack(rows)
        best = scores.argmax(1)
        attrs = tuple(attribute_vocab[b] for b in best.tolist())
        ascores = scores[np.arange(len(best)), best]
    return Detections(arr[:, :4], labels, arr[:, 4], attrs, ascores)


def read_attribute_vocab(path: str | Path) -> list[str]:
    """The attribute names of a Visual Genome vocabulary file (first synonym of each line)."""
    with open(path, encoding="utf-8") as f:
        return [line.split(",")[0].strip().lower() for line in f if line.strip()]


def read_image_folder(
    folder: str | Path, subset: str, environment: str, problems: list[Problem] | None = None
) -> list[Scene]:
    """Scenes for every image in a train folder (ENV1_train/, ENV2_train/), sizes from the headers."""
    folder = Path(folder)
    scenes = []
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() in IMAGE_SUFFIXES:
            if safe_child(folder, p.name) is None:
                raise_or_collect(
                    Problem(str(p), None, "a link that leaves the folder; refused"), problems
                )
                continue
            try:
                w, h = image_size(p)
            except IMAGE_ERRORS as exc:
                raise_or_collect(Problem(str(p), None, _image_problem(exc)), problems)
                continue
            scenes.append(
                Scene(f"{subset}/{p.stem}", environment, w, h, image_path=str(p), subset=subset)
            )
    return scenes
