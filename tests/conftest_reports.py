"""Small recorded sessions for the report, notebook and view tests.

One major-axis session (actions 3 and 4 invalid, validation of a*) and one grid session
(4 x 3 cells, some invalid), each with clouds, TF, candidates, outcomes with stability axes,
rewards and Q, the object's STL attachment and a ``comgrasp.object`` record with ``com_m``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from comgrasp import wellknown as wk
from comgrasp.analysis.learning.qlearning import QTable
from comgrasp.dataset.reward import compute_reward
from comgrasp.grasping.state_keys import GRID_ACTION_SLOT, grid_key, major_axis_key
from comgrasp.recorder import SessionRecorder
from comgrasp.records import GraspCandidate, Pose, Transform
from comgrasp.sim.objects import describe, get_object, write_stl
from factories import action_record, outcome_record

S = 1_000_000_000
OBJECT_ID = "bar_a_left"
GRID_OBJECT_ID = "tee_a"
OBJECT_POSITION = (0.35, 0.0, 0.02)
TCP_FROM_CAMERA = Transform(
    wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL, (0.0, 0.06, -0.02), (0.0, 0.0, 0.0, 1.0), 0
)
#: Gripper x-axis down (RPY (pi, 0, pi)): quaternion of a rotation by pi about y.
TCP_DOWN = (0.0, 1.0, 0.0, 0.0)


def _cloud(rng: np.random.Generator, n: int, pitch_deg: float) -> np.ndarray:
    """A small planar patch 0.2 m in front of the camera, tilted by ``pitch_deg``."""
    uv = rng.uniform(-0.02, 0.02, size=(n, 2))
    tilt = math.tan(math.radians(pitch_deg))
    z = 0.2 + uv[:, 0] * tilt + rng.normal(0.0, 5e-4, n)
    pts = np.column_stack([uv, z]).astype(np.float32)
    pts[0] = np.nan
    return pts


def _pitch_for(lever_m: float, rng: np.random.Generator, gain_deg_per_m: float) -> float:
    return float(np.clip(gain_deg_per_m * lever_m + rng.normal(0.0, 0.3), -90.0, 90.0))


def _major_candidates(offsets: list[float], invalid: set[int]) -> list[GraspCandidate]:
    out = []
    for i, off in enumerate(offsets):
        x, y, z = OBJECT_POSITION[0] + off, OBJECT_POSITION[1], OBJECT_POSITION[2] + 0.01
        out.append(
            GraspCandidate(
                index=i,
                safe=Pose((x, y, z + 0.1), TCP_DOWN),
                grasp=Pose((x, y, z), TCP_DOWN),
                yaw_rad=0.0,
                is_valid=i not in invalid,
                invalid_reason="collision" if i in invalid else "",
                offset_m=off,
            )
        )
    return out


def _grid_candidates(
    nx: int, ny: int, cell_m: float, invalid: set[tuple[int, int]]
) -> list[GraspCandidate]:
    out = []
    for i in range(nx):
        for j in range(ny):
            x = OBJECT_POSITION[0] + (i - (nx - 1) / 2) * cell_m
            y = OBJECT_POSITION[1] + (j - (ny - 1) / 2) * cell_m
            z = OBJECT_POSITION[2] + 0.01
            bad = (i, j) in invalid
            out.append(
                GraspCandidate(
                    index=i * ny + j,
                    safe=Pose((x, y, z + 0.1), TCP_DOWN),
                    grasp=Pose((x, y, z), TCP_DOWN),
                    yaw_rad=0.0,
                    is_valid=not bad,
                    invalid_reason="ik" if bad else "",
                    cell_i=i,
                    cell_j=j,
                    nx=nx,
                    ny=ny,
                )
            )
    return out


def _best(earned: dict[int, list[tuple[float, float]]]) -> int:
    """The selection rule on the helper's own records: success, mean R, -|mean dz|."""

    def score(a: int) -> tuple[float, float, float, int]:
        r = [x for x, _ in earned[a]]
        dz = [d for _, d in earned[a]]
        return (sum(x == 120.0 for x in r) / len(r), sum(r) / len(r), -abs(sum(dz) / len(dz)), -a)

    return max(earned, key=score)


def record_session(path: Path, *, strategy: str = wk.STRATEGY_MAJOR_AXIS, seed: int = 3) -> Path:
    """Record one small deterministic session of ``strategy`` at ``path``."""
    rng = np.random.default_rng(seed)
    grid = strategy == wk.STRATEGY_GRID
    object_id = GRID_OBJECT_ID if grid else OBJECT_ID
    spec = get_object(object_id)
    com_x = float(spec.com_m[0])
    nx, ny, cell_m = 4, 3, 0.025
    if grid:
        invalid_cells = {(0, 0), (3, 2)}
        cands = _grid_candidates(nx, ny, cell_m, invalid_cells)
        plan = [c.index for c in cands] * 2
    else:
        offsets = [-0.04, -0.02, 0.0, 0.02, 0.04]
        cands = _major_candidates(offsets, {3, 4})
        plan = [a for _ in range(5) for a in (0, 1, 2)]
    config = {
        "seed": seed,
        "object_id": object_id,
        "strategy": strategy,
        "qlearning": {"alpha": 0.05, "gamma": 0.95, "q_init": 0.0, "bootstrap": "same_state"},
    }
    table = QTable()
    with SessionRecorder(
        path,
        config=config,
        object_info=describe(spec),
        calibration={"tcp_from_camera": list(TCP_FROM_CAMERA.translation)},
        session_info={"created_ns": 1},
    ) as rec:
        rec.attach_mesh(object_id, write_stl(spec))
        rec.log_tf([TCP_FROM_CAMERA], static=True)
        rec.log_tf(
            [
                Transform(wk.FRAME_WORLD, wk.FRAME_BASE, (0.0, 0.0, 0.0), (0, 0, 0, 1), 0),
                Transform(wk.FRAME_BASE, wk.FRAME_OBJECT, OBJECT_POSITION, (0, 0, 0, 1), 0),
            ],
            static=True,
        )
        t = 10 * S
        rec.begin_episode(0, stamp_ns=t - S)
        rec.log_candidates(cands, object_id=object_id, strategy=strategy, stamp_ns=t - S)
        rec.log_cloud(
            wk.TOPIC_CLOUD_SCENE,
            _cloud(rng, 300, 0.0),
            frame_id=wk.FRAME_SCENE_OPTICAL,
            stamp_ns=t - S,
        )
        sequence = [(a, wk.PHASE_TRAIN) for a in plan] + [(-1, wk.PHASE_VALIDATE)] * 3
        earned: dict[int, list[tuple[float, float]]] = {}
        for step, (planned, phase) in enumerate(sequence):
            # validation executes a* of the training trials: most stable, then best mean reward
            action = planned if planned >= 0 else _best(earned)
            t = (step + 1) * 10 * S
            cand = cands[action]
            if grid:
                state = grid_key(object_id, 0.0, cand.cell_i, cand.cell_j, nx, ny)
                slot = GRID_ACTION_SLOT
                lever = com_x - (cand.grasp.position[0] - OBJECT_POSITION[0])
            else:
                state = major_axis_key(object_id, 0.0)
                slot = action
                lever = com_x - cand.offset_m
            index = rec.begin_trial(episode=0, phase=phase, stamp_ns=t)
            rec.log_action(
                action_record(
                    0,
                    index,
                    action,
                    phase=phase,
                    state_key=state,
                    explored=step % 4 == 0,
                    q_values=(0.0,) * 5,
                ),
                stamp_ns=t + 1,
            )
            grasp_pos = cand.grasp.position
            lift_pos = (grasp_pos[0], grasp_pos[1], grasp_pos[2] + 0.1)
            rec.log_tf([Transform(wk.FRAME_BASE, wk.FRAME_TCP, grasp_pos, TCP_DOWN, t + 10)])
            if not cand.is_valid:
                pitch, dz, n_lift = math.nan, math.nan, 0
            else:
                pitch = _pitch_for(lever, rng, 150.0 if grid else 600.0)
                dz = abs(pitch) * 2e-4 + float(rng.normal(0.0, 1e-4))
                n_lift = 1900  # points of the lift cloud: above the 1800 'object absent' limit
                rec.log_cloud(
                    wk.TOPIC_CLOUD_GRASP,
                    _cloud(rng, 400, 0.0),
                    frame_id=wk.FRAME_IN_HAND_OPTICAL,
                    stamp_ns=t + 10,
                )
                rec.log_tf([Transform(wk.FRAME_BASE, wk.FRAME_TCP, lift_pos, TCP_DOWN, t + 20)])
                rec.log_cloud(
                    wk.TOPIC_CLOUD_LIFT,
                    _cloud(rng, n_lift, pitch),
                    frame_id=wk.FRAME_IN_HAND_OPTICAL,
                    stamp_ns=t + 20,
                )
            reward, regime = compute_reward(
                abs(pitch), abs(dz), n_lift=n_lift, is_valid=cand.is_valid
            )
            before, after = table.update(state, slot, reward)
            if cand.is_valid:
                earned.setdefault(action, []).append((reward, dz))
            half = 0.05
            tilt = math.radians(0.0 if math.isnan(pitch) else pitch)
            rec.log_outcome(
                outcome_record(
                    0,
                    index,
                    action,
                    delta_theta_deg=pitch,
                    delta_z_m=dz,
                    n_lift=n_lift,
                    valid=cand.is_valid,
                    regime=regime,
                    reward=reward,
                    q_before=before,
                    q_after=after,
                    grasp_axis_start=(-half, 0.0, 0.2),
                    grasp_axis_end=(half, 0.0, 0.2),
                    lift_axis_start=(-half * math.cos(tilt), 0.0, 0.2 - half * math.sin(tilt)),
                    lift_axis_end=(half * math.cos(tilt), 0.0, 0.2 + half * math.sin(tilt)),
                ),
                stamp_ns=t + 25,
            )
            rec.end_trial(stamp_ns=t + 30)
        rec.end_episode(stamp_ns=t + 40)
    return path


__all__ = ["OBJECT_ID", "record_session"]
