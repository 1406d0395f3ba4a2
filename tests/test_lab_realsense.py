"""The RealSense path through the real ``pyrealsense2``: twin depth recorded by librealsense's
``software_device`` + ``recorder``, played back by the camera class and ``import realsense``.

The cloud of a played-back frame is the twin's cloud point for point (the twin already
quantizes depth to the camera's unit; librealsense keeps intrinsics as float32, hence the
tolerance of a few float32 steps), with the intrinsics and depth units the stream reports.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from comgrasp.cli.root import run
from comgrasp.lab.depth_cloud import DepthIntrinsics, DepthStreamError, cloud_from_depth
from comgrasp.lab.realsense_stream import CameraError, RealSenseStream, StreamSettings
from comgrasp.lab.recording_writer import depth_counts, write_recording
from comgrasp.robot import kinematics as kin
from comgrasp.sim.camera import grasp_scene_meshes, render_frame
from comgrasp.sim.objects import get_object
from comgrasp.sim.realsense import realsense
from lab_rehearsal import in_hand_frames, intrinsics_of_model, scene_frame


def cli(args: list[str]) -> int:
    """Run a command line as the console script does; its exit code."""
    try:
        run(args)
    except SystemExit as done:
        return int(done.code or 0)
    return 0


D415 = realsense("D415", 424, 240, clip_distance_m=0.30)
D455 = realsense("D455", 424, 240)


def _same_cloud(got: np.ndarray, want: np.ndarray) -> None:
    assert got.shape == want.shape and got.dtype == np.float32
    holes = ~np.isfinite(want[..., 2])
    assert np.array_equal(~np.isfinite(got[..., 2]), holes)  # the same pixels have depth
    assert np.isfinite(want[..., 2]).sum() > 1000  # the frames show something
    np.testing.assert_allclose(got[~holes], want[~holes], rtol=2e-6, atol=1e-7)


@pytest.fixture(scope="module")
def in_hand(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[np.ndarray]]:
    frames = in_hand_frames(2)
    path = tmp_path_factory.mktemp("rs") / "in_hand.db3"
    counts = [depth_counts(p, D415.depth_unit_m) for p in frames]
    assert write_recording(path, counts, intrinsics_of_model(D415), serial="415") == 4
    return path, frames


def test_played_back_d415_frames_are_the_twins_clouds(in_hand: tuple[Path, list]) -> None:
    path, frames = in_hand
    with RealSenseStream(StreamSettings(), recording=path, name="in-hand D415") as stream:
        assert stream.serial == "415"
        assert stream.depth_unit_m == pytest.approx(0.001, rel=1e-6)
        assert stream.intrinsics.fx == pytest.approx(D415.fx, rel=1e-6)
        assert stream.intrinsics.ppy == pytest.approx(D415.cy, rel=1e-6)
        for want in frames:
            _same_cloud(stream.capture().points, want)
        assert stream.at_end()
        with pytest.raises(CameraError, match=r"in-hand D415 .*no frame within .*end of the"):
            stream.capture()


def test_depth_units_come_from_the_stream(tmp_path: Path) -> None:
    """A camera set to 100 um per count: the recording says so and the cloud follows it."""
    fine = realsense("D455", 424, 240, depth_unit_m=0.0001)
    spec = get_object("bar_a_center")
    meshes, _ = grasp_scene_meshes(spec.mesh, kin.default_placement())
    want = render_frame(fine, kin.world_from_d455(), meshes, np.random.default_rng(3)).points
    path = tmp_path / "fine.db3"
    write_recording(
        path, [depth_counts(want, 0.0001)], intrinsics_of_model(fine), depth_unit_m=0.0001
    )
    with RealSenseStream(StreamSettings(), recording=path, name="scene") as stream:
        assert stream.depth_unit_m == pytest.approx(0.0001, rel=1e-6)
        _same_cloud(stream.capture().points, want)


def test_colour_is_mapped_onto_the_depth_pixels(tmp_path: Path) -> None:
    points, rgb = scene_frame()
    path = tmp_path / "scene.db3"
    write_recording(
        path, [depth_counts(points, 0.001)], intrinsics_of_model(D455), colour_frames=[rgb]
    )
    with RealSenseStream(StreamSettings(colour=True), recording=path, name="scene") as stream:
        frame = stream.capture()
    assert frame.rgb is not None
    seen = np.isfinite(points[..., 2])
    assert np.array_equal(frame.rgb[seen], rgb[seen])
    assert not frame.rgb[~seen].any()  # no depth, no colour


def test_another_resolution_is_refused_or_taken_as_the_lab_file_says(in_hand: tuple) -> None:
    path, frames = in_hand
    asked = StreamSettings(width=640, height=480)
    with pytest.raises(CameraError, match=r"no z16 depth stream 640x480; it holds Depth 424x240"):
        RealSenseStream(asked, recording=path, name="in-hand D415")
    taken = StreamSettings(width=640, height=480, resolution="any")
    with RealSenseStream(taken, recording=path, name="in-hand D415") as stream:
        assert (stream.intrinsics.width, stream.intrinsics.height) == (424, 240)
        _same_cloud(stream.capture().points, frames[0])


def test_a_dropped_frame_is_counted_and_the_rest_kept(tmp_path: Path) -> None:
    frames = in_hand_frames(2)
    path = tmp_path / "gap.db3"
    counts = [depth_counts(p, 0.001) for p in frames]
    assert write_recording(path, counts, intrinsics_of_model(D415), skip=[1]) == 3
    with RealSenseStream(StreamSettings(), recording=path, name="in-hand") as stream:
        got = [stream.capture() for _ in range(3)]
        assert [f.frame_number for f in got] == [0, 2, 3]
        assert stream.frame_gaps == 1
    _same_cloud(got[1].points, frames[2])


def test_clip_distance_drops_far_points_and_bad_images_are_refused() -> None:
    intr = DepthIntrinsics(4, 2, 100.0, 100.0, 1.5, 0.5)
    depth = np.array([[0, 100, 200, 400], [300, 301, 299, 1]], dtype=np.uint16)
    cloud = cloud_from_depth(depth, intr, 0.001, clip_distance_m=0.3)
    assert math.isnan(cloud[0, 0, 2]) and math.isnan(cloud[0, 3, 2])  # no depth; beyond 0.3
    assert math.isnan(cloud[1, 1, 2]) and cloud[1, 2, 2] == pytest.approx(0.299)
    assert cloud[0, 2].tolist() == pytest.approx(
        [(2 - 1.5) / 100 * 0.2, (0 - 0.5) / 100 * 0.2, 0.2]
    )
    with pytest.raises(DepthStreamError, match="does not match the stream's 4x2 z16"):
        cloud_from_depth(depth.astype(np.float32), intr, 0.001)  # type: ignore[arg-type]
    with pytest.raises(DepthStreamError, match="distortion"):
        DepthIntrinsics(4, 2, 100.0, 100.0, 1.5, 0.5, "brown_conrady", (0.1, 0, 0, 0, 0))


def test_import_realsense_writes_a_session_and_adds_to_one(
    in_hand: tuple[Path, list], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from comgrasp.dataset.session import open_session

    path, frames = in_hand
    out = tmp_path / "clouds"
    assert cli(["import", "realsense", str(path), "--out", str(out), "--role", "grasp"]) == 0
    line = capsys.readouterr().out
    assert "4 clouds (424x240" in line and "camera 415" in line
    session = open_session(out)
    row = session.trials.row(0, named=True)
    assert row["status"] == "incomplete" and "clouds only" in row["detail"]
    _same_cloud(session.cloud(0, "grasp"), frames[0])
    assert (
        cli(["import", "realsense", str(path), "--out", str(out), "--role", "lift", "--into"]) == 0
    )
    assert open_session(out).trials.height == 2  # appended, the first trial untouched
    assert open_session(out).cloud(0, "grasp").shape == (240, 424, 3)


def test_import_realsense_refuses_what_is_no_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bogus = tmp_path / "x.db3"
    bogus.write_bytes(b"not sqlite")
    assert cli(["import", "realsense", str(bogus), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bogus) in err[0] and "not a readable RealSense recording" in err[0]
    assert not (tmp_path / "s").exists()


def test_a_bag_that_is_no_realsense_recording_is_named(
    shared_bags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """librealsense reads the older ROS 1 ``.bag`` recordings too; another bag is refused."""
    bag = shared_bags / "ros_numpy_test.bag"
    assert cli(["import", "realsense", str(bag), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {bag}: not a readable RealSense recording") and "\n" not in err
