"""VGPI-Sim's splits: scenes drawn, rendered, detected and annotated, at the paper's sizes.

Every scene is drawn from its own generator seeded by (build seed, split, index), so a build is
the same whatever the number of worker processes, and one scene can be re-made alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgpi.model import GroundTruthObjects, InstructionTable, Scene
from vgpi.sim import annotator
from vgpi.sim.detector import detect
from vgpi.sim.render import FLOOR_ID, ROBOT_ID, TABLE_ID, WALL_ID, Rendered, instance_boxes, render
from vgpi.sim.world import ENVS, EnvSpec, SimObject, sample_layout

MIN_VISIBLE_PIXELS = 40


@dataclass(frozen=True)
class SplitSpec:
    """One split: where, how many images and instructions, how many objects, how hard."""

    name: str
    subset: str
    env: str
    images: int
    instructions: int  # pick instructions (Test-E: each also gets a place instruction)
    objects: tuple[int, ...]  # object counts drawn uniformly
    hard: bool = False
    place: bool = False


SPLITS: tuple[SplitSpec, ...] = (
    SplitSpec("test-h", "test-h", "env1", 60, 212, (9, 10, 11, 12, 13, 14), hard=True),
    SplitSpec("test-r", "test-r", "env1", 60, 180, (6, 7, 8, 9)),
    SplitSpec("test-e", "test-e", "env2", 30, 68, (7, 8, 9), place=True),
    SplitSpec("val-env1", "env1-val", "env1", 40, 140, (6, 8, 10, 12, 14)),
    SplitSpec("val-env2", "env2-val", "env2", 15, 34, (7, 8, 9), place=True),
    SplitSpec("train-env1", "env1-train", "env1", 540, 0, (5, 6, 7, 8, 9, 10, 11, 12, 13, 14)),
    SplitSpec("train-env2", "env2-train", "env2", 135, 0, (5, 6, 7, 8, 9)),
)
SPLIT_CODES = {s.name: k for k, s in enumerate(SPLITS)}


def _spread(total: int, n: int) -> list[int]:
    return [total // n + (i < total % n) for i in range(n)]


def scaled(spec: SplitSpec, scale: float) -> SplitSpec:
    """The split with its image and instruction counts multiplied by `scale` (at least one image)."""
    from dataclasses import replace

    images = max(1, round(spec.images * scale))
    return replace(
        spec, images=images, instructions=round(spec.instructions * images / spec.images)
    )


def things_from_truth(
    camera_pose: np.ndarray, objects: GroundTruthObjects
) -> list[annotator.Thing]:
    """What the annotator sees of a scene: each object's box centre on the table, from the camera."""
    R = np.asarray(camera_pose)[:3, :3]
    right = R[:2, 0] / np.linalg.norm(R[:2, 0])
    forward = R[:2, 2] / np.linalg.norm(R[:2, 2])
    xy = np.asarray(objects.centers, np.float64)[:, :2]
    return [
        annotator.Thing(int(i), c, a, float(p @ right), float(p @ forward), float(e[:2].max() / 2))
        for i, c, a, p, e in zip(
            objects.instance_ids, objects.categories, objects.attributes, xy, objects.extents
        )
    ]


def _png(rgb: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(
        ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 6]
    )
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


@dataclass(frozen=True)
class SimScene:
    scene: Scene
    instructions: list[dict]
    row: object = None  # the scene's `scenes` row (a pyarrow table), encoded where it was made


def make_scene(split: SplitSpec, index: int, seed: int, n_instructions: int) -> SimScene:
    """Draw, render, detect and (for test/val splits) annotate one scene; a layout that cannot
    give its quota of instructions (all but the two spares) is drawn again, so every split has
    its paper size for every seed."""
    unit = 2 if split.place else 1
    quota = max(1, n_instructions - 2) if n_instructions else 0
    for attempt in range(20):
        made = _make_scene(split, index, seed, n_instructions, attempt)
        if len(made.instructions) // unit >= quota:
            return made
    return made


def _make_scene(
    split: SplitSpec, index: int, seed: int, n_instructions: int, attempt: int
) -> SimScene:
    key = [seed, SPLIT_CODES.get(split.name, 99), index] + ([attempt] if attempt else [])
    rng = np.random.default_rng(key)
    env = ENVS[split.env]
    n_obj = int(split.objects[int(rng.integers(len(split.objects)))])
    objects = sample_layout(env, n_obj, rng)
    rendered: Rendered = render(env, objects, rng)
    cam = env.camera
    ids = np.array([o.instance_id for o in objects], np.int64)
    boxes, pixels = instance_boxes(rendered.instance, ids)
    keep = pixels >= MIN_VISIBLE_PIXELS
    part_ids = {"table": TABLE_ID, "wall": WALL_ID, "floor": FLOOR_ID, "robot": ROBOT_ID}
    pboxes, pcounts = instance_boxes(rendered.instance, np.array(list(part_ids.values())))
    part_boxes = {k: pboxes[j] for j, k in enumerate(part_ids) if pcounts[j] >= 30}
    kept = [o for o, k in zip(objects, keep) if k]
    detections = detect(
        boxes[keep],
        [o.category for o in kept],
        [o.colour for o in kept],
        pixels[keep],
        part_boxes,
        cam.width,
        cam.height,
        rng,
    )
    gt = GroundTruthObjects(
        ids[keep].astype(np.int32),
        tuple(o.category for o in kept),
        tuple(o.colour for o in kept),
        boxes[keep],
        rendered.centers[keep],
        rendered.extents[keep],
    )
    scene = Scene(
        image_id=f"{split.subset}/{index:04d}",
        environment=split.env,
        width=cam.width,
        height=cam.height,
        image=_png(rendered.rgb),
        subset=split.subset,
        detections=detections,
        depth=rendered.depth,
        intrinsics=cam.K,
        camera_pose=cam.pose,
        instance_map=np.where(np.isin(rendered.instance, ids[keep]), rendered.instance, 0),
        objects=gt,
    )
    rows = (
        _annotate(
            split, env, kept, things_from_truth(cam.pose, gt), boxes[keep], n_instructions, rng
        )
        if n_instructions
        else []
    )
    return SimScene(scene, rows)


def _annotate(
    split: SplitSpec,
    env: EnvSpec,
    objects: list[SimObject],
    things: list[annotator.Thing],
    boxes: np.ndarray,
    n: int,
    rng: np.random.Generator,
) -> list[dict]:
    box_of = {o.instance_id: b for o, b in zip(objects, boxes)}
    obj_of = {o.instance_id: o for o in objects}
    order = rng.permutation(len(things))
    rows: list[dict] = []
    for j in list(order) + list(rng.permutation(len(things))):  # a second round if needed
        if len(rows) // (2 if split.place else 1) >= n:
            break
        target = things[j]
        made = annotator.pick_instruction(things, target, rng, hard=split.hard)
        if made is None:
            continue
        if split.place:
            placed = _place(env, things, obj_of, target, rng)
            if placed is None:
                continue
        text, desc = made
        rows.append(
            {
                "action": "pick",
                "text": text,
                "box": box_of[target.instance_id],
                "template": annotator.to_json(desc),
                "target": target.instance_id,
            }
        )
        if split.place:
            rows.append(placed)
    return rows


def _place(env: EnvSpec, things, obj_of, picked, rng: np.random.Generator) -> dict | None:
    """A place instruction relative to another object, a destination the judges accept (the
    rule of `vgpi.place`: the named side, near the reference, on free table, never where the
    picked object stands), its table region and its image box."""
    from vgpi.place import DISTANCE_K, side_vectors

    cam = env.camera
    directions = side_vectors(cam.pose)
    x0, x1, y0, y1 = env.area
    mover = obj_of[picked.instance_id]
    rp = mover.radius
    for _ in range(16):
        ref = things[int(rng.integers(len(things)))]
        if ref.instance_id == picked.instance_id:
            continue
        relation = list(annotator.PLACE_RELATIONS)[int(rng.integers(4))]
        side = annotator.PLACE_SIDES[relation]
        o = obj_of[ref.instance_id]
        # the picked object's centre: past the reference by a gap of 1.5-4 cm, well inside the
        # judges' distance (k x the reference's size, measured from its footprint)
        gap = float(rng.uniform(0.015, 0.04))
        reach = rp + gap
        if reach > DISTANCE_K * 2 * o.radius * 0.9:
            continue
        center = np.array(o.position) + directions[side] * (o.radius + reach)
        if not (x0 - 0.05 < center[0] < x1 + 0.05 and y0 - 0.05 < center[1] < y1 + 0.05):
            continue
        blocked = any(
            np.hypot(*(np.array(p.position) - center)) < p.radius + rp + 0.01
            for p in obj_of.values()
            if p.instance_id != ref.instance_id
        )  # the picked object's own spot counts too: never "place it where it is"
        if blocked:
            continue
        height = max(mover.height, 0.03)
        corners = np.array(
            [
                [center[0] + sx * rp, center[1] + sy * rp, z]
                for sx in (-1, 1)
                for sy in (-1, 1)
                for z in (0.0, height)
            ]
        )
        uv = cam.project(corners) + 0.5  # pixel centres -> continuous box coordinates
        box = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
        if box[0] < 0 or box[1] < 0 or box[2] > cam.width or box[3] > cam.height:
            continue
        made = annotator.place_instruction(things, ref, relation, rng)
        if made is None:
            continue
        text, desc = made
        desc["reference_id"] = ref.instance_id
        desc["side"] = side
        desc["destination"] = [round(float(center[0]), 4), round(float(center[1]), 4)]
        return {
            "action": "place",
            "text": text,
            "box": box.astype(np.float32),
            "reference_box": None,  # filled from the reference object's box by the caller
            "reference": ref.instance_id,
            "preposition": annotator.PLACE_RELATIONS[relation],
            "template": annotator.to_json(desc),
            "target": -1,
            "region": np.array(
                [center[0] - rp, center[1] - rp, center[0] + rp, center[1] + rp], np.float32
            ),
        }
    return None


def _quiet_worker() -> None:
    """Workers leave signals to the parent: a stopped build ends without their tracebacks."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _job(args: tuple[SplitSpec, int, int, int]) -> SimScene:
    """One scene, its row encoded in the worker (PNG depth and instance map): the pixels travel
    to the writer once, compressed, and are not kept in the scene."""
    from dataclasses import replace

    from vgpi.formats import hf

    made = make_scene(*args)
    row = hf.scene_arrow([made.scene])
    light = replace(made.scene, image=None, depth=None, instance_map=None)
    return SimScene(light, made.instructions, row)


def _as_read(scene: Scene, row) -> Scene:
    """The scene as a reader of the built folder sees it (the default when nothing writes rows)."""
    from vgpi.formats import hf

    return hf.scenes_from_arrow(row)[0]


def _allocate(results: list[SimScene], quota: list[int], unit: int) -> list[SimScene]:
    """Keep each scene's quota of instructions (`unit` rows each); fill shortfalls from spares in order."""
    from dataclasses import replace

    take = [min(q, len(r.instructions) // unit) for r, q in zip(results, quota)]
    missing = sum(quota) - sum(take)
    for k, r in enumerate(results):
        if missing <= 0:
            break
        extra = min(missing, len(r.instructions) // unit - take[k])
        take[k] += extra
        missing -= extra
    return [replace(r, instructions=r.instructions[: t * unit]) for r, t in zip(results, take)]


def build_split_scenes(
    spec: SplitSpec, seed: int, workers: int = 2, engine=None, sink=_as_read
) -> tuple[list[Scene], InstructionTable]:
    """All scenes of one split and their annotator instructions (none for train splits).

    `sink(scene, row)` takes each scene as it is made, in order, with its encoded `scenes` row
    (`build.SceneShards.add` writes it) and returns the scene to keep.
    Each scene is seeded by (seed, split, index): the same bytes on any engine and worker count."""
    from vgpi.engine import Engine, imap_ordered

    per_image = _spread(spec.instructions, spec.images) if spec.instructions else [0] * spec.images
    # ask each scene for two spare instructions, so a scene that cannot fill its quota is made up for
    jobs = [
        (spec, i, seed, per_image[i] + 2 if spec.instructions else 0) for i in range(spec.images)
    ]
    engine = engine or Engine("local", workers)
    from vgpi.formats import hf

    # the workers encode rows with the `datasets` schema: import it before they fork (importing it
    # in a forked child of a parent with threads, e.g. a driver that runs Ray, can crash)
    hf.features("scenes")
    results = [
        SimScene(sink(r.scene, r.row), r.instructions)
        for r in imap_ordered(
            _job, jobs, engine, desc=spec.name, unit="scene", initializer=_quiet_worker
        )
    ]
    scenes = [r.scene for r in results]
    results = _allocate(results, per_image, 2 if spec.place else 1)
    cols: dict[str, list] = {
        k: []
        for k in (
            "uid",
            "image_id",
            "action",
            "text",
            "box",
            "reference_box",
            "preposition",
            "template",
            "target_instance",
            "place_region",
        )
    }
    nan4 = np.full(4, np.nan, np.float32)
    for r in results:
        gt = r.scene.objects
        box_of = dict(zip(gt.instance_ids.tolist(), gt.boxes)) if gt is not None else {}
        for k, row in enumerate(r.instructions):
            pair = k // 2 if spec.place else k
            suffix = f"-{row['action']}" if spec.place else ""
            cols["uid"].append(f"{r.scene.image_id}/{pair}{suffix}")
            cols["image_id"].append(r.scene.image_id)
            cols["action"].append(row["action"])
            cols["text"].append(row["text"])
            cols["box"].append(row["box"])
            cols["reference_box"].append(
                box_of[row["reference"]] if row["action"] == "place" else nan4
            )
            cols["preposition"].append(row.get("preposition", ""))
            cols["template"].append(row["template"])
            cols["target_instance"].append(row["target"])
            cols["place_region"].append(row.get("region", nan4))
    table = InstructionTable.from_columns(
        uid=cols["uid"],
        image_id=cols["image_id"],
        action=cols["action"],
        text=cols["text"],
        box=np.array(cols["box"], np.float32).reshape(-1, 4),
        reference_box=np.array(cols["reference_box"], np.float32).reshape(-1, 4),
        preposition=cols["preposition"],
        generator="sim-annotator",
        generator_version=ANNOTATOR_VERSION,
        template=cols["template"],
        target_instance=np.array(cols["target_instance"], np.int32),
        place_region=np.array(cols["place_region"], np.float32).reshape(-1, 4),
    )
    return scenes, table


ANNOTATOR_VERSION = "1.0"
