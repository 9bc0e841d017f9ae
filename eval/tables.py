"""Paper-style tables from result files (never from typed numbers): one builder, Markdown or LaTeX.

`offline_table`: the layout of the GVCCI paper's Table II. Rows are backbone x dataset; a Z-S
column (the backbone's zero-shot result; where a backbone has none, the strongest zero-shot
baseline on that split, flagged with a dagger); then one column per method and time step with
the absolute gain over Z-S in parentheses, computed from the printed (rounded) values so that
every cell adds up as printed, and marked * when a paired bootstrap over the same instructions
(both result folders' `samples_<split>.parquet`) gives p < 0.05; the best of each method in a
row in bold, every tied cell included.
`online_table`: the layout of Table III: a row per pick / place model pair, the four replay
columns, gains over the zero-shot row in parentheses.
LaTeX tables are `table*` (both columns of a two-column paper) with the tabular scaled to the
text width, since Table II has eleven columns.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

SPLIT_NAMES = {"test-h": "Test-H", "test-r": "Test-R", "test-e": "Test-E"}
METHOD_NAMES = {"pseudoq": "PseudoQ", "gvcci": "GVCCI", "gvcci+": "GVCCI+"}


def make_table(
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    fmt: str = "markdown",
    bold: Iterable[tuple[int, int]] = (),
    caption: str = "",
    wide: bool = False,
) -> str:
    """A table as Markdown or LaTeX (booktabs); `bold` lists (row, column) cells to set in bold."""
    bold = set(bold)

    def cell(r: int, c: int, text: str) -> str:
        if (r, c) not in bold:
            return text
        return f"**{text}**" if fmt == "markdown" else f"\\textbf{{{text}}}"

    body = [[cell(r, c, t) for c, t in enumerate(row)] for r, row in enumerate(rows)]
    if fmt == "markdown":
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in body]
        return "\n".join(lines) + (f"\n\n{caption}" if caption else "") + "\n"
    if fmt == "latex":

        def esc(s: str) -> str:
            return (
                s.replace("%", "\\%")
                .replace("&", "\\&")
                .replace("_", "\\_")
                .replace("†", "$^\\dagger$")
            )

        cols = "l" * 2 + "c" * (len(header) - 2)
        env = "table*" if wide else "table"
        lines = [f"\\begin{{{env}}}[t]", "\\centering"]
        lines += ["\\resizebox{\\textwidth}{!}{%"] if wide else []
        lines += [f"\\begin{{tabular}}{{{cols}}}", "\\toprule"]
        lines.append(" & ".join(esc(h) for h in header) + " \\\\")
        lines.append("\\midrule")
        lines += [" & ".join(esc(c) for c in row) + " \\\\" for row in body]
        lines += ["\\bottomrule", "\\end{tabular}"]
        lines += ["}"] if wide else []
        if caption:
            lines.append(f"\\caption{{{esc(caption)}}}")
        lines.append(f"\\end{{{env}}}")
        return "\n".join(lines) + "\n"
    raise ValueError(f"unknown table format {fmt!r}")


def load_results(paths: Iterable[str | Path]) -> list[dict]:
    """Result files, each remembering its folder (`_dir`) so its per-sample hits can be read."""
    from vgpi.errors import VgpiError

    out = []
    for p in paths:
        try:
            with open(p, encoding="utf-8") as f:
                r = json.load(f)
        except (OSError, ValueError) as exc:
            raise VgpiError(f"{p}: not a readable results file ({type(exc).__name__})") from None
        if not isinstance(r, dict):
            raise VgpiError(f"{p}: not a results file (expected a JSON object)")
        r["_dir"] = str(Path(p).parent)
        out.append(r)
    return out


def _hits(result: dict, split: str, action: str = "pick") -> dict[str, bool] | None:
    """uid -> hit of one split's samples, when the result's folder still holds them."""
    path = Path(result.get("_dir", "")) / f"samples_{split}.parquet"
    if "_dir" not in result or not path.is_file():
        return None
    import pyarrow.parquet as pq

    t = pq.read_table(path, columns=["uid", "action", "correct"]).to_pydict()
    return {u: bool(c) for u, a, c in zip(t["uid"], t["action"], t["correct"]) if a == action}


def _hit_sets(result: dict, split: str) -> list[dict[str, bool]] | None:
    """The per-sample hits of a result, one dict per seed when results were merged."""
    dirs = result.get("_dirs") or ([result["_dir"]] if "_dir" in result else [])
    sets = [_hits({"_dir": d}, split) for d in dirs]
    return None if not sets or any(h is None for h in sets) else sets  # type: ignore[return-value]


def significant(a: dict, b: dict, split: str, seed: int = 0) -> bool | None:
    """Is b's gain over a on `split` significant (paired bootstrap over the same instructions,
    pooled over seeds when merged, p < 0.05)? None if the samples are not there."""
    import numpy as np

    from vgpi.eval.metrics import paired_bootstrap

    sa, sb = _hit_sets(a, split), _hit_sets(b, split)
    if sa is None or sb is None:
        return None
    if len(sa) == 1 and len(sb) > 1:
        sa = sa * len(sb)
    if len(sa) != len(sb) or any(set(x) != set(y) for x, y in zip(sa, sb)):
        return None
    xa = np.concatenate([[x[u] for u in sorted(x)] for x in sa])
    xb = np.concatenate([[y[u] for u in sorted(y)] for y in sb])
    _, _, p = paired_bootstrap(xa, xb, seed)
    return p < 0.05


def merge_seeds(results: list[dict]) -> list[dict]:
    """One result per (backbone, method, environment, step): results of several seeds become one
    whose precision is the mean, with `sd` and `seeds` beside it and their folders in `_dirs`.
    (ENV1's and ENV2's runs share step numbers; they are different cells, never seeds.)"""
    import numpy as np

    groups: dict[tuple, list[dict]] = {}
    for r in results:
        m = r["model"]
        key = (
            m.get("backbone", m["name"]),
            m.get("method", "zero-shot"),
            m.get("env"),
            m.get("step"),
        )
        groups.setdefault(key, []).append(r)
    out = []
    for rs in groups.values():
        if len(rs) == 1:
            out.append(rs[0])
            continue
        splits: dict = {}
        for split in SPLIT_NAMES:
            vals = [v for r in rs if (v := _pick_precision(r, split)) is not None]
            if len(vals) == len(rs):
                splits[split] = {
                    "pick": {
                        "precision@0.5": float(np.mean(vals)),
                        "sd": float(np.std(vals, ddof=1)),
                        "seeds": len(vals),
                    }
                }
        out.append(
            {"model": rs[0]["model"], "splits": splits, "_dirs": [r.get("_dir", "") for r in rs]}
        )
    return out


def _pick_sd(result: dict, split: str) -> float | None:
    entry = result.get("splits", {}).get(split, {}).get("pick")
    return None if entry is None or "sd" not in entry else float(entry["sd"])


def _pct(v: float) -> float:
    """A precision as the table prints it (one decimal)."""
    return round(100 * v, 1)


def _pick_precision(result: dict, split: str) -> float | None:
    entry = result.get("splits", {}).get(split, {}).get("pick")
    return None if entry is None else float(entry["precision@0.5"])


def offline_table(results: list[dict], fmt: str = "markdown") -> str:
    """Table II from eval result files (their `model` tags: backbone, method, step); results of
    several seeds for one cell are shown as mean +- sd."""
    results = merge_seeds(results)
    tagged = [
        (
            r["model"].get("backbone", r["model"]["name"]),
            r["model"].get("method", "zero-shot"),
            r["model"].get("step"),
            r,
        )
        for r in results
    ]
    backbones = list(dict.fromkeys(b for b, m, _, _ in tagged if m != "zero-shot")) + list(
        dict.fromkeys(
            b
            for b, m, _, _ in tagged
            if m == "zero-shot" and b not in {x for x, mm, _, _ in tagged if mm != "zero-shot"}
        )
    )
    columns = sorted(
        {(m, int(s)) for _, m, s, _ in tagged if m != "zero-shot" and s is not None},
        key=lambda x: (list(METHOD_NAMES).index(x[0]) if x[0] in METHOD_NAMES else 9, x[1]),
    )
    splits = [s for s in SPLIT_NAMES if any(_pick_precision(r, s) is not None for *_, r in tagged)]
    header = ["Backbone", "Dataset", "Z-S", *[f"{METHOD_NAMES.get(m, m)} {s}" for m, s in columns]]
    rows, bold = [], []
    dagger = starred = seeded = False
    for b in backbones:
        for split in splits:
            zs_own = [
                _pick_precision(r, split) for bb, m, _, r in tagged if bb == b and m == "zero-shot"
            ]
            zs_own = [v for v in zs_own if v is not None]
            zs_result = None
            if zs_own:
                zs, mark = zs_own[0], ""
                zs_result = next(r for bb, m, _, r in tagged if bb == b and m == "zero-shot")
            else:
                candidates = [
                    (v, i)
                    for i, (_, m, _, r) in enumerate(tagged)
                    if m == "zero-shot" and (v := _pick_precision(r, split)) is not None
                ]
                zs, mark = (max(candidates)[0], "†") if candidates else (None, "")
                if candidates:
                    zs_result = tagged[max(candidates)[1]][3]
                dagger |= bool(mark)
            row = [b, SPLIT_NAMES[split], "-" if zs is None else f"{100 * zs:.1f}{mark}"]
            values: list[float | None] = []
            for m, s in columns:
                found = next(
                    (
                        (p, r)
                        for bb, mm, ss, r in tagged
                        if bb == b
                        and mm == m
                        and ss is not None
                        and int(ss) == s
                        and (p := _pick_precision(r, split)) is not None
                    ),
                    None,
                )
                v = None if found is None else _pct(found[0])
                values.append(v)
                if found is None:
                    row.append("-")
                else:
                    gain = ""
                    if zs is not None:
                        star = (
                            "*"
                            if zs_result is not None and significant(zs_result, found[1], split)
                            else ""
                        )
                        gain = f" ({v - _pct(zs):+.1f}{star})"
                        starred |= bool(star)
                    sd = _pick_sd(found[1], split)
                    spread = "" if sd is None else f" ± {100 * sd:.1f}"
                    seeded |= sd is not None
                    row.append(f"{v:.1f}{spread}{gain}")
            if not any(v is not None for v in values) and zs is None:
                continue
            for m in dict.fromkeys(mm for mm, _ in columns):
                idx = [k for k, (mm, _) in enumerate(columns) if mm == m and values[k] is not None]
                if idx:
                    top = max(values[k] for k in idx)  # type: ignore[type-var]
                    bold += [(len(rows), 3 + k) for k in idx if values[k] == top]
            rows.append(row)
    caption = "precision@0.5 (%), pick instructions; gains over Z-S in parentheses; best per method in bold (ties: all)."
    if seeded:
        caption += " Cells: mean ± sd over seeds."
    if starred:
        caption += (
            " * the gain is significant (paired bootstrap over the same instructions, p < 0.05)."
        )
    if dagger:
        caption += " † no zero-shot run of this backbone: Z-S is the strongest zero-shot baseline on the split."
    return make_table(header, rows, fmt, bold, caption, wide=fmt == "latex")


def place_k_table(rows_in: list[dict], fmt: str = "markdown") -> str:
    """The place-rule sensitivity: place inference at k = 1, 1.5, 2 reference sizes, a row a pair."""
    ks = ("1.0", "1.5", "2.0")
    header = ["Pick model", "Place model", *[f"k = {k}" for k in ks], "Place IoU > 0.5"]
    rows = []
    for r in rows_in:
        at = r.get("place_inference_at_k") or {}
        cells = [f"{_pct(at[k]):.1f}" if k in at else "-" for k in ks]
        iou = r.get("place_iou")
        rows.append(
            [
                str(r["pick_model"]),
                str(r["place_model"]),
                *cells,
                "-" if iou is None else f"{_pct(iou):.1f}",
            ]
        )
    return make_table(
        header,
        rows,
        fmt,
        caption="place inference (%) under the judges' rule at k x the reference's size (k = 1.5 in Table III); "
        "the IoU with the annotator's destination box as a secondary column.",
    )


ONLINE_COLUMNS = (
    ("pick_inference", "Pick inference"),
    ("pick_manipulation", "Pick manipulation"),
    ("place_inference", "Place inference"),
    ("pick_and_place", "Pick & Place"),
)


def online_table(rows_in: list[dict], fmt: str = "markdown") -> str:
    """Table III from replay result rows (`pick_model`, `place_model`, the four rates, `zero_shot`)."""
    base = next((r for r in rows_in if r.get("zero_shot")), rows_in[0] if rows_in else None)
    header = ["Pick model", "Place model", *[name for _, name in ONLINE_COLUMNS]]
    rows = []
    for r in rows_in:
        row = [str(r["pick_model"]), str(r["place_model"])]
        for key, _ in ONLINE_COLUMNS:
            v = r.get(key)
            if v is None:
                row.append("-")
                continue
            gain = (
                ""
                if r is base or base is None or base.get(key) is None
                else f" ({_pct(v) - _pct(base[key]):+.1f})"
            )
            row.append(f"{_pct(v):.1f}{gain}")
        rows.append(row)
    best = []
    for c, (key, _) in enumerate(ONLINE_COLUMNS):
        vals = [(_pct(r[key]), i) for i, r in enumerate(rows_in) if r.get(key) is not None]
        if vals:
            top = max(v for v, _ in vals)
            best += [(i, 2 + c) for v, i in vals if v == top]
    return make_table(
        header,
        rows,
        fmt,
        best,
        "success rates (%) over Test-E episodes; gains over the zero-shot row in parentheses; best in bold (ties: all).",
        wide=fmt == "latex",
    )
