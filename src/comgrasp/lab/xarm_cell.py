"""The real xArm6 cell: the :class:`~comgrasp.protocol.cell.Cell` of ``record --cell xarm``.

The arm moves through :class:`~comgrasp.lab.xarm_driver.XArmDriver` (every motion checked
before it is sent and every call after), the in-hand D415 and the scene D455 through
:class:`~comgrasp.lab.realsense_stream.RealSenseStream`. The TF tree is the twin's (same
frames, same topics) with the lab's calibrations in place of the twin's camera mounts; the
clock is the wall clock; nothing is known of the truth (``object_truth`` None, ``trial_truth``
empty: the truth columns of the session stay NaN).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.lab.lab_file import LabConfig
from comgrasp.lab.realsense_stream import CameraError, RealSenseStream
from comgrasp.lab.xarm_driver import ArmFault, XArmDriver
from comgrasp.protocol.cell import Capture
from comgrasp.records import Transform
from comgrasp.robot import kinematics as kin
from comgrasp.robot.gripper import GripperGeometry
from comgrasp.transforms import tq_from_matrix

FloatArray = NDArray[np.float64]
Operator = Callable[[str], None]


class CameraLost(ArmFault):
    """A camera gave no frame in a trial: the trial is aborted and the session stops."""


def lab_static_tf(config: LabConfig, stamp_ns: int) -> list[Transform]:
    """The twin's static tree with the lab's hand-eye and scene-camera calibrations."""
    static, _ = kin.tf_tree(kin.HOME_Q_RAD, stamp_ns)
    calibrated = {
        wk.FRAME_IN_HAND_OPTICAL: config.hand_eye,
        wk.FRAME_SCENE_OPTICAL: config.scene_camera,
    }
    out = []
    for t in static:
        cal = calibrated.get(t.child)
        if cal is not None:
            t = Transform(
                parent=wk.FRAME_TCP if t.child == wk.FRAME_IN_HAND_OPTICAL else wk.FRAME_WORLD,
                child=t.child,
                translation=tuple(float(v) for v in cal.translation),  # type: ignore[arg-type]
                rotation_xyzw=tuple(float(v) for v in cal.rotation_xyzw),  # type: ignore[arg-type]
                stamp_ns=stamp_ns,
            )
        out.append(t)
    return out


class XArmCell:
    """The xArm6 with its D415 in hand and D455 over the table."""

    def __init__(
        self,
        config: LabConfig,
        driver: XArmDriver,
        in_hand: RealSenseStream,
        scene: RealSenseStream,
        *,
        operator: Operator | None = None,
        clock: Callable[[], int] = time.time_ns,
    ) -> None:
        self.config = config
        self.driver = driver
        self.in_hand = in_hand
        self.scene = scene
        self._operator = operator
        self._clock = clock
        self.gripper = self.gripper_geometry()  # the Cell's gripper: fixed
        self._static = lab_static_tf(config, clock())
        self._moves = 0
        self._trial = -1
        self._trials_begun = 0
        self._at_rest_ns: int | None = None  # stamp of the joint reading since the last motion

    @staticmethod
    def gripper_geometry() -> GripperGeometry:
        """The xArm gripper's geometry (the candidates are validated against it)."""
        return GripperGeometry()

    def static_tf(self) -> list[Transform]:
        return list(self._static)

    def read_tf(self) -> list[Transform]:
        """The links at the joint angles the controller reports now (the arm is at rest)."""
        q = self.driver.joints_rad()
        self._at_rest_ns = self.now_ns()
        return kin.tf_tree(q, self._at_rest_ns)[1]

    def now_ns(self) -> int:
        return self._clock()

    def _ask(self, what: str) -> None:
        if self._operator is not None:
            self._operator(what)

    def _moving(self) -> None:
        self._at_rest_ns = None

    def home(self, what: str) -> None:
        """A checked joint motion to the lab's home pose."""
        self._moving()
        home = self.config.home_rad()
        self.driver.move_joints(home, kin.base_from_tcp(home), what)

    def begin_episode(self, episode: int) -> None:
        """Home, then the operator places the object."""
        self.home(f"home before episode {episode}")
        self._ask(f"episode {episode}: place {self.config.object_name} on the table")

    def object_truth(self) -> None:
        return None

    def _capture(self, stream: RealSenseStream, frame_id: str) -> Capture:
        try:
            frame = stream.capture()
        except CameraError as err:
            where = f"trial {self._trial}: " if self._trial >= 0 else ""
            raise CameraLost(f"{where}{err}") from None
        # Motions are waited for: the arm has not moved since the last joint reading, so the
        # cloud is stamped with it (the TF lookup of the stability metrics never extrapolates).
        stamp = self._at_rest_ns if self._at_rest_ns is not None else self.now_ns()
        return Capture(frame.points, frame_id, stamp, rgb=frame.rgb)

    def scene_cloud(self) -> Capture:
        return self._capture(self.scene, wk.FRAME_SCENE_OPTICAL)

    def begin_trial(self, episode: int, trial: int) -> None:
        """From the second trial on the operator puts the object back (when the lab says so)."""
        self._trial, self._moves = trial, 0
        if self._trials_begun and self.config.operator_replaces:
            self._ask(f"trial {trial}: put {self.config.object_name} back")
        self._trials_begun += 1

    def move_to(self, q_rad: FloatArray, base_from_tcp: FloatArray) -> None:
        name = ("SAFE", "GRASP")[min(self._moves, 1)]
        self._moves += 1
        self._moving()
        self.driver.move_joints(
            np.asarray(q_rad, dtype=np.float64), base_from_tcp, f"{name} of trial {self._trial}"
        )

    def close_gripper(self) -> None:
        self._moving()
        self.driver.close_gripper()

    def lift(self) -> None:
        self._moving()
        self.driver.lift(self.config.lift_m, self.driver.joints_rad())

    def open_gripper(self) -> None:
        self._moving()
        self.driver.open_gripper()

    def in_hand_cloud(self) -> Capture:
        return self._capture(self.in_hand, wk.FRAME_IN_HAND_OPTICAL)

    def trial_truth(self, base_from_object_est: FloatArray) -> dict[str, float]:
        return {}

    def end_trial(self, end_ns: int) -> None:
        """Home (the released object lies on the table for the operator)."""
        self.home(f"home after trial {self._trial}")
        self._trial = -1


def pose_text(base_from_tcp: FloatArray) -> str:
    """A TCP pose as the lab reads it: x y z in mm, quaternion."""
    t, q = tq_from_matrix(base_from_tcp)
    xyz = " ".join(f"{1000 * v:.1f}" for v in t)
    return f"[{xyz}] mm, q [{', '.join(f'{v:.3f}' for v in q)}]"


__all__ = ["CameraLost", "XArmCell", "lab_static_tf", "pose_text"]
