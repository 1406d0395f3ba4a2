"""The xArm6 at the SDK boundary: every motion checked before it is sent, every call checked after.

The vendor's ``XArmAPI`` (``xarm-python-sdk``) works in millimetres and degrees and answers
each call with a code (0 = done; ``APIState`` codes below 0 are the SDK's own, e.g. -1 not
connected, -6 TCP limit, -7 joint limit; 1 = the controller has an error, 2 a warning). This
driver is the only code that calls it:

- speed and acceleration are capped by the lab file (a lab file asking more is refused);
- each joint target is checked against the joint limits and its TCP pose (forward kinematics
  of the target, and the pose the planner meant) against the workspace box before it is sent,
  and so is the TCP along the way (the controller interpolates the joints linearly): outside
  is refused (:class:`MotionRefused`), never clipped;
- after every call the code is read, and the controller's error and warning codes
  (``get_err_warn_code``): an error stops the arm (``emergency_stop``) and aborts the trial
  with the code and the SDK's meaning of it (:class:`ControllerFault`); a lost connection
  likewise (:class:`ConnectionLost`); a gripper that does not move is :class:`GripperFault`;
- the first motion of a session waits for the operator's confirmation when one is asked for.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Final, cast

import numpy as np
from numpy.typing import NDArray

from comgrasp.protocol.cell import TrialAborted
from comgrasp.robot import kinematics as kin

FloatArray = NDArray[np.float64]

#: ``APIState`` codes of the SDK (xarm/x3/code.py) that this driver names.
CODE_NOT_CONNECTED: Final = -1
CODE_TCP_LIMIT: Final = -6
CODE_JOINT_LIMIT: Final = -7
CODE_EMERGENCY_STOP: Final = -9
CODE_HAS_ERROR: Final = 1
CODE_HAS_WARN: Final = 2
_API_STATE: Final = {
    -1: "not connected",
    -2: "not ready (motion not enabled or state not set)",
    -3: "API exception (bad parameter)",
    -6: "TCP limit",
    -7: "joint limit",
    -8: "out of range",
    -9: "emergency stop",
    1: "the controller has an error",
    2: "the controller has a warning",
    3: "no reply in time",
}
#: The xArm6's own ceilings (UFactory's specification): a lab file may ask for less only.
MAX_JOINT_SPEED_DEG_S: Final = 180.0
MAX_JOINT_ACC_DEG_S2: Final = 1145.0
MAX_TCP_SPEED_MM_S: Final = 1000.0
MAX_TCP_ACC_MM_S2: Final = 50000.0
#: A joint motion's path is checked against the workspace at least every this many degrees.
PATH_STEP_DEG: Final = 2.0


class ArmFault(TrialAborted):
    """The arm cannot go on: the trial is aborted and the session stops."""

    stop_session = True


class MotionRefused(TrialAborted):
    """A motion outside the workspace or the joint limits: not sent, the arm did not move."""

    stop_session = False


class ControllerFault(ArmFault):
    """The controller reported an error: the arm was stopped."""


class ConnectionLost(ArmFault):
    """The controller stopped answering: the arm was told to stop."""


class GripperFault(ArmFault):
    """The gripper did not do what it was told (did not move, or reported an error)."""


class SessionDeclined(ArmFault):
    """The operator did not confirm the first motion: nothing moved."""


def controller_error_text(code: int) -> str:
    """The SDK's title of a controller error code (``ControllerError``), e.g. 23 'Joints Angle
    Exceed Limit'."""
    from xarm.core.config.x_code import ControllerError

    return str(ControllerError(code).title["en"])


def controller_warn_text(code: int) -> str:
    """The SDK's title of a controller warning code."""
    from xarm.core.config.x_code import ControllerWarn

    return str(ControllerWarn(code).title["en"])


def api_state_text(code: int) -> str:
    """What an ``APIState`` return code means."""
    return _API_STATE.get(code, "unknown code")


@dataclass(frozen=True)
class SafetyLimits:
    """The lab's limits; every field is checked against the arm's own ceilings."""

    joint_speed_deg_s: float = 20.0
    joint_acc_deg_s2: float = 200.0
    tcp_speed_mm_s: float = 50.0
    tcp_acc_mm_s2: float = 500.0
    #: lower, upper per joint (deg): inside the arm's own limits
    joint_limits_deg: tuple[tuple[float, float], ...] = tuple(
        (math.degrees(lo), math.degrees(hi)) for lo, hi in kin.JOINT_LIMITS_RAD
    )
    #: the TCP's box in link_base (mm): x, y, z ranges
    workspace_mm: tuple[tuple[float, float], ...] = ((150.0, 700.0), (-400.0, 400.0), (5.0, 600.0))

    def __post_init__(self) -> None:
        for name, value, ceiling in (
            ("joint_speed_deg_s", self.joint_speed_deg_s, MAX_JOINT_SPEED_DEG_S),
            ("joint_acc_deg_s2", self.joint_acc_deg_s2, MAX_JOINT_ACC_DEG_S2),
            ("tcp_speed_mm_s", self.tcp_speed_mm_s, MAX_TCP_SPEED_MM_S),
            ("tcp_acc_mm_s2", self.tcp_acc_mm_s2, MAX_TCP_ACC_MM_S2),
        ):
            if not (math.isfinite(value) and 0.0 < value <= ceiling):
                msg = f"{name} {value}: must lie in (0, {ceiling}] (the xArm6's ceiling)"
                raise ValueError(msg)
        if len(self.joint_limits_deg) != 6:
            raise ValueError(f"joint_limits_deg: 6 pairs, got {len(self.joint_limits_deg)}")
        for j, ((lo, hi), (alo, ahi)) in enumerate(
            zip(self.joint_limits_deg, kin.JOINT_LIMITS_RAD, strict=True), start=1
        ):
            if not (
                math.degrees(alo) - 0.01 <= lo < hi <= math.degrees(ahi) + 0.01
            ):  # rad rounding
                msg = f"joint {j} limits [{lo}, {hi}] deg: must lie inside the arm's "
                msg += f"[{math.degrees(alo):.1f}, {math.degrees(ahi):.1f}]"
                raise ValueError(msg)
        if len(self.workspace_mm) != 3 or any(not lo < hi for lo, hi in self.workspace_mm):
            raise ValueError("workspace_mm: three [low, high] ranges (x, y, z) with low < high")

    def joint_violation(self, q_deg: Sequence[float]) -> str | None:
        """Why a joint target is refused, or None."""
        for j, (value, (lo, hi)) in enumerate(zip(q_deg, self.joint_limits_deg, strict=True), 1):
            if not (math.isfinite(value) and lo <= value <= hi):
                return f"joint {j} at {value:.1f} deg is outside [{lo:.1f}, {hi:.1f}]"
        return None

    def workspace_violation(self, xyz_mm: Sequence[float] | FloatArray, what: str) -> str | None:
        """Why a TCP position is refused, or None."""
        for axis, value, (lo, hi) in zip("xyz", xyz_mm, self.workspace_mm, strict=True):
            if not (math.isfinite(value) and lo <= value <= hi):
                where = f"[{lo:.0f}, {hi:.0f}]"
                return f"{what}: TCP {axis} = {value:.1f} mm is outside the workspace {where}"
        return None


@dataclass(frozen=True)
class GripperSettings:
    """The xArm gripper's positions (its own units, 0 closed .. 850 open) and speed."""

    open_pos: float = 850.0
    closed_pos: float = 0.0
    speed: float = 1500.0
    #: closing must move the jaws at least this far, or the gripper did not close
    min_travel: float = 20.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.closed_pos < self.open_pos <= 850.0:
            msg = f"need 0 <= closed_pos < open_pos <= 850, got {self.closed_pos}, {self.open_pos}"
            raise ValueError(msg)
        if not (0.0 < self.speed <= 5000.0 and 0.0 < self.min_travel < self.open_pos):
            msg = f"speed in (0, 5000] and min_travel in (0, open_pos), got {self.speed}, "
            msg += f"{self.min_travel}"
            raise ValueError(msg)


Confirm = Callable[[str], bool]


class XArmDriver:
    """The arm as the cell uses it: checked motions in radians and metres, faults raised."""

    def __init__(
        self,
        api: Any,
        limits: SafetyLimits,
        gripper: GripperSettings,
        *,
        address: str,
        confirm: Confirm | None = None,
    ) -> None:
        self.api = api
        self.limits = limits
        self.gripper = gripper
        self.address = address
        self._confirm = confirm
        self.moved = False
        self.warnings: list[str] = []
        self.stopped = False

    # -- checking -----------------------------------------------------------------------------
    def _check(self, call: str, code: int) -> None:
        """Raise the fault a call's code and the controller's codes mean (after every call)."""
        if code == CODE_NOT_CONNECTED or not self.api.connected:
            self.stop()
            raise ConnectionLost(f"arm {self.address}: connection lost during {call}")
        read, codes = self.api.get_err_warn_code()
        if read == CODE_NOT_CONNECTED:
            self.stop()
            raise ConnectionLost(f"arm {self.address}: connection lost during {call}")
        error, warn = (int(codes[0]), int(codes[1])) if read == 0 else (0, 0)
        if warn:
            self.warnings.append(f"{call}: warning {warn} ({controller_warn_text(warn)})")
        if error:
            self.stop()
            msg = f"arm {self.address}: controller error {error} "
            msg += f"({controller_error_text(error)}) during {call}; the arm was stopped"
            raise ControllerFault(msg)
        if code in (CODE_JOINT_LIMIT, CODE_TCP_LIMIT):
            raise MotionRefused(
                f"arm {self.address}: the controller refused {call}: code {code} "
                f"({api_state_text(code)})"
            )
        if code != 0:
            self.stop()
            msg = f"arm {self.address}: {call} returned {code} ({api_state_text(code)}); "
            msg += "the arm was stopped"
            raise ControllerFault(msg)

    def check_target(self, q_rad: FloatArray, base_from_tcp: FloatArray | None, what: str) -> None:
        """Refuse (MotionRefused) a joint target outside the limits or a TCP outside the box."""
        q_deg = [math.degrees(float(v)) for v in q_rad]
        why = self.limits.joint_violation(q_deg)
        if why is None:
            reached = kin.base_from_tcp(np.asarray(q_rad, dtype=np.float64))
            why = self.limits.workspace_violation(1000.0 * reached[:3, 3], what)
        if why is None and base_from_tcp is not None:
            why = self.limits.workspace_violation(1000.0 * base_from_tcp[:3, 3], what)
        if why is not None:
            raise MotionRefused(f"{what} refused: {why}")

    def check_path(self, q_from: FloatArray, q_to: FloatArray, what: str) -> None:
        """Refuse a joint motion whose TCP leaves the box on the way (the controller moves the
        joints linearly: the path is sampled every few degrees after its start)."""
        q0 = np.asarray(q_from, dtype=np.float64)
        q1 = np.asarray(q_to, dtype=np.float64)
        steps = max(2, math.ceil(math.degrees(float(np.max(np.abs(q1 - q0)))) / PATH_STEP_DEG))
        for t in np.linspace(0.0, 1.0, steps + 1)[1:]:
            reached = kin.base_from_tcp(q0 + t * (q1 - q0))
            why = self.limits.workspace_violation(1000.0 * reached[:3, 3], what)
            if why is not None:
                raise MotionRefused(f"{what} refused on the way ({100 * t:.0f}%): {why}")

    def _first_motion(self, what: str) -> None:
        if not self.moved and self._confirm is not None and not self._confirm(what):
            raise SessionDeclined(
                f"arm {self.address}: the first motion ({what}) was not confirmed"
            )
        self.moved = True

    # -- the SDK's calls ----------------------------------------------------------------------
    def prepare(self) -> None:
        """Enable, position mode, ready; the lab's acceleration caps; gripper enabled.

        A controller error found at the start is refused, not cleared: someone must look.
        """
        api = self.api
        read, codes = api.get_err_warn_code()
        if read == 0 and int(codes[0]):
            error = int(codes[0])
            msg = f"arm {self.address}: the controller reports error {error} "
            msg += f"({controller_error_text(error)}) from before; check the arm, clear the error "
            msg += "(UFactory Studio), then start again"
            raise ArmFault(msg)  # never cleared unseen: a collision or limit error means a look
        self._check("clean_warn", api.clean_warn())
        self._check("motion_enable", api.motion_enable(enable=True))
        self._check("set_mode", api.set_mode(0))
        self._check("set_state", api.set_state(state=0))
        self._check(
            "set_joint_maxacc", api.set_joint_maxacc(self.limits.joint_acc_deg_s2, is_radian=False)
        )
        self._check("set_tcp_maxacc", api.set_tcp_maxacc(self.limits.tcp_acc_mm_s2))
        self._check("set_gripper_enable", api.set_gripper_enable(True))
        self._check("set_gripper_mode", api.set_gripper_mode(0))
        self._check("set_gripper_speed", api.set_gripper_speed(self.gripper.speed))

    def joints_rad(self) -> FloatArray:
        """The six joint angles now (rad)."""
        code, angles = self.api.get_servo_angle(is_radian=False)
        self._check("get_servo_angle", code)
        return np.radians(np.asarray(angles[:6], dtype=np.float64))

    def move_joints(self, q_rad: FloatArray, base_from_tcp: FloatArray | None, what: str) -> None:
        """A checked joint motion at the capped speed, waited for."""
        self.check_target(q_rad, base_from_tcp, what)
        self.check_path(self.joints_rad(), q_rad, what)
        self._first_motion(what)
        code = self.api.set_servo_angle(
            angle=[math.degrees(float(v)) for v in q_rad],
            speed=self.limits.joint_speed_deg_s,
            mvacc=self.limits.joint_acc_deg_s2,
            is_radian=False,
            wait=True,
        )
        self._check(f"set_servo_angle ({what})", code)

    def lift(self, lift_m: float, q_now: FloatArray) -> None:
        """Straight up by ``lift_m`` at the capped TCP speed; the target's TCP is checked first."""
        reached = kin.base_from_tcp(np.asarray(q_now, dtype=np.float64))
        target = 1000.0 * reached[:3, 3] + np.array([0.0, 0.0, 1000.0 * lift_m])
        why = self.limits.workspace_violation(target, "lift")
        if why is not None:
            raise MotionRefused(f"lift refused: {why}")
        self._first_motion("lift")
        code = self.api.set_position(
            z=1000.0 * lift_m,
            relative=True,
            speed=self.limits.tcp_speed_mm_s,
            mvacc=self.limits.tcp_acc_mm_s2,
            wait=True,
        )
        self._check("set_position (lift)", code)

    def _gripper_to(self, pos: float, what: str) -> float:
        code = self.api.set_gripper_position(pos, wait=True, speed=self.gripper.speed)
        self._check(f"set_gripper_position ({what})", code)
        code, now = self.api.get_gripper_position()
        self._check("get_gripper_position", code)
        code, gripper_error = self.api.get_gripper_err_code()
        self._check("get_gripper_err_code", code)
        if gripper_error:
            self.stop()
            raise GripperFault(
                f"gripper {what}: gripper error {gripper_error}; the arm was stopped"
            )
        return float(now)

    def close_gripper(self) -> float:
        """Close; GripperFault if the jaws did not move (an empty close is not a fault)."""
        code, before = self.api.get_gripper_position()
        self._check("get_gripper_position", code)
        now = self._gripper_to(self.gripper.closed_pos, "close")
        if float(before) - now < self.gripper.min_travel:
            self.stop()
            msg = f"gripper did not close: at {now:.0f} after closing from {float(before):.0f} "
            msg += f"(less than {self.gripper.min_travel:.0f} of travel); the arm was stopped"
            raise GripperFault(msg)
        return now

    def open_gripper(self) -> float:
        """Open the jaws fully."""
        return self._gripper_to(self.gripper.open_pos, "open")

    def stop(self) -> None:
        """The SDK's stop (``emergency_stop``): never raises, may be called from a signal."""
        self.stopped = True
        with contextlib.suppress(Exception):  # the connection may be gone: never raise here
            self.api.emergency_stop()

    def disconnect(self) -> None:
        """Close the SDK's connection (its threads end)."""
        with contextlib.suppress(Exception):
            self.api.disconnect()


def _sdk_factory() -> Callable[..., Any]:
    """``XArmAPI``, imported without the version line the SDK prints on import."""
    with contextlib.redirect_stdout(io.StringIO()):
        from xarm.wrapper import XArmAPI
    return cast(Callable[..., Any], XArmAPI)


@contextlib.contextmanager
def _quiet_sdk(quiet: bool) -> Iterator[None]:
    """The SDK logs every failed call of a connection attempt to stdout: hush it meanwhile."""
    if not quiet:
        yield
        return
    from xarm.core.utils.log import logger

    level = logger.level
    logger.setLevel(logging.CRITICAL)
    ok = False
    try:
        yield
        ok = True
    finally:
        if ok:  # a failed attempt may go on logging in its thread: stay quiet then
            logger.setLevel(level)


def connect_arm(
    address: str, factory: Callable[..., Any] | None = None, *, timeout_s: float = 5.0
) -> Any:
    """An ``XArmAPI`` connected to ``address``; ArmFault in one line when nothing answers.

    The SDK raises a bare Exception when no socket opens, and may retry for many seconds
    when something accepts the connection but is no controller: the attempt runs in a thread
    given ``timeout_s``, after which the half-made API is closed and the address named.
    """
    sdk = factory is None
    make = _sdk_factory() if factory is None else factory
    api = make(address, is_radian=False, do_not_open=True)
    failure: list[BaseException] = []

    def attempt() -> None:
        try:
            api.connect()
        except Exception as err:  # the SDK's own: Exception('connect socket failed')
            failure.append(err)

    with _quiet_sdk(sdk):
        worker = threading.Thread(target=attempt, name=f"xarm-connect {address}", daemon=True)
        worker.start()
        worker.join(timeout_s)
        answered = not worker.is_alive() and not failure and bool(api.connected)
        if not answered:
            with contextlib.suppress(Exception):
                api.disconnect()
            why = (
                f"no controller answered within {timeout_s:g} s"
                if worker.is_alive()
                else f"no controller answers ({failure[0] if failure else 'not connected'})"
            )
            raise ArmFault(f"arm {address}: {why}")
    return api


__all__ = [
    "ArmFault",
    "ConnectionLost",
    "ControllerFault",
    "GripperFault",
    "GripperSettings",
    "MotionRefused",
    "SafetyLimits",
    "SessionDeclined",
    "XArmDriver",
    "api_state_text",
    "connect_arm",
    "controller_error_text",
]
