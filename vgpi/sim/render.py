"""Render a simulated tabletop on the CPU with Open3D's RaycastingScene: RGB, depth, instance ids.

Rays are generated here, one through each pixel centre at integer coordinates (OpenCV's
convention, so `x = (u - cx) z / fx` deprojects the stored depth exactly), as float32. Shading
is Lambertian with one directional light, an ambient term and hard shadows from a second ray cast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgpi.sim.catalog import CATEGORIES, mesh_parts
from vgpi.sim.world import EnvSpec, SimObject

TABLE_ID, WALL_ID, FLOOR_ID, ROBOT_ID, CLUTTER_ID = 1000, 1001, 1002, 1003, 1100
LIGHT = np.array([0.35, -0.55, 1.0]) / np.linalg.norm([0.35, -0.55, 1.0])
BACKGROUND = np.array([0.30, 0.30, 0.32])


@dataclass(frozen=True)
class Rendered:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres along the optical axis, NaN where no surface
    instance: np.ndarray  # (H, W) int32: object ids 1.., scene parts >= 1000, 0 background
    centers: np.ndarray  # (N, 3) world centres of the objects' bounding boxes
    extents: np.ndarray  # (N, 3) world axis-aligned extents


def camera_rays(env: EnvSpec) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 6) float32 world rays through integer pixel centres, and each ray's z in camera frame."""
    cam = env.camera
    u, v = np.meshgrid(
        np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64)
    )
    d_cam = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], -1)
    norm = np.linalg.norm(d_cam, axis=-1)
    d_world = (d_cam / norm[..., None]) @ cam.rotation.T
    origin = np.broadcast_to(np.array(cam.eye), d_world.shape)
    return np.concatenate([origin, d_world], -1).astype(np.float32), (1.0 / norm).astype(np.float32)


def _box_mesh(size: tuple[float, float, float], center: tuple[float, float, float]):
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_box(*size)
    m.translate((center[0] - size[0] / 2, center[1] - size[1] / 2, center[2] - size[2] / 2))
    return m


def _gripper_anchor(env: EnvSpec, side: float, height: float = 0.09) -> np.ndarray:
    """The world point at `height` above the table seen at the lower image edge, left or right."""
    cam = env.camera
    u, v = cam.width * (0.5 + 0.3 * side), cam.height * 0.9
    d = cam.rotation @ np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
    eye = np.array(cam.eye)
    return eye + d * (height - eye[2]) / d[2]


def _robot_parts(env: EnvSpec, side: float):
    """A two-finger gripper entering from the lower image edge (`side` -1 left, +1 right)."""
    import open3d as o3d

    x, y, z = _gripper_anchor(env, side)
    grey, dark = np.array([0.62, 0.63, 0.66]), np.array([0.22, 0.22, 0.24])
    parts = []
    for k in range(3):  # the wrist and palm, stepping back towards the camera
        seg = o3d.geometry.TriangleMesh.create_cylinder(
            radius=0.042 + 0.006 * k, height=0.07, resolution=20
        )
        seg.rotate(seg.get_rotation_matrix_from_xyz((np.pi / 2.4, 0, 0)), center=(0, 0, 0))
        seg.translate((x, y - 0.03 - 0.06 * k, z + 0.02 + 0.025 * k))
        parts.append((seg, grey if k % 2 == 0 else dark))
    for dx in (-0.028, 0.028):
        parts.append((_box_mesh((0.016, 0.05, 0.07), (x + dx, y + 0.025, z - 0.02)), dark))
    return parts


def _clutter_parts(rng: np.random.Generator):
    """Shelves, boxes and posters behind the ENV2 table: a busy background."""
    parts = []
    for _ in range(int(rng.integers(6, 11))):
        w, d, h = rng.uniform(0.08, 0.35), rng.uniform(0.05, 0.2), rng.uniform(0.08, 0.6)
        cx, cy = rng.uniform(-0.9, 0.9), rng.uniform(0.95, 1.25)
        parts.append(
            (_box_mesh((w, d, h), (cx, cy, rng.uniform(-0.2, 0.4))), rng.uniform(0.1, 0.9, 3))
        )
    for _ in range(int(rng.integers(3, 6))):  # posters on the wall
        w, h = rng.uniform(0.1, 0.3), rng.uniform(0.1, 0.3)
        parts.append(
            (
                _box_mesh((w, 0.01, h), (rng.uniform(-0.9, 0.9), 1.34, rng.uniform(0.3, 0.8))),
                rng.uniform(0.1, 0.9, 3),
            )
        )
    return parts


def render(
    env: EnvSpec, objects: list[SimObject], rng: np.random.Generator, noise: float = 0.012
) -> Rendered:
    """Render the scene; `rng` draws the clutter, the robot side and the pixel noise."""
    import open3d as o3d

    sc = o3d.t.geometry.RaycastingScene()
    geom_instance: list[int] = []
    geom_colour: list[np.ndarray] = []

    def add(mesh, colour, instance: int) -> None:
        sc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        geom_instance.append(instance)
        geom_colour.append(np.asarray(colour, np.float64))

    tx, ty = env.table_size
    add(_box_mesh((tx, ty, 0.04), (0.0, -0.15 + ty / 2, -0.02)), env.table_colour, TABLE_ID)
    add(_box_mesh((4.0, 4.0, 0.02), (0.0, 0.5, -0.76)), (0.45, 0.42, 0.40), FLOOR_ID)
    add(
        _box_mesh((4.0, 0.02, 3.0), (0.0, 1.36, 0.7)),
        (0.78, 0.78, 0.80) if not env.cluttered else (0.55, 0.6, 0.58),
        WALL_ID,
    )
    for mesh, colour in _robot_parts(env, -1.0 if rng.random() < 0.5 else 1.0):
        add(mesh, colour, ROBOT_ID)
    if env.cluttered:
        for k, (mesh, colour) in enumerate(_clutter_parts(rng)):
            add(mesh, colour, CLUTTER_ID + k)
    centers, extents = [], []
    for obj in objects:
        cat = CATEGORIES[obj.category]
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for mesh, colour in mesh_parts(cat, obj.size, obj.height, obj.yaw, obj.colour):
            mesh.translate((obj.position[0], obj.position[1], 0.0))
            verts = np.asarray(mesh.vertices)
            lo, hi = np.minimum(lo, verts.min(0)), np.maximum(hi, verts.max(0))
            add(mesh, colour, obj.instance_id)
        centers.append((lo + hi) / 2)
        extents.append(hi - lo)

    rays, z_per_t = camera_rays(env)
    hit = sc.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    gid = hit["geometry_ids"].numpy().astype(np.int64)
    normals = hit["primitive_normals"].numpy().astype(np.float64)
    valid = np.isfinite(t)
    gid_safe = np.where(valid, gid, 0)
    instance = np.where(valid, np.asarray(geom_instance, np.int32)[gid_safe], 0).astype(np.int32)
    dirs = rays[..., 3:].astype(np.float64)
    flip = np.sum(normals * dirs, -1) > 0
    normals[flip] *= -1
    points = rays[..., :3] + dirs * np.where(valid, t, 0)[..., None]

    shadow_rays = np.concatenate(
        [points + normals * 2e-3, np.broadcast_to(LIGHT, points.shape)], -1
    )
    shadow_rays = shadow_rays[valid].astype(np.float32)
    shadow = np.zeros(t.shape, bool)
    shadow[valid] = np.isfinite(sc.cast_rays(o3d.core.Tensor(shadow_rays))["t_hit"].numpy())

    base = np.asarray(geom_colour)[gid_safe]
    if env.cluttered:  # wood grain on the ENV2 table
        grain = 0.08 * np.sin(points[..., 0] * 90.0 + 3.0 * np.sin(points[..., 1] * 13.0))
        base = np.where((instance == TABLE_ID)[..., None], base * (1.0 + grain[..., None]), base)
    lambert = np.clip(normals @ LIGHT, 0.0, 1.0)
    light = 0.42 + 0.58 * lambert * np.where(shadow, 0.35, 1.0)
    rgb = np.where(valid[..., None], base * light[..., None], BACKGROUND)
    rgb = rgb + rng.normal(0.0, noise, rgb.shape)
    rgb8 = (np.clip(rgb, 0, 1) * 255).round().astype(np.uint8)
    depth = np.where(valid, t * z_per_t, np.nan).astype(np.float32)
    return Rendered(
        rgb8,
        depth,
        instance,
        np.asarray(centers, np.float32).reshape(-1, 3),
        np.asarray(extents, np.float32).reshape(-1, 3),
    )


def instance_boxes(
    instance: np.ndarray, ids: np.ndarray, min_pixels: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """(len(ids), 4) boxes covering each id's visible pixels ([u, u + 1) squares) and pixel counts."""
    h, w = instance.shape
    flat = instance.reshape(-1)
    us = np.tile(np.arange(w), h)
    vs = np.repeat(np.arange(h), w)
    boxes = np.full((len(ids), 4), np.nan, np.float32)
    counts = np.zeros(len(ids), np.int64)
    for k, i in enumerate(ids):
        m = flat == i
        n = int(m.sum())
        counts[k] = n
        if n >= min_pixels:
            boxes[k] = (us[m].min(), vs[m].min(), us[m].max() + 1, vs[m].max() + 1)
    return boxes, counts
