"""`vgpi info`: rows per config and split, objects per image, instruction lengths, box areas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from vgpi.boxes import box_area
from vgpi.formats import hf


def _stats(values: np.ndarray) -> dict[str, float]:
    values = np.asarray(values, np.float64)
    if values.size == 0:
        return {"n": 0}
    return {
        "n": int(values.size),
        "mean": round(float(values.mean()), 3),
        "min": round(float(values.min()), 3),
        "median": round(float(np.median(values)), 3),
        "max": round(float(values.max()), 3),
    }


def dataset_info(folder: str | Path, real_detections: str | Path | None = None) -> dict:
    """Statistics of a built folder, as a JSON-ready dict; with a real detection file, both detectors'."""
    folder = Path(folder)
    manifest = hf.read_manifest(folder)
    out: dict = {
        "path": str(folder),
        "name": manifest["name"],
        "dataset_version": manifest["dataset_version"],
        "fingerprint": manifest["fingerprint"],
        "configs": {},
    }
    sizes: dict[str, tuple[int, int]] = {}
    for split in manifest["configs"].get(hf.SCENES, {}):
        t = pq.read_table(
            folder / hf.shard_path(hf.SCENES, split),
            columns=["image_id", "subset", "width", "height", "detections", "objects"],
        )
        ids = t.column("image_id").to_pylist()
        sizes.update(zip(ids, zip(t.column("width").to_pylist(), t.column("height").to_pylist())))
        subsets = np.array(t.column("subset").to_pylist())
        n_det = np.array([len(d["labels"]) for d in t.column("detections").to_pylist()])
        n_obj = np.array(
            [np.nan if o is None else len(o["category"]) for o in t.column("objects").to_pylist()]
        )
        per_subset = {}
        for sub in sorted(set(subsets)):
            m = subsets == sub
            entry = {"images": int(m.sum()), "detections_per_image": _stats(n_det[m])}
            if not np.isnan(n_obj[m]).all():
                entry["objects_per_image"] = _stats(n_obj[m])
            per_subset[sub] = entry
        out["configs"].setdefault(hf.SCENES, {})[split] = {
            "rows": t.num_rows,
            "subsets": per_subset,
        }
    out["detector"] = _detector_comparison(folder, real_detections)
    for config, splits in manifest["configs"].items():
        if config == hf.SCENES:
            continue
        for split in splits:
            instr = hf.read_instructions(folder, config)
            words = np.array([len(str(x).split()) for x in instr.text])
            areas = box_area(instr.box)
            wh = np.array(
                [sizes.get(k, (np.nan, np.nan)) for k in instr.image_id], np.float64
            ).reshape(-1, 2)
            rel = areas / (wh[:, 0] * wh[:, 1])
            actions, counts = np.unique(instr.action.astype(str), return_counts=True)
            out["configs"][config] = {
                split: {
                    "rows": len(instr),
                    "images": len(set(instr.image_id.tolist())),
                    "actions": dict(zip(actions.tolist(), counts.tolist())),
                    "generators": sorted(set(instr.generator.tolist())),
                    "instruction_words": _stats(words),
                    "box_area_px": _stats(areas),
                    "box_area_fraction": _stats(rel[np.isfinite(rel)]),
                }
            }
    return out


def _detector_comparison(folder: Path, real: str | Path | None) -> dict:
    from vgpi.detection_stats import detection_stats
    from vgpi.formats.official import read_detections

    scenes = hf.read_scenes(folder, with_images=False, with_depth=False)
    by_env: dict[str, list] = {}
    for s in scenes.values():
        if "train" in s.subset:
            by_env.setdefault(s.environment, []).append(s.detections)
    out = {f"{env} train": detection_stats(d) for env, d in sorted(by_env.items())}
    if real is not None:
        out[f"real ({Path(real).name})"] = detection_stats(read_detections(real).values())
    return out


def format_info(info: dict) -> str:
    """The statistics as a plain-text table for people."""
    lines = [
        f"{info['name']} {info['dataset_version']}  ({info['path']})",
        f"fingerprint {info['fingerprint'][:16]}",
        "",
    ]
    header = f"{'config':<12}{'split':<12}{'rows':>8}{'images':>8}  {'details'}"
    lines += [header, "-" * len(header)]
    for config, splits in info["configs"].items():
        for split, s in splits.items():
            if config == hf.SCENES:
                for sub, e in s["subsets"].items():
                    obj = e.get("objects_per_image", e["detections_per_image"])
                    what = "objects" if "objects_per_image" in e else "detections"
                    lines.append(
                        f"{config:<12}{split:<12}{e['images']:>8}{e['images']:>8}  {sub}: {obj['mean']:.1f} {what}/image"
                    )
            else:
                w = s["instruction_words"]
                a = s["box_area_fraction"]
                acts = ", ".join(f"{k} {v}" for k, v in s["actions"].items())
                lines.append(
                    f"{config:<12}{split:<12}{s['rows']:>8}{s['images']:>8}  {acts}; "
                    f"{w.get('mean', 0):.1f} words; box {100 * a.get('mean', 0):.2f}% of image"
                )
    det = info.get("detector", {})
    if det:
        lines += ["", f"{'detections':<34}" + "".join(f"{k[:22]:>24}" for k in det)]
        rows = [
            (
                "per image min / median / max",
                lambda d: "{min} / {median:g} / {max}".format(**d["detections_per_image"]),
            ),
            (
                "score p5 / p50 / p95",
                lambda d: "{p5:.2f} / {p50:.2f} / {p95:.2f}".format(**d["score_percentiles"]),
            ),
            ("scene-part share", lambda d: f"{100 * d['scene_part_share']:.1f}%"),
        ]
        for name, fmt in rows:
            lines.append(
                f"{name:<34}"
                + "".join(
                    f"{fmt(d) if 'score_percentiles' in d else '-':>24}" for d in det.values()
                )
            )
    return "\n".join(lines)
