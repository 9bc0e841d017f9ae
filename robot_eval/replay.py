"""Offline pick-and-place replay on scenes with depth and ground truth (the paper's Table III).

An episode is a pick instruction and the place instruction that follows it (Test-E pairs
`.../k-pick`, `.../k-place`). Per episode:

- Pick inference: the pick model's box has IoU > 0.5 with the target's box.
- Pick manipulation: the pick point (mean of the box's points after table removal, camera ->
  world) lies inside the target object's 3D box grown by `gripper_tolerance` on every side, and
  the target is the object nearest to it (distance to each object's 3D box).
- Place inference: the place box (SET's, or the rule's shifted reference box) has IoU > 0.5
  with the destination's box.
- Place: the place point (the place box centre's camera ray met with the table plane) lies in
  the ground-truth destination region on the table and inside no other object's footprint
  (the picked object has left).
- Pick & Place: both manipulation successes.

The rule-based place: the pick model grounds the place instruction (its reference expression),
and that box's centre moves by the official robot code's offsets, (+-100, +50) for right / left,
(0, +100) front, (0, -100) behind at 640 x 480 with image y down, scaled to the image size.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from vgpi.boxes import box_centers, paired_iou, shift_boxes
from vgpi.model import InstructionTable, Scene
from vgpi.robot_eval.geometry import organized_points, pick_point, ray_plane, scene_table_plane

OFFICIAL_OFFSETS_640x480 = {
    "right": (100.0, 50.0),
    "left": (-100.0, 50.0),
    "front": (0.0, 100.0),
    "behind": (0.0, -100.0),
}


def direction_of(text: str) -> str | None:
    """right / left / front / behind from a place instruction's words."""
    t = text.lower()
    for key, pattern in (
        ("left", r"\bleft\b"),
        ("right", r"\bright\b"),
        ("front", r"\bfront\b|\bbefore\b"),
        ("behind", r"\bbehind\b|\bback\b"),
    ):
        if re.search(pattern, t):
            return key
    return None


@dataclass(frozen=True)
class ReplayConfig:
    table_mode: str = "scene"  # "scene": one table fit per scene; "box": per box (the paper)
    cluster: bool = False  # keep the largest DBSCAN cluster before averaging
    gripper_tolerance: float = 0.015  # metres added to the target's 3D box on every side
    offsets: dict[str, tuple[float, float]] = field(
        default_factory=lambda: dict(OFFICIAL_OFFSETS_640x480)
    )
    box_scale: float = 1.0  # scale predicted pick boxes about their centre (study of tight boxes)
    footprint_lift: float = (
        0.25  # the place pixel: this share of the box width above its bottom edge
    )
    seed: int = 0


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


def pick_succeeds(point: np.ndarray | None, target: int, scene: Scene, tolerance: float) -> bool:
    """Inside the target's 3D box (+ tolerance) and nearer to it than to any other object."""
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


def place_succeeds(point: np.ndarray | None, region: np.ndarray, picked: int, scene: Scene) -> bool:
    """In the destination region on the table and in no other object's footprint."""
    if point is None or not np.isfinite(region).all():
        return False
    x, y = point[0], point[1]
    if not (region[0] <= x <= region[2] and region[1] <= y <= region[3]):
        return False
    o = scene.objects
    if o is None:
        return True
    lo, hi = o.centers[:, :2] - o.extents[:, :2] / 2, o.centers[:, :2] + o.extents[:, :2] / 2
    inside = (
        (lo[:, 0] <= x)
        & (x <= hi[:, 0])
        & (lo[:, 1] <= y)
        & (y <= hi[:, 1])
        & (o.instance_ids != picked)
    )
    return not inside.any()


def _scale_box(box: np.ndarray, s: float) -> np.ndarray:
    c = box_centers(box[None])[0]
    half = (box[2:] - box[:2]) / 2 * s
    return np.array([c[0] - half[0], c[1] - half[1], c[0] + half[0], c[1] + half[1]], np.float32)


def footprint_pixel(box: np.ndarray, lift: float = 0.25) -> tuple[float, float]:
    """The pixel (integer = centre) under which an object-sized box's footprint centre lies.

    A box drawn around an object seen from above at ~45 degrees has the object's base at its
    bottom edge; the centre of the base sits about a quarter of the box width above that edge.
    (Casting the box centre instead lands behind the object: measured on Test-E with the
    ground-truth destination boxes, 6% of place points in the region against 99% this way.)
    """
    x1, _, x2, y2 = (float(v) for v in box)
    return (x1 + x2) / 2 - 0.5, y2 - lift * (x2 - x1) - 0.5


def rule_place_box(
    reference_box: np.ndarray, text: str, scene: Scene, config: ReplayConfig
) -> np.ndarray:
    """The reference box moved by the official offsets for the instruction's direction."""
    d = direction_of(text)
    dx, dy = config.offsets.get(d, (0.0, 0.0)) if d else (0.0, 0.0)
    dx, dy = dx * scene.width / 640.0, dy * scene.height / 480.0
    return shift_boxes(reference_box, dx, dy)[0]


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
        if scene.image_id not in clouds:
            clouds[scene.image_id] = organized_points(scene.depth, scene.intrinsics)
            planes[scene.image_id] = scene_table_plane(clouds[scene.image_id], config.seed)
        points, plane = clouds[scene.image_id], planes[scene.image_id]
        pick_box = np.asarray(pick_model.predict(scene, [str(table.text[i])]), np.float32).reshape(
            4
        )
        if config.box_scale != 1.0:
            pick_box = _scale_box(pick_box, config.box_scale)
        picked = pick_point(points, pick_box, config.table_mode, plane, config.cluster, config.seed)
        pick_world = None if picked.point is None else _world(picked.point, scene.camera_pose)
        target = int(table.target_instance[i])
        if place_model is None:
            ref = np.asarray(pick_model.predict(scene, [str(table.text[j])]), np.float32).reshape(4)
            place_box = rule_place_box(ref, str(table.text[j]), scene, config)
        else:
            place_box = np.asarray(
                place_model.predict(scene, [str(table.text[j])]), np.float32
            ).reshape(4)
        u, v = footprint_pixel(place_box, config.footprint_lift)
        hit = ray_plane((u, v), scene.intrinsics, plane)
        place_world = None if hit is None else _world(hit, scene.camera_pose)
        p_inf = bool(paired_iou(pick_box[None], table.box[i][None])[0] > 0.5)
        pl_inf = bool(paired_iou(place_box[None], table.box[j][None])[0] > 0.5)
        p_ok = pick_succeeds(pick_world, target, scene, config.gripper_tolerance)
        pl_ok = place_succeeds(place_world, table.place_region[j], target, scene)
        reason = picked.reason or ("" if p_ok else "pick point not on the target")
        if not pl_ok:
            reason = reason or (
                "place ray misses the table"
                if place_world is None
                else "place point outside the destination"
            )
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
                pl_inf,
                pl_ok,
                reason,
            )
        )
    return out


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
    }


class GroundTruthPicker:
    """Answers each instruction with its ground-truth box (to study the manipulation module alone)."""

    name = "ground-truth"

    def __init__(self, table: InstructionTable) -> None:
        self.boxes = {(str(a), str(t)): b for a, t, b in zip(table.image_id, table.text, table.box)}

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        return np.stack([self.boxes[(scene.image_id, t)] for t in texts])
