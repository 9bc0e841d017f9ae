"""`gvcci+`: GVCCI's templates with wider language (beyond the paper; opt-in, its own rows).

What it adds to every GVCCI expression set (`generators/gvcci.py`, unchanged underneath):

- ordinals along the table within a category and within a colour + category group: "the second
  cup from the left", "the first red ball from the right" (groups of two or more, the first three
  from each end);
- the robot's point of view along the depth axis within those groups: the object nearest the
  camera (the robot stands at the camera's side) is "the cup closest to the robot", "the cup at
  the front", the farthest "the cup farthest from the robot", "the cup at the back";
- command frames: besides GVCCI's `pick` / `grasp` / `fetch` / bare expression, one more frame
  per expression, drawn (seeded) from `FRAMES`.

Where the words come from, honestly: they are everyday English spatial and request phrasing
chosen by a vgpi developer who had seen samples of VGPI-Sim's val and test instructions (the
simulated annotator's), not mined from a lexical resource. Gains of `gvcci+` on VGPI-Sim's tests
are therefore an upper bound for instructions written by people, which vgpi does not have.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from vgpi.boxes import box_centers
from vgpi.generators.gvcci import (
    GvcciConfig,
    _Expressions,
    ambiguous,
    assemble,
    expressions,
    group_ranks,
)
from vgpi.generators.preprocess import Objects, SceneInput, preprocess
from vgpi.model import InstructionTable

VERSION = "1.0.0"
ORDINALS = ("first", "second", "third")
FRAMES = (
    "pick up the {}",
    "grab the {}",
    "take the {}",
    "get me the {}",
    "give me the {}",
    "hand me the {}",
    "bring me the {}",
    "could you pass me the {}",
    "can you pick up the {}",
    "i want the {}",
    "the {}, please",
    "please pick up the {}",
)


@dataclass(frozen=True)
class GvcciPlusConfig:
    base: GvcciConfig = field(default_factory=GvcciConfig)
    ordinals: bool = True
    robot_view: bool = True
    frames: tuple[str, ...] = FRAMES  # one more command frame per expression; () for none
    seed: int = 0


def more_expressions(objs: Objects, config: GvcciPlusConfig) -> _Expressions:
    """Ordinal and robot's-view expressions for every object that belongs to a group."""
    ex = _Expressions()
    if len(objs) == 0:
        return ex
    centers = box_centers(objs.boxes)
    labels, attrs = objs.labels.astype(str), objs.attributes.astype(str)
    phrase = [f"{a} {c}" if a else c for a, c in zip(attrs.tolist(), labels.tolist())]
    _, label_code = np.unique(labels, return_inverse=True)
    _, attr_code = np.unique(attrs, return_inverse=True)
    cat = objs.image.astype(np.int64) * (int(label_code.max()) + 1) + label_code
    colour = cat * (int(attr_code.max()) + 1) + attr_code
    for key, fam, names in (
        (cat, "VI/category", labels.tolist()),
        (colour, "VI/category+attribute", phrase),
    ):
        usable = attrs != "" if fam.endswith("attribute") else np.ones(len(objs), bool)
        left, n = group_ranks(key, centers[:, 0])
        back, _ = group_ranks(key, centers[:, 1])  # image y grows towards the camera: rank 0 = back
        right, front = n - 1 - left, n - 1 - back
        for k in np.flatnonzero(usable & (n >= 2)).tolist():
            name = names[k]
            if config.ordinals:
                if left[k] < len(ORDINALS):
                    ex.add(k, f"{ORDINALS[left[k]]} {name} from the left", fam)
                if right[k] < len(ORDINALS):
                    ex.add(k, f"{ORDINALS[right[k]]} {name} from the right", fam)
            if config.robot_view:
                if front[k] == 0:
                    ex.add(k, f"{name} closest to the robot", fam)
                    ex.add(k, f"{name} at the front", fam)
                if back[k] == 0:
                    ex.add(k, f"{name} farthest from the robot", fam)
                    ex.add(k, f"{name} at the back", fam)
    return ex


def generate(
    scenes: Sequence[SceneInput], config: GvcciPlusConfig | None = None
) -> InstructionTable:
    """GVCCI's rows plus the ordinal / robot's-view expressions and one extra command frame each."""
    config = config or GvcciPlusConfig()
    base = config.base
    objs = preprocess(scenes, base.preprocess)
    ex = expressions(objs, base)
    extra = more_expressions(objs, config)
    ex = _Expressions(ex.obj + extra.obj, ex.text + extra.text, ex.template + extra.template)
    if base.drop_ambiguous:
        ex = ex.select(~ambiguous(objs, ex))
    table = assemble(objs, ex, base.pick_commands, base.place, "gvcci+", VERSION, None, base.seed)
    if config.frames and len(ex.obj):
        rng = np.random.default_rng(config.seed)
        pick = np.flatnonzero(table.action == "pick")[: len(ex.obj)]  # the first command's block
        frame = rng.integers(0, len(config.frames), len(pick))
        framed = table.select(pick)
        texts = [config.frames[f].format(t) for f, t in zip(frame.tolist(), ex.text)]
        framed = replace(framed, text=np.asarray(texts, dtype=object))
        table = InstructionTable.concat([table, framed])
        table = replace(table, uid=np.arange(len(table), dtype=np.int64))
    if base.max_per_image is not None:
        from vgpi.generators.gvcci import _subsample

        image = np.unique(table.image_id.astype(str), return_inverse=True)[1]
        table = table.select(_subsample(image, base.max_per_image, base.seed))
    return table
