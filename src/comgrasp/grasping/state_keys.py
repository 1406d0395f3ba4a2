"""Q-table state keys of the seed's two encodings (section 4.2), as canonical text.

Major-axis: ``s = (object_id, yaw_bin, offset_bin)``; all five actions (the five offsets
along the axis) share the state of one object placement, so ``offset_bin`` is the bin of the
candidate set's reference offset (0 when candidates are centred on the mesh centroid). This
is what makes the seed's "Q ~ 30 after five stable trials" a same-state bootstrap.

Grid: ``s = (object_id, yaw_bin, offset_bin, i, j, n_x, n_y)``: each cell is a state, and
grasping the cell is action slot :data:`GRID_ACTION_SLOT` of that state's Q vector.
"""

from __future__ import annotations

import math

#: Number of actions per state (seed: NUM_GRASP_ACTIONS = 5).
NUM_GRASP_ACTIONS = 5
#: The Q-vector slot a grid trial updates (choosing a cell = "grasp here").
GRID_ACTION_SLOT = 0
YAW_BIN_DEG = 45
OFFSET_BIN_MM = 5


def yaw_bin(yaw_rad: float) -> int:
    """Yaw discretized in 45 degree steps, as in the seed: floor(deg / 45) * 45, in [0, 360)."""
    deg = math.degrees(yaw_rad) % 360.0
    return math.floor(deg / YAW_BIN_DEG) * YAW_BIN_DEG % 360


def offset_bin(offset_m: float) -> int:
    """Axial offset discretized in 5 mm steps (millimetres): floor(mm / 5) * 5."""
    return math.floor(round(offset_m * 1000.0, 9) / OFFSET_BIN_MM) * OFFSET_BIN_MM


def major_axis_key(object_id: str, yaw_rad: float, offset_m: float = 0.0) -> str:
    """State key of a major-axis trial, e.g. ``"bar_a|yaw=0|off=0"``."""
    return f"{object_id}|yaw={yaw_bin(yaw_rad)}|off={offset_bin(offset_m)}"


def grid_key(
    object_id: str, yaw_rad: float, i: int, j: int, nx: int, ny: int, offset_m: float = 0.0
) -> str:
    """State key of a grid trial, e.g. ``"tee|yaw=0|off=0|i=2|j=1|nx=4|ny=3"``."""
    if not (0 <= i < nx and 0 <= j < ny):
        msg = f"cell ({i}, {j}) outside a {nx} x {ny} grid"
        raise ValueError(msg)
    return f"{major_axis_key(object_id, yaw_rad, offset_m)}|i={i}|j={j}|nx={nx}|ny={ny}"
