"""The PseudoQ baseline generator (Jiang et al., CVPR 2022), as its published generator does it.

Per image: every class kept (no class filter), boxes under 1/64 of the image dropped, overlaps
removed (IoU > 0.4, the lower score goes), attributes with score > 0.3; spatial words computed
among all objects of a class; then the top 3 objects by score become targets (never people or
clothes: `people_clothes_classes.txt`). Spatial words from the box centre relative to same-class
objects and to the image:
left / right / middle / center, top / bottom, and front / behind from the box-area ratio.
Templates: `{noun}`, `{noun} {rel}`, `{noun} on the {left|right}`, `{noun} in the
{front|behind|middle|center}`, `{rel} {noun}`, where noun is `{attr} {class}` or `{class}`.

As in the GVCCI paper's comparison, every other module is the same as GVCCI's: the same pick
commands are added, and place instructions are built the same way from its expressions.

Differences from the published script (`pseudo_sample_generation/pseudo_query_generation.py`):

1. the people/clothes templates are left out (no people on a tabletop), so people never fill the
   top-3 slots the script gives them first; the class list of people and clothes is vgpi's own;
2. the "top" test for middle objects uses a quarter of the image height (the script compares y
   with a quarter of the width);
3. no random subsample of 10 per image unless `max_per_image` is set;
4. repeated spatial words of one object give one expression each (the script repeats them);
5. the same pick commands and place construction as GVCCI's (the GVCCI paper's comparison).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from vgpi.boxes import box_area, box_centers
from vgpi.generators.gvcci import PlaceConfig, _Expressions, _group_rank, ambiguous, assemble
from vgpi.generators.preprocess import (
    Objects,
    PreprocessConfig,
    SceneInput,
    load_class_list,
    preprocess,
    top_n_per_image,
)
from vgpi.model import InstructionTable

VERSION = "1.1.0"  # 1.1: spatial words before the top-3 selection; no people / clothes targets
PEOPLE_CLOTHES = "people_clothes_classes.txt"


@dataclass(frozen=True)
class PseudoqConfig:
    """PseudoQ's published settings, and the modules it shares with GVCCI in the paper's comparison."""

    preprocess: PreprocessConfig = field(
        default_factory=lambda: PreprocessConfig(
            classes=None,
            max_area_fraction=None,
            min_area_fraction=1 / 64,
            attribute_score=0.3,
            top_n=3,
        )
    )
    pick_commands: tuple[str, ...] = ("", "pick", "grasp", "fetch")
    place: PlaceConfig | None = field(default_factory=PlaceConfig)
    horizontal_px: float = 50.0
    vertical_px: float = 50.0
    area_ratio: tuple[float, float] = (0.4, 0.8)
    max_per_image: int | None = None
    seed: int = 0
    drop_ambiguous: bool = False


def spatial_words(objs: Objects, config: PseudoqConfig) -> list[list[str]]:
    """The spatial words of each object, among the objects of its class in its image."""
    words: list[list[str]] = [[] for _ in range(len(objs))]
    if len(objs) == 0:
        return words
    centers = box_centers(objs.boxes)
    areas = box_area(objs.boxes)
    wh = objs.sizes[objs.image]
    _, code = np.unique(objs.labels.astype(str), return_inverse=True)
    key = objs.image.astype(np.int64) * (int(code.max()) + 1) + code
    for axis, thresh, (lo_word, hi_word) in (
        (0, config.horizontal_px, ("left", "right")),
        (1, config.vertical_px, ("top", "bottom")),
    ):
        order, starts, ends, _ = _group_rank(key, centers[:, axis])
        v = centers[order, axis]
        for g0 in np.unique(starts):
            g1 = ends[g0]
            n = g1 - g0
            if n < 2 or v[g1 - 1] - v[g0] <= thresh:
                continue
            members = order[g0:g1]
            words[members[0]].append(lo_word)
            words[members[-1]].append(hi_word)
            for m in members[1:-1]:
                size = wh[m, axis]
                pos = centers[m, axis]
                if axis == 0 and n == 3:
                    words[m] += ["middle", "center"]
                elif pos > size * 3 / 4:
                    words[m].append(hi_word)
                elif pos < size / 4:
                    words[m].append(lo_word)
                elif axis == 0:
                    words[m] += ["middle", "center"]
    order, starts, ends, _ = _group_rank(key, areas)
    low, high = config.area_ratio
    for g0 in np.unique(starts):
        g1 = ends[g0]
        members = order[g0:g1]
        if len(members) < 2 or areas[members[0]] / areas[members[-1]] >= low:
            continue
        words[members[0]].append("behind")
        words[members[-1]].append("front")
        if len(members) > 3:
            for m in members[1:-1]:
                ratio = areas[m] / areas[members[-1]]
                if ratio < low:
                    words[m].append("behind")
                elif ratio > high:
                    words[m].append("front")
    return words


def expressions(
    objs: Objects, config: PseudoqConfig, words: list[list[str]] | None = None
) -> _Expressions:
    """PseudoQ's templates for every kept object (spatial `words` per object, if computed)."""
    ex = _Expressions()
    for k, rels in enumerate(spatial_words(objs, config) if words is None else words):
        a, c = objs.attributes[k], objs.labels[k]
        noun = f"{a} {c}" if a else c
        ex.add(k, noun, "noun")
        for r in dict.fromkeys(rels):  # a word once per object
            ex.add(k, f"{noun} {r}", "noun-rel")
            if r in ("left", "right"):
                ex.add(k, f"{noun} on the {r}", "noun-on-rel")
            if r in ("front", "behind", "middle", "center"):
                ex.add(k, f"{noun} in the {r}", "noun-in-rel")
            ex.add(k, f"{r} {noun}", "rel-noun")
    return ex


def generate(scenes: Sequence[SceneInput], config: PseudoqConfig | None = None) -> InstructionTable:
    """PseudoQ pick (and, as in the paper's comparison, place) instructions for every image."""
    config = config or PseudoqConfig()
    # as the published generator: spatial words among ALL detected objects of a class, then the
    # top n objects (never people or clothes, which have templates of their own there)
    objs = preprocess(scenes, replace(config.preprocess, top_n=None))
    words = spatial_words(objs, config)
    eligible = ~np.isin(objs.labels.astype(str), sorted(load_class_list(PEOPLE_CLOTHES)))
    keep = (
        eligible
        if config.preprocess.top_n is None
        else top_n_per_image(objs.image, objs.scores, config.preprocess.top_n, eligible)
    )
    objs = objs.select(keep)
    words = [w for w, k in zip(words, keep) if k]
    ex = expressions(objs, config, words)
    if config.drop_ambiguous:
        ex = ex.select(~ambiguous(objs, ex))
    return assemble(
        objs,
        ex,
        config.pick_commands,
        config.place,
        "pseudoq",
        VERSION,
        config.max_per_image,
        config.seed,
    )
