"""The GVCCI instruction generator (Kim et al., IROS 2023), as the paper describes it.

Per object: category c, attribute a (when detected), absolute table location b. The relation
heuristic f gives (1) relations among objects of the same category (leftmost, rightmost, left,
right, middle/center, in front, in behind), (2) the same relations among objects of the same
category and attribute, (3) relations to nearby objects (next to, on the left/right side of, in
front of, behind). Templates: I `{a} {c}` (or `{c}`), II `{R} {c}` / `{c} {R}`, III the same
with `{a}`, IV `{a} {c} {R} {A} {C}`, V `{a} {c} on the {b} of the table`. Pick instructions are
a command plus an expression; place instructions are `place it` + a preposition + an expression
of a reference object, whose box, shifted by the preposition, is the target (B~).

Deviations from the official script (`instruction_generation/generate_instructions.py`), where
it does not do what the paper says, each with its effect on the 540 real ENV1 detection sets
(`python benchmarks/generators_real.py`; `gvcci-official` is the script itself: 160,476 pick rows):

1. the class list is vgpi's own `manipulable_classes.txt` (manipulable Visual Genome classes;
   the official list keeps `table`, `desk`, `shirt` and drops e.g. `cap`, `candle`, `book`):
   with the official list 161,068 pick rows instead of 179,092, and through the cross-class
   overlap removal some official objects are replaced by a near-identical box of an added class
   (27 real cups by `cap`);
2. attributes: each object takes the best-overlapping attribute detection of its class (IoU >
   0.5, score > 0.4), without first removing overlapping attribute detections; the script
   removes them (IoU > 0.4) and then takes the last match (no real attribute file was published:
   the difference is measured only on synthetic ones, see docs/findings.md);
3. every object gets its table location (the script gives one only to the last object of a class);
4. same-category-and-attribute relations are computed (the script resets its grouping dict inside
   the loop so they never fire, and would index the wrong dict if they did);
5. "left"/"right" are added once for classes of exactly three objects (the script adds them three times);
6. the bare-noun template `{c}` is generated for objects without an attribute (commented out there);
7. `top_n` is honoured (the script always keeps 100);
8. "in behind" / "behind" instead of "behind of";
9. place instructions are generated (the script writes pick expressions only): the paper's
   relation terms and the reference box moved by its own size (`PlaceConfig`, `vgpi.place`);
10. identical (image, box, text) rows are removed (repeats of an expression for one object);
11. no random subsample of 10 per image unless `max_per_image` is set. What the paper's run
    used is not known: it reports 97,448 GET for ENV1; the official full set is 160,476 rows and
    the official notebook prints 170,712.

`drop_ambiguous` (off by default, `vgpi generate --drop-ambiguous`) leaves out expressions that
the generator also makes for another object of the image: 23.8% of the default's pick texts,
19.3% of the official script's (98,204 pick rows remain). On val it changed GET's precision by
+6.3 (step 135) and +1.1 (step 540) points, neither significant, so the default keeps them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vgpi.boxes import box_area, box_centers, clip_boxes
from vgpi.generators.preprocess import (
    Objects,
    PreprocessConfig,
    SceneInput,
    load_class_list,
    preprocess,
)
from vgpi.model import InstructionTable
from vgpi.place import PAPER_TERMS, official_shift, shift_box_by_size

VERSION = "1.0.0"

# the paper's relation terms and the side each names (vgpi.place holds the geometry)
PLACE_PREPOSITIONS: dict[str, str] = {term: side for side, term in PAPER_TERMS.items()}


@dataclass(frozen=True)
class PlaceConfig:
    """How place instructions are made: commands, prepositions and the target box B~.

    `shift="size"` (default): the reference box moved to the named side by its own size plus
    `margin` of it (`vgpi.place.shift_box_by_size`), the image-space twin of the rule-based place
    in metres: the paper "shifts the bounding box to the front of the red cup", and detections
    carry no metric geometry. `shift="official"`: the official robot code's inference-time pixel
    offsets, scaled isotropically (`vgpi.place.official_shift`)."""

    commands: tuple[str, ...] = ("place it",)
    prepositions: dict[str, str] = field(default_factory=lambda: dict(PLACE_PREPOSITIONS))
    shift: str = "size"
    margin: float = 0.2
    min_visible: float = 0.5  # drop a shifted box when less than this share stays in the image


@dataclass(frozen=True)
class GvcciConfig:
    """Every knob of the generator; defaults follow the paper and the official script."""

    preprocess: PreprocessConfig = field(
        default_factory=lambda: PreprocessConfig(classes=load_class_list())
    )
    pick_commands: tuple[str, ...] = ("", "pick", "grasp", "fetch")  # "" keeps the bare expression
    place: PlaceConfig | None = field(default_factory=PlaceConfig)
    align_px: float = 30.0  # same-category relations need this gap between neighbours
    horizontal_px: tuple[float, float] = (
        120.0,
        45.0,
    )  # |dx|, |dy| limits for next to / left / right
    vertical_px: tuple[float, float] = (45.0, 120.0)  # |dx|, |dy| limits for in front of / behind
    max_per_image: int | None = None
    seed: int = 0
    drop_ambiguous: bool = False  # drop expressions that also fit another object (see `ambiguous`)


@dataclass
class _Expressions:
    obj: list[int] = field(default_factory=list)
    text: list[str] = field(default_factory=list)
    template: list[str] = field(default_factory=list)

    def add(self, obj: int, text: str, template: str) -> None:
        self.obj.append(obj)
        self.text.append(text)
        self.template.append(template)

    def extend(self, objs, texts: list[str], template: str) -> None:
        self.obj.extend(objs)
        self.text.extend(texts)
        self.template.extend([template] * len(texts))

    def select(self, keep: np.ndarray) -> _Expressions:
        idx = np.flatnonzero(keep).tolist()
        return _Expressions(
            [self.obj[i] for i in idx], [self.text[i] for i in idx], [self.template[i] for i in idx]
        )


def ambiguous(objs: Objects, ex: _Expressions) -> np.ndarray:
    """Expressions whose text the generator also produced for another object of the same image:
    a referring expression that fits several objects is a wrong training label."""
    if not ex.obj:
        return np.zeros(0, bool)
    import pandas as pd

    frame = pd.DataFrame({"image": objs.image[np.asarray(ex.obj)], "text": ex.text, "obj": ex.obj})
    distinct = frame.groupby(["image", "text"], sort=False)["obj"].transform("nunique")
    return distinct.to_numpy() > 1


def _group_rank(keys: np.ndarray, values: np.ndarray):
    """Sort objects by (key, value); return order, each sorted row's group start, end and rank."""
    order = np.lexsort((values, keys))
    k = keys[order]
    starts = np.searchsorted(k, k, side="left")
    ends = np.searchsorted(k, k, side="right")
    return order, starts, ends, np.arange(len(k)) - starts


def group_ranks(keys: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per item: its 0-based rank by `values` within its key group, and the group's size."""
    order, starts, ends, sorted_rank = _group_rank(keys, values)
    rank = np.empty(len(keys), np.int64)
    size = np.empty(len(keys), np.int64)
    rank[order] = sorted_rank
    size[order] = ends - starts
    return rank, size


def same_group_relations(
    keys: np.ndarray, centers: np.ndarray, align: float
) -> list[tuple[int, str, str]]:
    """(object, relation word, position) for objects sharing a key: position `pre` or `post` the noun."""
    out: list[tuple[int, str, str]] = []
    if len(keys) == 0:
        return out
    for axis in (0, 1):
        order, starts, ends, rank = _group_rank(keys, centers[:, axis])
        v = centers[order, axis]
        size = ends - starts
        multi = size > 1
        first = multi & (rank == 0)
        last = multi & (rank == size - 1)
        gap_first = np.where(first, v[np.minimum(starts + 1, len(v) - 1)] - v, 0)
        gap_last = np.where(last, v - v[np.maximum(ends - 2, 0)], 0)
        if axis == 0:
            for i in np.flatnonzero(last & (gap_last > align)):
                out.append((int(order[i]), "rightmost", "pre"))
            for i in np.flatnonzero(first & (gap_first > align)):
                out.append((int(order[i]), "leftmost", "pre"))
            for i in np.flatnonzero(first):
                out.append((int(order[i]), "left", "pre"))
            for i in np.flatnonzero(last):
                out.append((int(order[i]), "right", "pre"))
            middle = (
                multi
                & (size >= 3)
                & (((size == 3) & (rank == 1)) | ((size > 3) & (rank == size // 2)))
            )
            for i in np.flatnonzero(middle):
                out.append((int(order[i]), "middle", "pre"))
                out.append((int(order[i]), "center", "pre"))
        else:
            for i in np.flatnonzero(last & (gap_last > align)):
                out.append((int(order[i]), "in front", "post"))
            for i in np.flatnonzero(first & (gap_first > align)):
                out.append((int(order[i]), "in behind", "post"))
    return out


def nearby_relations(
    objs: Objects, centers: np.ndarray, config: GvcciConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (i, j) and a relation code: 0 next to + left side, 1 next to + right side, 2 behind, 3 in front of."""
    n_img = len(objs.image_ids)
    counts = np.bincount(objs.image, minlength=n_img)
    if len(objs) == 0:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0, int)
    nmax = int(counts.max())
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(len(objs)) - starts[objs.image]
    pc = np.full((n_img, nmax, 2), np.nan)
    pc[objs.image, slot] = centers
    dx = pc[:, :, None, 0] - pc[:, None, :, 0]
    dy = pc[:, :, None, 1] - pc[:, None, :, 1]
    adx, ady = np.abs(dx), np.abs(dy)
    with np.errstate(invalid="ignore"):
        horiz = (adx < config.horizontal_px[0]) & (ady < config.horizontal_px[1]) & (adx > ady)
        vert = (adx < config.vertical_px[0]) & (ady < config.vertical_px[1]) & (ady > adx)
    img, a, b = np.nonzero(horiz | vert)
    i, j = starts[img] + a, starts[img] + b
    code = np.where(
        horiz[img, a, b], np.where(dx[img, a, b] < 0, 0, 1), np.where(dy[img, a, b] < 0, 2, 3)
    )
    return i, j, code


def _first_of_each(keys: np.ndarray) -> np.ndarray:
    """Sorted indices of the first row of each distinct row of an (N, k) integer array."""
    if len(keys) == 0:
        return np.zeros(0, np.int64)
    return np.sort(np.unique(keys, axis=0, return_index=True)[1])


def table_locations(centers: np.ndarray, sizes: np.ndarray) -> list[list[str]]:
    """Absolute places on the table from the box centre (thirds across, top 2/5 down)."""
    w, h = sizes[:, 0], sizes[:, 1]
    x, y = centers[:, 0], centers[:, 1]
    top = y < h * 2 / 5
    out = []
    for xi, wi, ti in zip(x, w, top):
        if xi > wi * 2 / 3:
            out.append(["right side", "top right"] if ti else ["right side"])
        elif xi < wi / 3:
            out.append(["left side", "top left"] if ti else ["left side"])
        else:
            out.append(
                ["middle", "center", "top middle", "top center"] if ti else ["middle", "center"]
            )
    return out


def expressions(objs: Objects, config: GvcciConfig) -> _Expressions:
    """Every referring expression of every object, with its template family and relation type."""
    centers = box_centers(objs.boxes)
    labels, attrs = objs.labels.tolist(), objs.attributes.tolist()
    phrase = [f"{a} {c}" if a else c for a, c in zip(attrs, labels)]
    ex = _Expressions()
    ex.extend(range(len(objs)), phrase, "I/name")
    locs = table_locations(centers, objs.sizes[objs.image])
    pairs = [(k, loc) for k, ls in enumerate(locs) for loc in ls]
    ex.extend(
        [k for k, _ in pairs],
        [f"{phrase[k]} on the {loc} of the table" for k, loc in pairs],
        "V/location",
    )
    _, label_code = (
        np.unique(objs.labels.astype(str), return_inverse=True)
        if len(objs)
        else (None, np.zeros(0, int))
    )
    cat_key = objs.image.astype(np.int64) * (int(label_code.max(initial=0)) + 1) + label_code
    for k, word, pos in same_group_relations(cat_key, centers, config.align_px):
        fam = "III" if attrs[k] else "II"
        ex.add(
            k, f"{word} {phrase[k]}" if pos == "pre" else f"{phrase[k]} {word}", f"{fam}/category"
        )
    has_attr = objs.attributes != ""
    if has_attr.any():
        idx = np.flatnonzero(has_attr)
        _, attr_code = np.unique(objs.attributes[idx].astype(str), return_inverse=True)
        key = cat_key[idx] * (int(attr_code.max(initial=0)) + 1) + attr_code
        for k, word, pos in same_group_relations(key, centers[idx], config.align_px):
            o = int(idx[k])
            ex.add(
                o,
                f"{word} {phrase[o]}" if pos == "pre" else f"{phrase[o]} {word}",
                "III/category+attribute",
            )
    words = ("on the left side of", "on the right side of", "behind", "in front of")
    ii, jj, code = nearby_relations(objs, centers, config)
    # one expression per (object, relation, phrase of the other): two "cans" next to a cup give one
    pcode = (
        np.unique(np.asarray(phrase, dtype=object).astype(str), return_inverse=True)[1]
        if phrase
        else np.zeros(0, int)
    )
    keep = _first_of_each(np.stack([ii, code, pcode[jj]], 1))
    ii, jj, code = ii[keep], jj[keep], code[keep]
    horiz = np.flatnonzero(code < 2)
    horiz = horiz[_first_of_each(np.stack([ii[horiz], pcode[jj[horiz]]], 1))]
    hi, hj = ii[horiz].tolist(), jj[horiz].tolist()
    ii, jj, code = ii.tolist(), jj.tolist(), code.tolist()
    nxt = list(zip(hi, hj))
    ex.extend(
        [i for i, _ in nxt], [f"{phrase[i]} next to {phrase[j]}" for i, j in nxt], "IV/nearby"
    )
    ex.extend(
        ii, [f"{phrase[i]} {words[c]} {phrase[j]}" for i, j, c in zip(ii, jj, code)], "IV/nearby"
    )
    return ex


def generate(scenes: Sequence[SceneInput], config: GvcciConfig | None = None) -> InstructionTable:
    """GET (pick) and SET (place) instructions for every image, deduplicated, in image order."""
    config = config or GvcciConfig()
    objs = preprocess(scenes, config.preprocess)
    ex = expressions(objs, config)
    if config.drop_ambiguous:
        ex = ex.select(~ambiguous(objs, ex))
    return assemble(
        objs,
        ex,
        config.pick_commands,
        config.place,
        "gvcci",
        VERSION,
        config.max_per_image,
        config.seed,
    )


def assemble(
    objs: Objects,
    ex: _Expressions,
    pick_commands: tuple[str, ...],
    place: PlaceConfig | None,
    generator: str,
    version: str,
    max_per_image: int | None,
    seed: int,
) -> InstructionTable:
    """Expressions -> pick rows (a command each), then place rows (a preposition each).

    Expressions are unique per object (`expressions` makes them so), hence so are the rows'
    (image, box, text). Rows come in blocks (one per command, then one per preposition); `uid`
    is the row number (the writer prefixes it).
    """
    obj = np.asarray(ex.obj, np.int64)
    texts, templates = ex.text, ex.template
    text: list[str] = []
    tmpl: list[str] = []
    prep_col: list[str] = []
    row_obj, boxes, refs = [], [], []
    for cmd in pick_commands:
        text += [f"{cmd} the {t}" for t in texts] if cmd else texts
        tmpl += templates
        row_obj.append(obj)
        boxes.append(objs.boxes[obj])
    n_pick = len(text)
    prep_col += [""] * n_pick
    refs.append(np.full((n_pick, 4), np.nan, np.float32))
    if place is not None and len(obj):
        ref = objs.boxes[obj].astype(np.float64)
        wh = objs.sizes[objs.image[obj]]
        area = box_area(ref)
        for prep, side in place.prepositions.items():
            if place.shift == "official":
                moved = np.concatenate(
                    [official_shift(r, side, int(w)) for r, w in zip(ref, wh[:, 0])]
                ).reshape(-1, 4)
            else:
                moved = shift_box_by_size(ref, side, place.margin)
            shifted = clip_boxes(moved, wh[:, 0], wh[:, 1])
            sel = np.flatnonzero(box_area(shifted) >= place.min_visible * area).tolist()
            for cmd in place.commands:
                head = f"{cmd} {prep} the "
                text += [head + texts[k] for k in sel]
                tmpl += [templates[k] for k in sel]
                prep_col += [prep] * len(sel)
                row_obj.append(obj[sel])
                boxes.append(shifted[sel])
                refs.append(ref[sel])
    image = objs.image[np.concatenate(row_obj)] if row_obj else np.zeros(0, np.int64)
    n = len(text)
    action = np.empty(n, dtype=object)
    action[:n_pick] = "pick"
    action[n_pick:] = "place"
    table = InstructionTable.from_columns(
        uid=np.arange(n, dtype=np.int64),
        image_id=np.asarray(objs.image_ids, dtype=object)[image],
        action=action,
        text=np.asarray(text, dtype=object),
        box=np.concatenate(boxes).astype(np.float32) if boxes else np.zeros((0, 4), np.float32),
        reference_box=np.concatenate(refs).astype(np.float32),
        preposition=np.asarray(prep_col, dtype=object),
        generator=generator,
        generator_version=version,
        template=np.asarray(tmpl, dtype=object),
    )
    if max_per_image is not None:
        table = table.select(_subsample(image, max_per_image, seed))
    return table


def _subsample(image: np.ndarray, k: int, seed: int) -> np.ndarray:
    """At most `k` rows an image, drawn with a seeded generator (the official `each_image_query`)."""
    rng = np.random.default_rng(seed)
    keys = rng.random(len(image))
    order = np.lexsort((keys, image))
    starts = np.searchsorted(image[order], image[order], side="left")
    keep = np.zeros(len(image), bool)
    keep[order[(np.arange(len(order)) - starts) < k]] = True
    return keep
