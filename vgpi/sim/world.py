"""Tabletop layouts and camera poses of the two simulated environments.

World frame: the table top is the plane z = 0, x points to the right of the robot, y away from it
(the robot stands at y < 0 and the camera looks from behind it), z up. Objects stand on the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgpi.sim.catalog import CATEGORIES, ENV_CATEGORIES


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: OpenCV intrinsics (integer pixel centres) and its pose in the world."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    eye: tuple[float, float, float]
    target: tuple[float, float, float]

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], np.float64)

    @property
    def rotation(self) -> np.ndarray:
        """Camera-to-world rotation: camera x right, y down, z forward."""
        eye, target = np.array(self.eye), np.array(self.target)
        f = (target - eye) / np.linalg.norm(target - eye)
        r = np.cross(f, [0.0, 0.0, 1.0])
        r /= np.linalg.norm(r)
        d = np.cross(f, r)
        return np.stack([r, d, f], 1)

    @property
    def pose(self) -> np.ndarray:
        """4 x 4 camera-to-world transform."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.eye
        return T

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 2) pixel coordinates (integer = pixel centre) of world points."""
        pc = (np.asarray(points_world, np.float64) - np.array(self.eye)) @ self.rotation
        return np.stack(
            [self.fx * pc[:, 0] / pc[:, 2] + self.cx, self.fy * pc[:, 1] / pc[:, 2] + self.cy], 1
        )


@dataclass(frozen=True)
class EnvSpec:
    """What makes an environment: image size, camera, table, layout area, clutter."""

    name: str
    camera: Camera
    table_size: tuple[float, float]  # x, y extent (m); the table spans y from -0.15
    table_colour: tuple[float, float, float]
    area: tuple[float, float, float, float]  # where objects may stand: x0, x1, y0, y1
    size_scale: float  # multiplies category sizes
    cluttered: bool


ENVS: dict[str, EnvSpec] = {
    "env1": EnvSpec(
        name="env1",
        camera=Camera(372, 216, 300.0, 300.0, 185.5, 107.5, (0.0, -0.42, 0.62), (0.0, 0.33, 0.0)),
        table_size=(1.5, 1.1),
        table_colour=(0.90, 0.90, 0.88),
        area=(-0.46, 0.46, 0.05, 0.62),
        size_scale=1.0,
        cluttered=False,
    ),
    "env2": EnvSpec(
        name="env2",
        camera=Camera(372, 216, 345.0, 345.0, 185.5, 107.5, (0.15, -0.36, 0.56), (0.0, 0.30, 0.02)),
        table_size=(1.3, 0.95),
        table_colour=(0.62, 0.48, 0.34),
        area=(-0.36, 0.36, 0.06, 0.54),
        size_scale=1.45,
        cluttered=True,
    ),
}


@dataclass(frozen=True)
class SimObject:
    """One object on the table: what it is and where it stands (world frame)."""

    instance_id: int
    category: str
    colour: str
    position: tuple[float, float]  # x, y on the table
    yaw: float
    size: float
    height: float
    radius: float  # footprint radius used to keep objects apart


def sample_layout(env: EnvSpec, n_objects: int, rng: np.random.Generator) -> list[SimObject]:
    """Objects on the table, with several of the same category and colour (as the real scenes are)."""
    names = ENV_CATEGORIES[env.name]
    n_kinds = int(np.clip(rng.integers(2, 6), 1, n_objects))
    kinds = list(rng.choice(names, size=n_kinds, replace=False))
    objects: list[SimObject] = []
    x0, x1, y0, y1 = env.area
    tries = 0
    while len(objects) < n_objects and tries < 4000:
        tries += 1
        cat = CATEGORIES[
            kinds[int(rng.integers(len(kinds)))]
            if rng.random() < 0.85
            else names[int(rng.integers(len(names)))]
        ]
        same = [o for o in objects if o.category == cat.name]
        if same and rng.random() < 0.45:
            colour = same[int(rng.integers(len(same)))].colour  # a twin: same category and colour
        else:
            colour = cat.colours[int(rng.integers(len(cat.colours)))]
        size = float(rng.uniform(*cat.size)) * env.size_scale
        height = float(rng.uniform(*cat.height)) * env.size_scale if cat.height[1] > 0 else 0.0
        radius = _footprint(cat.shape, size)
        x = float(rng.uniform(x0 + radius, x1 - radius))
        y = float(rng.uniform(y0 + radius, y1 - radius))
        if any(
            np.hypot(x - o.position[0], y - o.position[1]) < radius + o.radius + 0.015
            for o in objects
        ):
            continue
        objects.append(
            SimObject(
                len(objects) + 1,
                cat.name,
                colour,
                (x, y),
                float(rng.uniform(-0.6, 0.6)),
                size,
                height,
                radius,
            )
        )
    return objects


def _footprint(shape: str, size: float) -> float:
    return {
        "cup": size * 1.35,
        "box": size * 1.3,
        "toy": size * 1.25,
        "banana": size * 0.95,
        "shoe": size * 1.05,
        "cap": size * 1.25,
        "bear": size * 1.25,
    }.get(shape, size * 1.05)
