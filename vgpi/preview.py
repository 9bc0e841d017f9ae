"""`vgpi preview`: a contact sheet of scenes with their boxes and instructions, as a PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vgpi.errors import VgpiError
from vgpi.formats import hf

PALETTE = [
    (230, 25, 75),
    (60, 180, 75),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
]


def _decode(data: bytes) -> np.ndarray:
    import cv2

    return cv2.cvtColor(
        cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )


def _panel(img: np.ndarray, boxes: list[tuple[np.ndarray, str]], scale: int = 2) -> np.ndarray:
    """The image enlarged, each box drawn in its own colour, its caption in the same colour below."""
    import cv2

    big = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    lines = []
    for k, (box, caption) in enumerate(boxes):
        colour = PALETTE[k % len(PALETTE)]
        if np.isfinite(box).all():
            x1, y1, x2, y2 = (np.asarray(box) * scale).round().astype(int)
            cv2.rectangle(big, (x1, y1), (x2, y2), colour, 2)
        if caption:
            lines.append((caption, colour))
    pad = np.full((18 * max(len(lines), 1) + 6, big.shape[1], 3), 255, np.uint8)
    for k, (text, colour) in enumerate(lines):
        cv2.putText(
            pad, text[:90], (4, 16 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA
        )
    return np.concatenate([big, pad], 0)


def contact_sheet(
    folder: str | Path, config: str, n: int = 8, columns: int = 2, per_image: int = 4
) -> np.ndarray:
    """An RGB grid of the first `n` images of `config` (a scenes split name or an instruction config)."""
    folder = Path(folder)
    manifest = hf.read_manifest(folder)
    scenes = hf.read_scenes(folder, with_images=True, with_depth=False)
    panels = []
    if config in manifest["configs"].get(hf.SCENES, {}) or config.startswith(("env1", "env2")):
        chosen = [s for s in scenes.values() if s.environment == config or s.subset == config][:n]
        for s in chosen:
            items = [(b, "") for b in s.objects.boxes] if s.objects is not None else []
            items += [
                (b, f"det: {lab} {sc:.2f}")
                for b, lab, sc in zip(
                    s.detections.boxes[:3], s.detections.labels, s.detections.scores
                )
            ]
            panels.append(_panel(_decode(s.read_image_bytes()), items))
    elif config in manifest["configs"]:
        table = hf.read_instructions(folder, config)
        for image_id in list(dict.fromkeys(table.image_id.tolist()))[:n]:
            rows = np.flatnonzero(table.image_id == image_id)[:per_image]
            items = [(table.box[i], f"{table.action[i]}: {table.text[i]}") for i in rows]
            panels.append(_panel(_decode(scenes[image_id].read_image_bytes()), items))
    else:
        raise VgpiError(
            f"{folder}: no config or scenes split named {config!r}; have {sorted(manifest['configs'])}"
        )
    if not panels:
        raise VgpiError(f"{folder}: {config!r} holds no images")
    height = max(p.shape[0] for p in panels)
    panels = [
        np.pad(p, ((0, height - p.shape[0]), (0, 0), (0, 0)), constant_values=255) for p in panels
    ]
    while len(panels) % columns:
        panels.append(np.full_like(panels[0], 255))
    rows = [np.concatenate(panels[i : i + columns], 1) for i in range(0, len(panels), columns)]
    return np.concatenate(rows, 0)


def write_png(rgb: np.ndarray, path: str | Path) -> Path:
    """Write an RGB array as PNG atomically."""
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise VgpiError(f"{path}: PNG encoding failed")
    from vgpi.atomic import write_bytes

    return write_bytes(path, buf.tobytes())
