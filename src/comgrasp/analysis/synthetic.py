"""Synthetic trials tables: the online Q-learning loop over made-up outcomes, for tests,
benchmarks and notebooks that need a table without recording one (seeded, so the same
arguments give the same table)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import polars as pl

from comgrasp.analysis.learning.qlearning import QTable
from comgrasp.dataset.reward import compute_reward
from comgrasp.dataset.schema import validate
from comgrasp.grasping.state_keys import GRID_ACTION_SLOT, grid_key, major_axis_key


def synthetic_trials(
    rng: np.random.Generator,
    *,
    n_trials: int = 25,
    strategy: str = "major-axis",
    session: str = "synthetic",
    com_m: tuple[float, float] = (0.01, 0.0),
    offsets_m: tuple[float, ...] = (-0.04, -0.02, 0.0, 0.02, 0.04),
    valid_actions: tuple[int, ...] = (0, 1, 2, 3, 4),
    grid_shape: tuple[int, int] = (4, 3),
    cell_m: float = 0.025,
    invalid_cells: tuple[tuple[int, int], ...] = (),
    k_deg_per_m: float = 400.0,
    noise_deg: float = 0.5,
    n_validate: int = 0,
    dead_zone_m: float | None = None,
) -> pl.DataFrame:
    """A trials table with the reader's schema from a simple gravity-torque model.

    Signed pitch = k (c - p) . x_g + noise; with ``dead_zone_m`` the friction-limited pivot
    instead (docs/learning.md, "CoM estimates": creep of 20 deg/m inside the dead zone, the
    turn acos(d0 / |arm|) beyond it); the logged reward, regime and Q come from this
    package's reward and Q-learning code (seed constants, alpha 0.05, gamma 0.95), so the
    table looks like a twin session. For tests, benchmarks and examples.
    """
    rows: list[dict[str, Any]] = []
    table = QTable()
    nx, ny = grid_shape
    cells = [(i, j) for i in range(nx) for j in range(ny)]
    for t in range(n_trials + n_validate):
        phase = "train" if t < n_trials else "validate"
        row: dict[str, Any] = {"session": session, "episode": 0, "trial": t, "phase": phase}
        row.update(object_id="synthetic_object", strategy=strategy, status="complete")
        if strategy == "grid":
            i, j = cells[t % len(cells)] if phase == "train" else cells[0]
            yaw = 0.0 if (t // len(cells)) % 2 == 0 else math.pi / 2
            px = (i - (nx - 1) / 2) * cell_m + rng.uniform(-0.4, 0.4) * cell_m
            py = (j - (ny - 1) / 2) * cell_m + rng.uniform(-0.4, 0.4) * cell_m
            state = grid_key("synthetic_object", 0.0, i, j, nx, ny)
            slot = GRID_ACTION_SLOT
            valid = (i, j) not in invalid_cells
            lever = (com_m[0] - px) * math.cos(yaw) + (com_m[1] - py) * math.sin(yaw)
            row.update(cell_i=i, cell_j=j, nx=nx, ny=ny, grasp_offset=None)
            row.update(grasp_x_obj_m=px, grasp_y_obj_m=py, grasp_yaw_obj_rad=yaw)
        else:
            slot = valid_actions[t % len(valid_actions)] if phase == "train" else valid_actions[0]
            state = major_axis_key("synthetic_object", 0.0)
            valid = True
            lever = com_m[0] - offsets_m[slot]
            row.update(cell_i=None, cell_j=None, nx=None, ny=None, grasp_offset=offsets_m[slot])
        if dead_zone_m is None:
            ideal = k_deg_per_m * lever
        elif abs(lever) <= dead_zone_m:
            ideal = 20.0 * lever
        else:
            ideal = math.copysign(math.degrees(math.acos(dead_zone_m / abs(lever))), lever)
        pitch = float(np.clip(ideal + rng.normal(0.0, noise_deg), -90.0, 90.0))
        dz = float(abs(pitch) * 2e-4 * rng.uniform(0.5, 1.5) + rng.normal(0.0, 2e-4))
        n_lift = 5000
        if not valid:
            pitch, dz, n_lift = math.nan, math.nan, 0
        elif abs(pitch) > 60.0 and rng.random() < 0.5:
            pitch, dz, n_lift = math.nan, math.nan, 100
        reward, regime = compute_reward(abs(pitch), abs(dz), n_lift=n_lift, is_valid=valid)
        before, after = table.update(state, slot, reward)
        row.update(
            action=slot, state_key=state, is_valid=valid, invalid_reason="" if valid else "ik"
        )
        row.update(theta_deg=abs(pitch), z_m=abs(dz), delta_theta_deg=pitch, delta_z_m=dz)
        row.update(
            n_lift=float(n_lift), regime=regime, reward=reward, q_before=before, q_after=after
        )
        row.update(drop=regime == "drop", stable=regime == "stable")
        rows.append(row)
    return validate(pl.DataFrame(rows, infer_schema_length=None), source=f"<{session}>")


__all__ = ["synthetic_trials"]
