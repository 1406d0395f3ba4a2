"""The lab file of ``record --cell xarm``: the arm, the cameras, the calibrations, the session.

One YAML file a lab writes once (``examples/xarm-lab.yaml``, docs/xarm-lab-guide.md): the
arm's address, speed and acceleration caps, workspace box and joint limits; the gripper; the
two cameras' serial numbers and stream settings (the thesis's resolutions: the in-hand D415 at
424x240, seed file 000_9de0d789c8269500.txt, Fig. 5.1); the hand-eye and scene-camera
calibrations as transforms with their source; the catalogue object; the learning constants.
Every key is checked; an unknown key or a bad value is one line naming the file and the key.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.errors import ComgraspError
from comgrasp.lab.realsense_stream import StreamSettings
from comgrasp.lab.xarm_driver import GripperSettings, SafetyLimits
from comgrasp.robot import kinematics as kin
from comgrasp.safe_yaml import load_file
from comgrasp.transforms import matrix_from_tq

FloatArray = NDArray[np.float64]

#: Lift height of the thesis's protocol (the object is held 10 cm above the table).
DEFAULT_LIFT_M: Final = 0.10


class LabFileError(ComgraspError):
    """A lab file that cannot be used (named, with the key and the reason)."""


@dataclass(frozen=True)
class Calibration:
    """One calibrated transform (``parent_from_child``) and where it came from."""

    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]
    source: str

    def matrix(self) -> FloatArray:
        return matrix_from_tq(self.translation, self.rotation_xyzw)

    def as_dict(self) -> dict[str, Any]:
        return {
            "translation": list(self.translation),
            "rotation_xyzw": list(self.rotation_xyzw),
            "source": self.source,
        }


@dataclass(frozen=True)
class CameraSettings:
    """One camera of the cell: which device (or a recording), its model and its stream."""

    model: str
    serial: str | None
    recording: Path | None
    stream: StreamSettings


@dataclass(frozen=True)
class LabSession:
    """The learning side of the session (the twin's defaults where not given)."""

    seed: int = 0
    strategy: str = wk.STRATEGY_MAJOR_AXIS
    trials: int = 25
    validate: int = 5
    episodes: int = 1
    compression: str = "zstd"


@dataclass(frozen=True)
class LabConfig:
    """Everything ``record --cell xarm`` reads from the lab file."""

    path: Path
    address: str
    limits: SafetyLimits
    gripper: GripperSettings
    in_hand: CameraSettings
    scene: CameraSettings
    hand_eye: Calibration  # link_tcp -> in-hand depth optical frame
    scene_camera: Calibration  # link_base -> scene depth optical frame
    object_name: str
    session: LabSession = field(default_factory=LabSession)
    lift_m: float = DEFAULT_LIFT_M
    home_deg: tuple[float, ...] = tuple(math.degrees(float(v)) for v in kin.HOME_Q_RAD)
    operator_replaces: bool = True  # ask the operator to put the object back each trial
    connect_timeout_s: float = 5.0
    #: slots holding a slug (None: the catalogue entry's default)
    object_filled: tuple[str, ...] | None = None
    #: the lab's object catalogue (``catalog:``, relative to the lab file), else
    #: ``$COMGRASP_OBJECTS``, else the built-ins
    catalog: Path | None = None

    def home_rad(self) -> FloatArray:
        return np.radians(np.asarray(self.home_deg, dtype=np.float64))

    def with_address(self, address: str) -> LabConfig:
        return replace(self, address=address)

    def as_dict(self) -> dict[str, Any]:
        """The lab's settings as the session config records them (no machine paths)."""

        def camera(c: CameraSettings) -> dict[str, Any]:
            return {"model": c.model, "serial": c.serial, **asdict(c.stream)}

        limits = asdict(self.limits)  # every field, in their order; the ranges as lists
        limits.update(
            joint_limits_deg=[list(p) for p in self.limits.joint_limits_deg],
            workspace_mm=[list(p) for p in self.limits.workspace_mm],
        )
        return {
            "address": self.address,
            "connect_timeout_s": self.connect_timeout_s,
            **limits,
            "gripper": asdict(self.gripper),
            "lift_m": self.lift_m,
            "home_deg": list(self.home_deg),
            "in_hand_camera": camera(self.in_hand),
            "scene_camera": camera(self.scene),
            "hand_eye": self.hand_eye.as_dict(),
            "scene_calibration": self.scene_camera.as_dict(),
            "operator_replaces": self.operator_replaces,
        }


class _Reader:
    """Typed access to one mapping of the file; every key read is ticked off."""

    def __init__(self, path: Path, where: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise LabFileError(f"{path}: {where or 'the file'} must be a mapping")
        self.path, self.where, self.data = path, where, data
        self.seen: set[str] = set()

    def fail(self, key: str, why: str) -> LabFileError:
        name = f"{self.where}.{key}" if self.where else key
        return LabFileError(f"{self.path}: {name}: {why}")

    def get(self, key: str, default: Any = ..., kind: type | tuple[type, ...] = object) -> Any:
        self.seen.add(key)
        if key not in self.data:
            if default is ...:
                raise self.fail(key, "missing")
            return default
        value = self.data[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (isinstance(value, bool) and kind in (int, float)):
            raise self.fail(key, f"got {value!r}")
        return value

    def sub(self, key: str, default: Any = ...) -> _Reader:
        value = self.get(key, {} if default is not ... else ..., dict)
        where = f"{self.where}.{key}" if self.where else key
        return _Reader(self.path, where, value)

    def settings(self, defaults: Any) -> dict[str, Any]:
        """The keys named as the plain fields (numbers, flags, text) of the dataclass
        ``defaults``, each of its default's type, the default where the file leaves it out:
        a setting is named once, in its dataclass."""
        out = {}
        for f in fields(defaults):
            default = getattr(defaults, f.name)
            if isinstance(default, bool | int | float | str):
                out[f.name] = self.get(f.name, default, type(default))
        return out

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            raise self.fail(unknown[0], f"unknown key (known: {sorted(self.seen)})")


def _object(top: _Reader) -> tuple[str, tuple[str, ...] | None]:
    """``object: NAME`` or ``object: {entry: NAME, filled: [slot, ...]}`` (a catalogue entry,
    as the ROS 2 lab file names it)."""
    value = top.get("object", kind=(str, dict))
    if isinstance(value, str):
        return value, None
    obj = top.sub("object")
    name = obj.get("entry", kind=str)
    filled = obj.get("filled", None, list)
    obj.done()
    if filled is not None and not all(isinstance(v, str) for v in filled):
        raise obj.fail("filled", f"a list of slot names, got {filled!r}")
    return name, None if filled is None else tuple(filled)


def _numbers(r: _Reader, key: str, n: int, default: Any = ...) -> tuple[float, ...]:
    value = r.get(key, default, (list, tuple))
    if len(value) != n or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value
    ):
        raise r.fail(key, f"{n} finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _pairs(r: _Reader, key: str, n: int, default: tuple[tuple[float, float], ...]) -> Any:
    value = r.get(key, None)
    if value is None:
        return default
    if not isinstance(value, list | tuple) or len(value) != n:
        raise r.fail(key, f"{n} [low, high] pairs, got {value!r}")
    out = []
    for item in value:
        if not (isinstance(item, list | tuple) and len(item) == 2):
            raise r.fail(key, f"{n} [low, high] pairs, got {value!r}")
        out.append((float(item[0]), float(item[1])))
    return tuple(out)


def _calibration(r: _Reader) -> Calibration:
    t = _numbers(r, "translation", 3)
    q = _numbers(r, "rotation_xyzw", 4)
    if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-3:
        raise r.fail("rotation_xyzw", f"not a unit quaternion: {list(q)}")
    source = r.get("source", kind=str)
    if not source.strip():
        raise r.fail("source", "say where the calibration comes from (method, date)")
    r.done()
    return Calibration(t, q, source)  # type: ignore[arg-type]


def _camera(r: _Reader, model: str, base_dir: Path, defaults: StreamSettings) -> CameraSettings:
    serial = r.get("serial", None, (str, int))
    recording = r.get("recording", None, str)
    if (serial is None) == (recording is None):
        raise r.fail("serial", "give the camera's serial number (or a recording to play back)")
    try:
        stream = StreamSettings(**r.settings(defaults))
    except ValueError as err:
        raise LabFileError(f"{r.path}: {r.where}: {err}") from None
    r.get("model", model, str)
    r.done()
    rec = None if recording is None else (base_dir / recording)
    return CameraSettings(model, None if serial is None else str(serial), rec, stream)


def load_lab_file(path: Path) -> LabConfig:
    """Read and check a lab file (LabFileError naming the file and key on anything wrong)."""
    try:
        data = load_file(path)
    except OSError as err:
        raise LabFileError(f"{path}: cannot read ({err.strerror or err})") from None
    except Exception as err:  # yaml errors: one line
        raise LabFileError(f"{path}: not a YAML lab file ({str(err).splitlines()[0]})") from None
    top = _Reader(path, "", data)
    arm = top.sub("arm")
    address = str(arm.get("address", kind=(str, int)))
    connect_timeout_s = arm.get("connect_timeout_s", 5.0, float)
    if not 0.0 < connect_timeout_s <= 60.0:
        raise arm.fail("connect_timeout_s", f"must lie in (0, 60] s, got {connect_timeout_s}")
    base = SafetyLimits()
    try:
        limits = SafetyLimits(
            **arm.settings(base),
            joint_limits_deg=_pairs(arm, "joint_limits_deg", 6, base.joint_limits_deg),
            workspace_mm=_pairs(arm, "workspace_mm", 3, base.workspace_mm),
        )
    except ValueError as err:
        raise LabFileError(f"{path}: arm: {err}") from None
    lift_m = arm.get("lift_m", DEFAULT_LIFT_M, float)
    if not 0.0 < lift_m <= 0.3:
        raise arm.fail("lift_m", f"must lie in (0, 0.3] m, got {lift_m}")
    home = _numbers(arm, "home_deg", 6, [math.degrees(float(v)) for v in kin.HOME_Q_RAD])
    why = limits.joint_violation(home)
    if why is not None:
        raise arm.fail("home_deg", why)
    arm.done()
    g = top.sub("gripper", {})
    try:
        gripper = GripperSettings(**g.settings(GripperSettings()))
    except ValueError as err:
        raise LabFileError(f"{path}: gripper: {err}") from None
    g.done()
    cams = top.sub("cameras")
    in_hand = _camera(
        cams.sub("in_hand"),
        "D415",
        path.parent,
        StreamSettings(width=424, height=240, clip_distance_m=0.30),
    )
    scene = _camera(cams.sub("scene"), "D455", path.parent, StreamSettings(colour=True))
    cams.done()
    cal = top.sub("calibration")
    hand_eye = _calibration(cal.sub("hand_eye"))
    scene_cal = _calibration(cal.sub("scene_camera"))
    cal.done()
    object_name, object_filled = _object(top)
    catalog_value = top.get("catalog", None, str)
    catalog = None if catalog_value is None else path.parent / Path(catalog_value)
    s = top.sub("session", {})
    session = LabSession(**s.settings(LabSession()))
    s.done()
    if session.strategy not in (wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID):
        raise s.fail("strategy", f"major-axis or grid, got {session.strategy!r}")
    if session.compression not in wk.COMPRESSIONS:
        raise s.fail("compression", f"none, lz4 or zstd, got {session.compression!r}")
    if session.trials < 0 or session.validate < 0 or session.episodes < 1:
        raise s.fail("trials", "trials and validate >= 0, episodes >= 1")
    operator = top.sub("operator", {})
    replaces = operator.get("replaces_object", True, bool)
    operator.done()
    top.done()
    return LabConfig(
        path=path,
        address=address,
        limits=limits,
        gripper=gripper,
        in_hand=in_hand,
        scene=scene,
        hand_eye=hand_eye,
        scene_camera=scene_cal,
        object_name=object_name,
        object_filled=object_filled,
        catalog=catalog,
        session=session,
        lift_m=lift_m,
        home_deg=home,
        operator_replaces=replaces,
        connect_timeout_s=connect_timeout_s,
    )


__all__ = [
    "DEFAULT_LIFT_M",
    "Calibration",
    "CameraSettings",
    "LabConfig",
    "LabFileError",
    "LabSession",
    "load_lab_file",
]
