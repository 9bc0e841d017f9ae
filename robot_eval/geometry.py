"""Point-cloud geometry of the replay: organised clouds, points in a box, table planes, rays.

Table removal two ways:

- per box (the paper's and the official robot code's way): Open3D `segment_plane` on the
  points inside the predicted box, the dominant plane's inliers removed;
- whole scene: one `segment_plane` on the scene's cloud, done once per scene; the points of a
  box within `threshold` of that plane (or under it) are removed.

Open3D's RANSAC is reproducible only when seeded before every call and run on one thread, so
every call here does both. Points go to `Vector3dVector` as float64 (float32 is hundreds of
times slower there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PLANE_THRESHOLD = 0.01  # metres, as the official robot code


def organized_points(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W, 3) camera-frame points of a depth map (OpenCV intrinsics, integer pixel centres); NaN where no depth."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    z = np.where(depth > 0, depth, np.nan).astype(np.float64)
    return np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], -1)


def box_pixels(box: np.ndarray, width: int, height: int) -> tuple[slice, slice]:
    """The pixel rows and columns a continuous xyxy box covers (pixel squares [u, u + 1))."""
    x1, y1, x2, y2 = np.asarray(box, np.float64)
    c0, c1 = int(np.clip(np.floor(x1), 0, width)), int(np.clip(np.ceil(x2), 0, width))
    r0, r1 = int(np.clip(np.floor(y1), 0, height)), int(np.clip(np.ceil(y2), 0, height))
    return slice(r0, r1), slice(c0, c1)


def points_in_box(points: np.ndarray, box: np.ndarray) -> np.ndarray:
    """(N, 3) finite points of the organised cloud inside the box."""
    rows, cols = box_pixels(box, points.shape[1], points.shape[0])
    p = points[rows, cols].reshape(-1, 3)
    return p[np.isfinite(p).all(1)]


def _o3d_cloud(points: np.ndarray):
    import open3d as o3d

    return o3d.geometry.PointCloud(
        o3d.utility.Vector3dVector(np.ascontiguousarray(points, np.float64))
    )


def segment_plane(
    points: np.ndarray, threshold: float = PLANE_THRESHOLD, iterations: int = 200, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Open3D RANSAC plane (a, b, c, d with ax + by + cz + d = 0, normal towards the camera) and
    the inlier mask; seeded and single-threaded so the same input gives the same plane."""
    import open3d as o3d

    o3d.utility.random.seed(seed)
    o3d.utility.set_max_threads(1)
    plane, inliers = _o3d_cloud(points).segment_plane(threshold, 3, iterations)
    plane = np.asarray(plane, np.float64)
    if plane[3] < 0:  # the camera (origin) on the positive side
        plane = -plane
    mask = np.zeros(len(points), bool)
    mask[np.asarray(inliers, int)] = True
    return plane, mask


def plane_distance(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Signed distances to the plane, positive on the camera's side."""
    n = plane[:3] / np.linalg.norm(plane[:3])
    return points @ n + plane[3] / np.linalg.norm(plane[:3])


def scene_table_plane(points: np.ndarray, seed: int = 0, sample: int = 20000) -> np.ndarray:
    """The dominant plane of the whole scene (the table), fitted once on a seeded subsample."""
    p = points.reshape(-1, 3)
    p = p[np.isfinite(p).all(1)]
    if len(p) > sample:
        p = p[np.random.default_rng(seed).choice(len(p), sample, replace=False)]
    plane, _ = segment_plane(p, iterations=1000, seed=seed)
    return plane


def largest_cluster(points: np.ndarray, eps: float = 0.02, min_points: int = 10) -> np.ndarray:
    """The points of the largest DBSCAN cluster (all points when clustering finds none)."""
    import open3d as o3d

    o3d.utility.set_max_threads(1)
    labels = np.asarray(_o3d_cloud(points).cluster_dbscan(eps, min_points))
    if len(labels) == 0 or labels.max() < 0:
        return points
    best = np.bincount(labels[labels >= 0]).argmax()
    return points[labels == best]


def ray_plane(pixel: tuple[float, float], K: np.ndarray, plane: np.ndarray) -> np.ndarray | None:
    """Where the camera ray through a pixel (integer = centre) meets the plane; None if it does not."""
    d = np.array([(pixel[0] - K[0, 2]) / K[0, 0], (pixel[1] - K[1, 2]) / K[1, 1], 1.0])
    denom = plane[:3] @ d
    if abs(denom) < 1e-9:
        return None
    s = -plane[3] / denom
    return None if s <= 0 else d * s


def _remove_box_plane(
    points: np.ndarray, up_plane: np.ndarray | None, seed: int, max_tilt_deg: float = 15.0
) -> np.ndarray:
    """Per-box table removal: the box's dominant plane, restricted (when `up_plane` is given) to
    planes parallel to the table, as the official code's near-horizontal planes; a vertical face
    found first is set aside for the search but kept in the object's points. Up to three rounds."""
    search = np.arange(len(points))
    for k in range(3):
        if len(search) < 3:
            break
        plane, inliers = segment_plane(points[search], seed=seed + k)
        if up_plane is None:
            return np.delete(points, search[inliers], axis=0)
        cos = abs(plane[:3] @ up_plane[:3]) / (
            np.linalg.norm(plane[:3]) * np.linalg.norm(up_plane[:3])
        )
        if cos >= np.cos(np.radians(max_tilt_deg)):
            return np.delete(points, search[inliers], axis=0)
        search = search[~inliers]
    return points


@dataclass(frozen=True)
class PickResult:
    point: np.ndarray | None  # camera frame
    reason: str  # "" when a point was found


def pick_point(
    points: np.ndarray,
    box: np.ndarray,
    mode: str = "scene",
    scene_plane: np.ndarray | None = None,
    cluster: bool = False,
    seed: int = 0,
) -> PickResult:
    """Mean of the box's points once the table is removed (`mode` per-box or scene), as the paper."""
    h, w = points.shape[:2]
    x1, y1, x2, y2 = box
    if not (np.isfinite(box).all() and x2 > x1 and y2 > y1):
        return PickResult(None, "invalid box")
    if x2 <= 0 or y2 <= 0 or x1 >= w or y1 >= h:
        return PickResult(None, "box outside the image")
    p = points_in_box(points, box)
    if len(p) < 3:
        return PickResult(None, "fewer than 3 points with depth in the box")
    if mode == "box":
        p = _remove_box_plane(p, scene_plane, seed)
    elif mode == "scene":
        if scene_plane is None:
            raise ValueError("scene mode needs the scene's table plane")
        p = p[plane_distance(p, scene_plane) > PLANE_THRESHOLD]
    else:
        raise ValueError(f"unknown table removal mode {mode!r}")
    if len(p) < 3:
        return PickResult(None, "nothing left after table removal")
    if cluster:
        p = largest_cluster(p)
    return PickResult(p.mean(0), "")
