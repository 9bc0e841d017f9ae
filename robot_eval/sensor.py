"""A structured-light / active-stereo RGB-D camera's depth errors, applied to a perfect depth map
so that the replay's point clouds look like the robot's (seeded; `vgpi replay --depth noisy`).

The parameters, with their sources:

- axial noise grows with the square of the distance: sigma_z(z) = 0.0012 + 0.0019 (z - 0.4)^2
  metres (Nguyen, Izadi and Lovell 2012, "Modeling Kinect Sensor Noise for Improved 3D
  Reconstruction and Tracking", 3DIMPVT, eq. for 10-60 degree surfaces); stereo cameras of the
  RealSense D400 family follow the same z^2 law (Intel, "Best-Known-Methods for Tuning Intel
  RealSense D400 Depth Cameras", RMS error = z^2 x subpixel / (focal x baseline));
- lateral noise of about 0.8 pixel at object edges (Nguyen et al. 2012): at depth edges the
  measured depth comes from a neighbour up to one pixel away;
- quantisation: depth in 1 mm units (the D400's default depth unit, the 16-bit PNGs' step);
- flying pixels at depth discontinuities (> 2 cm between neighbours): a mix of the two surfaces
  (Sabov and Krueger 2008, "Identification and correction of flying pixels in range camera
  data"), and missing values in the projector's shadow beside a near edge;
- holes: a small share of random invalid pixels, and more on dark, low-albedo surfaces, where
  the projected pattern is too faint (Khoshelham and Elberink 2012, Sensors 12(2)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthNoise:
    """The error model's parameters (defaults from the sources in the module docstring)."""

    sigma0: float = 0.0012  # m
    sigma2: float = 0.0019  # m per m^2 past z0
    z0: float = 0.4  # m
    quantum: float = 0.001  # m
    edge_jump: float = 0.02  # m between neighbours: a depth discontinuity
    flying: float = 0.5  # share of edge pixels given a mix of the two surfaces
    shadow: float = 0.3  # share of edge pixels on the far side lost in the projector's shadow
    dropout: float = 0.01  # random invalid pixels
    dark: float = 0.12  # luminance under which the pattern is too faint
    dark_dropout: float = 0.5  # share of dark pixels lost


def noisy_depth(
    depth: np.ndarray, seed: int, rgb: np.ndarray | None = None, noise: DepthNoise = DepthNoise()
) -> np.ndarray:
    """The depth map (metres, NaN = none) as the camera would measure it."""
    rng = np.random.default_rng(seed)
    z = np.asarray(depth, np.float64).copy()
    valid = np.isfinite(z) & (z > 0)
    sigma = noise.sigma0 + noise.sigma2 * np.square(np.clip(z - noise.z0, 0, None))
    z = z + rng.normal(0.0, 1.0, z.shape) * np.where(valid, sigma, 0.0)
    # depth edges: the largest jump to a 4-neighbour
    padded = np.pad(np.where(valid, depth, np.nan), 1, mode="edge")
    centre = padded[1:-1, 1:-1]
    neighbours = np.stack(
        [padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]], 0
    )
    with np.errstate(invalid="ignore"):
        jump = np.nanmax(np.abs(neighbours - centre[None]), 0)
        far = np.nanmax(neighbours, 0)
    edge = valid & (np.nan_to_num(jump) > noise.edge_jump)
    mix = edge & (rng.random(z.shape) < noise.flying)
    t = rng.random(z.shape)
    z = np.where(mix, t * z + (1 - t) * np.nan_to_num(far, nan=0.0), z)  # between the surfaces
    behind = edge & (np.nan_to_num(far) > 0) & (depth >= np.nan_to_num(far) - 1e-6)
    lost = (behind & (rng.random(z.shape) < noise.shadow)) | (rng.random(z.shape) < noise.dropout)
    if rgb is not None:
        lum = (np.asarray(rgb, np.float64)[..., :3] / 255.0) @ np.array([0.299, 0.587, 0.114])
        lost |= (lum < noise.dark) & (rng.random(z.shape) < noise.dark_dropout)
    z = np.round(z / noise.quantum) * noise.quantum
    z[~valid | lost | (z <= 0)] = np.nan
    return z.astype(np.float32)
