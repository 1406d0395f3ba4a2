"""Offline replay of a session's scene perception, beside what the episode recorded.

The episode protocol ran :func:`comgrasp.analysis.perception.scene.perceive_scene` once per
episode on the scene D455 cloud it recorded and logged the outcome (``/comgrasp/detection``).
The replay reads the same cloud, TF and STL attachments back, rebuilds the same database and
generator, and gets the same detections bit for bit under the recorded parameters; with
``--perception`` it shows what other parameters would have decided. Where the session holds
the ground-truth pose (the twin), it reports translation and rotation errors per object and
per stage.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import polars as pl
import trimesh
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.analysis.perception.fit import STATUS_FOUND, pose_error
from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.analysis.perception.scene import (
    ScenePerception,
    build_database,
    mesh_from_stl,
    meshes_from_attachments,
    perceive_scene,
)
from comgrasp.dataset.session import open_sessions
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.errors import ReplayError, SessionError
from comgrasp.progress_types import DoneTotalLabelProgress
from comgrasp.transforms import matrix_from_tq

FloatArray = NDArray[np.float64]

# ---------------------------------------------------------------------------------------------
# Object database from a folder (``--objects``)


def meshes_from_folder(directory: str | Path) -> dict[str, trimesh.Trimesh]:
    """Every ``*.stl`` of a folder as a mesh, by file stem (the object id)."""
    folder = Path(directory)
    if not folder.is_dir():
        msg = f"--objects {folder}: not a folder"
        raise ReplayError(msg)
    out: dict[str, trimesh.Trimesh] = {}
    for path in sorted(folder.iterdir()):
        if path.suffix.lower() == ".stl":
            try:
                out[path.stem] = mesh_from_stl(path.read_bytes(), name=str(path))
            except (OSError, ValueError) as err:
                raise ReplayError(str(err)) from None
    if not out:
        msg = f"--objects {folder}: no .stl file"
        raise ReplayError(msg)
    return out


def meshes_from_catalog(catalog: Any, object_id: str) -> dict[str, trimesh.Trimesh]:
    """One mesh per geometry of a catalogue (``--catalog``), the session's object under its
    id, as the online database has them (float32 STL bytes in metres)."""
    # the catalogue brings trimesh (about 1.5 s to import): only when a mesh is looked up
    from comgrasp.catalog.spec import stl_bytes

    own = catalog.entry(object_id).geometry_id if object_id in catalog.names() else None
    out: dict[str, trimesh.Trimesh] = {}
    for geometry, spec in catalog.geometry_specs().items():
        key = object_id if geometry == own else geometry
        out[key] = mesh_from_stl(stl_bytes(spec.mesh, key), name=key)
    return out


# ---------------------------------------------------------------------------------------------
# Replay


@dataclass(frozen=True)
class PerceptionReplay:
    """Result of :func:`replay_perception`: one row per detection, and two summaries."""

    detections: pl.DataFrame
    by_object: pl.DataFrame
    by_stage: pl.DataFrame
    problems: tuple[str, ...]

    @property
    def bit_exact(self) -> bool | None:
        """True when every recorded episode was reproduced bit for bit (None: none recorded)."""
        col = self.detections.get_column("bit_exact").drop_nulls()
        return None if col.len() == 0 else bool(col.all())


_ROW_SCHEMA: Final = {
    "session": pl.String(),
    "episode": pl.Int64(),
    "trial": pl.Int64(),
    "cluster": pl.Int64(),
    "status": pl.String(),
    "stage": pl.String(),
    "object_id": pl.String(),
    "true_object_id": pl.String(),
    "fitness": pl.Float64(),
    "rmse_m": pl.Float64(),
    "coverage": pl.Float64(),
    "visible_fraction": pl.Float64(),
    "symmetric": pl.Boolean(),
    "translation_error_m": pl.Float64(),
    "rotation_error_deg": pl.Float64(),
    "selected": pl.Boolean(),
    "recorded_status": pl.String(),
    "bit_exact": pl.Boolean(),
    "reason": pl.String(),
}


def _pose_of(msg: Any) -> FloatArray:
    pose = msg.pose
    p, q = pose.position, pose.orientation
    return matrix_from_tq(
        (float(p.x), float(p.y), float(p.z)), (float(q.x), float(q.y), float(q.z), float(q.w))
    )


def _episode_messages(session: Any, trial: int) -> tuple[FloatArray | None, str | None]:
    """Ground-truth pose and recorded detection JSON of the episode of ``trial``."""
    truth: FloatArray | None = None
    recorded: str | None = None
    for topic, _, msg in session.messages(trial, [wk.TOPIC_OBJECT_POSE_TRUE, wk.TOPIC_DETECTION]):
        if topic == wk.TOPIC_OBJECT_POSE_TRUE and truth is None:
            truth = _pose_of(msg)
        elif topic == wk.TOPIC_DETECTION and recorded is None:
            recorded = str(msg.data)
    return truth, recorded


def _recorded_settings(config: Mapping[str, Any]) -> tuple[dict[str, Any], list[str] | None, str]:
    section = config.get("perception")
    if not isinstance(section, Mapping):
        return {}, None, "pruned"
    params = section.get("params")
    ids = section.get("database")
    return (
        dict(params) if isinstance(params, Mapping) else {},
        [str(i) for i in ids] if isinstance(ids, list) else None,
        str(section.get("order", "pruned")),
    )


def _meshes_by_record(session: Any) -> dict[str, trimesh.Trimesh]:
    """A session that attaches no mesh (a lab's): its object's mesh from the catalogue in use
    (``$COMGRASP_OBJECTS`` over the built-ins), found by the STL hash it records; one line
    naming the hash when the catalogue does not hold it."""
    # the catalogue brings trimesh (about 1.5 s to import): only when a mesh is looked up
    from comgrasp.catalog import open_catalog, record_mesh_stl

    info = session.metadata.get(wk.METADATA_OBJECT, {})
    record = info.get("catalog_entry") if isinstance(info, Mapping) else None
    if not isinstance(record, Mapping):
        msg = (
            f"{session.path}: the session attaches no mesh and records no catalogue entry; "
            "pass --objects DIR or --catalog DIR"
        )
        raise ReplayError(msg)
    object_id = str(session.config.get("object_id") or record.get("name") or "")
    _, stl = record_mesh_stl(dict(record), open_catalog(None), where=str(session.path))
    return {object_id: mesh_from_stl(stl, name=object_id)}


def _canonical(values: Any) -> str:
    return json.dumps(values, sort_keys=True)


def _replay_session(
    session: Any,
    *,
    sets: Sequence[str],
    objects: Mapping[str, trimesh.Trimesh] | None,
    problems: list[str],
    catalog: Any = None,
) -> list[dict[str, Any]]:
    path = session.path
    config = session.config
    recorded_params, recorded_ids, order = _recorded_settings(config)
    try:
        params = PerceptionParams.from_dict(recorded_params).replace_from_strings(list(sets))
    except ValueError as err:
        raise ReplayError(f"{path}: perception parameters: {err}") from None
    if order not in ("pruned", "literal"):
        raise ReplayError(f"{path}: unknown perception order {order!r} in the session config")
    seed = SessionConfig.from_mapping(config, source=str(path)).seed or 0
    if objects is None and catalog is not None:
        objects = meshes_from_catalog(catalog, str(config.get("object_id") or ""))
    if objects is None and not any(
        n.startswith(wk.ATTACHMENT_MESH_PREFIX) for n in session.attachments
    ):
        objects = _meshes_by_record(session)
    if objects is None:
        try:
            meshes = meshes_from_attachments(session.attachments, recorded_ids)
        except ValueError as err:
            raise ReplayError(f"{path}: object database: {err}; pass --objects DIR") from None
    else:
        meshes = dict(objects)
    database = build_database(meshes, params=params, seed=seed)
    symmetries = {m.object_id: m.symmetries for m in database}
    true_id = str(config.get("object_id") or "")
    same_inputs = not sets and objects is None
    rows: list[dict[str, Any]] = []
    trials = session.trials.drop_nulls("episode").sort("trial")
    for episode in sorted(set(trials.get_column("episode").to_list())):
        trial = int(trials.filter(pl.col("episode") == episode)["trial"].min())
        try:
            cloud = session.cloud_message(trial, "scene")
            base_from_camera = session.tf(
                wk.FRAME_BASE, wk.FRAME_SCENE_OPTICAL, cloud.stamp_ns, trial=trial
            )
        except SessionError as err:
            problems.append(f"{session.name} episode {episode}: skipped: {err}")
            continue
        truth, recorded_text = _episode_messages(session, trial)
        recorded = None
        if recorded_text is not None:
            try:
                recorded = ScenePerception.from_json(recorded_text)
            except (ValueError, KeyError, TypeError) as err:
                problems.append(
                    f"{session.name} episode {episode}: recorded detection unreadable ({err}); "
                    "not compared"
                )
                recorded_text = None
        expected = recorded.object_id if recorded is not None else true_id
        result = perceive_scene(
            cloud.points,
            base_from_camera=base_from_camera,
            database=database,
            params=params,
            seed=seed,
            episode=int(episode),
            object_id=expected,
            order=order,  # type: ignore[arg-type]
        )
        exact: bool | None = None
        if recorded is not None and same_inputs and recorded_text is not None:
            exact = _canonical(json.loads(recorded_text)["detections"]) == _canonical(
                json.loads(result.to_json())["detections"]
            )
            if not exact:
                problems.append(
                    f"{session.name} episode {episode}: replay differs from the recorded detection"
                )
        for index, det in enumerate(result.detections):
            t_err = r_err = math.nan
            if truth is not None and det.base_from_object is not None and det.object_id == true_id:
                t_err, r_err = pose_error(
                    det.base_from_object, truth, symmetries.get(det.object_id, ())
                )
            rec_det = (
                recorded.detections[index]
                if recorded is not None and index < len(recorded.detections)
                else None
            )
            rows.append(
                {
                    "session": session.name,
                    "episode": int(episode),
                    "trial": trial,
                    "cluster": index,
                    "status": det.status,
                    "stage": det.stage,
                    "object_id": det.object_id,
                    "true_object_id": true_id or None,
                    "fitness": det.fitness,
                    "rmse_m": det.rmse_m if math.isfinite(det.rmse_m) else math.nan,
                    "coverage": det.coverage,
                    "visible_fraction": det.visible_fraction,
                    "symmetric": bool(det.alternatives),
                    "translation_error_m": t_err,
                    "rotation_error_deg": r_err,
                    "selected": index == result.selected,
                    "recorded_status": None if rec_det is None else rec_det.status,
                    "bit_exact": exact,
                    "reason": det.reason,
                }
            )
    return rows


def _summary(df: pl.DataFrame, by: str) -> pl.DataFrame:
    """Count, share found and error statistics per ``by`` (object_id or stage)."""
    return (
        df.with_columns(pl.col(by).fill_null("(none)"))
        .group_by(by)
        .agg(
            pl.len().alias("n"),
            (pl.col("status") == STATUS_FOUND).sum().alias("found"),
            pl.col("translation_error_m").drop_nans().mean().alias("mean_translation_error_m"),
            pl.col("translation_error_m").drop_nans().max().alias("max_translation_error_m"),
            pl.col("rotation_error_deg").drop_nans().mean().alias("mean_rotation_error_deg"),
            pl.col("rotation_error_deg").drop_nans().max().alias("max_rotation_error_deg"),
            pl.col("fitness").mean().alias("mean_fitness"),
            pl.col("rmse_m").drop_nans().mean().alias("mean_rmse_m"),
        )
        .sort(by)
    )


def replay_perception(
    paths: Iterable[str | Path],
    *,
    sets: Sequence[str] = (),
    objects_dir: str | Path | None = None,
    progress: DoneTotalLabelProgress | None = None,
    catalog_dir: str | Path | None = None,
) -> PerceptionReplay:
    """Recompute every episode's detections from the recorded scene clouds and TF.

    ``sets`` are ``NAME=VALUE`` overrides of the recorded :class:`PerceptionParams`;
    ``objects_dir`` (a folder of STLs) or ``catalog_dir`` (an object catalogue, one mesh per
    geometry) replaces the session's STL attachments as the database. A session that
    cannot be read raises :class:`SessionError`; an episode without a scene cloud or TF is
    skipped and listed in ``problems``.
    """
    sessions = open_sessions(paths)
    if not sessions:
        raise ReplayError("no session given")
    objects = None if objects_dir is None else meshes_from_folder(objects_dir)
    catalog = None
    if catalog_dir is not None:
        # the catalogue brings trimesh (about 1.5 s to import): only when a mesh is looked up
        from comgrasp.catalog import open_catalog

        catalog = open_catalog(catalog_dir)
    problems: list[str] = []
    rows: list[dict[str, Any]] = []
    for done, session in enumerate(sessions):
        rows.extend(
            _replay_session(session, sets=sets, objects=objects, problems=problems, catalog=catalog)
        )
        if progress is not None:
            progress(done + 1, len(sessions), session.name)
    table = pl.DataFrame(rows, schema=_ROW_SCHEMA, orient="row")
    return PerceptionReplay(
        detections=table,
        by_object=_summary(table, "object_id"),
        by_stage=_summary(table, "stage"),
        problems=tuple(problems),
    )


__all__ = [
    "PerceptionReplay",
    "meshes_from_folder",
    "replay_perception",
]
