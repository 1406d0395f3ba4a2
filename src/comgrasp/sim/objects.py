"""Objects of the twin: parametric meshes like the thesis's 3D-printed set, with weight slots.

Every object lives in its own frame: x along the major (long) axis, z up, origin at the
centre of the footprint with z = 0 on the table face. Ground truth (mass, CoM, inertia)
comes from the printed body plus the inserted weights.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import NDArray


@dataclass(frozen=True)
class ObjectSpec:
    """One physical configuration of one geometry (a geometry with weights in given slots)."""

    object_id: str
    family: str  # "single-axis" | "multi-axis"
    mesh: trimesh.Trimesh  # watertight, object frame, metres
    mass_kg: float
    com_m: NDArray[np.float64]  # (3,), object frame
    inertia_kgm2: NDArray[np.float64]  # (3, 3) about the CoM, object-frame axes
    description: str = ""
    geometry_id: str = ""  # objects sharing a geometry differ only in their weights
    weights: tuple[str, ...] = field(default=())  # names of the occupied slots

    def __post_init__(self) -> None:
        if self.mass_kg <= 0.0:
            msg = f"{self.object_id}: mass must be positive, got {self.mass_kg}"
            raise ValueError(msg)
        if np.shape(self.com_m) != (3,) or np.shape(self.inertia_kgm2) != (3, 3):
            msg = f"{self.object_id}: com_m must be (3,) and inertia_kgm2 (3, 3)"
            raise ValueError(msg)
