"""The pinhole ray grid shared by the twin's rendered cameras and the real RealSense streams.

One function, so a real depth image becomes a cloud with the same per-pixel rays (and so the
same float32 bits) as the twin's raycast: ``point = ray * z``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray


@lru_cache(maxsize=16)
def pixel_rays(
    width: int, height: int, fx: float, fy: float, cx: float, cy: float
) -> NDArray[np.float32]:
    """Ray directions (H, W, 3) with z = 1 of every pixel, so a ray's hit distance is its z;
    computed in float64 and stored as float32, read-only (cached)."""
    u = (np.arange(width, dtype=np.float64) - cx) / fx
    v = (np.arange(height, dtype=np.float64) - cy) / fy
    rays = np.empty((height, width, 3), dtype=np.float32)
    rays[..., 0] = u[np.newaxis, :]
    rays[..., 1] = v[:, np.newaxis]
    rays[..., 2] = 1.0
    rays.setflags(write=False)
    return rays


__all__ = ["pixel_rays"]
