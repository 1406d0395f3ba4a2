"""One RealSense depth camera through ``pyrealsense2``: a live camera by serial, or a recording.

A live camera streams through ``rs.pipeline`` (each capture takes the newest frame). A
recording (``.db3`` as librealsense writes it; the older ``.bag``) is played back not in real
time through its sensors, frame by frame: a frame callback hands copies to a small bounded
queue and blocks while it is full, so the player waits for the consumer and no frame is lost
(the pipeline's own queue would drop frames of a recording read slower than it was made).
Intrinsics and depth units come from the stream, never from the lab file; the lab file says
which resolution it expects (``exact``: refuse another; ``any``: take the stream's own) and
how long a frame may take before the capture fails. Colour, when enabled, is mapped onto the
depth pixels through the stream's own extrinsics (:func:`colour_on_depth`).
"""

from __future__ import annotations

import contextlib
import math
import queue
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from comgrasp.lab.depth_cloud import (
    DepthIntrinsics,
    DepthStreamError,
    cloud_from_depth,
    colour_on_depth,
)

ResolutionRule = Literal["exact", "any"]
#: Frames copied out of a recording and not yet captured (the player waits beyond this).
_PLAYBACK_QUEUE = 4
#: A recording that says it has stopped still hands out the frames it queued within this.
_END_OF_FILE_MS = 200


class CameraError(DepthStreamError):
    """A camera or recording that gives no usable frame (named, with the reason)."""


@contextlib.contextmanager
def signals_to_python() -> Iterator[None]:
    """Start librealsense's threads with Ctrl-C and SIGTERM blocked in them.

    A thread inherits the signal mask of the thread that makes it: made in here, librealsense's
    threads never receive a Ctrl-C, so the kernel hands it to a Python thread (whose handler
    stops the arm and closes the trial) instead of interrupting a librealsense call, which may
    end the process (abort).
    """
    handled = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, handled)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@dataclass(frozen=True)
class StreamSettings:
    """What the lab file asks of one camera's depth (and colour) stream."""

    width: int = 424
    height: int = 240
    fps: int = 30
    colour: bool = False
    resolution: ResolutionRule = "exact"
    frame_timeout_ms: int = 2000
    clip_distance_m: float = 0.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.fps <= 0:
            msg = f"stream {self.width}x{self.height} @ {self.fps}: must be positive"
            raise ValueError(msg)
        if self.resolution not in ("exact", "any"):
            msg = f"resolution must be 'exact' or 'any', got {self.resolution!r}"
            raise ValueError(msg)
        if self.frame_timeout_ms <= 0:
            msg = f"frame_timeout_ms must be positive, got {self.frame_timeout_ms}"
            raise ValueError(msg)
        if not (math.isfinite(self.clip_distance_m) and self.clip_distance_m >= 0.0):
            msg = f"clip_distance_m must be >= 0 (0 = off), got {self.clip_distance_m}"
            raise ValueError(msg)


@dataclass(frozen=True, eq=False)
class DepthFrame:
    """One frame as the stream gave it, with the cloud of :func:`cloud_from_depth`."""

    points: NDArray[np.float32]  # (H, W, 3) depth optical frame, metres, NaN holes
    rgb: NDArray[np.uint8] | None  # (H, W, 3) colour of each depth pixel, or None
    intrinsics: DepthIntrinsics
    depth_unit_m: float
    frame_number: int
    timestamp_ms: float


@dataclass(frozen=True, eq=False)
class _Raw:
    """A frame's pixels copied out of librealsense (the frame itself is released)."""

    number: int
    timestamp_ms: float
    pixels: NDArray[Any]


def intrinsics_of(profile: Any) -> DepthIntrinsics:
    """The :class:`DepthIntrinsics` a ``pyrealsense2`` video stream profile reports."""
    intr = profile.as_video_stream_profile().get_intrinsics()
    return DepthIntrinsics(
        width=int(intr.width),
        height=int(intr.height),
        fx=float(intr.fx),
        fy=float(intr.fy),
        ppx=float(intr.ppx),
        ppy=float(intr.ppy),
        model=str(intr.model).rsplit(".", 1)[-1],
        coeffs=tuple(float(c) for c in intr.coeffs),
    )


def extrinsic_matrix(source: Any, target: Any) -> NDArray[np.float64]:
    """``target_from_source`` of two stream profiles (librealsense's rotation is column-major)."""
    e = source.get_extrinsics_to(target)
    m = np.eye(4, dtype=np.float64)
    m[:3, :3] = np.asarray(e.rotation, dtype=np.float64).reshape(3, 3).T
    m[:3, 3] = np.asarray(e.translation, dtype=np.float64)
    return m


def _describe(profile: Any) -> str:
    v = profile.as_video_stream_profile()
    fmt = str(profile.format()).rsplit(".", 1)[-1]
    return f"{profile.stream_name()} {v.width()}x{v.height()} {fmt} @ {profile.fps()}"


def _pick(
    profiles: list[Any], stream: Any, formats: tuple[Any, ...], size: tuple[int, int] | None
) -> Any:
    for p in profiles:
        if p.stream_type() != stream or p.format() not in formats:
            continue
        v = p.as_video_stream_profile()
        if size is None or (v.width(), v.height()) == size:
            return p
    return None


def recorded_streams(path: Path) -> list[str]:
    """The streams a recording holds, as ``Depth 424x240 z16 @ 30`` (CameraError if unreadable)."""
    import pyrealsense2 as rs

    try:
        with signals_to_python():
            device = rs.context().load_device(str(path))
    except RuntimeError as err:
        raise CameraError(f"{path}: not a readable RealSense recording ({err})") from None
    return [_describe(p) for s in device.query_sensors() for p in s.get_stream_profiles()]


class _Playback:
    """A recording's sensors started with callbacks into bounded queues (no frame dropped)."""

    def __init__(self, path: Path, settings: StreamSettings, source: str) -> None:
        import pyrealsense2 as rs

        self._rs = rs
        self.device = rs.context().load_device(str(path))
        self.playback = self.device.as_playback()
        self.playback.set_real_time(False)
        self._closed = threading.Event()
        #: callbacks running now: the sensors are stopped only once none is (librealsense
        #: frees a sensor under a callback still inside Python otherwise: a crash)
        self._running = 0
        self._idle = threading.Condition()
        self._started: list[Any] = []
        size = None if settings.resolution == "any" else (settings.width, settings.height)
        by_sensor = [(s, list(s.get_stream_profiles())) for s in self.device.query_sensors()]
        everything = [p for _, ps in by_sensor for p in ps]
        depth = [(s, _pick(ps, rs.stream.depth, (rs.format.z16,), size)) for s, ps in by_sensor]
        depth = [(s, p) for s, p in depth if p is not None]
        if not depth:
            want = "z16 depth stream" + ("" if size is None else f" {size[0]}x{size[1]}")
            held = ", ".join(_describe(p) for p in everything) or "no stream"
            raise CameraError(f"{source}: no {want}; it holds {held}")
        self.depth_sensor, self.depth_profile = depth[0]
        self.colour_sensor = self.colour_profile = None
        if settings.colour:
            formats = (rs.format.rgb8, rs.format.bgr8)
            colour = [(s, _pick(ps, rs.stream.color, formats, None)) for s, ps in by_sensor]
            colour = [(s, p) for s, p in colour if p is not None]
            if not colour:
                held = ", ".join(_describe(p) for p in everything)
                raise CameraError(f"{source}: no colour stream (rgb8/bgr8); it holds {held}")
            self.colour_sensor, self.colour_profile = colour[0]
        self.depth_queue: queue.Queue[_Raw] = queue.Queue(_PLAYBACK_QUEUE)
        self.colour_queue: queue.Queue[_Raw] = queue.Queue(_PLAYBACK_QUEUE)
        self._start(self.depth_sensor, self.depth_profile, self.depth_queue)
        if self.colour_sensor is not None:
            self._start(self.colour_sensor, self.colour_profile, self.colour_queue)

    def _start(self, sensor: Any, profile: Any, out: queue.Queue[_Raw]) -> None:
        closed = self._closed
        bgr = self._rs.format.bgr8

        def on_frame(frame: Any) -> None:
            with self._idle:
                if closed.is_set():
                    return
                self._running += 1
            try:
                pixels = np.array(frame.get_data(), copy=True)
                if frame.get_profile().format() == bgr:
                    pixels = pixels[..., ::-1].copy()
                item = _Raw(int(frame.get_frame_number()), float(frame.get_timestamp()), pixels)
                while not closed.is_set():  # the player waits for the consumer
                    try:
                        out.put(item, timeout=0.05)
                        return
                    except queue.Full:
                        continue
            finally:
                with self._idle:
                    self._running -= 1
                    self._idle.notify_all()

        sensor.open(profile)
        sensor.start(on_frame)
        self._started.append(sensor)

    def stopped(self) -> bool:
        return bool(self.playback.current_status() == self._rs.playback_status.stopped)

    def close(self) -> None:
        """Pause the player, let its callbacks return, then stop and close the sensors."""
        self._closed.set()
        if self._started and not self.stopped():
            with contextlib.suppress(RuntimeError):
                self.playback.pause()
        for q in (self.depth_queue, self.colour_queue):
            with contextlib.suppress(queue.Empty):
                while True:
                    q.get_nowait()
        with self._idle:  # a callback sees ``closed`` within one put timeout (0.05 s)
            self._idle.wait_for(lambda: self._running == 0, timeout=2.0)
        with signals_to_python():
            for sensor in self._started:
                sensor.stop()
                sensor.close()
        self._started.clear()


class RealSenseStream:
    """A started camera or recording; :meth:`capture` gives the next frame as a cloud.

    ``source`` names it in every error (``in-hand D415 (serial 123)`` or the file).
    """

    def __init__(
        self,
        settings: StreamSettings,
        *,
        serial: str | None = None,
        recording: Path | None = None,
        name: str = "camera",
    ) -> None:
        import pyrealsense2 as rs

        if (serial is None) == (recording is None):
            msg = f"{name}: give a serial number or a recording, not both or neither"
            raise CameraError(msg)
        self._rs = rs
        self.settings = settings
        self.source = f"{name} ({recording})" if recording else f"{name} (serial {serial})"
        self._pipeline: Any = None
        self._playback: _Playback | None = None
        self._open = True
        if recording is not None:
            if not recording.is_file():
                raise CameraError(f"{self.source}: no such recording")
            try:
                with signals_to_python():
                    self._playback = _Playback(recording, settings, self.source)
            except RuntimeError as err:
                raise CameraError(f"{self.source}: not a readable recording ({err})") from None
            device = self._playback.device
            depth_profile = self._playback.depth_profile
            colour_profile = self._playback.colour_profile
        else:
            with signals_to_python():
                device, depth_profile, colour_profile = self._start_live(str(serial))
        self.depth_unit_m = float(device.first_depth_sensor().get_depth_scale())
        self.intrinsics = intrinsics_of(depth_profile)
        self.serial = str(device.get_info(rs.camera_info.serial_number))
        self._colour: tuple[DepthIntrinsics, NDArray[np.float64]] | None = None
        if colour_profile is not None:
            self._colour = (
                intrinsics_of(colour_profile),
                extrinsic_matrix(depth_profile, colour_profile),
            )
        self.frames_read = 0
        self.last_frame_number = -1
        self.frame_gaps = 0  # frames the stream numbered but never delivered

    def _start_live(self, serial: str) -> tuple[Any, Any, Any]:
        rs, s = self._rs, self.settings
        config = rs.config()
        config.enable_device(serial)
        w, h, fps = (0, 0, 0) if s.resolution == "any" else (s.width, s.height, s.fps)
        config.enable_stream(rs.stream.depth, w, h, rs.format.z16, fps)
        if s.colour:
            config.enable_stream(rs.stream.color, w, h, rs.format.rgb8, fps)
        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(config)
        except RuntimeError as err:
            want = "depth" if s.resolution == "any" else f"{w}x{h} @ {fps} depth"
            want += " and colour" if s.colour else ""
            raise CameraError(f"{self.source}: cannot stream {want} ({err})") from None
        self._pipeline = pipeline
        colour = profile.get_stream(rs.stream.color) if s.colour else None
        return profile.get_device(), profile.get_stream(rs.stream.depth), colour

    def _next_live(self, timeout_ms: int) -> tuple[_Raw, _Raw | None] | None:
        ok, frames = self._pipeline.try_wait_for_frames(timeout_ms)
        if not ok:
            return None
        depth = frames.get_depth_frame()
        if not depth:
            raise CameraError(f"{self.source}: a frame set without depth")
        raw = _Raw(
            int(depth.get_frame_number()),
            float(depth.get_timestamp()),
            np.array(depth.get_data(), dtype=np.uint16, copy=True),
        )
        colour = None
        if self._colour is not None:
            c = frames.get_color_frame()
            if c:
                colour = _Raw(
                    int(c.get_frame_number()),
                    float(c.get_timestamp()),
                    np.array(c.get_data(), copy=True),
                )
        return raw, colour

    def _next_recorded(self, timeout_ms: int) -> tuple[_Raw, _Raw | None] | None:
        playback = self._playback
        assert playback is not None
        if playback.stopped():
            timeout_ms = min(timeout_ms, _END_OF_FILE_MS)  # only frames already queued
        try:
            depth = playback.depth_queue.get(timeout=timeout_ms / 1000.0)
        except queue.Empty:
            return None
        colour = None
        if self._colour is not None:
            try:  # the colour frame recorded with it (they alternate in the file)
                colour = playback.colour_queue.get(timeout=_END_OF_FILE_MS / 1000.0)
            except queue.Empty:
                colour = None
        return depth, colour

    def at_end(self) -> bool:
        """Whether a recording has nothing more to give (never true for a live camera)."""
        playback = self._playback
        return playback is not None and playback.stopped() and playback.depth_queue.empty()

    def capture(self) -> DepthFrame:
        """The next depth frame as a cloud (and colour); CameraError on a timeout."""
        if not self._open:
            raise CameraError(f"{self.source}: the stream is closed")
        timeout = self.settings.frame_timeout_ms
        got = (
            self._next_live(timeout) if self._pipeline is not None else self._next_recorded(timeout)
        )
        if got is None:
            end = " (end of the recording)" if self._playback is not None and self.at_end() else ""
            msg = f"{self.source}: no frame within {timeout} ms after {self.frames_read}{end}"
            raise CameraError(msg)
        depth, colour = got
        if self.last_frame_number >= 0 and depth.number > self.last_frame_number + 1:
            self.frame_gaps += depth.number - self.last_frame_number - 1
        self.last_frame_number = depth.number
        self.frames_read += 1
        points = cloud_from_depth(
            depth.pixels,
            self.intrinsics,
            self.depth_unit_m,
            clip_distance_m=self.settings.clip_distance_m,
        )
        rgb = None
        if colour is not None and self._colour is not None:
            rgb = colour_on_depth(points, colour.pixels, *self._colour)
        return DepthFrame(
            points, rgb, self.intrinsics, self.depth_unit_m, depth.number, depth.timestamp_ms
        )

    def close(self) -> None:
        """Stop streaming (idempotent): librealsense's threads and the file are released."""
        self._open = False
        pipeline, self._pipeline = self._pipeline, None
        playback, self._playback = self._playback, None
        if pipeline is not None:
            pipeline.stop()
        if playback is not None:
            playback.close()

    def __enter__(self) -> RealSenseStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = [
    "CameraError",
    "DepthFrame",
    "RealSenseStream",
    "StreamSettings",
    "extrinsic_matrix",
    "intrinsics_of",
    "recorded_streams",
    "signals_to_python",
]
