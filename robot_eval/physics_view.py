"""Pictures of the MuJoCo replay from the scene's own camera, before and after the episode: what
the paper's human judges looked at, rendered with Open3D's ray casting (no OpenGL needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

TABLE_RGB = np.array([0.85, 0.84, 0.80])
TARGET_RGB = np.array([0.90, 0.25, 0.20])
OTHER_RGB = np.array([0.35, 0.55, 0.85])
LIGHT = np.array([0.3, -0.4, 0.87]) / np.linalg.norm([0.3, -0.4, 0.87])


def _mesh(geom: str, size: list[float], pose: list[float]):
    import open3d as o3d

    g = o3d.geometry.TriangleMesh
    if geom == "sphere":
        m = g.create_sphere(radius=size[0], resolution=16)
    elif geom == "cylinder":
        m = g.create_cylinder(radius=size[0], height=2 * size[1], resolution=24)
    else:
        m = g.create_box(2 * size[0], 2 * size[1], 2 * size[2])
        m.translate((-size[0], -size[1], -size[2]))
    w, x, y, z = pose[3:]
    m.rotate(g.get_rotation_matrix_from_quaternion((w, x, y, z)), center=(0, 0, 0))
    m.translate(pose[:3])
    return m


def render_state(environment: str, bodies: list[dict], target: int, when: str) -> np.ndarray:
    """(H, W, 3) uint8: the table and the simulated bodies at `when` ("start" or "final")."""
    import open3d as o3d

    from vgpi.sim.render import camera_rays
    from vgpi.sim.world import ENVS

    env = ENVS[environment]
    sc = o3d.t.geometry.RaycastingScene()
    colours = [TABLE_RGB]
    tx, ty = env.table_size
    table = o3d.geometry.TriangleMesh.create_box(tx, ty, 0.04)
    table.translate((-tx / 2, -0.15, -0.04))
    sc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(table))
    for b in bodies:
        sc.add_triangles(
            o3d.t.geometry.TriangleMesh.from_legacy(_mesh(b["geom"], b["size"], b[when]))
        )
        colours.append(TARGET_RGB if b["id"] == target else OTHER_RGB)
    rays, _ = camera_rays(env)
    hit = sc.cast_rays(o3d.core.Tensor(rays))
    valid = np.isfinite(hit["t_hit"].numpy())
    gid = np.where(valid, hit["geometry_ids"].numpy().astype(np.int64), 0)
    normals = hit["primitive_normals"].numpy().astype(np.float64)
    flip = np.sum(normals * rays[..., 3:], -1) > 0
    normals[flip] *= -1
    shade = 0.45 + 0.55 * np.clip(normals @ LIGHT, 0, 1)
    rgb = np.where(valid[..., None], np.asarray(colours)[gid] * shade[..., None], 0.15)
    return (np.clip(rgb, 0, 1) * 255).round().astype(np.uint8)


def before_after(scene, episode) -> np.ndarray | None:
    """The camera image beside the simulated start and end of one episode, labelled."""
    import cv2

    from vgpi.models.get import decode_rgb

    physics = episode.physics
    if not physics or not physics.get("bodies"):
        return None
    target = physics.get("target")
    panels = [decode_rgb(scene.read_image_bytes())]
    panels += [
        render_state(scene.environment, physics["bodies"], target, w) for w in ("start", "final")
    ]
    row = np.concatenate(
        [cv2.resize(p, (panels[0].shape[1], panels[0].shape[0])) for p in panels], 1
    )
    row = cv2.resize(row, None, fx=1.5, fy=1.5, interpolation=cv2.INTER_LINEAR)
    label = episode.reason or "pick and place succeeded"
    for text, x in (
        (f"{episode.uid}: {label}"[:90], 6),
        ("before", row.shape[1] // 3 + 6),
        ("after", 2 * row.shape[1] // 3 + 6),
    ):
        cv2.putText(row, text, (x, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(
            row, text, (x, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
        )
    return row


def physics_figures(results: list, scenes: dict, out: Path, sheet_rows: int = 12) -> list[Path]:
    """One before/after PNG per outcome kind, and a contact sheet of the first `sheet_rows`
    episodes (successes and failures as they come)."""
    from vgpi.preview import write_png

    written, seen, rows = [], set(), []
    for r in results:
        row = None
        kind = (r.reason or "success").split(":")[0]
        if kind not in seen:
            row = before_after(scenes[r.image_id], r)
            if row is not None:
                seen.add(kind)
                name = "physics_" + "".join(c if c.isalnum() else "-" for c in kind)[:40] + ".png"
                written.append(write_png(row, out / name))
        if len(rows) < sheet_rows:
            row = row if row is not None else before_after(scenes[r.image_id], r)
            if row is not None:
                rows.append(row)
    if rows:
        written.append(write_png(np.concatenate(rows, 0), out / "physics_contact_sheet.png"))
    return written
