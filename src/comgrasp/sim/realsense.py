"""RealSense D415 / D455 depth camera models: pinhole intrinsics, range limits and noise figures.

Intrinsics follow from the published depth fields of view (D415 65 x 40 deg, D455 87 x 58 deg)
for the 16:9 modes; the 4:3 mode 640x480 is the 848x480 mode cropped at the sides, as the
sensor does, so it keeps that mode's focal length. Min-Z per resolution comes from the
datasheet table the thesis quotes (seed file 000_9de0d789c8269500.txt, Fig. 5.1): the D415 at
424x240 sees from 160 mm. Depth noise of a stereo camera grows with z^2:
``sigma_z = z^2 * subpixel / (f_px * baseline)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Literal

RealSenseModel = Literal["D415", "D455"]

#: Depth field of view (horizontal, vertical) in degrees, from the product datasheets.
DEPTH_FOV_DEG: Final[dict[str, tuple[float, float]]] = {
    "D415": (65.0, 40.0),
    "D455": (87.0, 58.0),
}

#: Stereo baseline in metres.
BASELINE_M: Final[dict[str, float]] = {"D415": 0.055, "D455": 0.095}

#: Upper end of the ideal range in metres (datasheets: D415 up to 10 m, D455 up to 6 m).
MAX_Z_M: Final[dict[str, float]] = {"D415": 10.0, "D455": 6.0}

#: Min-Z in millimetres per (width, height), seed Fig. 5.1 (D410/D415 and D450/D455 columns).
MIN_Z_MM: Final[dict[str, dict[tuple[int, int], int]]] = {
    "D415": {
        (1280, 720): 450,
        (848, 480): 310,
        (640, 480): 310,
        (640, 360): 240,
        (480, 270): 180,
        (424, 240): 160,
    },
    "D455": {
        (1280, 720): 520,
        (848, 480): 350,
        (640, 480): 320,
        (640, 360): 260,
        (480, 270): 200,
        (424, 240): 180,
    },
}

#: Subpixel disparity accuracy (RealSense whitepapers quote 0.05 to 0.1 px; 0.08 is typical).
DEFAULT_SUBPIXEL_PX: Final = 0.08
#: Share of valid pixels randomly reported as holes (speckle, texture-less patches).
DEFAULT_HOLE_RATE: Final = 0.01
#: Pixels whose ray meets the surface at a cosine below this are holes (grazing incidence).
DEFAULT_MIN_INCIDENCE_COS: Final = 0.05

#: Default resolutions: the in-hand D415 as the thesis ran it, a small scene D455 for fixtures.
DEFAULT_IN_HAND_RESOLUTION: Final = (424, 240)
DEFAULT_SCENE_RESOLUTION: Final = (424, 240)
#: RealSense D4xx default depth scale (``depth_units``): 1 mm per count.
DEFAULT_DEPTH_UNIT_M: Final = 0.001


@dataclass(frozen=True)
class CameraModel:
    """A pinhole depth camera with RealSense-like range limits, noise and holes (pixels, metres)."""

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    min_z_m: float
    max_z_m: float
    baseline_m: float
    subpixel: float = DEFAULT_SUBPIXEL_PX
    hole_rate: float = DEFAULT_HOLE_RATE
    min_incidence_cos: float = DEFAULT_MIN_INCIDENCE_COS
    #: Depth quantum: RealSense D4xx cameras report uint16 depth in units of 1 mm by default.
    depth_unit_m: float = DEFAULT_DEPTH_UNIT_M
    #: Points farther than this are dropped (realsense-ros ``clip_distance``); 0 = off.
    clip_distance_m: float = 0.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            msg = f"{self.name}: resolution must be positive, got {self.width}x{self.height}"
            raise ValueError(msg)
        for label, value in (("fx", self.fx), ("fy", self.fy), ("baseline_m", self.baseline_m)):
            if not (math.isfinite(value) and value > 0.0):
                msg = f"{self.name}: {label} must be positive and finite, got {value}"
                raise ValueError(msg)
        if not (math.isfinite(self.cx) and math.isfinite(self.cy)):
            msg = f"{self.name}: principal point must be finite, got ({self.cx}, {self.cy})"
            raise ValueError(msg)
        if not (0.0 <= self.min_z_m < self.max_z_m and math.isfinite(self.max_z_m)):
            msg = f"{self.name}: need 0 <= min_z_m < max_z_m, got {self.min_z_m}, {self.max_z_m}"
            raise ValueError(msg)
        if not (math.isfinite(self.subpixel) and self.subpixel >= 0.0):
            msg = f"{self.name}: subpixel must be >= 0, got {self.subpixel}"
            raise ValueError(msg)
        if not (0.0 <= self.hole_rate < 1.0):
            msg = f"{self.name}: hole_rate must lie in [0, 1), got {self.hole_rate}"
            raise ValueError(msg)
        if not (math.isfinite(self.depth_unit_m) and self.depth_unit_m >= 0.0):
            msg = f"{self.name}: depth_unit_m must be >= 0, got {self.depth_unit_m}"
            raise ValueError(msg)
        if not (math.isfinite(self.clip_distance_m) and self.clip_distance_m >= 0.0):
            msg = f"{self.name}: clip_distance_m must be >= 0 (0 = off), got {self.clip_distance_m}"
            raise ValueError(msg)
        if not (0.0 <= self.min_incidence_cos < 1.0):
            msg = f"{self.name}: min_incidence_cos must lie in [0, 1), got {self.min_incidence_cos}"
            raise ValueError(msg)

    def k_matrix(self) -> list[list[float]]:
        """3 x 3 pinhole matrix K (row major), as in sensor_msgs/CameraInfo."""
        return [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]

    def depth_sigma_m(self, z_m: float) -> float:
        """Standard deviation of the depth at range ``z_m`` (stereo: grows with z^2)."""
        return z_m * z_m * self.subpixel / (self.fx * self.baseline_m)

    def as_dict(self) -> dict[str, float | int | str]:
        """Plain dict for the session's calibration record."""
        return {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "min_z_m": self.min_z_m,
            "max_z_m": self.max_z_m,
            "baseline_m": self.baseline_m,
            "subpixel": self.subpixel,
            "hole_rate": self.hole_rate,
            "min_incidence_cos": self.min_incidence_cos,
            "depth_unit_m": self.depth_unit_m,
            "clip_distance_m": self.clip_distance_m,
        }


def supported_resolutions(model: RealSenseModel) -> list[tuple[int, int]]:
    """The (width, height) pairs of the datasheet table for ``model``, largest first."""
    if model not in MIN_Z_MM:
        msg = f"unknown RealSense model {model!r}; known: {sorted(MIN_Z_MM)}"
        raise ValueError(msg)
    return list(MIN_Z_MM[model])


def realsense(
    model: RealSenseModel,
    width: int,
    height: int,
    *,
    subpixel: float = DEFAULT_SUBPIXEL_PX,
    hole_rate: float = DEFAULT_HOLE_RATE,
    min_incidence_cos: float = DEFAULT_MIN_INCIDENCE_COS,
    depth_unit_m: float = DEFAULT_DEPTH_UNIT_M,
    clip_distance_m: float = 0.0,
) -> CameraModel:
    """Depth camera model of a D415 or D455 at one of the datasheet resolutions."""
    resolutions = supported_resolutions(model)
    if (width, height) not in resolutions:
        listed = ", ".join(f"{w}x{h}" for w, h in resolutions)
        msg = f"{model} has no depth mode {width}x{height} in the datasheet table; use {listed}"
        raise ValueError(msg)
    hfov_deg, vfov_deg = DEPTH_FOV_DEG[model]
    # 640x480 is the 848x480 mode cropped at the sides: same focal length.
    fov_width = 848 if (width, height) == (640, 480) else width
    fx = (fov_width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    fy = (height / 2.0) / math.tan(math.radians(vfov_deg) / 2.0)
    return CameraModel(
        name=f"{model}@{width}x{height}",
        width=width,
        height=height,
        fx=fx,
        fy=fy,
        cx=(width - 1) / 2.0,
        cy=(height - 1) / 2.0,
        min_z_m=MIN_Z_MM[model][(width, height)] / 1000.0,
        max_z_m=MAX_Z_M[model],
        baseline_m=BASELINE_M[model],
        subpixel=subpixel,
        hole_rate=hole_rate,
        min_incidence_cos=min_incidence_cos,
        depth_unit_m=depth_unit_m,
        clip_distance_m=clip_distance_m,
    )


def in_hand_d415(width: int = 424, height: int = 240) -> CameraModel:
    """The in-hand D415, by default at 424x240 as the thesis ran it (min-Z 160 mm)."""
    return realsense("D415", width, height)


def scene_d455(width: int = 424, height: int = 240) -> CameraModel:
    """The scene D455; a low default resolution keeps fixtures small."""
    return realsense("D455", width, height)
