"""Export the grasps learned in sessions, in the object frame (``comgrasp grasps export``).

Statistics and a* come from the trials
(:func:`comgrasp.analysis.statistics.stats.summarize`, the seed's rule, 5.2); each grasp's
pose comes from its episode's ``/object/pose`` and is stored through
:func:`comgrasp.grasping.knowledge.object_frame_grasp`, so it can be reused on another
placement (seed file 000_9de0d789c8269500.txt, 4.4.5-4.4.6).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import polars as pl
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.analysis.statistics.stats import (
    selection_key,
    summarize_table,
)
from comgrasp.dataset.loader import load
from comgrasp.dataset.session import open_sessions
from comgrasp.errors import ReplayError
from comgrasp.grasping.knowledge import (
    GraspKnowledge,
    Key,
    ObjectGrasps,
    key_of_candidate,
    object_frame_grasp,
    rank_of,
)
from comgrasp.records import GraspCandidate
from comgrasp.transforms import matrix_from_tq

FloatArray = NDArray[np.float64]


def _object_pose(session: Any, trial: int) -> FloatArray | None:
    for _, _, msg in session.messages(trial, [wk.TOPIC_OBJECT_POSE]):
        p, q = msg.pose.position, msg.pose.orientation
        return matrix_from_tq(
            (float(p.x), float(p.y), float(p.z)), (float(q.x), float(q.y), float(q.z), float(q.w))
        )
    return None


def _episode_grasps(session: Any, strategy: str) -> dict[Key, tuple[GraspCandidate, FloatArray]]:
    """Per key, the candidate of the first episode that has it (first valid one per cell)."""
    out: dict[Key, tuple[GraspCandidate, FloatArray]] = {}
    trials = session.trials.drop_nulls("episode").sort("trial")
    for episode in sorted(set(trials.get_column("episode").to_list())):
        trial = int(trials.filter(pl.col("episode") == episode)["trial"].min())
        pose = _object_pose(session, trial)
        if pose is None:
            continue
        candidates = session.candidates(trial)
        for c in sorted(candidates, key=lambda c: (not c.is_valid, c.index)):
            out.setdefault(key_of_candidate(c, strategy), (c, pose))
    return out


def _pose_source(session: Any) -> str:
    twin = session.config.get("twin")
    if isinstance(twin, Mapping) and twin.get("object_pose_source"):
        return str(twin["object_pose_source"])
    return "recorded /object/pose"


def _check_object_mesh(session: Any, catalog_dir: str | Path | None) -> None:
    """The grasps are in the frame of the session's STL: it must be attached to the session
    or be in the catalogue by the hash the session records (CatalogError naming the hash when
    it is absent or changed). With a catalogue given, an entry of the session's object name
    must still have the session's STL: a later validation run takes the catalogue's."""
    info = session.metadata.get(wk.METADATA_OBJECT, {})
    record = info.get("catalog_entry") if isinstance(info, Mapping) else None
    if not isinstance(record, Mapping):
        return  # a session older than the catalogue: its attachments are all there is
    attached = any(n.startswith(wk.ATTACHMENT_MESH_PREFIX) for n in session.attachments)
    if attached and catalog_dir is None:
        return
    # the catalogue brings trimesh (about 1.5 s to import): only when a mesh is looked up
    from comgrasp.catalog import check_record, open_catalog

    catalog = open_catalog(catalog_dir)
    if attached and str(record.get("name", "")) not in catalog.names():
        return  # the session holds its mesh, and the catalogue knows no other under its name
    check_record(dict(record), catalog, where=str(session.path))


def export_grasps(
    paths: Iterable[str | Path], *, catalog_dir: str | Path | None = None
) -> GraspKnowledge:
    """Object-frame grasps learned in the training trials of the sessions, per object.

    Statistics and a* pool every session of an object; a key's pose comes from the first
    session and episode that offered it, expressed in that episode's ``/object/pose`` (the
    perceived pose in twin sessions). ``catalog_dir`` (else ``$COMGRASP_OBJECTS`` and the
    built-ins, for a session that attaches no mesh) must hold each session's object by the
    STL hash it recorded. Raises ReplayError when nothing can be exported, CatalogError when
    a session's object is not in the catalogue or its STL changed.
    """
    sessions = open_sessions(paths)
    if not sessions:
        raise ReplayError("no session given")
    for s in sessions:
        _check_object_mesh(s, catalog_dir)
    by_object: dict[str, list[Any]] = {}
    for s in sessions:
        object_id = str(s.config.get("object_id") or "")
        if not object_id:
            raise ReplayError(f"{s.path}: the session config names no object_id")
        by_object.setdefault(object_id, []).append(s)
    objects: dict[str, ObjectGrasps] = {}
    for object_id, group in by_object.items():
        strategies = {str(s.config.get("strategy")) for s in group}
        if len(strategies) != 1:
            raise ReplayError(f"{object_id}: sessions mix strategies {sorted(strategies)}")
        strategy = strategies.pop()
        loaded = load([s.path for s in group])
        by: Literal["action", "cell"] = "cell" if strategy == wk.STRATEGY_GRID else "action"
        summary = summarize_table(
            loaded.trials,
            by=by,
            phase=wk.PHASE_TRAIN,
            candidates=loaded.candidates,
            configs=loaded.configs,
        )
        rows = {r.key: r for r in summary.rows}
        executed = [r for r in summary.rows if r.valid and r.n > 0]
        executed.sort(key=lambda r: r.key if isinstance(r.key, tuple) else (r.key, 0))
        executed.sort(key=selection_key, reverse=True)  # stable: ties keep key order, as a*
        rank = {r.key: i + 1 for i, r in enumerate(executed)}
        poses: dict[Key, tuple[GraspCandidate, FloatArray]] = {}
        for s in group:
            for key, value in _episode_grasps(s, strategy).items():
                poses.setdefault(key, value)
        grasps = []
        for key in sorted(poses, key=lambda k: k if isinstance(k, tuple) else (k, 0)):
            candidate, pose = poses[key]
            row = rows.get(key)
            grasps.append(
                object_frame_grasp(
                    candidate,
                    pose,
                    key=key,
                    rank=rank.get(key),
                    stats={} if row is None else row.to_json(),
                )
            )
        grasps.sort(key=rank_of)
        best = summary.best if summary.best in poses else None
        info = group[0].metadata.get(wk.METADATA_OBJECT, {})
        objects[object_id] = ObjectGrasps(
            object_id=object_id,
            strategy=strategy,
            selected=best,
            grasps=tuple(grasps),
            geometry_id=str(info.get("geometry_id", "")),
            sessions=tuple(s.name for s in group),
            pose_source=", ".join(sorted({_pose_source(s) for s in group})),
        )
    return GraspKnowledge(objects)


__all__ = ["export_grasps"]
