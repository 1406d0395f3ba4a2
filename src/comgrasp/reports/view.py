"""A trial in 3-D: a rerun recording built from a session (saved as .rrd or sent to a viewer).

Entities mirror the TF tree (``world/link_base/link_tcp/...``), so axes and boxes move with
the logged transforms; the clouds are placed in ``link_base`` with the TF of their own stamp
(an entity under the camera frame would be drawn with the transform of the cursor's time).
Per trial: the in-hand clouds at grasp and lift, the two stability axes (the outcome's axis
points, in ``link_tcp``), the candidates coloured by validity and by Q (with a legend of the
colour scale), the object pose; per episode: the D455 scene cloud; once: the gripper and
the object mesh from the STL attachment. A whole session is one recording with one trial
timeline ``trial`` (the trial index: step trial by trial) beside ``session_time``.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.errors import ComgraspError, SessionError
from comgrasp.records import GraspCandidate, Transform
from comgrasp.reports.mesh import object_mesh, with_catalog_mesh

#: Colours (RGBA) of valid and invalid candidates.
VALID_RGBA = (46, 160, 67, 255)
INVALID_RGBA = (214, 39, 40, 255)
#: Gripper boxes in link_tcp (centre, half size; metres): palm and two fingers, open 8 cm.
GRIPPER_BOXES: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
    ((0.0, 0.0, -0.07), (0.02, 0.05, 0.015)),
    ((0.0, 0.04, -0.03), (0.01, 0.006, 0.03)),
    ((0.0, -0.04, -0.03), (0.01, 0.006, 0.03)),
)
ROOT = "world"
#: The one timeline that steps through a session trial by trial (a sequence: the trial index).
TRIAL_TIMELINE = "trial"
#: Colour of the scene (D455) cloud when it carries no colours.
SCENE_RGBA = (120, 120, 120, 255)


@dataclass(frozen=True)
class ViewSummary:
    """What a view logged: entity paths and timelines (sorted), trials shown."""

    entities: tuple[str, ...]
    timelines: tuple[str, ...]
    trials: tuple[int, ...]


def q_legend(q: Sequence[float | None]) -> str:
    """Markdown legend of :func:`q_colours` for the same values: what blue, white, red and
    grey mean, with the scale's end values."""
    known = [abs(float(v)) for v in q if v is not None and np.isfinite(v)]
    scale = max(known, default=0.0) or 1.0
    return (
        "**Candidates coloured by Q** (the latest logged Q before this trial)\n\n"
        f"- blue: Q = +{scale:.3g} (the largest |Q| of this trial's candidates)\n"
        "- white: Q = 0\n"
        f"- red: Q = -{scale:.3g}\n"
        "- grey: no Q yet (never tried)\n\n"
        "**Candidates by validity**: green valid, red invalid (not executed).\n\n"
        "**Clouds**: blue in-hand at grasp, orange in-hand at lift, grey the D455 scene."
    )


def has_display(env: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a viewer window can open: always on macOS and Windows, else with an X11 or
    Wayland display."""
    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def fallback_recording_path(session_path: str | Path, trial: int | None = None) -> Path:
    """A new ``.rrd`` name in the working folder for a view that cannot be shown: never an
    existing file (``<session>[-trialN].rrd``, then ``-1``, ``-2``...)."""
    stem = Path(session_path).name or "view"
    stem += "" if trial is None else f"-trial{trial}"
    candidate = Path(f"{stem}.rrd")
    n = 0
    while candidate.exists():
        n += 1
        candidate = Path(f"{stem}-{n}.rrd")
    return candidate


def q_colours(q: Sequence[float | None]) -> NDArray[np.uint8]:
    """RGBA per value: blue (high) to red (low) on a symmetric scale; grey when unknown."""
    values = np.array([np.nan if v is None else float(v) for v in q], dtype=np.float64)
    out = np.tile(np.array([150, 150, 150, 255], dtype=np.uint8), (values.size, 1))
    known = np.isfinite(values)
    if known.any():
        scale = float(np.max(np.abs(values[known]))) or 1.0
        t = np.clip(values[known] / scale, -1.0, 1.0)  # -1 red .. +1 blue
        red = np.where(t < 0, 255, 255 * (1 - t))
        blue = np.where(t > 0, 255, 255 * (1 + t))
        green = 255 * (1 - np.abs(t))
        out[known, 0] = red.astype(np.uint8)
        out[known, 1] = green.astype(np.uint8)
        out[known, 2] = blue.astype(np.uint8)
    return out


class FrameTree:
    """Entity path of every TF frame: the chain from its root, under ``world``."""

    def __init__(self, transforms: Iterable[Transform]) -> None:
        self.parent: dict[str, str] = {}
        for tf in transforms:
            child, parent = tf.child.lstrip("/"), tf.parent.lstrip("/")
            if child != parent:
                self.parent.setdefault(child, parent)

    def path(self, frame: str) -> str:
        """``world/<root>/.../<frame>``; a frame named ``world`` is the root itself."""
        chain = [frame.lstrip("/")]
        seen = set(chain)
        while chain[-1] in self.parent and self.parent[chain[-1]] not in seen:
            chain.append(self.parent[chain[-1]])
            seen.add(chain[-1])
        parts = [f for f in reversed(chain) if f != ROOT]
        return "/".join([ROOT, *parts])


def _finite_points(points: NDArray[np.float32]) -> NDArray[np.float32]:
    flat = points.reshape(-1, 3)
    return flat[np.all(np.isfinite(flat), axis=1)]


def _tf_messages(session: Any, trial: int) -> tuple[list[Transform], list[Transform]]:
    from comgrasp.msgs.convert import transforms_of

    static: list[Transform] = []
    dynamic: list[Transform] = []
    for topic, _, msg in session.messages(trial, [wk.TOPIC_TF, wk.TOPIC_TF_STATIC]):
        (static if topic == wk.TOPIC_TF_STATIC else dynamic).extend(transforms_of(msg))
    return static, dynamic


def _q_by_action(trials: pl.DataFrame, upto_trial: int) -> dict[int, float]:
    """Latest logged Q of each candidate before ``upto_trial``.

    Major axis: Q of the trial's own state (one placement); grid: each cell is its own state,
    so every earlier trial counts (the action is the cell's candidate index).
    """
    this = trials.filter(pl.col("trial") == upto_trial)
    rows = trials.filter(pl.col("trial") < upto_trial)
    if this.height and this["strategy"][0] != wk.STRATEGY_GRID:
        rows = rows.filter(pl.col("state_key") == this["state_key"][0])
    out: dict[int, float] = {}
    for action, q in zip(
        rows.sort("trial")["action"].to_list(), rows.sort("trial")["q_after"].to_list(), strict=True
    ):
        if action is not None and q is not None:
            out[int(action)] = float(q)
    return out


def _log_candidates(
    rr: Any, rec: Any, base: str, cands: Sequence[GraspCandidate], q: Mapping[int, float]
) -> None:
    pos = np.array([c.grasp.position for c in cands], dtype=np.float64).reshape(-1, 3)
    labels = [f"{c.index}" if c.cell_i < 0 else f"({c.cell_i},{c.cell_j})" for c in cands]
    valid = [VALID_RGBA if c.is_valid else INVALID_RGBA for c in cands]
    rec.log(
        f"{base}/candidates/validity",
        rr.Points3D(pos, colors=valid, radii=0.004, labels=labels),
    )
    values = [q.get(c.index) for c in cands]
    rec.log("legend", rr.TextDocument(q_legend(values), media_type=rr.MediaType.MARKDOWN))
    text = [
        f"{lab}: Q={v:.3g}" if v is not None else f"{lab}: Q=?"
        for lab, v in zip(labels, values, strict=True)
    ]
    rec.log(
        f"{base}/candidates/q",
        rr.Points3D(
            pos + np.array([0.0, 0.0, 0.01]), colors=q_colours(values), radii=0.004, labels=text
        ),
    )


def _log_transform(rr: Any, rec: Any, tree: FrameTree, tf: Transform, *, static: bool) -> None:
    rec.log(
        tree.path(tf.child),
        rr.Transform3D(translation=tf.translation, quaternion=rr.Quaternion(xyzw=tf.rotation_xyzw)),
        static=static,
    )


def log_session_view(
    session_path: str | Path,
    rec: Any,
    *,
    trial: int | None = None,
    catalog: str | Path | None = None,
) -> ViewSummary:
    """Log a session (or one trial) into the rerun RecordingStream ``rec``."""
    import rerun as rr

    from comgrasp.dataset.session import open_session

    session = open_session(session_path)
    trials = session.trials.filter(pl.col("status") != "aborted")
    if trial is not None:
        trials = trials.filter(pl.col("trial") == trial)
        if not trials.height:
            known = ", ".join(str(t) for t in session.trials["trial"].to_list()) or "none"
            raise SessionError(f"no trial {trial} to view (trials: {known})", path=session.path)
    if not trials.height:
        raise SessionError("no trial to view", path=session.path)
    shown = [int(t) for t in trials["trial"].to_list()]
    entities: set[str] = set()
    timelines = {"session_time", TRIAL_TIMELINE}

    def log(path: str, archetype: Any, *, static: bool = False) -> None:
        rec.log(path, archetype, static=static)
        entities.add(path)

    all_static: list[Transform] = []
    all_dynamic: dict[int, list[Transform]] = {}
    for t in shown:
        st, dyn = _tf_messages(session, t)
        all_static.extend(st)
        all_dynamic[t] = dyn
    tree = FrameTree([*all_static, *(tf for d in all_dynamic.values() for tf in d)])
    rec.log(ROOT, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for frame in sorted(set(tree.parent) | set(tree.parent.values())):
        if frame != ROOT:
            log(tree.path(frame), rr.TransformAxes3D(0.05), static=True)
    seen_static: set[tuple[str, str]] = set()
    for tf in all_static:
        if (tf.parent, tf.child) not in seen_static:
            seen_static.add((tf.parent, tf.child))
            _log_transform(rr, rec, tree, tf, static=True)
            entities.add(tree.path(tf.child))

    object_entity, poses = _object_entity(session, tree, shown)
    object_info = session.metadata.get(wk.METADATA_OBJECT, {})
    mesh = object_mesh(with_catalog_mesh(session.attachments, object_info, catalog), object_info)
    if mesh is not None:
        _, tri = mesh
        verts = tri.reshape(-1, 3)
        faces = np.arange(verts.shape[0], dtype=np.uint32).reshape(-1, 3)
        log(
            f"{object_entity}/mesh",
            rr.Mesh3D(
                vertex_positions=verts, triangle_indices=faces, albedo_factor=(180, 180, 200, 255)
            ),
            static=True,
        )
    tcp = tree.path(wk.FRAME_TCP)
    log(
        f"{tcp}/gripper",
        rr.Boxes3D(
            centers=[b[0] for b in GRIPPER_BOXES],
            half_sizes=[b[1] for b in GRIPPER_BOXES],
            colors=[(90, 90, 90, 255)] * len(GRIPPER_BOXES),
            fill_mode="solid",
        ),
        static=True,
    )
    base = tree.path(wk.FRAME_BASE)
    camera = tree.path(wk.FRAME_IN_HAND_OPTICAL)
    scene_episodes: set[Any] = set()
    for row in trials.iter_rows(named=True):
        t = int(row["trial"])
        start_ns = int(row["start_ns"] or 0)

        def at(stamp_ns: int, t: int = t) -> None:
            rec.reset_time()
            rec.set_time(TRIAL_TIMELINE, sequence=t)
            rec.set_time("session_time", timestamp=stamp_ns * 1e-9)

        for tf in all_dynamic.get(t, []):
            at(tf.stamp_ns)
            _log_transform(rr, rec, tree, tf, static=False)
            entities.add(tree.path(tf.child))
        at(start_ns)
        if row.get("episode") not in scene_episodes:  # one scene cloud per episode
            scene_episodes.add(row.get("episode"))
            if _log_scene(rr, rec, session, t, base, at):
                entities.add(f"{base}/clouds/scene")
        at(start_ns)
        try:
            cands = session.candidates(t)
        except SessionError:
            cands = []
        if cands:
            _log_candidates(rr, rec, base, cands, _q_by_action(session.trials, t))
            entities.update({f"{base}/candidates/validity", f"{base}/candidates/q", "legend"})
        if t in poses:
            at(start_ns)
            translation, rotation = poses[t]
            rec.log(
                object_entity,
                rr.Transform3D(translation=translation, quaternion=rr.Quaternion(xyzw=rotation)),
            )
            entities.add(object_entity)
        lift_stamp = start_ns
        for phase, colour in (("grasp", (31, 119, 180, 255)), ("lift", (255, 127, 14, 255))):
            try:
                msg = session.cloud_message(t, phase)
            except SessionError:
                continue
            stamp = int(getattr(msg, "stamp_ns", start_ns) or start_ns)
            lift_stamp = max(lift_stamp, stamp)
            at(stamp)
            pts = _finite_points(msg.points)
            # placed in link_base with the TF of the cloud's own stamp: rerun would draw a
            # camera-frame entity with the transform of the cursor's time instead
            try:
                base_from_cloud = session.tf(wk.FRAME_BASE, msg.frame_id, stamp, trial=t)
            except SessionError:
                log(f"{camera}/cloud/{phase}", rr.Points3D(pts, colors=colour, radii=0.0008))
                continue
            in_base = pts.astype(np.float64) @ base_from_cloud[:3, :3].T + base_from_cloud[:3, 3]
            log(f"{base}/clouds/{phase}", rr.Points3D(in_base, colors=colour, radii=0.0008))
        axes = _outcome_axes(session, t)
        if axes is not None:
            at(lift_stamp)
            for name, (a, b), colour in (
                ("grasp_axis", axes[0], (31, 119, 180, 255)),
                ("lift_axis", axes[1], (255, 127, 14, 255)),
            ):
                log(
                    f"{tcp}/stability/{name}", rr.LineStrips3D([[a, b]], colors=colour, radii=0.001)
                )
    rec.reset_time()
    return ViewSummary(tuple(sorted(entities)), tuple(sorted(timelines)), tuple(shown))


def _log_scene(rr: Any, rec: Any, session: Any, trial: int, base: str, at: Any) -> bool:
    """The episode's D455 scene cloud, placed in link_base with the TF of its stamp."""
    try:
        msg = session.cloud_message(trial, "scene")
        stamp = int(msg.stamp_ns)
        base_from_cloud = session.tf(wk.FRAME_BASE, msg.frame_id, stamp, trial=trial)
    except SessionError:
        return False
    flat = msg.points.reshape(-1, 3)
    keep = np.all(np.isfinite(flat), axis=1)
    pts = flat[keep].astype(np.float64) @ base_from_cloud[:3, :3].T + base_from_cloud[:3, 3]
    colours: Any = SCENE_RGBA
    if msg.rgb is not None and msg.rgb.reshape(-1, 3).shape[0] == flat.shape[0]:
        colours = msg.rgb.reshape(-1, 3)[keep]
    at(stamp)
    rec.log(f"{base}/clouds/scene", rr.Points3D(pts, colors=colours, radii=0.001))
    return True


def _object_entity(
    session: Any, tree: FrameTree, trials: Sequence[int]
) -> tuple[str, dict[int, tuple[tuple[float, float, float], tuple[float, float, float, float]]]]:
    """Entity of the object and, when it is no TF frame, its pose per trial.

    The object frame comes from TF when recorded there; else from the trial's pose message
    (the twin's ground truth first, then the estimate), as a child of the pose's frame.
    """
    if wk.FRAME_OBJECT in tree.parent:
        return tree.path(wk.FRAME_OBJECT), {}
    poses: dict[int, tuple[tuple[float, float, float], tuple[float, float, float, float]]] = {}
    frame = wk.FRAME_BASE
    for t in trials:
        found: dict[str, Any] = {}
        for topic, _, msg in session.messages(t, [wk.TOPIC_OBJECT_POSE_TRUE, wk.TOPIC_OBJECT_POSE]):
            found.setdefault(topic, msg)
        msg = found.get(wk.TOPIC_OBJECT_POSE_TRUE, found.get(wk.TOPIC_OBJECT_POSE))
        if msg is None:
            continue
        frame = str(msg.header.frame_id) or frame
        p, q = msg.pose.position, msg.pose.orientation
        poses[t] = (
            (float(p.x), float(p.y), float(p.z)),
            (float(q.x), float(q.y), float(q.z), float(q.w)),
        )
    return f"{tree.path(frame)}/{wk.FRAME_OBJECT}", poses


def _outcome_axes(session: Any, trial: int) -> tuple[tuple[Any, Any], tuple[Any, Any]] | None:
    """(grasp axis, lift axis) endpoints from the trial's outcome, None when not measured."""
    for _, _, msg in session.messages(trial, [wk.TOPIC_OUTCOME]):
        pts = []
        for name in ("grasp_axis_start", "grasp_axis_end", "lift_axis_start", "lift_axis_end"):
            p = getattr(msg, name)
            pts.append((float(p.x), float(p.y), float(p.z)))
        arr = np.array(pts)
        if not np.all(np.isfinite(arr)):
            return None
        return (pts[0], pts[1]), (pts[2], pts[3])
    return None


def _stream(session_path: Path, trial: int | None) -> Any:
    import rerun as rr

    rid = f"comgrasp-{session_path.name}" + ("" if trial is None else f"-trial{trial}")
    return rr.RecordingStream("comgrasp", recording_id=rid, send_properties=False)


def _missing_folders(folder: Path) -> list[Path]:
    """The folders of ``folder`` (itself and its parents) that do not exist, deepest first."""
    missing: list[Path] = []
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return missing


def save_view(
    session_path: str | Path,
    out: str | Path,
    *,
    trial: int | None = None,
    catalog: str | Path | None = None,
) -> ViewSummary:
    """Write the view of a session (or one trial) to an .rrd file.

    The recording is written under a hidden temporary name beside ``out`` and renamed to
    ``out`` once complete: a view that fails (an unknown trial, an unreadable session, Ctrl-C)
    leaves no partial file, no folder it made, and an existing ``out`` as it was.
    """
    path = Path(session_path)
    out_path = Path(out)
    if out_path.suffix != ".rrd":
        raise ComgraspError(f"{out_path}: the recording file must end in .rrd")
    made = _missing_folders(out_path.parent)
    partial = out_path.with_name(f".{out_path.name}.{os.getpid()}.{os.urandom(4).hex()}.partial")
    rec = _stream(path, trial)
    try:
        try:
            out_path.parent.mkdir(parents=True, exist_ok=True)
            rec.save(partial)
        except (OSError, RuntimeError) as err:
            raise ComgraspError(f"{out_path}: cannot write the recording: {err}") from None
        summary = log_session_view(path, rec, trial=trial, catalog=catalog)
        rec.flush()
        rec.disconnect()
        try:
            partial.replace(out_path)
        except OSError as err:
            raise ComgraspError(f"{out_path}: cannot write the recording: {err}") from None
    except BaseException:
        with contextlib.suppress(Exception):
            rec.disconnect()
        partial.unlink(missing_ok=True)
        for folder in made:
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
    return summary


def spawn_view(
    session_path: str | Path, *, trial: int | None = None, catalog: str | Path | None = None
) -> ViewSummary:
    """Start a rerun viewer and send the view of a session (or one trial) to it."""
    path = Path(session_path)
    rec = _stream(path, trial)
    try:
        rec.spawn()
    except (OSError, RuntimeError) as err:
        raise ComgraspError(f"cannot start the rerun viewer: {err}") from None
    summary = log_session_view(path, rec, trial=trial, catalog=catalog)
    rec.flush()
    return summary


__all__ = [
    "GRIPPER_BOXES",
    "TRIAL_TIMELINE",
    "FrameTree",
    "ViewSummary",
    "fallback_recording_path",
    "has_display",
    "log_session_view",
    "q_colours",
    "q_legend",
    "save_view",
    "spawn_view",
]
