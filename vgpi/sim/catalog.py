"""What VGPI-Sim's tables hold: object categories (Visual Genome names), sizes, colours, shapes.

Sizes are metres, colours are Visual Genome attribute names with an RGB value each. Each
category builds its mesh from Open3D primitives; every part of an object shares its instance id.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.80, 0.10, 0.10),
    "blue": (0.12, 0.30, 0.85),
    "green": (0.15, 0.65, 0.20),
    "yellow": (0.95, 0.85, 0.15),
    "white": (0.93, 0.93, 0.93),
    "black": (0.10, 0.10, 0.10),
    "orange": (0.98, 0.55, 0.10),
    "pink": (0.95, 0.55, 0.70),
    "purple": (0.50, 0.20, 0.65),
    "brown": (0.50, 0.30, 0.15),
    "gray": (0.55, 0.55, 0.55),
}

# colours the simulated detector (and a person) easily mixes up
SIMILAR_COLOURS: dict[str, tuple[str, ...]] = {
    "red": ("orange", "pink"),
    "orange": ("red", "yellow"),
    "yellow": ("orange", "white"),
    "pink": ("red", "purple"),
    "purple": ("blue", "pink"),
    "blue": ("purple", "gray"),
    "green": ("gray",),
    "white": ("gray",),
    "gray": ("white", "black"),
    "black": ("gray",),
    "brown": ("black", "orange"),
}


@dataclass(frozen=True)
class Category:
    """One kind of object: its Visual Genome name, shape, size range (m) and usual colours."""

    name: str
    shape: str
    size: tuple[float, float]  # characteristic size range (radius or half-width), metres
    height: tuple[float, float]
    colours: tuple[str, ...]


CATEGORIES: dict[str, Category] = {
    c.name: c
    for c in (
        Category(
            "cup",
            "cup",
            (0.032, 0.042),
            (0.075, 0.10),
            ("red", "blue", "green", "yellow", "white", "pink", "black"),
        ),
        Category(
            "can",
            "cylinder",
            (0.030, 0.034),
            (0.11, 0.125),
            ("red", "blue", "green", "gray", "black", "yellow"),
        ),
        Category(
            "bottle",
            "bottle",
            (0.030, 0.038),
            (0.18, 0.24),
            ("green", "blue", "white", "red", "brown"),
        ),
        Category(
            "ball",
            "sphere",
            (0.028, 0.045),
            (0.0, 0.0),
            ("red", "blue", "yellow", "green", "white", "orange"),
        ),
        Category("bear", "bear", (0.045, 0.060), (0.0, 0.0), ("brown", "white", "pink", "yellow")),
        Category(
            "toy", "toy", (0.030, 0.045), (0.05, 0.08), ("red", "blue", "yellow", "green", "purple")
        ),
        Category(
            "box", "box", (0.035, 0.060), (0.05, 0.10), ("brown", "white", "red", "blue", "yellow")
        ),
        Category(
            "bowl", "bowl", (0.055, 0.075), (0.04, 0.06), ("white", "blue", "red", "green", "black")
        ),
        Category("banana", "banana", (0.075, 0.095), (0.022, 0.028), ("yellow", "green")),
        Category("apple", "sphere", (0.033, 0.040), (0.0, 0.0), ("red", "green", "yellow")),
        Category("orange", "sphere", (0.035, 0.042), (0.0, 0.0), ("orange",)),
        Category(
            "shoe", "shoe", (0.10, 0.13), (0.06, 0.08), ("white", "black", "red", "blue", "gray")
        ),
        Category(
            "cap", "cap", (0.070, 0.085), (0.0, 0.0), ("red", "blue", "black", "white", "green")
        ),
        Category(
            "flowers",
            "flowers",
            (0.035, 0.045),
            (0.14, 0.20),
            ("red", "pink", "yellow", "white", "purple"),
        ),
        Category("tomato", "sphere", (0.025, 0.032), (0.0, 0.0), ("red",)),
    )
}

# object categories per environment (ENV2 holds larger things, as the paper's ENV2 does)
ENV_CATEGORIES: dict[str, tuple[str, ...]] = {
    "env1": (
        "cup",
        "can",
        "bottle",
        "ball",
        "bear",
        "toy",
        "box",
        "bowl",
        "banana",
        "apple",
        "orange",
        "cap",
        "flowers",
        "tomato",
    ),
    "env2": (
        "cup",
        "can",
        "ball",
        "bear",
        "box",
        "bowl",
        "banana",
        "shoe",
        "cap",
        "apple",
    ),
}


def mesh_parts(category: Category, size: float, height: float, yaw: float, colour: str):
    """(legacy Open3D meshes, RGB) parts of one object standing at the origin on z = 0."""
    import open3d as o3d

    g = o3d.geometry.TriangleMesh
    rgb = np.array(COLOURS[colour])
    dark = rgb * 0.55 + 0.05
    light = np.clip(rgb * 0.6 + 0.4, 0, 1)
    parts: list[tuple[object, np.ndarray]] = []

    def cyl(r: float, h: float, z0: float, c: np.ndarray, res: int = 20) -> None:
        m = g.create_cylinder(radius=r, height=h, resolution=res, split=1)
        m.translate((0, 0, z0 + h / 2))
        parts.append((m, c))

    def sphere(r: float, center: tuple[float, float, float], c: np.ndarray, res: int = 10) -> None:
        m = g.create_sphere(radius=r, resolution=res)
        m.translate(center)
        parts.append((m, c))

    def box(
        w: float, d: float, h: float, center: tuple[float, float, float], c: np.ndarray
    ) -> None:
        m = g.create_box(w, d, h)
        m.translate((center[0] - w / 2, center[1] - d / 2, center[2] - h / 2))
        parts.append((m, c))

    s, h = size, height
    if category.shape == "cup":
        cyl(s, h, 0, rgb)
        cyl(s * 0.86, 0.004, h - 0.003, dark)  # the dark inside seen from above
        box(0.012, s * 0.7, h * 0.55, (s + 0.004, 0, h * 0.55), rgb)
    elif category.shape == "cylinder":
        cyl(s, h * 0.15, 0, np.array([0.75, 0.75, 0.78]))
        cyl(s, h * 0.7, h * 0.15, rgb)
        cyl(s, h * 0.15, h * 0.85, np.array([0.75, 0.75, 0.78]))
    elif category.shape == "bottle":
        cyl(s, h * 0.62, 0, rgb)
        cyl(s * 0.6, h * 0.12, h * 0.62, rgb)
        cyl(s * 0.38, h * 0.26, h * 0.74, light)
    elif category.shape == "sphere":
        sphere(s, (0, 0, s), rgb, 14)
        if category.name == "ball":  # a seam around the ball
            cyl(s * 1.01, s * 0.12, s * 0.94, light, 24)
        elif category.name == "apple":
            cyl(0.003, s * 0.45, s * 1.85, np.array([0.35, 0.22, 0.1]), 6)
            sphere(s * 0.22, (s * 0.2, 0, s * 2.0), np.array([0.2, 0.6, 0.2]), 5)
        elif category.name == "tomato":
            cyl(s * 0.35, s * 0.12, s * 1.9, np.array([0.15, 0.5, 0.15]), 8)
        elif category.name == "orange":
            sphere(s * 0.12, (0, 0, s * 2.0), np.array([0.45, 0.5, 0.15]), 5)
    elif category.shape == "bear":
        sphere(s, (0, 0, s), rgb)
        sphere(s * 0.7, (0, 0, 2 * s + s * 0.55), rgb)
        for dx in (-1, 1):
            sphere(s * 0.25, (dx * s * 0.5, 0, 2 * s + s * 1.1), dark, 6)
            sphere(s * 0.32, (dx * s * 0.85, -s * 0.2, s * 0.4), rgb, 6)
        sphere(s * 0.22, (0, -s * 0.62, 2 * s + s * 0.45), light, 6)
    elif category.shape == "toy":
        box(2 * s, 1.4 * s, h * 0.55, (0, 0, h * 0.275), rgb)
        sphere(s * 0.55, (0, 0, h * 0.55 + s * 0.5), light, 8)
    elif category.shape == "box":
        box(2 * s, 1.6 * s, h, (0, 0, h / 2), rgb)
        box(2 * s + 0.002, 0.01, h + 0.002, (0, 0, h / 2), dark)  # tape
    elif category.shape == "bowl":
        cyl(s * 0.55, h * 0.25, 0, rgb)
        cyl(s, h * 0.75, h * 0.25, rgb, 24)
        cyl(s * 0.88, 0.004, h - 0.003, dark, 24)
    elif category.shape == "banana":
        for i, t in enumerate(np.linspace(-1, 1, 5)):
            sphere(
                h * (1.0 - 0.25 * abs(t)),
                (t * s * 0.8, 0.35 * s * t * t, h),
                rgb if i % 4 else dark,
                8,
            )
    elif category.shape == "shoe":
        box(2 * s, 0.8 * s, h * 0.45, (0, 0, h * 0.225), rgb)
        box(0.9 * s, 0.75 * s, h * 0.55, (-0.5 * s, 0, h * 0.45 + h * 0.275), rgb)
        box(2 * s + 0.004, 0.8 * s + 0.004, h * 0.12, (0, 0, h * 0.06), np.array([0.9, 0.9, 0.9]))
    elif category.shape == "cap":
        m = g.create_sphere(radius=s * 0.75, resolution=12)
        verts = np.asarray(m.vertices)
        verts[:, 2] = np.maximum(verts[:, 2], 0) * 0.8
        m.vertices = o3d.utility.Vector3dVector(verts)
        parts.append((m, rgb))
        box(s * 1.0, s * 0.9, 0.008, (0, -s * 1.1, 0.004), rgb)
    elif category.shape == "flowers":
        cyl(s, h * 0.45, 0, np.array([0.55, 0.35, 0.2]))
        cyl(0.005, h * 0.4, h * 0.45, np.array([0.2, 0.55, 0.2]), 6)
        for k in range(5):
            a = 2 * np.pi * k / 5
            sphere(s * 0.45, (np.cos(a) * s * 0.6, np.sin(a) * s * 0.6, h * 0.9), rgb, 6)
    else:  # pragma: no cover - the catalog is closed
        raise ValueError(category.shape)
    rot = g.get_rotation_matrix_from_xyz((0.0, 0.0, yaw))
    for m, _ in parts:
        m.rotate(rot, center=(0, 0, 0))
    return parts
