"""The 3-D view: an .rrd written from a session reads back with the expected entities."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr

from comgrasp import wellknown as wk
from comgrasp.errors import ComgraspError, SessionError
from comgrasp.records import Transform
from comgrasp.reports.view import (
    TRIAL_TIMELINE,
    FrameTree,
    fallback_recording_path,
    has_display,
    q_colours,
    q_legend,
    save_view,
)
from conftest_reports import record_session

TCP = "/world/link_base/link_tcp"
CAMERA = f"{TCP}/d415_color_optical_frame"


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("view") / "major")


def _chunks(path: Path) -> list[Any]:
    return list(rr.chunk.RrdReader(path).stream())


def test_saved_recording_has_every_entity(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "view.rrd"
    summary = save_view(session, out)
    chunks = _chunks(out)
    entities = {c.entity_path for c in chunks}
    expected = {
        "/world/link_base/object/mesh",
        f"{TCP}/gripper",
        f"{TCP}/stability/grasp_axis",
        f"{TCP}/stability/lift_axis",
        "/world/link_base/clouds/grasp",
        "/world/link_base/clouds/lift",
        "/world/link_base/candidates/validity",
        "/world/link_base/candidates/q",
        "/legend",
        TCP,
        CAMERA,
    }
    assert expected <= entities
    assert {f"/{e}" for e in summary.entities} <= entities
    timelines = {t for c in chunks for t in c.timeline_names}
    # one recording, one trial timeline (not one timeline per trial)
    assert timelines - {"log_time"} == {TRIAL_TIMELINE, "session_time"}  # rerun adds log_time
    assert len(summary.trials) == 18
    # clouds and axes are per trial: logged on that trial's timeline only
    lift = [c for c in chunks if c.entity_path == "/world/link_base/clouds/lift"]
    assert sum(c.num_rows for c in lift) == 18
    assert all("session_time" in c.timeline_names for c in lift)
    mesh = [c for c in chunks if c.entity_path.endswith("/object/mesh")]
    assert mesh and all(c.is_static for c in mesh)


def test_one_trial_gets_one_timeline(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "one.rrd"
    summary = save_view(session, out, trial=4)
    assert summary.trials == (4,)
    timelines = {t for c in _chunks(out) for t in c.timeline_names}
    assert timelines - {"log_time"} == {TRIAL_TIMELINE, "session_time"}  # rerun adds log_time


def test_scene_cloud_once_per_episode(tmp_path: Path) -> None:
    import polars as pl

    from comgrasp.dataset.session import open_session

    session = Path(__file__).resolve().parents[1] / "datasets/fixtures/major_axis_bar_a_right"
    if not session.is_dir():
        pytest.skip("no fixture sessions (make fixtures)")
    out = tmp_path / "scene.rrd"
    save_view(session, out)
    scene = [c for c in _chunks(out) if c.entity_path == "/world/link_base/clouds/scene"]
    episodes = open_session(session).trials.filter(pl.col("status") != "aborted")["episode"]
    assert sum(c.num_rows for c in scene) == episodes.n_unique()


def test_q_legend_names_the_scale_of_the_colours() -> None:
    text = q_legend([-40.0, 10.0, None])
    assert "blue: Q = +40" in text and "red: Q = -40" in text and "grey: no Q yet" in text
    assert "blue: Q = +1 " in q_legend([None])


def test_display_detection_and_a_fallback_name_that_overwrites_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert not has_display({}, "linux")
    assert has_display({"DISPLAY": ":0"}, "linux") and has_display(
        {"WAYLAND_DISPLAY": "w"}, "linux"
    )
    assert has_display({}, "darwin")
    monkeypatch.chdir(tmp_path)
    assert fallback_recording_path("sessions/bar") == Path("bar.rrd")
    Path("bar.rrd").write_bytes(b"mine")
    assert fallback_recording_path("sessions/bar") == Path("bar-1.rrd")
    assert fallback_recording_path("sessions/bar", 5) == Path("bar-trial5.rrd")


def test_cli_view_without_display_saves_and_says_so(session: Path, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    run = [sys.executable, "-c", "from comgrasp.cli import main; main()", "view"]
    done = subprocess.run(
        [*run, str(session), "--trial", "1"],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "no display" in done.stderr
    saved = tmp_path / f"{session.name}-trial1.rrd"
    assert saved.is_file() and str(saved.name) in done.stdout


def test_unknown_trial_is_a_session_error(session: Path, tmp_path: Path) -> None:
    with pytest.raises(SessionError, match="no trial 99"):
        save_view(session, tmp_path / "x.rrd", trial=99)


def test_a_failed_save_leaves_no_file_and_keeps_the_old_one(session: Path, tmp_path: Path) -> None:
    """A view that fails (unknown trial, unreadable session) writes nothing: no empty or
    partial .rrd, no folder made for it, and a file it was to replace stays as it was."""
    with pytest.raises(SessionError, match="no trial 99"):
        save_view(session, tmp_path / "new" / "deeper" / "x.rrd", trial=99)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    with pytest.raises(ComgraspError):
        save_view(junk, tmp_path / "junk.rrd")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap"]
    old = tmp_path / "old.rrd"
    save_view(session, old, trial=2)
    before = old.read_bytes()
    with pytest.raises(SessionError, match="no trial 99"):
        save_view(session, old, trial=99)
    assert old.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap", "old.rrd"]


def test_cli_view_that_fails_says_why_in_one_line_and_leaves_no_file(
    session: Path, tmp_path: Path
) -> None:
    out = tmp_path / "views" / "v.rrd"
    run = [sys.executable, "-c", "from comgrasp.cli import main; main()", "view"]
    done = subprocess.run(
        [*run, str(session), "--trial", "99", "--save", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2 and done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "no trial 99" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_frame_tree_paths_follow_tf() -> None:
    tree = FrameTree(
        [
            Transform(wk.FRAME_BASE, wk.FRAME_TCP, (0, 0, 0), (0, 0, 0, 1), 0),
            Transform(wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL, (0, 0, 0), (0, 0, 0, 1), 0),
            Transform(wk.FRAME_WORLD, wk.FRAME_BASE, (0, 0, 0), (0, 0, 0, 1), 0),
        ]
    )
    assert tree.path(wk.FRAME_IN_HAND_OPTICAL) == (
        "world/link_base/link_tcp/d415_color_optical_frame"
    )
    assert tree.path("unknown") == "world/unknown"


def test_q_colours_run_from_red_to_blue() -> None:
    c = q_colours([-10.0, 0.0, 10.0, None])
    np.testing.assert_array_equal(c[0, :3], [255, 0, 0])
    np.testing.assert_array_equal(c[2, :3], [0, 0, 255])
    np.testing.assert_array_equal(c[3, :3], [150, 150, 150])


def test_cli_view_saves_an_rrd(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "cli.rrd"
    run = [sys.executable, "-c", "from comgrasp.cli import main; main()", "view"]
    done = subprocess.run(
        [*run, str(session), "--trial", "2", "--save", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("1 trial, ")
    assert {c.entity_path for c in _chunks(out)} >= {"/world/link_base/clouds/grasp"}


def test_rerun_opens_our_trial_mcap_directly(session: Path, tmp_path: Path) -> None:
    """rerun's own MCAP loader reads a trial file: what it shows is documented in reports.md."""
    rerun_cli = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(rerun_cli).exists():
        pytest.skip("the rerun CLI is not installed")
    trial = sorted(session.glob("trial_*.mcap"))[0]
    out = tmp_path / "trial.rrd"
    done = subprocess.run(
        [rerun_cli, "mcap", "convert", str(trial), "-o", str(out)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    columns: dict[str, set[str]] = {}
    for c in _chunks(out):
        columns.setdefault(c.entity_path, set()).update(c.to_record_batch().schema.names)
    # PointCloud2 -> Points3D, TFMessage -> Transform3D with named frames
    assert "Points3D:positions" in columns[wk.TOPIC_CLOUD_GRASP]
    assert "Transform3D:child_frame" in columns[wk.TOPIC_TF]
    # our own types arrive as decoded messages, session records as MCAP metadata
    assert any("GraspOutcome" in name for name in columns[wk.TOPIC_OUTCOME])
    assert wk.METADATA_OBJECT in columns["/__mcap_metadata"]
