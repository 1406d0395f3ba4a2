"""The stability basin: where on the object each choice grasps, and how well it held there.

The seed's Figure 5.x reading (000_9de0d789c8269500.txt, 5.2): mean Theta and Z of each
action against its grasp offset along the major axis, or of each grid column against the
column's x in the object frame. For a grid, :func:`grid_geometry` places the nx x ny cells on
the footprint (from the mesh the generator laid them on, else the object's bounds, else a fit
to the logged grasp points); the report draws what these functions return.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from comgrasp.analysis.learning.ablation import LearningReplay, choice_values
from comgrasp.analysis.statistics.stats import Key, MetricSummary, Summary, mean_ci
from comgrasp.grasping.candidates import GridParams, grid_layout

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BasinPoints:
    """One point per choice: its x (m or cell units), label, and Theta / Z statistics."""

    x: FloatArray
    labels: tuple[str, ...]
    theta: tuple[MetricSummary, ...]
    z: tuple[MetricSummary, ...]


@dataclass(frozen=True)
class GridGeometry:
    """Lower-left corner and cell size of the grid in the object frame (``metric``: metres;
    else cell-index units)."""

    x_min: float
    y_min: float
    cell_x: float
    cell_y: float
    metric: bool


def strategy_rows(trials: pl.DataFrame, grid: bool) -> pl.DataFrame:
    """The trials of grid sessions (``grid``) or of the others."""
    is_grid = pl.col("strategy") == "grid"
    return trials.filter(is_grid if grid else ~is_grid)


def _train_valid(trials: pl.DataFrame) -> pl.DataFrame:
    return trials.filter((pl.col("phase") == "train") & pl.col("is_valid"))


def _basin(groups: Iterable[tuple[float, str, pl.DataFrame]]) -> BasinPoints | None:
    """Theta and Z statistics of each (x, label, trials) group; None without any group."""
    xs: list[float] = []
    labels: list[str] = []
    theta: list[MetricSummary] = []
    z: list[MetricSummary] = []
    for x, label, part in groups:
        xs.append(x)
        labels.append(label)
        theta.append(mean_ci(part["theta_deg"].fill_null(np.nan).to_numpy()))
        z.append(mean_ci(part["z_m"].fill_null(np.nan).to_numpy()))
    if not xs:
        return None
    return BasinPoints(np.array(xs), tuple(labels), tuple(theta), tuple(z))


def axis_basin(trials: pl.DataFrame, summary: Summary) -> BasinPoints | None:
    """Per executed action: the mean grasp offset along the major axis, Theta and Z."""
    train = _train_valid(trials)

    def groups() -> Iterator[tuple[float, str, pl.DataFrame]]:
        for key in [r.key for r in summary.rows if r.valid and r.n > 0]:
            part = train.filter(pl.col("action") == key)
            offs = part["grasp_offset"].drop_nulls().to_numpy()
            if part.height and offs.size:
                yield float(np.mean(offs)), f"a{key}", part

    return _basin(groups())


def grid_column_basin(
    trials: pl.DataFrame, keys: Sequence[tuple[int, int]], geometry: GridGeometry
) -> BasinPoints | None:
    """Per grid column i (pooled over j): the column centre's x, Theta and Z."""
    train = _train_valid(trials)

    def groups() -> Iterator[tuple[float, str, pl.DataFrame]]:
        for i in sorted({k[0] for k in keys}):
            col = train.filter(pl.col("cell_i") == i)
            if col.height:
                yield geometry.x_min + (i + 0.5) * geometry.cell_x, f"i={i}", col

    return _basin(groups())


def grid_shape(trials: pl.DataFrame, keys: Sequence[tuple[int, int]]) -> tuple[int, int]:
    """(nx, ny) of a session's grid: as logged, else from the cells seen."""
    nx = int(trials["nx"].fill_null(0).max() or 0)  # type: ignore[arg-type,unused-ignore]
    ny = int(trials["ny"].fill_null(0).max() or 0)  # type: ignore[arg-type,unused-ignore]
    if nx <= 0 or ny <= 0:
        nx = max((k[0] for k in keys), default=0) + 1
        ny = max((k[1] for k in keys), default=0) + 1
    return nx, ny


def _spacing(index: FloatArray, coord: FloatArray, n: int) -> tuple[float, float]:
    """(lower edge, cell size) along one axis from per-trial cell indices and grasp coordinates.

    Least squares of coord ≈ edge + (index + 0.5) * size over the trials (the samples jitter
    around the cell centres, seed 4.1.2).
    """
    if np.unique(index).size < 2:
        return float(np.mean(coord)) - 0.5, 1.0
    a = np.column_stack([np.ones_like(index), index + 0.5])
    (edge, size), *_ = np.linalg.lstsq(a, coord, rcond=None)
    return float(edge), float(size)


def grid_geometry(
    nx: int,
    ny: int,
    tri: FloatArray | None,
    obj: Mapping[str, Any],
    trials: pl.DataFrame,
) -> GridGeometry:
    """The nx x ny grid over the footprint.

    From the mesh (the grid generator's layout), else the object's bounds, else the logged
    grasp points in the object frame; else cell-index units (``metric`` False).
    """
    if tri is not None:
        verts = tri.reshape(-1, 3)
        try:
            layout = grid_layout(verts, GridParams(n_target_x=nx, n_target_y=ny))
        except ValueError:
            layout = None
        if layout is not None and (layout.nx, layout.ny) == (nx, ny):
            return GridGeometry(
                layout.x_min, layout.y_min, layout.cell_x_m, layout.cell_y_m, metric=True
            )
        lo, hi = verts[:, :2].min(axis=0), verts[:, :2].max(axis=0)
        cx, cy = float(hi[0] - lo[0]) / nx, float(hi[1] - lo[1]) / ny
        return GridGeometry(float(lo[0]), float(lo[1]), cx, cy, metric=True)
    bounds = obj.get("bounds_m")
    if bounds is not None:
        lo_b, hi_b = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
        cx, cy = float(hi_b[0] - lo_b[0]) / nx, float(hi_b[1] - lo_b[1]) / ny
        return GridGeometry(float(lo_b[0]), float(lo_b[1]), cx, cy, metric=True)
    cols = ("cell_i", "cell_j", "grasp_x_obj_m", "grasp_y_obj_m")
    if all(c in trials.columns for c in cols):
        pts = trials.select(cols).drop_nulls().filter(pl.col("grasp_x_obj_m").is_not_nan())
        if pts.height >= 2:
            arr = pts.cast(pl.Float64).to_numpy()
            x0, cx = _spacing(arr[:, 0], arr[:, 2], nx)
            y0, cy = _spacing(arr[:, 1], arr[:, 3], ny)
            if cx > 0 and cy > 0:
                return GridGeometry(x0, y0, cx, cy, metric=True)
    return GridGeometry(0.0, 0.0, 1.0, 1.0, metric=False)


def final_q(replays: Sequence[LearningReplay], session: str) -> dict[Key, float]:
    """The replayed final Q of each choice of ``session`` (empty when it was not replayed)."""
    q_of: dict[Key, float] = {}
    for rep in replays:
        if rep.sequence.session == session:
            values = choice_values(rep.sequence, rep.result)
            q_of = {k: float(v) for k, v in zip(rep.sequence.choices, values, strict=True)}
    return q_of


__all__ = [
    "BasinPoints",
    "GridGeometry",
    "axis_basin",
    "final_q",
    "grid_column_basin",
    "grid_geometry",
    "grid_shape",
    "strategy_rows",
]
