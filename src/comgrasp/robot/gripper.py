"""Geometry of the cell's parallel-jaw gripper (the xArm Gripper's size and stroke), in link_tcp.

link_tcp: z is the approach direction (from the palm toward the fingertips), the jaws close
along y, x lies along the pads' width. The TCP sits midway between the pad centres. Physics,
camera rendering and candidate collision checks all use these boxes, so the gripper they see is
one and the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GripperBox:
    """One box of the gripper: name, half extents (m) and pose in link_tcp."""

    name: str
    half_extents_m: tuple[float, float, float]
    tcp_from_box: FloatArray  # (4, 4)


@dataclass(frozen=True)
class GripperGeometry:
    """Sizes of the gripper (metres, kilograms); defaults follow the xArm Gripper (stroke 86 mm)."""

    stroke_m: float = 0.086  # widest opening between the pads
    pad_width_m: float = 0.020  # along TCP x
    pad_length_m: float = 0.025  # along TCP z, centred on the TCP
    finger_thickness_m: float = 0.008  # along TCP y
    finger_length_m: float = 0.060  # along TCP z, from the tip up to the palm
    palm_size_m: tuple[float, float, float] = (0.060, 0.140, 0.050)  # full x, y, z
    palm_mass_kg: float = 0.80
    finger_mass_kg: float = 0.05

    def __post_init__(self) -> None:
        values = {
            "stroke_m": self.stroke_m,
            "pad_width_m": self.pad_width_m,
            "pad_length_m": self.pad_length_m,
            "finger_thickness_m": self.finger_thickness_m,
            "finger_length_m": self.finger_length_m,
            "palm_mass_kg": self.palm_mass_kg,
            "finger_mass_kg": self.finger_mass_kg,
        }
        for name, value in values.items():
            if not (math.isfinite(value) and value > 0.0):
                msg = f"gripper {name} must be positive, got {value}"
                raise ValueError(msg)
        if len(self.palm_size_m) != 3 or min(self.palm_size_m) <= 0.0:
            msg = f"gripper palm_size_m must be 3 positive sizes, got {self.palm_size_m}"
            raise ValueError(msg)
        if self.finger_length_m < self.pad_length_m:
            msg = "gripper finger_length_m must be at least pad_length_m"
            raise ValueError(msg)
        if self.palm_size_m[1] < self.stroke_m + 2.0 * self.finger_thickness_m:
            msg = "gripper palm must be wide enough to carry the open fingers"
            raise ValueError(msg)

    @property
    def tip_z_m(self) -> float:
        """z of the fingertips in link_tcp (the TCP lies this far above the tips)."""
        return self.pad_length_m / 2.0

    @property
    def palm_bottom_z_m(self) -> float:
        """z of the palm's lower face in link_tcp."""
        return self.tip_z_m - self.finger_length_m

    def check_opening(self, opening_m: float) -> None:
        """Raise ValueError unless ``0 <= opening_m <= stroke_m``."""
        if not (0.0 <= opening_m <= self.stroke_m + 1e-9):
            msg = f"gripper opening must lie in [0, {self.stroke_m}] m, got {opening_m}"
            raise ValueError(msg)

    def boxes(self, opening_m: float) -> list[GripperBox]:
        """Palm and two finger boxes with the pads ``opening_m`` apart."""
        self.check_opening(opening_m)
        finger_half = (
            self.pad_width_m / 2.0,
            self.finger_thickness_m / 2.0,
            self.finger_length_m / 2.0,
        )
        finger_z = self.tip_z_m - self.finger_length_m / 2.0
        finger_y = opening_m / 2.0 + self.finger_thickness_m / 2.0
        palm_half = (
            self.palm_size_m[0] / 2.0,
            self.palm_size_m[1] / 2.0,
            self.palm_size_m[2] / 2.0,
        )
        palm_z = self.palm_bottom_z_m - self.palm_size_m[2] / 2.0
        return [
            GripperBox("palm", palm_half, _translation(0.0, 0.0, palm_z)),
            GripperBox("finger_left", finger_half, _translation(0.0, finger_y, finger_z)),
            GripperBox("finger_right", finger_half, _translation(0.0, -finger_y, finger_z)),
        ]

    def meshes(self, opening_m: float) -> list[tuple[trimesh.Trimesh, FloatArray]]:
        """Box meshes of :meth:`boxes` with their ``tcp_from_mesh``, for rendering."""
        return [
            (trimesh.creation.box(extents=[2.0 * h for h in box.half_extents_m]), box.tcp_from_box)
            for box in self.boxes(opening_m)
        ]


def _translation(x: float, y: float, z: float) -> FloatArray:
    m = np.eye(4, dtype=np.float64)
    m[:3, 3] = (x, y, z)
    return m
