"""A whole session on the real cell's code: the fake arm and played-back RealSense recordings.

The session is the twin's format (the same topics but the ground truth, the same TF tree,
candidates, actions, outcomes, constants) with the truth columns NaN, and the reading commands
take it as they take a twin session. After a hundred aborted trials no thread, file or signal
handler is left behind.
"""

from __future__ import annotations

import math
import signal
import threading
from pathlib import Path

import pytest

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.dataset.trialset import load_trials
from comgrasp.lab.fake_xarm import FakeFaults, fake_factory
from comgrasp.lab.lab_file import load_lab_file
from comgrasp.lab.lab_session import run_lab_session
from comgrasp.sim.cell import TwinConfig, run_twin_session
from lab_rehearsal import make_rehearsal
from test_lab_realsense import cli


@pytest.fixture(scope="module")
def lab_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("lab")
    lab_file = make_rehearsal(folder, trials=6, validate=2).lab_file
    result = run_lab_session(
        load_lab_file(lab_file), folder / "session", arm_factory=fake_factory()
    )
    assert result.stopped_by == "done" and not result.aborted
    return folder / "session"


def _tf_edges(session_dir: Path, trial: int) -> set[tuple[str, str]]:
    session = open_session(session_dir)
    edges = set()
    for _, _, message in session.messages(trial, [wk.TOPIC_TF, wk.TOPIC_TF_STATIC]):
        edges |= {(t.header.frame_id, t.child_frame_id) for t in message.transforms}  # type: ignore[attr-defined]
    return edges


def test_the_session_is_the_twins_format_without_the_truth(
    lab_session: Path, tmp_path: Path
) -> None:
    twin = run_twin_session(TwinConfig(trials=1, validate=0), tmp_path / "twin").path
    lab_topics = set(open_session(lab_session).info()["topics"])
    twin_topics = set(open_session(twin).info()["topics"])
    assert lab_topics == twin_topics - {wk.TOPIC_OBJECT_POSE_TRUE}
    assert _tf_edges(lab_session, 0) == _tf_edges(twin, 0)
    loaded = load_trials([lab_session])
    trials = loaded.trials
    assert trials.height == 8 and set(trials["status"]) == {"complete"}
    assert trials["phase"].to_list() == ["train"] * 6 + ["validate"] * 2
    for column in ("com_x_obj_true_m", "pitch_true_deg", "dz_true_m"):
        assert column not in trials.columns or all(
            v is None or math.isnan(v) for v in trials[column].to_list()
        )
    config = open_session(lab_session).config
    assert config["source"] == "xarm" and config["lab"]["hand_eye"]["source"]
    assert loaded.candidates.height == 5  # the candidate set is in the session
    # the same object record as a twin session of that catalogue entry
    lab_entry = open_session(lab_session).metadata["comgrasp.object"]["catalog_entry"]
    twin_entry = open_session(twin).metadata["comgrasp.object"]["catalog_entry"]
    assert lab_entry == twin_entry and lab_entry["name"] == "bar_a_center"


def test_the_lab_file_names_an_entry_of_its_own_catalogue(tmp_path: Path) -> None:
    import yaml

    from comgrasp.catalog import open_catalog
    from comgrasp.catalog.add import add_object
    from comgrasp.lab.objects import lab_object, lab_object_record

    rehearsal = make_rehearsal(tmp_path / "lab", trials=1, validate=0)
    builtin = open_catalog(None).spec("bar_a_center")
    stl = tmp_path / "bar.stl"
    builtin.mesh.export(stl)
    add_object(tmp_path / "lab" / "objects", "lab_bar", stl=stl, mass_kg=0.25,
               com_m=(0.02, 0.0, 0.015), units="m")  # fmt: skip
    document = yaml.safe_load(rehearsal.lab_file.read_text(encoding="utf-8"))
    document["object"] = {"entry": "lab_bar"}
    document["catalog"] = "objects"  # relative to the lab file
    rehearsal.lab_file.write_text(yaml.safe_dump(document), encoding="utf-8")
    config = load_lab_file(rehearsal.lab_file)
    spec = lab_object(config)
    assert spec.object_id == "lab_bar" and spec.mass_kg == pytest.approx(0.25)
    record = lab_object_record(config, spec)
    assert record["name"] == "lab_bar" and not record["builtin"]
    document["object"] = {"entry": "no_such_part"}
    rehearsal.lab_file.write_text(yaml.safe_dump(document), encoding="utf-8")
    with pytest.raises(Exception, match="no_such_part"):
        lab_object(load_lab_file(rehearsal.lab_file))


def test_summary_replay_and_report_read_the_session(lab_session: Path, tmp_path: Path) -> None:
    assert cli(["summary", str(lab_session)]) == 0
    table = tmp_path / "replayed.parquet"
    assert cli(["replay", "stability", str(lab_session), "--out", str(table)]) == 0
    import polars as pl

    replayed = pl.read_parquet(table)
    assert replayed.height == 8
    assert (replayed["diff_theta_deg"].abs().max() or 0.0) == 0.0  # the online values again
    assert (
        cli(["report", str(lab_session), "--out", str(tmp_path / "report"), "--n-boot", "50"]) == 0
    )
    assert (tmp_path / "report" / "report.md").is_file()


def _open_files() -> int:
    return sum(1 for _ in Path("/proc/self/fd").iterdir())


@pytest.mark.slow
def test_a_hundred_aborted_trials_leave_no_thread_file_or_handler(tmp_path: Path) -> None:
    lab_file = make_rehearsal(tmp_path / "lab", trials=100, validate=0, recorded_trials=1).lab_file
    config = load_lab_file(lab_file)
    # homes are motions 1 and 2, then each trial's SAFE (refused by the controller) and home
    refused = FakeFaults(refuse_motions=frozenset(range(3, 203, 2)))
    threads, files = threading.active_count(), _open_files()
    result = run_lab_session(config, tmp_path / "s", arm_factory=fake_factory(refused))
    assert len(result.aborted) == 100 and result.stopped_by == "done"
    for n in range(5):  # sessions ended by a controller error mid-trial, each its own
        stopped = run_lab_session(
            config, tmp_path / f"e{n}", arm_factory=fake_factory(FakeFaults(error_at_motion=3))
        )
        assert "controller error 31" in stopped.stopped_by
    assert threading.active_count() == threads
    assert _open_files() == files
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert open_session(tmp_path / "s").trials["status"].unique().to_list() == ["aborted"]
