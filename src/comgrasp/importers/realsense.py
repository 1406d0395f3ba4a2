"""``comgrasp import realsense``: a RealSense recording's depth frames as a session's clouds.

The recording (``.db3`` as librealsense and the RealSense Viewer write it, or an older
``.bag``) is played back through ``pyrealsense2`` frame by frame
(:class:`comgrasp.lab.realsense_stream.RealSenseStream`, the class the live cell captures
with), and each depth frame becomes a PointCloud2 through the one depth-to-cloud function
(:func:`comgrasp.lab.depth_cloud.cloud_from_depth`) with the recording's own intrinsics and
depth units, coloured where the recording has colour. The clouds go into one trial of a new
session (status ``incomplete``: clouds only, no grasp protocol), or, with ``into``, into one
new trial appended to an existing session (nothing already there is rewritten). Frames the
recording numbered but never delivered are counted and reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comgrasp import __version__
from comgrasp import wellknown as wk
from comgrasp.errors import ImportDataError
from comgrasp.lab.depth_cloud import DepthIntrinsics, DepthStreamError
from comgrasp.lab.realsense_stream import RealSenseStream, StreamSettings, recorded_streams
from comgrasp.progress_types import DoneProgress
from comgrasp.recorder import SessionRecorder

#: Where the clouds go: the session's cloud topics by role, with their optical frame.
ROLES = {
    "scene": (wk.TOPIC_CLOUD_SCENE, wk.FRAME_SCENE_OPTICAL),
    "grasp": (wk.TOPIC_CLOUD_GRASP, wk.FRAME_IN_HAND_OPTICAL),
    "lift": (wk.TOPIC_CLOUD_LIFT, wk.FRAME_IN_HAND_OPTICAL),
}


@dataclass(frozen=True)
class RealSenseImport:
    """What an import wrote."""

    path: Path
    trial: int
    clouds: int
    frame_gaps: int
    intrinsics: DepthIntrinsics
    depth_unit_m: float
    serial: str
    coloured: bool


def _calibration(stream: RealSenseStream, recording: Path) -> dict[str, Any]:
    return {
        "camera": {
            "serial": stream.serial,
            "depth_unit_m": stream.depth_unit_m,
            "intrinsics": stream.intrinsics.as_dict(),
        },
        "source": f"RealSense recording {recording.name}",
    }


def import_realsense(
    recording: Path,
    out: Path,
    *,
    role: str = "scene",
    into: bool = False,
    overwrite: bool = False,
    progress: DoneProgress | None = None,
) -> RealSenseImport:
    """Write the recording's clouds into a new session at ``out`` (or append to it: ``into``)."""
    if role not in ROLES:
        raise ImportDataError(f"--role must be one of {', '.join(ROLES)}, got {role!r}")
    topic, frame_id = ROLES[role]
    try:
        streams = recorded_streams(recording)
    except DepthStreamError as err:
        raise ImportDataError(str(err)) from None
    colour = any(s.startswith("Color") for s in streams)
    settings = StreamSettings(resolution="any", colour=colour)
    try:
        stream = RealSenseStream(settings, recording=recording, name="recording")
    except DepthStreamError as err:
        raise ImportDataError(str(err)) from None
    with stream:
        records: dict[str, Any] = {
            "config": {
                "source": "realsense",
                "software_version": __version__,
                "recording": recording.name,
                "role": role,
            },
            "calibration": _calibration(stream, recording),
            "object_info": {},
        }
        if into:
            records = _session_records(out)
        recorder = SessionRecorder(
            out,
            **records,
            session_info={"source": "realsense"},
            compression="zstd",
            overwrite=overwrite,
            resume=into,
        )
        with recorder:
            first = None
            clouds, last, trial = 0, 0, 0
            episode = _next_episode(out) if into else 0
            while not stream.at_end():
                try:
                    frame = stream.capture()
                except DepthStreamError as err:
                    if stream.at_end():
                        break
                    raise ImportDataError(f"{recording}: frame {clouds}: {err}") from None
                stamp = max(last, round(frame.timestamp_ms * 1e6))  # never backwards
                if first is None:
                    first = stamp
                    recorder.begin_episode(episode, stamp_ns=stamp)
                    trial = recorder.begin_trial(episode=episode, stamp_ns=stamp)
                recorder.log_cloud(
                    topic, frame.points, rgb=frame.rgb, frame_id=frame_id, stamp_ns=stamp
                )
                clouds, last = clouds + 1, stamp
                if progress is not None:
                    progress(clouds)
            if first is None:
                raise ImportDataError(f"{recording}: the recording holds no depth frame")
            gaps = stream.frame_gaps
            detail = f"RealSense recording {recording.name}: {clouds} clouds on {topic}"
            detail += f", {gaps} frames dropped in the recording" if gaps else ""
            detail += "; clouds only, no grasp protocol"
            recorder.end_trial(stamp_ns=last, incomplete=True, detail=detail)
            recorder.end_episode(stamp_ns=last)
            path = recorder.path
    return RealSenseImport(
        Path(path),
        trial,
        clouds,
        gaps,
        stream.intrinsics,
        stream.depth_unit_m,
        stream.serial,
        colour,
    )


def _session_records(out: Path) -> dict[str, Any]:
    """The records of the session the clouds are added to (resume checks they are its own)."""
    from comgrasp.dataset.session import open_session

    if not out.is_dir():
        raise ImportDataError(f"{out}: --into needs an existing session")
    session = open_session(out)
    meta = session.metadata
    return {
        "config": dict(meta.get(wk.METADATA_CONFIG, {})),
        "calibration": dict(meta.get(wk.METADATA_CALIBRATION, {})),
        "object_info": dict(meta.get(wk.METADATA_OBJECT, {})),
    }


def _next_episode(out: Path) -> int:
    from comgrasp.dataset.session import open_session

    episodes = open_session(out).trials["episode"].drop_nulls()
    return int(episodes.max()) + 1 if len(episodes) else 0  # type: ignore[arg-type]


__all__ = ["ROLES", "RealSenseImport", "import_realsense"]
