"""The knobs of one grasp-and-lift simulation: friction, gripper force and speed, timing, solver.

One dataclass, read by the scene's MJCF (:mod:`comgrasp.sim.mjcf`) and by the run of a grasp
(:mod:`comgrasp.sim.physics`), and recorded whole in the session's config.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from comgrasp.robot.gripper import GripperGeometry


@dataclass(frozen=True)
class PhysicsParams:
    """Every knob of one grasp-and-lift simulation (SI units)."""

    friction_sliding: float = 0.4  # pad/object Coulomb coefficient
    friction_torsional: float = 0.002  # m, MuJoCo torsional coefficient (patch size)
    friction_rolling: float = 0.0001  # m
    table_friction_sliding: float = 0.5
    gripper_force_n: float = 8.0  # squeezing force of each jaw
    closing_speed_mps: float = 0.15  # free closing speed of each jaw (sets finger damping)
    lift_height_m: float = 0.10
    settle_s: float = 0.05
    approach_s: float = 0.30
    close_max_s: float = 0.60
    lift_s: float = 0.50
    hold_s: float = 0.40
    timestep_s: float = 0.002
    contact_condim: int = 6  # 4: torsional friction; 6: also rolling
    impratio: float = 10.0  # elliptic-cone friction stiffness (MuJoCo)
    noslip_iterations: int = 0  # MuJoCo's no-slip solver: removes creep under static friction
    weld_timeconst_s: float = 0.01  # stiffness of the arm holding the palm on its target
    voxel_pitch_m: float = 0.0025  # resolution of the object's collision boxes
    trajectory_hz: float = 20.0  # rate of the returned pose samples (for /tf)
    gripper: GripperGeometry = field(default_factory=GripperGeometry)

    def __post_init__(self) -> None:
        positive = {
            "friction_sliding": self.friction_sliding,
            "table_friction_sliding": self.table_friction_sliding,
            "gripper_force_n": self.gripper_force_n,
            "closing_speed_mps": self.closing_speed_mps,
            "lift_height_m": self.lift_height_m,
            "approach_s": self.approach_s,
            "close_max_s": self.close_max_s,
            "lift_s": self.lift_s,
            "timestep_s": self.timestep_s,
            "impratio": self.impratio,
            "weld_timeconst_s": self.weld_timeconst_s,
            "voxel_pitch_m": self.voxel_pitch_m,
            "trajectory_hz": self.trajectory_hz,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                msg = f"PhysicsParams.{name} must be positive and finite, got {value}"
                raise ValueError(msg)
        non_negative = {
            "friction_torsional": self.friction_torsional,
            "friction_rolling": self.friction_rolling,
            "settle_s": self.settle_s,
            "hold_s": self.hold_s,
        }
        for name, value in non_negative.items():
            if not (math.isfinite(value) and value >= 0.0):
                msg = f"PhysicsParams.{name} must be >= 0 and finite, got {value}"
                raise ValueError(msg)
        if self.noslip_iterations < 0:
            msg = f"PhysicsParams.noslip_iterations must be >= 0, got {self.noslip_iterations}"
            raise ValueError(msg)
        if self.contact_condim not in (3, 4, 6):
            msg = f"PhysicsParams.contact_condim must be 3, 4 or 6, got {self.contact_condim}"
            raise ValueError(msg)
        if self.timestep_s > 0.01:
            msg = f"PhysicsParams.timestep_s above 10 ms makes contacts unstable: {self.timestep_s}"
            raise ValueError(msg)
        if self.weld_timeconst_s < 2.0 * self.timestep_s:
            msg = "PhysicsParams.weld_timeconst_s must be at least twice timestep_s"
            raise ValueError(msg)

    def as_dict(self) -> dict[str, Any]:
        """Plain dict for the session's config record: every field, in their order."""
        out = asdict(self)
        out["gripper"]["palm_size_m"] = list(self.gripper.palm_size_m)
        return out


__all__ = ["PhysicsParams"]
