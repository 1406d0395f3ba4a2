"""Write a RealSense recording (``.db3``) from depth images, through ``pyrealsense2`` itself.

librealsense's ``software_device`` stands in for a camera with the given intrinsics, depth
units and serial number, and its ``recorder`` writes what the device streams: the file is the
one the RealSense tools write for a real D415 or D455. The tests and the benchmarks feed it the
twin's raycast depth, so the real camera path can be run without a camera.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from comgrasp.lab.depth_cloud import DepthIntrinsics
from comgrasp.lab.realsense_stream import CameraError, signals_to_python

#: Frame period written into the recording (30 fps).
FRAME_PERIOD_MS = 1000.0 / 30.0


def depth_counts(points: NDArray[np.float32], depth_unit_m: float) -> NDArray[np.uint16]:
    """uint16 depth counts of an organized cloud's z (0 where NaN), as the camera reports."""
    z = np.asarray(points, dtype=np.float64)[..., 2]
    counts = np.where(np.isfinite(z), np.rint(np.nan_to_num(z) / depth_unit_m), 0.0)
    return np.clip(counts, 0, 65535).astype(np.uint16)


def write_recording(
    path: Path,
    depth_frames: Iterable[NDArray[np.uint16]],
    intrinsics: DepthIntrinsics,
    *,
    depth_unit_m: float = 0.001,
    serial: str = "000000000000",
    name: str = "Intel RealSense D415",
    colour_frames: Iterable[NDArray[np.uint8]] | None = None,
    skip: Iterable[int] = (),
) -> int:
    """Record the frames into ``path`` (.db3); returns how many were written.

    ``skip``: frame numbers never delivered (a recording with dropped frames). Colour frames,
    when given, are a second stream of the same size with an identity extrinsic to depth.
    """
    import pyrealsense2 as rs

    if path.suffix != ".db3":
        raise CameraError(f"{path}: librealsense records .db3 files only")
    with signals_to_python():
        return _write(
            rs, path, depth_frames, intrinsics, depth_unit_m, serial, name, colour_frames, skip
        )


def _write(
    rs: Any,
    path: Path,
    depth_frames: Iterable[NDArray[np.uint16]],
    intrinsics: DepthIntrinsics,
    depth_unit_m: float,
    serial: str,
    name: str,
    colour_frames: Iterable[NDArray[np.uint8]] | None,
    skip: Iterable[int],
) -> int:
    device = rs.software_device()
    device.register_info(rs.camera_info.serial_number, serial)
    device.register_info(rs.camera_info.name, name)
    sensor = device.add_sensor("Stereo Module")
    intr = rs.intrinsics()
    intr.width, intr.height = intrinsics.width, intrinsics.height
    intr.fx, intr.fy, intr.ppx, intr.ppy = (
        intrinsics.fx,
        intrinsics.fy,
        intrinsics.ppx,
        intrinsics.ppy,
    )
    intr.model = rs.distortion.brown_conrady
    intr.coeffs = [0.0] * 5
    stream = rs.video_stream()
    stream.type, stream.index, stream.uid = rs.stream.depth, 0, 1
    stream.width, stream.height, stream.fps = intrinsics.width, intrinsics.height, 30
    stream.bpp, stream.fmt, stream.intrinsics = 2, rs.format.z16, intr
    depth_profile = sensor.add_video_stream(stream, True).as_video_stream_profile()
    sensor.add_read_only_option(rs.option.depth_units, depth_unit_m)
    colour_sensor = colour_profile = None
    if colour_frames is not None:
        colour_sensor = device.add_sensor("RGB Camera")
        cstream = rs.video_stream()
        cstream.type, cstream.index, cstream.uid = rs.stream.color, 0, 2
        cstream.width, cstream.height, cstream.fps = intrinsics.width, intrinsics.height, 30
        cstream.bpp, cstream.fmt, cstream.intrinsics = 3, rs.format.rgb8, intr
        colour_profile = colour_sensor.add_video_stream(cstream, True).as_video_stream_profile()
        identity = rs.extrinsics()
        identity.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        identity.translation = [0.0, 0.0, 0.0]
        depth_profile.register_extrinsics_to(colour_profile, identity)
    recorder = rs.recorder(str(path), device)
    sinks = []
    try:
        depth_queue = rs.frame_queue(4)
        sensor.open(depth_profile)
        sensor.start(depth_queue)
        sinks.append((sensor, depth_queue))
        colour_queue = None
        if colour_sensor is not None:
            colour_queue = rs.frame_queue(4)
            colour_sensor.open(colour_profile)
            colour_sensor.start(colour_queue)
            sinks.append((colour_sensor, colour_queue))
        skipped = set(skip)
        colours = iter(colour_frames) if colour_frames is not None else None
        written = 0
        for number, depth in enumerate(depth_frames):
            colour = next(colours) if colours is not None else None
            if number in skipped:
                continue
            stamp = number * FRAME_PERIOD_MS
            _send(rs, sensor, depth_profile, depth, 2, stamp, number)
            depth_queue.wait_for_frame(1000)
            if colour_sensor is not None and colour is not None and colour_queue is not None:
                _send(rs, colour_sensor, colour_profile, colour, 3, stamp, number)
                colour_queue.wait_for_frame(1000)
            written += 1
    finally:
        for s, _ in sinks:
            s.stop()
            s.close()
        del recorder
    return written


def _send(
    rs: object,
    sensor: object,
    profile: object,
    pixels: NDArray[np.generic],
    bpp: int,
    stamp_ms: float,
    number: int,
) -> None:
    frame = rs.software_video_frame()  # type: ignore[attr-defined]
    data = np.ascontiguousarray(pixels)
    frame.pixels = data
    frame.bpp = bpp
    frame.stride = data.shape[1] * bpp
    frame.timestamp = stamp_ms
    frame.domain = rs.timestamp_domain.hardware_clock  # type: ignore[attr-defined]
    frame.frame_number = number
    frame.profile = profile
    sensor.on_video_frame(frame)  # type: ignore[attr-defined]


__all__ = ["FRAME_PERIOD_MS", "depth_counts", "write_recording"]
