"""`vgpi replay`: the offline pick-and-place study on a built folder, with Table III and figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vgpi import __version__
from vgpi.commands.evaluate import load_splits
from vgpi.robot_eval.replay import EpisodeResult, ReplayConfig, rates, replay

SCHEMA = "vgpi.replay/1"


def _load(spec: str, seed: int):
    from vgpi.model_loading import load_model

    return load_model(spec, seed)


def run_replay(
    pairs: list[tuple[str, str]],
    data: str | Path,
    split: str = "test-e",
    out: str | Path | None = None,
    config: ReplayConfig | None = None,
    zero_shot: str = "largest-box",
) -> dict:
    """Replay the zero-shot pair (`zero_shot` + rule) and each (pick, place) pair; write
    results.json (Table III rows, every episode of the last pair) and its failure PNGs."""
    config = config or ReplayConfig()
    tables, scenes, dataset = load_splits(data, [split], with_depth=True)
    table = tables[split]
    todo = [(zero_shot, "rule", True)] + [
        (p, q, False) for p, q in pairs if (p, q) != (zero_shot, "rule")
    ]
    rows, last = [], []
    for pick_spec, place_spec, is_zero in todo:
        pick_model, pick_meta = _load(pick_spec, config.seed)
        place_model, place_meta = (
            (None, {"label": "rule"}) if place_spec == "rule" else _load(place_spec, config.seed)
        )
        last = replay(pick_model, place_model, table, scenes, config)
        rows.append(
            {
                "pick_model": pick_meta.get("label", pick_meta["name"]),
                "place_model": place_meta.get("label", place_meta.get("name")),
                "pick_model_sha256": pick_meta.get("sha256"),
                "place_model_sha256": place_meta.get("sha256"),
                "zero_shot": is_zero,
                **rates(last),
            }
        )
    summary = {
        "schema": SCHEMA,
        "vgpi_version": __version__,
        "dataset": dataset,
        "split": split,
        "config": {
            k: (v if not isinstance(v, dict) else {kk: list(vv) for kk, vv in v.items()})
            for k, v in config.__dict__.items()
        },
        "rows": rows,
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        summary["failure_figures"] = [str(p) for p in failure_figures(last, scenes, out)]
        if config.engine == "mujoco":
            from vgpi.robot_eval.physics_view import physics_figures

            summary["physics_figures"] = [str(p) for p in physics_figures(last, scenes, out)]
        summary["episodes"] = [_episode_dict(r) for r in last]
        from vgpi.atomic import write_text

        write_text(out / "results.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _episode_dict(r: EpisodeResult) -> dict:
    def arr(x):
        return None if x is None else [round(float(v), 4) for v in x]

    return {
        "uid": r.uid,
        "image_id": r.image_id,
        "pick_box": arr(r.pick_box),
        "place_box": arr(r.place_box),
        "pick_point": arr(r.pick_point),
        "place_point": arr(r.place_point),
        "pick_inference": r.pick_inference,
        "pick_manipulation": r.pick_manipulation,
        "place_inference": r.place_inference,
        "place": r.place,
        "reason": r.reason,
        "physics": r.physics,
    }


def failure_figures(results: list[EpisodeResult], scenes: dict, out: Path) -> list[Path]:
    """One PNG per failure kind: the first such episode's image, its boxes and projected points."""
    import cv2

    from vgpi.models.get import decode_rgb
    from vgpi.preview import write_png

    written = []
    seen: set[str] = set()
    for r in results:
        if not r.reason or r.reason in seen:
            continue
        seen.add(r.reason)
        scene = scenes[r.image_id]
        img = cv2.resize(
            decode_rgb(scene.read_image_bytes()), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST
        ).copy()
        for box, colour in ((r.pick_box, (230, 25, 75)), (r.place_box, (0, 130, 200))):
            if np.isfinite(box).all():
                x1, y1, x2, y2 = (np.asarray(box) * 2).astype(int)
                cv2.rectangle(img, (x1, y1), (x2, y2), colour, 2)
        for point, colour in ((r.pick_point, (230, 25, 75)), (r.place_point, (0, 130, 200))):
            if point is not None:
                pc = np.linalg.inv(scene.camera_pose) @ np.r_[point, 1.0]
                u, v = (
                    scene.intrinsics[0, 0] * pc[0] / pc[2] + scene.intrinsics[0, 2],
                    scene.intrinsics[1, 1] * pc[1] / pc[2] + scene.intrinsics[1, 2],
                )
                cv2.drawMarker(
                    img, (int(2 * u + 1), int(2 * v + 1)), colour, cv2.MARKER_CROSS, 14, 2
                )
        cv2.putText(
            img,
            r.reason[:60],
            (6, 20),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.55,
            (255, 255, 255),
            2,
            cv2.LINE_AA,
        )
        name = "failure_" + "".join(c if c.isalnum() else "-" for c in r.reason)[:50] + ".png"
        written.append(write_png(img, out / name))
    return written
