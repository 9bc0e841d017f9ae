"""Offline pick-and-place replay on scenes with depth and ground truth (the paper's Table III).

An episode is a pick instruction and the place instruction that follows it (Test-E pairs
`.../k-pick`, `.../k-place`). Per episode:

- Pick inference: the pick model's box has IoU > 0.5 with the target's box.
- Pick manipulation: the pick point (mean of the box's points after table removal, camera ->
  world) lies inside the target object's 3D box grown by `gripper_tolerance` on every side, and
  the target is the object nearest to it (distance to each object's 3D box).
- Place inference: the predicted destination point satisfies the judges' rule of `vgpi.place`
  (the named side of the reference, near it, on free table); the point comes from the rule
  (the reference footprint moved in table metres) or from SET's box through the same footprint
  projection. `place_iou` (the place box's IoU > 0.5 with the annotator's destination box) stays
  as a secondary column: a perfect rule scores low on it, since any free spot on the side counts.
- Pick & Place: pick manipulation and place both succeed.

The rule-based place, as the paper's: the place instruction is split into command, relation
term and referring expression (`vgpi.place.parse_place`); the pick model grounds the
expression; the reference's footprint is found on the table and moved along the named side by
its own extent plus a margin (`--place-rule metric`), or the box is moved by the official robot
code's pixel offsets (`--place-rule official`, scaled isotropically).
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass

import numpy as np

from vgpi.boxes import box_centers, paired_iou, shift_boxes
from vgpi.errors import VgpiError
from vgpi.model import InstructionTable, Scene
from vgpi.place import (
    DISTANCE_K,
    judge_place,
    official_shift,
    parse_place,
    rule_destination,
)
from vgpi.robot_eval.geometry import organized_points, pick_point, ray_plane, scene_table_plane

SENSITIVITY_K = (1.0, 1.5, 2.0)


@dataclass(frozen=True)
class ReplayConfig:
    table_mode: str = "scene"  # "scene": one table fit per scene; "box": per box (the paper)
    cluster: bool = False  # keep the largest DBSCAN cluster before averaging
    gripper_tolerance: float = 0.015  # metres added to the target's 3D box on every side
    place_rule: str = "metric"  # "metric": move the footprint in table metres; "official": pixels
    k: float = DISTANCE_K  # the judges' distance: k x the reference's size
    strict: bool = False  # keep half the picked object's radius clear around the place point
    box_scale: float = 1.0  # scale predicted pick boxes about their centre (study of tight boxes)
    depth: str = "ideal"  # "noisy": the RGB-D camera's errors (robot_eval/sensor.py)
    seed: int = 0
    engine: str = (
        "geometric"  # "mujoco": grasp, carry and release in physics (robot_eval/physics.py)
    )


@dataclass(frozen=True)
class EpisodeResult:
    uid: str
    image_id: str
    pick_box: np.ndarray
    place_box: np.ndarray
    pick_point: np.ndarray | None  # world
    place_point: np.ndarray | None  # world
    pick_inference: bool
    pick_manipulation: bool
    place_inference: bool
    place: bool
    reason: str
    place_iou: bool = False
    place_at_k: dict | None = None  # k -> judged ok, the sensitivity study
    physics: dict | None = None  # the MuJoCo outcome: lifted objects, start / final centres


def episodes(table: InstructionTable) -> list[tuple[int, int]]:
    """(pick row, place row) pairs: a place row follows its pick by uid (`k-pick` / `k-place`)."""
    index = {str(u): i for i, u in enumerate(table.uid.tolist())}
    out = []
    for i, u in enumerate(table.uid.tolist()):
        u = str(u)
        if table.action[i] == "pick" and u.endswith("-pick") and u[:-5] + "-place" in index:
            out.append((i, index[u[:-5] + "-place"]))
    return out


def _world(p_cam: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return pose[:3, :3] @ p_cam + pose[:3, 3]


def _aabb_distance(p: np.ndarray, centers: np.ndarray, extents: np.ndarray) -> np.ndarray:
    d = np.clip(np.abs(p[None] - centers) - extents / 2, 0, None)
    return np.linalg.norm(d, axis=1)


def surface_points(scene: Scene) -> dict[int, np.ndarray]:
    """Every visible surface (world points) from the ideal depth and the instance map: each
    object's under its instance id, the table and background under 0 (every 2nd pixel)."""
    pts = organized_points(scene.depth, scene.intrinsics)  # type: ignore[arg-type]
    ids = scene.instance_map
    out: dict[int, np.ndarray] = {}
    for k in np.unique(ids).tolist():  # type: ignore[arg-type]
        mask = ids == k
        if k == 0:
            mask &= (np.indices(mask.shape).sum(0) % 2) == 0
        p = pts[mask]
        p = p[np.isfinite(p).all(1)]
        out[int(k)] = p @ scene.camera_pose[:3, :3].T + scene.camera_pose[:3, 3]  # type: ignore[index]
    return out


def pick_on_surface(point: np.ndarray | None, target: int, surfaces: dict[int, np.ndarray]) -> bool:
    """The surface nearest to the pick point is the target's (not the table's, not another
    object's): a centroid over bare table inside the target's footprint fails."""
    if point is None or target not in surfaces or not len(surfaces[target]):
        return False
    dist = {
        k: float(np.min(np.linalg.norm(p - point, axis=1))) for k, p in surfaces.items() if len(p)
    }
    return dist[target] <= min(dist.values()) + 1e-9


def pick_succeeds(point: np.ndarray | None, target: int, scene: Scene, tolerance: float) -> bool:
    """Inside the target's 3D box (+ tolerance) and nearer to it than to any other object (the
    fallback when the scene has no instance map)."""
    if point is None or scene.objects is None:
        return False
    ids = scene.objects.instance_ids
    k = np.flatnonzero(ids == target)
    if not len(k):
        return False
    dist = _aabb_distance(
        point, scene.objects.centers.astype(np.float64), scene.objects.extents.astype(np.float64)
    )
    return bool(dist[k[0]] <= tolerance and dist[k[0]] <= dist.min() + 1e-9)


def _scale_box(box: np.ndarray, s: float) -> np.ndarray:
    c = box_centers(box[None])[0]
    half = (box[2:] - box[:2]) / 2 * s
    return np.array([c[0] - half[0], c[1] - half[1], c[0] + half[0], c[1] + half[1]], np.float32)


def footprint(
    box: np.ndarray, K: np.ndarray, plane: np.ndarray, pose: np.ndarray
) -> tuple[np.ndarray, float] | None:
    """The footprint centre (world) and width (m) of the object a box outlines, from geometry: the
    box's bottom edge meets the table at the footprint's near edge; the width comes from the
    bottom corners' rays; the centre lies half a width further along the viewing direction
    (objects about as deep as wide). None when a ray misses the table."""
    x1, _, x2, y2 = (float(v) for v in box)
    v = y2 - 0.5  # continuous coordinates -> pixel index (integer = centre)
    hits = [ray_plane((u - 0.5, v), K, plane) for u in (x1, (x1 + x2) / 2, x2)]
    if any(h is None for h in hits):
        return None
    left, mid, right = (_world(h, pose) for h in hits)  # type: ignore[arg-type]
    width = float(np.linalg.norm(right[:2] - left[:2]))
    away = mid[:2] - pose[:2, 3]
    away /= max(np.linalg.norm(away), 1e-9)
    centre = mid.copy()
    centre[:2] += away * width / 2
    return centre, width


def _project(point_world: np.ndarray, K: np.ndarray, pose: np.ndarray) -> np.ndarray | None:
    p = pose[:3, :3].T @ (np.asarray(point_world, np.float64) - pose[:3, 3])
    if p[2] <= 0:
        return None
    return np.array([K[0, 0] * p[0] / p[2] + K[0, 2] + 0.5, K[1, 1] * p[1] / p[2] + K[1, 2] + 0.5])


def on_table(point_world: np.ndarray, scene: Scene) -> bool:
    """The point is in view and the camera sees table (or an object standing on it) there, not
    past the table's edge: the depth at its pixel is not beyond the point."""
    uv = _project(point_world, scene.intrinsics, scene.camera_pose)  # type: ignore[arg-type]
    if uv is None or not (0 <= uv[0] < scene.width and 0 <= uv[1] < scene.height):
        return False
    depth = scene.depth[int(uv[1]), int(uv[0])]  # type: ignore[index]
    p = scene.camera_pose[:3, :3].T @ (point_world - scene.camera_pose[:3, 3])  # type: ignore[index]
    return bool(np.isfinite(depth) and depth <= p[2] + 0.02)


@dataclass(frozen=True)
class PlaceTarget:
    """What the judges need to know of a place instruction (from the annotator's record)."""

    side: str
    reference: int


def place_target(table: InstructionTable, j: int) -> PlaceTarget | None:
    """The named side and the reference object of place row `j`, when the row carries them."""
    try:
        desc = json.loads(str(table.template[j]))
    except ValueError:
        return None
    if not isinstance(desc, dict) or "reference_id" not in desc:
        return None
    parsed = parse_place(str(table.text[j]))
    side = desc.get("side") or (parsed.side if parsed else None)
    return None if side is None else PlaceTarget(side, int(desc["reference_id"]))


def place_by_rule(
    ref_box: np.ndarray, side: str, scene: Scene, plane: np.ndarray, rule: str
) -> tuple[np.ndarray | None, np.ndarray]:
    """(place point in the world, place box) of the rule-based place from the reference's box."""
    K, pose = scene.intrinsics, scene.camera_pose
    if rule == "official":
        box = official_shift(ref_box, side, scene.width)[0]
        fp = footprint(box, K, plane, pose)  # type: ignore[arg-type]
        return (None if fp is None else fp[0]), box
    fp = footprint(ref_box, K, plane, pose)  # type: ignore[arg-type]
    if fp is None:
        return None, np.asarray(ref_box, np.float64)
    centre, size = fp
    xy = rule_destination(centre, size, side, pose)  # type: ignore[arg-type]
    point = np.array([xy[0], xy[1], centre[2]])
    a, b = _project(centre, K, pose), _project(point, K, pose)  # type: ignore[arg-type]
    box = np.asarray(ref_box, np.float64)
    if a is not None and b is not None:
        box = shift_boxes(box, b[0] - a[0], b[1] - a[1])[0]
    return point, box


def replay(
    pick_model,
    place_model,
    table: InstructionTable,
    scenes: dict[str, Scene],
    config: ReplayConfig = ReplayConfig(),
) -> list[EpisodeResult]:
    """Every episode of `table` with the pick model and the place model (None: the rule)."""
    out: list[EpisodeResult] = []
    planes: dict[str, np.ndarray] = {}
    clouds: dict[str, np.ndarray] = {}
    surfaces: dict[str, dict[int, np.ndarray]] = {}
    for i, j in episodes(table):
        scene = scenes[str(table.image_id[i])]
        if scene.depth is None or scene.intrinsics is None or scene.camera_pose is None:
            out.append(
                EpisodeResult(
                    str(table.uid[i]),
                    scene.image_id,
                    table.box[i],
                    table.box[j],
                    None,
                    None,
                    False,
                    False,
                    False,
                    False,
                    "scene has no depth",
                )
            )
            continue
        if scene.objects is None:
            raise VgpiError(
                f"scene {scene.image_id}: no 3D ground truth (objects) to judge the episode: "
                "the replay needs simulated scenes"
            )
        if scene.image_id not in clouds:
            depth = scene.depth
            if config.depth == "noisy":
                from vgpi.robot_eval.sensor import noisy_depth

                rgb = _rgb(scene) if scene.image is not None else None
                seed = zlib.crc32(f"{config.seed}:{scene.image_id}".encode())  # per scene
                depth = noisy_depth(scene.depth, seed, rgb)
            clouds[scene.image_id] = organized_points(depth, scene.intrinsics)
            planes[scene.image_id] = scene_table_plane(clouds[scene.image_id], config.seed)
            if scene.instance_map is not None:
                surfaces[scene.image_id] = surface_points(scene)
        points, plane = clouds[scene.image_id], planes[scene.image_id]
        pick_box = np.asarray(pick_model.predict(scene, [str(table.text[i])]), np.float32).reshape(
            4
        )
        if config.box_scale != 1.0:
            pick_box = _scale_box(pick_box, config.box_scale)
        picked = pick_point(points, pick_box, config.table_mode, plane, config.cluster, config.seed)
        pick_world = None if picked.point is None else _world(picked.point, scene.camera_pose)
        target = int(table.target_instance[i])
        place_text = str(table.text[j])
        parsed = parse_place(place_text)
        goal = place_target(table, j)
        side = goal.side if goal is not None else (parsed.side if parsed else None)
        place_world, place_box, place_reason = None, np.full(4, np.nan), ""
        if place_model is None:
            if parsed is None:
                place_reason = "no relation term in the place instruction"
            else:
                ref = _answer(pick_model, scene, parsed.expression)
                if ref is None:
                    place_reason = "the reference expression grounds to nothing"
                else:
                    place_world, place_box = place_by_rule(
                        ref, parsed.side, scene, plane, config.place_rule
                    )
        else:
            place_box = _answer(place_model, scene, place_text)
            if place_box is None:
                place_reason = "the place model gave no box"
            else:
                fp = footprint(place_box, scene.intrinsics, plane, scene.camera_pose)
                place_world = None if fp is None else fp[0]
        if place_world is None and not place_reason:
            place_reason = "the place point misses the table"
        verdicts = {}
        if goal is None or side is None:
            place_reason = (
                place_reason or "the place row names no reference object (no ground truth)"
            )
        else:
            table_ok = place_world is not None and on_table(place_world, scene)
            for kk in sorted({config.k, *SENSITIVITY_K}):
                verdicts[kk] = judge_place(
                    place_world,
                    side,
                    goal.reference,
                    target,
                    scene.objects.instance_ids,
                    scene.objects.centers,
                    scene.objects.extents,
                    scene.camera_pose,
                    on_table=table_ok,
                    k=kk,
                    strict=config.strict,
                )
        verdict = verdicts.get(config.k)
        pl_ok = bool(verdict and verdict.ok)
        if verdict is not None and not verdict.ok and not place_reason:
            place_reason = verdict.reason
        p_inf = bool(paired_iou(pick_box[None], table.box[i][None])[0] > 0.5)
        pl_iou = bool(
            np.isfinite(place_box).all()
            and paired_iou(place_box[None], table.box[j][None])[0] > 0.5
        )
        if scene.image_id in surfaces:
            p_ok = pick_succeeds(
                pick_world, target, scene, config.gripper_tolerance
            ) and pick_on_surface(pick_world, target, surfaces[scene.image_id])
        else:
            p_ok = pick_succeeds(pick_world, target, scene, config.gripper_tolerance)
        reason = picked.reason or ("" if p_ok else "pick point not on the target")
        if not pl_ok:
            reason = "; ".join(r for r in (reason, place_reason) if r)
        physics = None
        placed = pl_ok
        if config.engine == "mujoco":
            outcome = physics_episode(scene, target, pick_world, place_world, goal, side, config)
            p_ok, placed = outcome.picked, outcome.placed
            reason = outcome.reason
            physics = {
                "target": target,
                "lifted": outcome.lifted_ids,
                "start_centres": outcome.start_centres,
                "final_centres": outcome.final_centres,
                "placed_in_physics": outcome.placed,
                "trace": outcome.trace,
                "bodies": outcome.bodies,
            }
        out.append(
            EpisodeResult(
                str(table.uid[i]),
                scene.image_id,
                pick_box,
                place_box,
                pick_world,
                place_world,
                p_inf,
                p_ok,
                pl_ok,
                placed,
                reason,
                pl_iou,
                {str(kk): v.ok for kk, v in verdicts.items()},
                physics,
            )
        )
    return out


def table_bounds(scene: Scene) -> tuple[float, float, float, float]:
    """x0, x1, y0, y1 of the scene's table (VGPI-Sim's environments)."""
    from vgpi.sim.world import ENVS

    env = ENVS.get(scene.environment)
    if env is None:
        raise VgpiError(
            f"scene {scene.image_id}: environment {scene.environment!r} has no table model "
            "for the mujoco replay (use --engine geometric)"
        )
    tx, ty = env.table_size
    return (-tx / 2, tx / 2, -0.15, -0.15 + ty)


def physics_episode(
    scene: Scene,
    target: int,
    pick_world: np.ndarray | None,
    place_world: np.ndarray | None,
    goal: PlaceTarget | None,
    side: str | None,
    config: ReplayConfig,
):
    """The episode in MuJoCo; the place rule judges where the target came to rest."""
    from vgpi.robot_eval.physics import simulate_episode
    from vgpi.sim.catalog import CATEGORIES

    objects = scene.objects
    if objects is None or not np.isfinite(objects.centers).all():
        raise VgpiError(
            f"scene {scene.image_id}: no 3D ground truth for the mujoco replay (use --engine geometric)"
        )
    ids = [int(k) for k in objects.instance_ids]
    shapes = [CATEGORIES[c].shape if c in CATEGORIES else "box" for c in objects.categories]

    def judge(point: np.ndarray) -> tuple[bool, str]:
        if goal is None or side is None:
            return False, "the place row names no reference object"
        v = judge_place(
            np.array([point[0], point[1], 0.0]),
            side,
            goal.reference,
            target,
            objects.instance_ids,
            objects.centers,
            objects.extents,
            scene.camera_pose,
            on_table=True,
            k=config.k,
            strict=config.strict,
        )
        return v.ok, v.reason

    return simulate_episode(
        ids,
        shapes,
        np.asarray(objects.centers, np.float64),
        np.asarray(objects.extents, np.float64),
        table_bounds(scene),
        target,
        pick_world,
        place_world,
        judge,
    )


def _rgb(scene: Scene) -> np.ndarray:
    import io

    from PIL import Image

    with Image.open(io.BytesIO(scene.read_image_bytes())) as im:
        return np.asarray(im.convert("RGB"))


def _answer(model, scene: Scene, text: str) -> np.ndarray | None:
    """One model's box for one text; None when it gives none (NaN, wrong shape, an error)."""
    try:
        box = np.asarray(model.predict(scene, [text]), np.float64).reshape(4)
    except Exception:
        return None
    return box if np.isfinite(box).all() else None


def rates(results: list[EpisodeResult]) -> dict:
    """The four Table III columns over the episodes."""
    n = len(results)

    def share(f) -> float:
        return float(np.mean([f(r) for r in results])) if n else float("nan")

    return {
        "episodes": n,
        "pick_inference": share(lambda r: r.pick_inference),
        "pick_manipulation": share(lambda r: r.pick_manipulation),
        "place_inference": share(lambda r: r.place_inference),
        "pick_and_place": share(lambda r: r.pick_manipulation and r.place),
        "place_iou": share(lambda r: r.place_iou),
        "place_inference_at_k": {
            str(k): share(lambda r, k=k: bool((r.place_at_k or {}).get(str(k))))
            for k in SENSITIVITY_K
        },
    }


class GroundTruthPicker:
    """Answers each pick instruction with its ground-truth box, and a place instruction's
    referring expression (or the whole place sentence) with the reference's box: the manipulation
    module and the rule studied alone."""

    name = "ground-truth"

    def __init__(self, table: InstructionTable) -> None:
        self.boxes: dict[tuple[str, str], np.ndarray] = {}
        for a, t, b, ref, act in zip(
            table.image_id, table.text, table.box, table.reference_box, table.action
        ):
            if act == "place":
                parsed = parse_place(str(t))
                self.boxes[(str(a), str(t))] = ref
                if parsed is not None:
                    self.boxes.setdefault((str(a), parsed.expression), ref)
            else:
                self.boxes[(str(a), str(t))] = b

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        nan = np.full(4, np.nan, np.float32)
        return np.stack([self.boxes.get((scene.image_id, t), nan) for t in texts])


class GroundTruthPlacer:
    """A place model that answers each place instruction with the annotator's destination box
    (the oracle SET)."""

    name = "ground-truth-place"

    def __init__(self, table: InstructionTable) -> None:
        self.boxes = {
            (str(a), str(t)): b
            for a, t, b, act in zip(table.image_id, table.text, table.box, table.action)
            if act == "place"
        }

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        nan = np.full(4, np.nan, np.float32)
        return np.stack([self.boxes.get((scene.image_id, t), nan) for t in texts])
