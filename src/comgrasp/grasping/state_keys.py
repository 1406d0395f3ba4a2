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
#: How yaw is binned (session config ``state_yaw_bins``): the seed's floor, or bins centred
#: on the multiples of 45 degrees (a placement at -0.3 degrees then stays in ``yaw=0``
#: instead of falling into ``yaw=315``).
YAW_BINS_FLOOR = "floor"
YAW_BINS_CENTRED = "centred"
YAW_BINS = (YAW_BINS_FLOOR, YAW_BINS_CENTRED)


def check_yaw_bins(bins: str) -> None:
    """Raise ValueError unless ``bins`` is one of :data:`YAW_BINS`."""
    if bins not in YAW_BINS:
        msg = f"state_yaw_bins must be one of {YAW_BINS}, got {bins!r}"
        raise ValueError(msg)


def yaw_bin(yaw_rad: float, bins: str = YAW_BINS_FLOOR) -> int:
    """Yaw discretized in 45 degree steps, in [0, 360): as in the seed, floor(deg / 45) * 45;
    with ``bins="centred"``, the nearest multiple of 45 (bins [-22.5, 22.5), ...)."""
    check_yaw_bins(bins)
    deg = math.degrees(yaw_rad) % 360.0
    if bins == YAW_BINS_CENTRED:
        return math.floor(deg / YAW_BIN_DEG + 0.5) * YAW_BIN_DEG % 360
    return math.floor(deg / YAW_BIN_DEG) * YAW_BIN_DEG % 360


def offset_bin(offset_m: float) -> int:
    """Axial offset discretized in 5 mm steps (millimetres): floor(mm / 5) * 5."""
    return math.floor(round(offset_m * 1000.0, 9) / OFFSET_BIN_MM) * OFFSET_BIN_MM


def major_axis_key(
    object_id: str, yaw_rad: float, offset_m: float = 0.0, *, yaw_bins: str = YAW_BINS_FLOOR
) -> str:
    """State key of a major-axis trial, e.g. ``"bar_a|yaw=0|off=0"``."""
    return f"{object_id}|yaw={yaw_bin(yaw_rad, yaw_bins)}|off={offset_bin(offset_m)}"


def grid_key(
    object_id: str,
    yaw_rad: float,
    i: int,
    j: int,
    nx: int,
    ny: int,
    offset_m: float = 0.0,
    *,
    yaw_bins: str = YAW_BINS_FLOOR,
) -> str:
    """State key of a grid trial, e.g. ``"tee|yaw=0|off=0|i=2|j=1|nx=4|ny=3"``."""
    if not (0 <= i < nx and 0 <= j < ny):
        msg = f"cell ({i}, {j}) outside a {nx} x {ny} grid"
        raise ValueError(msg)
    head = major_axis_key(object_id, yaw_rad, offset_m, yaw_bins=yaw_bins)
    return f"{head}|i={i}|j={j}|nx={nx}|ny={ny}"
