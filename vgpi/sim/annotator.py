"""The simulated human annotator of VGPI-Sim's test and val splits.

It writes free-form pick and place instructions from ground-truth 3D positions, with its own
vocabulary (synonyms, ordinals, distances to the robot, relations to landmarks), independent of
the instruction generators. Every description is stored as a structured record (in the
`template` column, JSON) that `resolve` evaluates against the scene: an instruction is kept only
when exactly one object satisfies it, with margins so that no borderline relation gets through.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from vgpi.place import PAPER_TERMS

NOUNS: dict[str, tuple[str, ...]] = {
    "cup": ("cup", "mug", "coffee cup"),
    "can": ("can", "soda can", "tin can"),
    "bottle": ("bottle",),
    "ball": ("ball",),
    "bear": ("teddy bear", "bear", "teddy"),
    "toy": ("toy", "toy figure"),
    "box": ("box", "carton"),
    "bowl": ("bowl",),
    "banana": ("banana",),
    "apple": ("apple",),
    "orange": ("orange",),
    "shoe": ("shoe", "sneaker"),
    "cap": ("cap", "baseball cap", "hat"),
    "flowers": ("flowers", "flower pot", "bouquet"),
    "tomato": ("tomato",),
}
COLOUR_WORDS: dict[str, tuple[str, ...]] = {"gray": ("gray", "grey")}
PICK_FRAMES = (
    "could you bring me {d}",
    "grab {d}",
    "pick up {d}",
    "hand me {d}",
    "I need {d}",
    "get me {d}, please",
    "please take {d}",
    "can you fetch {d}?",
    "{d}, please",
    "give me {d}",
    "I'd like {d}",
    "lift {d}",
)
PLACE_FRAMES = (
    "put it {r} {d}",
    "place it {r} {d}",
    "set it down {r} {d}",
    "drop it {r} {d}",
    "leave it {r} {d}",
    "move it {r} {d}",
    "now put it {r} {d}",
    "then place it {r} {d}, please",
)
RELATION_WORDS = {
    "left_of": ("to the left of", "left of", "on the left of"),
    "right_of": ("to the right of", "right of", "on the right of"),
    "behind": ("behind", "in back of"),
    "front_of": ("in front of", "just before"),
    "next_to": ("next to", "beside", "near"),
}
# the paper's protocol: annotators used the relation terms {in front of, in behind, on the
# left/right side of} so that the rule-based parser works (vgpi.place.PAPER_TERMS)
PLACE_SIDES = {"left_of": "left", "right_of": "right", "behind": "behind", "front_of": "front"}
PLACE_RELATIONS = {relation: PAPER_TERMS[side] for relation, side in PLACE_SIDES.items()}
ORDINALS = ("first", "second", "third", "fourth")
MARGIN = 0.035  # metres: a relation holds only with this much to spare


@dataclass(frozen=True)
class Thing:
    """What the annotator knows of one visible object: table-plane coordinates seen from the camera."""

    instance_id: int
    category: str
    colour: str
    a: float  # along the camera's right on the table (left < right)
    b: float  # along the camera's forward on the table (front/near the robot < behind)
    radius: float


def _group(things: list[Thing], desc: dict) -> list[Thing]:
    return [
        t
        for t in things
        if t.category == desc["category"]
        and (desc.get("colour") is None or t.colour == desc["colour"])
    ]


def _dist(s: Thing, t: Thing) -> float:
    return float(np.hypot(s.a - t.a, s.b - t.b))


def _relation(t: Thing, landmark: Thing, rel: str, slack: float) -> bool:
    """Does `t` stand in `rel` to `landmark`? `slack` > 0 loosens (to rule others out), < 0 tightens."""
    da, db, d = t.a - landmark.a, t.b - landmark.b, _dist(t, landmark)
    near = d < 0.32 + slack
    if rel == "left_of":
        return near and da < -MARGIN + slack and abs(db) < 0.12 + slack
    if rel == "right_of":
        return near and da > MARGIN - slack and abs(db) < 0.12 + slack
    if rel == "behind":
        return near and db > MARGIN - slack and abs(da) < 0.12 + slack
    if rel == "front_of":
        return near and db < -MARGIN + slack and abs(da) < 0.12 + slack
    if rel == "next_to":
        return d < 0.15 + slack
    raise ValueError(rel)


def resolve(things: list[Thing], desc: dict) -> list[int]:
    """Instance ids of every object that the structured description `desc` fits."""
    group = _group(things, desc)
    kind = desc["kind"]
    if kind == "name":
        return [t.instance_id for t in group]
    if kind == "ordinal":
        key = (lambda t: t.a) if desc["from"] == "left" else (lambda t: -t.a)
        ranked = sorted(group, key=key)
        k = desc["index"]
        if k >= len(ranked) or any(
            abs(ranked[j + 1].a - ranked[j].a) < MARGIN for j in range(len(ranked) - 1)
        ):
            return []
        return [ranked[k].instance_id]
    if kind == "distance":
        key = (lambda t: t.b) if desc["end"] == "near" else (lambda t: -t.b)
        ranked = sorted(group, key=key)
        if len(ranked) > 1 and abs(ranked[1].b - ranked[0].b) < MARGIN:
            return []
        return [ranked[0].instance_id] if ranked else []
    landmarks = resolve(things, desc["landmark"])
    if len(landmarks) != 1:
        return []
    landmark = next(t for t in things if t.instance_id == landmarks[0])
    group = [t for t in group if t.instance_id != landmark.instance_id]
    if kind == "relation":
        strict = [t for t in group if _relation(t, landmark, desc["relation"], -0.0)]
        loose = [t for t in group if _relation(t, landmark, desc["relation"], 0.06)]
        return (
            [t.instance_id for t in strict] if len(loose) == 1 else [t.instance_id for t in loose]
        )
    if kind == "closest":
        ranked = sorted(group, key=lambda t: _dist(t, landmark))
        if len(ranked) > 1 and _dist(ranked[1], landmark) < 1.5 * _dist(ranked[0], landmark):
            return []
        return [ranked[0].instance_id] if ranked else []
    raise ValueError(kind)


def _noun_phrase(desc: dict, rng: np.random.Generator) -> str:
    noun = _pick(NOUNS[desc["category"]], rng)
    colour = desc.get("colour")
    head = f"{_pick(COLOUR_WORDS.get(colour, (colour,)), rng)} {noun}" if colour else noun
    kind = desc["kind"]
    if kind == "name":
        return f"the {head}"
    if kind == "ordinal":
        k, side = desc["index"], desc["from"]
        if k == 0 and rng.random() < 0.5:
            return _pick((f"the {side}most {head}", f"the {head} on the far {side}"), rng)
        return f"the {ORDINALS[k]} {head} from the {side}"
    if kind == "distance":
        if desc["end"] == "near":
            return _pick(
                (
                    f"the {head} closest to the robot",
                    f"the {head} nearest to you",
                    f"the front {head}",
                ),
                rng,
            )
        return _pick(
            (
                f"the {head} farthest from the robot",
                f"the {head} at the back",
                f"the {head} furthest away",
            ),
            rng,
        )
    landmark = _noun_phrase(desc["landmark"], rng)
    if kind == "relation":
        return f"the {head} {_pick(RELATION_WORDS[desc['relation']], rng)} {landmark}"
    return f"the {head} closest to {landmark}"


def _pick(options: tuple[str, ...], rng: np.random.Generator) -> str:
    return options[int(rng.integers(len(options)))]


def descriptions(things: list[Thing], target: Thing) -> list[dict]:
    """Every structured description that singles `target` out (checked with `resolve`)."""
    out: list[dict] = []
    same_cat = [t for t in things if t.category == target.category]
    groups = [{"category": target.category, "colour": None}]
    if len({t.colour for t in same_cat}) > 1:  # naming a colour only helps when colours differ
        groups.append({"category": target.category, "colour": target.colour})
    landmarks = [
        d
        for t in things
        if t.category != target.category
        for d in (
            {"kind": "name", "category": t.category, "colour": None},
            {"kind": "name", "category": t.category, "colour": t.colour},
        )
        if resolve(things, d) == [t.instance_id]
    ][:6]
    for g in groups:
        size = len(_group(things, {**g, "kind": "name"}))
        cands: list[dict] = [{"kind": "name", **g}]
        if size > 1:
            cands += [
                {"kind": "ordinal", **g, "from": s, "index": k}
                for s in ("left", "right")
                for k in range(min(size, 4))
            ]
            cands += [{"kind": "distance", **g, "end": e} for e in ("near", "far")]
            for lm in landmarks:
                cands += [
                    {"kind": "relation", **g, "relation": r, "landmark": lm} for r in RELATION_WORDS
                ]
                cands.append({"kind": "closest", **g, "landmark": lm})
        out += [c for c in cands if resolve(things, c) == [target.instance_id]]
    # prefer the most specific group: a colour is only named when the category alone is ambiguous
    unique_names = [c for c in out if c["kind"] == "name"]
    if unique_names:
        return [unique_names[0]] + [c for c in out if c["kind"] != "name"]
    return out


def pick_instruction(
    things: list[Thing], target: Thing, rng: np.random.Generator, hard: bool = False
) -> tuple[str, dict] | None:
    """A free-form pick instruction for `target` and its structured description, or None."""
    cands = descriptions(things, target)
    if not cands:
        return None
    if hard:
        fancy = [c for c in cands if c["kind"] != "name" or c.get("colour")]
        cands = fancy or cands
    desc = cands[int(rng.integers(len(cands)))]
    text = _pick(PICK_FRAMES, rng).format(d=_noun_phrase(desc, rng))
    return text[0].upper() + text[1:] if rng.random() < 0.3 else text, desc


def place_instruction(
    things: list[Thing], reference: Thing, relation: str, rng: np.random.Generator
) -> tuple[str, dict] | None:
    """A free-form place instruction relative to `reference`, or None when it cannot be named."""
    cands = [
        c for c in descriptions(things, reference) if c["kind"] in ("name", "ordinal", "distance")
    ]
    if not cands:
        return None
    desc = cands[int(rng.integers(len(cands)))]
    text = _pick(PLACE_FRAMES, rng).format(r=PLACE_RELATIONS[relation], d=_noun_phrase(desc, rng))
    return text, {"kind": "place", "relation": relation, "reference": desc}


def to_json(desc: dict) -> str:
    return json.dumps(desc, sort_keys=True)
