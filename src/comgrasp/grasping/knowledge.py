"""Grasp knowledge in the object (STL) frame: the file, and its reuse on new placements.

The seed file 000_9de0d789c8269500.txt (4.4.5, 4.4.6) stores what was learned in the STL
frame, so that a grasp found on one placement is reused on another through the current
STL-to-robot transform that perception gives. Here a grasp is ``object_from_tcp`` =
inverse(``base_from_object`` as estimated in its episode) @ ``base_from_tcp`` of the
candidate; on a new placement it becomes ``base_from_object_new @ object_from_tcp``. The
selected grasp is a* by the seed's rule (5.2, :func:`comgrasp.analysis.statistics.stats.select_best`);
the other valid ones are ranked by the same lexicographic key. Exporting them from sessions
summarizes trials, so it lives with the analysis (:mod:`comgrasp.analysis.grasp_export`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.errors import ImportDataError
from comgrasp.records import GraspCandidate, Pose
from comgrasp.transforms import invert, matrix_from_tq, tq_from_matrix

FloatArray = NDArray[np.float64]
Key = int | tuple[int, int]

#: ``format`` of the JSON file written by :func:`save_grasps`.
GRASPS_FORMAT: Final = "comgrasp.grasps/1"


def _matrix(value: Any, what: str) -> FloatArray:
    m = np.asarray(value, dtype=np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        msg = f"{what} must be a finite 4 x 4 matrix, got shape {m.shape}"
        raise ValueError(msg)
    return m


def _key_json(key: Key) -> Any:
    return list(key) if isinstance(key, tuple) else key


def _key_of(value: Any) -> Key:
    if isinstance(value, list | tuple):
        i, j = value
        return (int(i), int(j))
    return int(value)


@dataclass(frozen=True, eq=False)
class ObjectFrameGrasp:
    """One candidate (action or cell) in the object frame, with its training statistics."""

    key: Key  # action index (major-axis) or (cell_i, cell_j) (grid)
    object_from_tcp_grasp: FloatArray  # (4, 4)
    object_from_tcp_safe: FloatArray  # (4, 4)
    yaw_obj_rad: float  # candidate yaw minus the object's yaw (both about link_base z)
    rank: int | None  # 1 = a*, 2, ... over valid executed keys; None when not ranked
    stats: Mapping[str, Any] = field(default_factory=dict)  # GroupStats.to_json()
    offset_m: float = 0.0
    cell_i: int = -1
    cell_j: int = -1
    nx: int = 0
    ny: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "object_from_tcp_grasp", _matrix(self.object_from_tcp_grasp, "grasp pose")
        )
        object.__setattr__(
            self, "object_from_tcp_safe", _matrix(self.object_from_tcp_safe, "safe pose")
        )
        if self.rank is not None and self.rank < 1:
            msg = f"rank must be >= 1 or None, got {self.rank}"
            raise ValueError(msg)
        if not math.isfinite(self.yaw_obj_rad):
            msg = "yaw_obj_rad must be finite"
            raise ValueError(msg)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (matrices row-major)."""
        return {
            "key": _key_json(self.key),
            "rank": self.rank,
            "object_from_tcp_grasp": self.object_from_tcp_grasp.tolist(),
            "object_from_tcp_safe": self.object_from_tcp_safe.tolist(),
            "yaw_obj_rad": self.yaw_obj_rad,
            "offset_m": self.offset_m,
            "cell_i": self.cell_i,
            "cell_j": self.cell_j,
            "nx": self.nx,
            "ny": self.ny,
            "stats": dict(self.stats),
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> ObjectFrameGrasp:
        """Inverse of :meth:`to_dict`."""
        rank = values.get("rank")
        return cls(
            key=_key_of(values["key"]),
            object_from_tcp_grasp=np.asarray(values["object_from_tcp_grasp"], dtype=np.float64),
            object_from_tcp_safe=np.asarray(values["object_from_tcp_safe"], dtype=np.float64),
            yaw_obj_rad=float(values.get("yaw_obj_rad", 0.0)),
            rank=None if rank is None else int(rank),
            stats=dict(values.get("stats") or {}),
            offset_m=float(values.get("offset_m", 0.0)),
            cell_i=int(values.get("cell_i", -1)),
            cell_j=int(values.get("cell_j", -1)),
            nx=int(values.get("nx", 0)),
            ny=int(values.get("ny", 0)),
        )


@dataclass(frozen=True, eq=False)
class ObjectGrasps:
    """What was learned about one object: a* and every candidate, in the object frame."""

    object_id: str
    strategy: str
    selected: Key | None
    grasps: tuple[ObjectFrameGrasp, ...]  # ranked ones first (by rank), then the rest by key
    geometry_id: str = ""
    sessions: tuple[str, ...] = ()
    pose_source: str = ""  # where the object poses of the sessions came from

    def __post_init__(self) -> None:
        if not self.object_id:
            msg = "object_id must not be empty"
            raise ValueError(msg)
        if self.strategy not in (wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID):
            msg = f"{self.object_id}: unknown strategy {self.strategy!r}"
            raise ValueError(msg)
        keys = [g.key for g in self.grasps]
        if len(set(keys)) != len(keys):
            msg = f"{self.object_id}: a key appears twice among the grasps"
            raise ValueError(msg)
        if self.selected is not None and self.selected not in keys:
            msg = f"{self.object_id}: selected key {self.selected} has no grasp"
            raise ValueError(msg)

    @property
    def ranked(self) -> tuple[ObjectFrameGrasp, ...]:
        """The valid executed grasps, best first (a* first)."""
        return tuple(sorted((g for g in self.grasps if g.rank is not None), key=rank_of))

    def grasp(self, key: Key) -> ObjectFrameGrasp:
        """The grasp of one key."""
        for g in self.grasps:
            if g.key == key:
                return g
        msg = f"{self.object_id}: no grasp for key {key}"
        raise KeyError(msg)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "object_id": self.object_id,
            "geometry_id": self.geometry_id,
            "strategy": self.strategy,
            "selected": None if self.selected is None else _key_json(self.selected),
            "sessions": list(self.sessions),
            "pose_source": self.pose_source,
            "grasps": [g.to_dict() for g in self.grasps],
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> ObjectGrasps:
        """Inverse of :meth:`to_dict`."""
        selected = values.get("selected")
        return cls(
            object_id=str(values["object_id"]),
            strategy=str(values["strategy"]),
            selected=None if selected is None else _key_of(selected),
            grasps=tuple(ObjectFrameGrasp.from_dict(g) for g in values.get("grasps", ())),
            geometry_id=str(values.get("geometry_id", "")),
            sessions=tuple(str(s) for s in values.get("sessions", ())),
            pose_source=str(values.get("pose_source", "")),
        )


def rank_of(g: ObjectFrameGrasp) -> int:
    """Sort key of ranked grasps: rank 1 first, unranked ones last."""
    return g.rank if g.rank is not None else 1 << 30


@dataclass(frozen=True, eq=False)
class GraspKnowledge:
    """Object-frame grasps of several objects (the file ``comgrasp grasps export`` writes)."""

    objects: Mapping[str, ObjectGrasps]

    def object(self, object_id: str) -> ObjectGrasps:
        """One object's grasps; ImportDataError naming the known objects otherwise."""
        found = self.objects.get(object_id)
        if found is None:
            known = ", ".join(sorted(self.objects)) or "none"
            msg = f"no grasps for object {object_id!r} (the file holds: {known})"
            raise ImportDataError(msg)
        return found

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "format": GRASPS_FORMAT,
            "frame": "object (STL) frame; grasp = inverse(base_from_object) @ base_from_tcp",
            "objects": {k: self.objects[k].to_dict() for k in sorted(self.objects)},
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> GraspKnowledge:
        """Inverse of :meth:`to_dict`; ValueError on another format."""
        if values.get("format") != GRASPS_FORMAT:
            msg = f"format must be {GRASPS_FORMAT!r}, got {values.get('format')!r}"
            raise ValueError(msg)
        objects = values.get("objects")
        if not isinstance(objects, Mapping):
            msg = "'objects' must be a mapping of object id to grasps"
            raise ValueError(msg)
        return cls({str(k): ObjectGrasps.from_dict(v) for k, v in objects.items()})


def save_grasps(knowledge: GraspKnowledge, out: str | Path) -> Path:
    """Write the knowledge as canonical JSON (sorted keys, two-space indent)."""
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(knowledge.to_dict(), sort_keys=True, indent=2) + "\n")
    return path


def load_grasps(path: str | Path) -> GraspKnowledge:
    """Read a grasps file; ImportDataError with the file and the reason when it is bad."""
    p = Path(path)
    try:
        values = json.loads(p.read_text())
        return GraspKnowledge.from_dict(values)
    except OSError as err:
        raise ImportDataError(f"cannot read: {err.strerror or err}", path=p) from None
    except (ValueError, KeyError, TypeError) as err:
        raise ImportDataError(f"not a comgrasp grasps file: {err}", path=p) from None


def validation_grasps(path: str | Path, object_id: str) -> ObjectGrasps:
    """The grasps of one object from a file, checked fit for a validation session."""
    grasps = load_grasps(path).object(object_id)
    if grasps.selected is None:
        msg = f"the grasps of {object_id!r} hold no selected grasp (no training trials?)"
        raise ImportDataError(msg, path=path)
    return grasps


# ---------------------------------------------------------------------------------------------
# Mapping to a placement


def _yaw_of(m: FloatArray) -> float:
    return math.atan2(float(m[1, 0]), float(m[0, 0]))


def _wrap(angle_rad: float) -> float:
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


def _pose(m: FloatArray) -> Pose:
    t, q = tq_from_matrix(m)
    return Pose(t, q)


def map_grasp(
    grasp: ObjectFrameGrasp, base_from_object: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(``base_from_tcp_safe``, ``base_from_tcp_grasp``) of a grasp on a placement."""
    m = _matrix(base_from_object, "base_from_object")
    return m @ grasp.object_from_tcp_safe, m @ grasp.object_from_tcp_grasp


def candidates_on_placement(
    grasps: ObjectGrasps, base_from_object: FloatArray
) -> list[GraspCandidate]:
    """Every grasp of the object as a candidate on a placement (index = position, keys kept).

    Major-axis: ordered by action, so a candidate's index is its action again when the
    export holds every action. Grid: ordered by cell. All come back ``is_valid=True``:
    validation on the new placement is a separate step (``CellValidator``).
    """
    m = _matrix(base_from_object, "base_from_object")
    yaw_object = _yaw_of(m)
    ordered = sorted(grasps.grasps, key=lambda g: g.key if isinstance(g.key, tuple) else (g.key, 0))
    out: list[GraspCandidate] = []
    for index, g in enumerate(ordered):
        safe, grasp = map_grasp(g, m)
        out.append(
            GraspCandidate(
                index=index,
                safe=_pose(safe),
                grasp=_pose(grasp),
                yaw_rad=_wrap(g.yaw_obj_rad + yaw_object),
                is_valid=True,
                offset_m=g.offset_m,
                cell_i=g.cell_i,
                cell_j=g.cell_j,
                nx=g.nx,
                ny=g.ny,
            )
        )
    return out


def key_of_candidate(candidate: GraspCandidate, strategy: str) -> Key:
    """The learning key of a candidate: its action index, or its cell."""
    if strategy == wk.STRATEGY_GRID:
        return (candidate.cell_i, candidate.cell_j)
    return candidate.index


# ---------------------------------------------------------------------------------------------
# Export from sessions


def object_frame_grasp(
    candidate: GraspCandidate,
    base_from_object: FloatArray,
    *,
    key: Key,
    rank: int | None,
    stats: Mapping[str, Any],
) -> ObjectFrameGrasp:
    """One candidate of an episode in the object frame of that episode's (estimated) pose."""
    m = _matrix(base_from_object, "base_from_object")
    object_from_base = invert(m)

    def local(pose: Pose) -> FloatArray:
        return object_from_base @ matrix_from_tq(pose.position, pose.orientation_xyzw)

    return ObjectFrameGrasp(
        key=key,
        object_from_tcp_grasp=local(candidate.grasp),
        object_from_tcp_safe=local(candidate.safe),
        yaw_obj_rad=_wrap(candidate.yaw_rad - _yaw_of(m)),
        rank=rank,
        stats=dict(stats),
        offset_m=candidate.offset_m,
        cell_i=candidate.cell_i,
        cell_j=candidate.cell_j,
        nx=candidate.nx,
        ny=candidate.ny,
    )


__all__ = [
    "GRASPS_FORMAT",
    "GraspKnowledge",
    "ObjectFrameGrasp",
    "ObjectGrasps",
    "candidates_on_placement",
    "key_of_candidate",
    "load_grasps",
    "map_grasp",
    "object_frame_grasp",
    "rank_of",
    "save_grasps",
    "validation_grasps",
]
