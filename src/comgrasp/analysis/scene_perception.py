"""The online perception step of an episode: detect the objects in the scene cloud, pick the one
the candidates are placed from, and the record of it (JSON on ``/comgrasp/detection``).

One function, :func:`perceive_scene`, for both the episode protocol (``comgrasp.protocol``) and
the offline replay (:mod:`comgrasp.analysis.perception.replay`): the same cloud, TF, STL bytes
and seed give the same detections bit for bit.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import trimesh
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.analysis.perception.fit import (
    Detection,
    ObjectModel,
    Order,
    build_object_database,
    detect_objects,
)
from comgrasp.analysis.perception.params import PerceptionParams, database_rng, perception_rng
from comgrasp.dataset.tf_buffer import TfBuffer

FloatArray = NDArray[np.float64]

#: Version of the JSON on ``/comgrasp/detection``.
DETECTION_FORMAT: Final = 1
SOURCE_PERCEPTION: Final = "perception"
SOURCE_GROUND_TRUTH: Final = "ground_truth"

# ---------------------------------------------------------------------------------------------
# Object database from STL bytes (the same code online and in replay)


def mesh_from_stl(data: bytes, *, name: str = "mesh") -> trimesh.Trimesh:
    """A mesh from STL bytes; online and replay load meshes alike, so databases match."""
    try:
        mesh = trimesh.load(io.BytesIO(data), file_type="stl", force="mesh")
    except Exception as err:  # trimesh raises several types for a bad file
        msg = f"{name}: not a readable STL mesh ({err})"
        raise ValueError(msg) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        msg = f"{name}: the STL holds no triangles"
        raise ValueError(msg)
    return mesh


def meshes_from_attachments(
    attachments: Mapping[str, bytes], ids: Sequence[str] | None = None
) -> dict[str, trimesh.Trimesh]:
    """``mesh/<id>.stl`` attachments as meshes by id (only ``ids`` when given, all else)."""
    prefix, suffix = wk.ATTACHMENT_MESH_PREFIX, ".stl"
    found = {
        name[len(prefix) : -len(suffix)]: data
        for name, data in attachments.items()
        if name.startswith(prefix) and name.lower().endswith(suffix)
    }
    wanted = sorted(found) if ids is None else list(ids)
    missing = [i for i in wanted if i not in found]
    if missing:
        msg = (
            f"no mesh attachment for {', '.join(missing)} (attached: {', '.join(found) or 'none'})"
        )
        raise ValueError(msg)
    return {i: mesh_from_stl(found[i], name=f"{prefix}{i}{suffix}") for i in wanted}


def scene_base_from_camera(tf: TfBuffer, stamp_ns: int) -> FloatArray:
    """``link_base_from_d455_optical`` at the scene cloud's stamp, from recorded TF."""
    return tf.lookup(wk.FRAME_BASE, wk.FRAME_SCENE_OPTICAL, stamp_ns)


# The episode record


@dataclass(frozen=True, eq=False)
class ScenePerception:
    """What perception said in one episode, and which pose the candidates were placed from.

    ``selected`` is the detection that found the expected object (None when none did).
    ``source`` says where the candidates were placed from: ``perception`` (that detection's
    pose) or ``ground_truth`` (twin only: perception failed, ``reason`` says why, or the
    session was configured so).
    """

    episode: int
    object_id: str  # the object expected on the table ("" when unknown)
    source: str
    reason: str
    selected: int | None
    detections: tuple[Detection, ...]
    database: tuple[str, ...]
    order: str = "pruned"

    def __post_init__(self) -> None:
        if self.source not in (SOURCE_PERCEPTION, SOURCE_GROUND_TRUTH):
            msg = f"source must be {SOURCE_PERCEPTION!r} or {SOURCE_GROUND_TRUTH!r}"
            raise ValueError(msg)
        if self.selected is not None and not 0 <= self.selected < len(self.detections):
            msg = f"selected detection {self.selected} out of range"
            raise ValueError(msg)
        if self.source == SOURCE_PERCEPTION and self.selected is None:
            msg = "candidates placed from perception need a selected detection"
            raise ValueError(msg)

    @property
    def detection(self) -> Detection | None:
        """The detection of the expected object (None when perception did not find it)."""
        return None if self.selected is None else self.detections[self.selected]

    @property
    def base_from_object(self) -> FloatArray | None:
        """The estimated ``link_base_from_object`` (None when not found)."""
        det = self.detection
        return None if det is None else det.base_from_object

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "format": DETECTION_FORMAT,
            "episode": self.episode,
            "object_id": self.object_id,
            "source": self.source,
            "reason": self.reason,
            "selected": self.selected,
            "order": self.order,
            "database": list(self.database),
            "detections": [d.to_dict() for d in self.detections],
        }

    def to_json(self) -> str:
        """Canonical JSON (sorted keys): floats survive exactly."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> ScenePerception:
        """Inverse of :meth:`to_dict`."""
        selected = values.get("selected")
        return cls(
            episode=int(values["episode"]),
            object_id=str(values.get("object_id") or ""),
            source=str(values["source"]),
            reason=str(values.get("reason", "")),
            selected=None if selected is None else int(selected),
            detections=tuple(Detection.from_dict(d) for d in values.get("detections", ())),
            database=tuple(str(i) for i in values.get("database", ())),
            order=str(values.get("order", "pruned")),
        )

    @classmethod
    def from_json(cls, text: str) -> ScenePerception:
        """Inverse of :meth:`to_json`."""
        return cls.from_dict(json.loads(text))


def select_detection(detections: Sequence[Detection], object_id: str) -> tuple[int | None, str]:
    """Index of the detection to place candidates from, and why (or why none).

    The first ``found`` detection of ``object_id`` (of any object when it is ""): a best
    guess of an ambiguous detection is never used, nor a detection of another object.
    """
    for index, det in enumerate(detections):
        if det.found and (not object_id or det.object_id == object_id):
            return index, det.reason
    notes = "; ".join(f"{d.status} ({d.stage}): {d.reason}" for d in detections)
    what = object_id or "any object"
    return None, f"perception did not find {what}: {notes or 'no detection'}"


def perceive_scene(
    scene_points_in_camera: NDArray[np.floating[Any]],
    *,
    base_from_camera: FloatArray,
    database: Sequence[ObjectModel],
    params: PerceptionParams,
    seed: int,
    episode: int,
    object_id: str = "",
    order: Order = "pruned",
) -> ScenePerception:
    """Detections in one episode's scene cloud and the one the candidates are placed from."""
    detections = detect_objects(
        scene_points_in_camera,
        base_from_camera=base_from_camera,
        database=database,
        params=params,
        rng=perception_rng(seed, episode),
        order=order,
    )
    selected, reason = select_detection(detections, object_id)
    return ScenePerception(
        episode=episode,
        object_id=object_id,
        source=SOURCE_GROUND_TRUTH if selected is None else SOURCE_PERCEPTION,
        reason=reason,
        selected=selected,
        detections=tuple(detections),
        database=tuple(m.object_id for m in database),
        order=order,
    )


def build_database(
    meshes: Mapping[str, trimesh.Trimesh], *, params: PerceptionParams, seed: int
) -> tuple[ObjectModel, ...]:
    """The object database of a session: ids sorted, sampled with ``database_rng(seed)``."""
    return build_object_database(meshes, params=params, rng=database_rng(seed))


# ---------------------------------------------------------------------------------------------
# Replay


__all__ = [
    "DETECTION_FORMAT",
    "SOURCE_GROUND_TRUTH",
    "SOURCE_PERCEPTION",
    "ScenePerception",
    "build_database",
    "mesh_from_stl",
    "meshes_from_attachments",
    "perceive_scene",
    "scene_base_from_camera",
    "select_detection",
]
