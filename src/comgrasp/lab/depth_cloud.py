"""Depth image -> organized point cloud: the one conversion of the live cameras and the import.

A RealSense depth frame is uint16 counts of ``depth_units`` metres; 0 means no depth. Each
pixel (u, v) with depth z deprojects through the stream's pinhole intrinsics as
``x = (u - ppx) / fx * z``, ``y = (v - ppy) / fy * z`` (librealsense's
``rs2_deproject_pixel_to_point`` for a stream without distortion, which is what D4xx depth
streams report), through the same ray grid as the twin's cameras
(:func:`comgrasp.pinhole.pixel_rays`): (H, W, 3) float32 in the depth optical frame, NaN
where there is no depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from comgrasp import pinhole
from comgrasp.errors import ComgraspError

#: Distortion models whose zero coefficients mean a plain pinhole (librealsense's names).
PINHOLE_MODELS = ("none", "brown_conrady", "inverse_brown_conrady", "modified_brown_conrady")


class DepthStreamError(ComgraspError):
    """A depth stream the conversion cannot read truthfully (bad intrinsics, distortion)."""


@dataclass(frozen=True)
class DepthIntrinsics:
    """Pinhole intrinsics of one depth stream, as the stream reports them (pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float
    model: str = "none"
    coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            msg = f"depth stream {self.width}x{self.height}: resolution must be positive"
            raise DepthStreamError(msg)
        if not all(math.isfinite(v) and v > 0 for v in (self.fx, self.fy)):
            msg = f"depth stream: focal lengths must be positive, got {self.fx}, {self.fy}"
            raise DepthStreamError(msg)
        if not (math.isfinite(self.ppx) and math.isfinite(self.ppy)):
            msg = f"depth stream: principal point must be finite, got {self.ppx}, {self.ppy}"
            raise DepthStreamError(msg)
        if any(c != 0.0 for c in self.coeffs) and self.model != "none":
            msg = f"depth stream: distortion {self.model} with coefficients {list(self.coeffs)}"
            msg += " is not supported (D4xx depth streams report none)"
            raise DepthStreamError(msg)

    def as_dict(self) -> dict[str, object]:
        """Plain dict for the session's calibration record."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "ppx": self.ppx,
            "ppy": self.ppy,
            "model": self.model,
            "coeffs": list(self.coeffs),
        }


def _rays(intrinsics: DepthIntrinsics) -> NDArray[np.float32]:
    """Per-pixel rays with z = 1: the twin's own grid (:func:`comgrasp.pinhole.pixel_rays`)."""
    i = intrinsics
    return pinhole.pixel_rays(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy)


def cloud_from_depth(
    depth: NDArray[np.uint16],
    intrinsics: DepthIntrinsics,
    depth_unit_m: float,
    *,
    clip_distance_m: float = 0.0,
) -> NDArray[np.float32]:
    """Organized (H, W, 3) float32 cloud of a depth image; NaN where depth is 0 or clipped.

    ``clip_distance_m`` drops points beyond it (realsense-ros ``clip_distance``; 0 = off).
    """
    image = np.asarray(depth)
    if image.dtype != np.uint16 or image.shape != (intrinsics.height, intrinsics.width):
        msg = f"depth image {image.dtype} {image.shape} does not match the stream's "
        msg += f"{intrinsics.width}x{intrinsics.height} z16"
        raise DepthStreamError(msg)
    if not (math.isfinite(depth_unit_m) and depth_unit_m > 0.0):
        msg = f"depth units must be positive metres per count, got {depth_unit_m}"
        raise DepthStreamError(msg)
    z = image.astype(np.float32) * np.float32(depth_unit_m)
    points = _rays(intrinsics) * z[..., np.newaxis]
    missing = image == 0
    if clip_distance_m > 0.0:
        missing |= z > np.float32(clip_distance_m)
    points[missing] = np.nan
    return points


def colour_on_depth(
    points: NDArray[np.float32],
    colour: NDArray[np.uint8],
    colour_intrinsics: DepthIntrinsics,
    depth_to_colour: NDArray[np.float64],
) -> NDArray[np.uint8]:
    """The colour of every depth pixel: each point projected into the colour image.

    ``depth_to_colour`` is the 4 x 4 extrinsic of the depth stream to the colour stream (as
    librealsense's ``get_extrinsics_to`` gives it). Pixels without depth, or whose point falls
    outside the colour image, are black.
    """
    h, w = points.shape[:2]
    out = np.zeros((h, w, 3), dtype=np.uint8)
    image = np.asarray(colour)
    if image.shape[:2] != (colour_intrinsics.height, colour_intrinsics.width):
        msg = f"colour image {image.shape} does not match its stream's "
        msg += f"{colour_intrinsics.width}x{colour_intrinsics.height}"
        raise DepthStreamError(msg)
    flat = points.reshape(-1, 3).astype(np.float64)
    valid = np.isfinite(flat[:, 2])
    p = flat[valid] @ depth_to_colour[:3, :3].T + depth_to_colour[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(colour_intrinsics.fx * p[:, 0] / p[:, 2] + colour_intrinsics.ppx)
        v = np.rint(colour_intrinsics.fy * p[:, 1] / p[:, 2] + colour_intrinsics.ppy)
    inside = (p[:, 2] > 0) & (u >= 0) & (u < colour_intrinsics.width)
    inside &= (v >= 0) & (v < colour_intrinsics.height)
    rows = np.flatnonzero(valid)[inside]
    sampled = image[v[inside].astype(np.intp), u[inside].astype(np.intp)]
    out.reshape(-1, 3)[rows] = sampled[:, :3]
    return out


__all__ = [
    "PINHOLE_MODELS",
    "DepthIntrinsics",
    "DepthStreamError",
    "cloud_from_depth",
    "colour_on_depth",
]
