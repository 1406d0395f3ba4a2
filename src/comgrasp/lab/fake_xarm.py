"""A stand-in for the SDK's ``XArmAPI`` with scripted faults: the arm for tests and benchmarks.

Its public methods are the ones :class:`comgrasp.lab.xarm_driver.XArmDriver` calls, with the
installed ``XArmAPI``'s names, signatures (``tests/test_lab_xarm.py`` compares them with
``inspect.signature``, so an SDK upgrade that changes one fails that test), return
conventions (a code, or ``(code, value)``), units (mm, degrees; gripper 0..850) and codes
(``APIState``: -1 not connected, -7 joint limit; 1 = the controller has an error, whose code
``get_err_warn_code`` then reports). Motion is instant unless ``motion_s`` is set; joint state
follows the commands (a relative lift through the twin's inverse kinematics).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from comgrasp.robot import kinematics as kin


@dataclass
class FakeFaults:
    """What goes wrong, and when (counting motion calls of the session from 1)."""

    error_at_motion: int | None = None  # the controller reports error_code during this motion
    error_code: int = 31  # Collision Caused Abnormal Current
    drop_at_motion: int | None = None  # the connection is gone from this motion on
    joint_limit_at_motion: int | None = None  # the controller refuses this motion (-7)
    refuse_motions: frozenset[int] = frozenset()  # ... and these (-7)
    gripper_stuck: bool = False  # the gripper reports the same position whatever it is told
    warn_code: int = 0  # a warning the controller keeps reporting
    refuse_connect: bool = False  # no controller answers at the address
    error_at_start: int = 0  # the controller already has this error when the session starts


@dataclass
class FakeLog:
    """What the fake was told (tests read it)."""

    calls: list[str] = field(default_factory=list)
    motions: int = 0
    stops: int = 0
    speeds: list[tuple[str, float, float]] = field(default_factory=list)  # (call, speed, mvacc)


class FakeXArmAPI:
    """``XArmAPI``'s calls that the driver uses, on a simulated controller."""

    def __init__(self, port=None, is_radian=False, do_not_open=False, **kwargs):
        self._port = port
        self._is_radian = bool(is_radian)
        self.faults: FakeFaults = kwargs.pop("faults", None) or FakeFaults()
        self.motion_s: float = float(kwargs.pop("motion_s", 0.0))
        self.log = FakeLog()
        self._connected = False
        self._error = self.faults.error_at_start
        self._angles_deg = [math.degrees(float(v)) for v in kin.HOME_Q_RAD]
        self._gripper = 850.0
        self._gripper_speed = 0.0
        if not do_not_open:
            self.connect()

    # -- connection -----------------------------------------------------------------------------
    def connect(self, port=None, baudrate=None, timeout=None, axis=None, **kwargs):
        self.log.calls.append("connect")
        if self.faults.refuse_connect:
            raise Exception("connect socket failed")  # what the SDK raises
        self._connected = True

    def disconnect(self):
        self.log.calls.append("disconnect")
        self._connected = False

    @property
    def connected(self):
        return self._connected

    def _code(self, name: str) -> int:
        self.log.calls.append(name)
        if not self._connected:
            return -1
        return 1 if self._error else 0

    # -- state ----------------------------------------------------------------------------------
    def get_err_warn_code(self, show=False, lang="en"):
        if not self._connected:
            return -1, [0, 0]
        return 0, [self._error, self.faults.warn_code]

    def clean_warn(self):
        return self._code("clean_warn")

    def clean_error(self):
        self.log.calls.append("clean_error")
        if not self._connected:
            return -1
        self._error = 0
        return 0

    def motion_enable(self, enable=True, servo_id=None):
        return self._code("motion_enable")

    def set_mode(self, mode=0, detection_param=0):
        return self._code("set_mode")

    def set_state(self, state=0):
        return self._code("set_state")

    def set_joint_maxacc(self, acc, is_radian=None):
        return self._code("set_joint_maxacc")

    def set_tcp_maxacc(self, acc):
        return self._code("set_tcp_maxacc")

    def emergency_stop(self):
        self.log.calls.append("emergency_stop")
        self.log.stops += 1

    def get_servo_angle(self, servo_id=None, is_radian=None, is_real=False):
        code = self._code("get_servo_angle")
        radian = self._is_radian if is_radian is None else is_radian
        values = [*self._angles_deg, 0.0]  # the SDK reports seven, the seventh 0 on an xArm6
        return code, [math.radians(v) if radian else v for v in values]

    # -- motion ---------------------------------------------------------------------------------
    def _motion(self, name: str) -> int | None:
        """The scripted fault of this motion as its return code, or None (go on)."""
        self.log.calls.append(name)
        self.log.motions += 1
        n, f = self.log.motions, self.faults
        if f.drop_at_motion is not None and n >= f.drop_at_motion:
            self._connected = False
        if not self._connected:
            return -1
        if self._error:
            return 1
        if f.joint_limit_at_motion == n or n in f.refuse_motions:
            return -7
        if self.motion_s:
            time.sleep(self.motion_s)
        if f.error_at_motion == n:
            self._error = f.error_code
            return 1
        return None

    def set_servo_angle(
        self,
        servo_id=None,
        angle=None,
        speed=None,
        mvacc=None,
        mvtime=None,
        relative=False,
        is_radian=None,
        wait=False,
        timeout=None,
        radius=None,
        **kwargs,
    ):
        self.log.speeds.append(("set_servo_angle", speed, mvacc))
        fault = self._motion("set_servo_angle")
        if fault is not None:
            return fault
        radian = self._is_radian if is_radian is None else is_radian
        target = [math.degrees(v) if radian else float(v) for v in (angle or [])[:6]]
        self._angles_deg = target
        return 0

    def set_position(
        self,
        x=None,
        y=None,
        z=None,
        roll=None,
        pitch=None,
        yaw=None,
        radius=None,
        speed=None,
        mvacc=None,
        mvtime=None,
        relative=False,
        is_radian=None,
        wait=False,
        timeout=None,
        **kwargs,
    ):
        self.log.speeds.append(("set_position", speed, mvacc))
        fault = self._motion("set_position")
        if fault is not None:
            return fault
        q = np.radians(np.asarray(self._angles_deg, dtype=np.float64))
        pose = kin.base_from_tcp(q)
        if relative:
            pose[:3, 3] += np.array([x or 0.0, y or 0.0, z or 0.0]) / 1000.0
        result = kin.ik(pose, q)
        if not result.success:
            return -6  # TCP limit: the SDK's code for an unreachable pose
        self._angles_deg = [math.degrees(float(v)) for v in result.q]
        return 0

    # -- gripper --------------------------------------------------------------------------------
    def set_gripper_enable(self, enable, **kwargs):
        return self._code("set_gripper_enable")

    def set_gripper_mode(self, mode, **kwargs):
        return self._code("set_gripper_mode")

    def set_gripper_speed(self, speed, **kwargs):
        self._gripper_speed = float(speed)
        return self._code("set_gripper_speed")

    def set_gripper_position(
        self, pos, wait=False, speed=None, auto_enable=False, timeout=None, **kwargs
    ):
        code = self._code("set_gripper_position")
        if code == 0 and not self.faults.gripper_stuck:
            self._gripper = float(pos)
        return code

    def get_gripper_position(self, **kwargs):
        return self._code("get_gripper_position"), self._gripper

    def get_gripper_err_code(self, **kwargs):
        return self._code("get_gripper_err_code"), 0


def fake_factory(faults: FakeFaults | None = None, *, motion_s: float = 0.0) -> Any:
    """A factory with ``XArmAPI``'s call shape that makes fakes with these faults."""

    def make(port: Any = None, is_radian: bool = False, do_not_open: bool = False) -> FakeXArmAPI:
        return FakeXArmAPI(
            port, is_radian=is_radian, do_not_open=do_not_open, faults=faults, motion_s=motion_s
        )

    return make


__all__ = ["FakeFaults", "FakeLog", "FakeXArmAPI", "fake_factory"]
