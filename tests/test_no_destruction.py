"""Commands never replace or delete what they did not write.

Outputs that exist are replaced only with ``--overwrite``; an output that is its own input
is refused always; an import replaces only a session, never the bag it reads. What is ours is
told by the mark comgrasp writes (comgrasp.owner_mark), never by names: a report replaces
only what its mark lists, ``record --overwrite`` only a marked session, or one recorded
before marks existed that passes every check doctor makes.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from comgrasp.cli import app
from comgrasp.cli.outputs import OutputError, check_output
from comgrasp.errors import ComgraspError, ImportDataError, RecorderError
from comgrasp.importers.bag import import_bag
from comgrasp.owner_mark import MARK_FILE, parse_mark
from comgrasp.recorder import SessionRecorder
from comgrasp.storage import layout
from comgrasp.storage.ownership import not_our_session
from conftest import SHARED_DATA
from test_session_reader import record_session

runner = CliRunner()


def test_check_output_rules(tmp_path: Path) -> None:
    existing = tmp_path / "t.csv"
    existing.write_text("a\n", encoding="utf-8")
    check_output(tmp_path / "new.csv", overwrite=False)
    with pytest.raises(OutputError, match="pass --overwrite"):
        check_output(existing, overwrite=False)
    # --overwrite replaces only a file comgrasp wrote (tests/test_output_marks.py)
    with pytest.raises(OutputError, match="not written by comgrasp"):
        check_output(existing, overwrite=True)
    with pytest.raises(OutputError, match="input"):
        check_output(existing, overwrite=True, inputs=[existing])
    with pytest.raises(OutputError, match="input"):
        check_output(tmp_path / "sub" / "x.csv", overwrite=True, inputs=[tmp_path])
    with pytest.raises(OutputError, match="is a folder"):
        check_output(tmp_path, overwrite=True)
    # a report folder may hold its own input table; a non-empty folder needs --overwrite
    with pytest.raises(OutputError, match="pass --overwrite"):
        check_output(tmp_path, overwrite=False, folder=True, inputs=[existing])
    check_output(tmp_path, overwrite=True, folder=True, inputs=[existing])


def test_trials_refuses_to_replace_a_file_silently(tmp_path: Path) -> None:
    session = record_session(tmp_path / "s", n_trials=2)
    out = tmp_path / "notes.csv"
    out.write_text("my notes\n", encoding="utf-8")
    result = runner.invoke(app, ["trials", str(session), "--out", str(out)])
    assert isinstance(result.exception, ComgraspError) and "--overwrite" in str(result.exception)
    assert out.read_text(encoding="utf-8") == "my notes\n"
    # not ours: --overwrite does not replace it either
    result = runner.invoke(app, ["trials", str(session), "--out", str(out), "--overwrite"])
    assert isinstance(result.exception, ComgraspError)
    assert "not written by comgrasp" in str(result.exception)
    assert out.read_text(encoding="utf-8") == "my notes\n"
    ours = tmp_path / "trials.csv"
    for extra in ([], ["--overwrite"]):
        result = runner.invoke(app, ["trials", str(session), "--out", str(ours), *extra])
        assert result.exit_code == 0, result.output
    assert ours.read_text(encoding="utf-8").startswith("session,")
    inside = runner.invoke(app, ["trials", str(session), "--out", str(session / "t.csv")])
    assert isinstance(inside.exception, ComgraspError) and "input" in str(inside.exception)
    assert not (session / "t.csv").exists()


def test_import_never_destroys_its_input(tmp_path: Path) -> None:
    bags = SHARED_DATA / "bags"
    if not (bags / "test_bag_mcap").is_dir():
        pytest.skip(f"interop bags not present at {bags}")
    bag = shutil.copytree(bags / "test_bag_mcap", tmp_path / "bag")
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(ImportDataError, match="refusing"):
        import_bag(bag, bag, overwrite=True)
    # another user folder as the output: refused too, nothing deleted
    user = tmp_path / "user"
    user.mkdir()
    (user / "keep.txt").write_text("x", encoding="utf-8")
    with pytest.raises(ImportDataError, match="not a comgrasp session"):
        import_bag(bag, user, overwrite=True)
    assert (user / "keep.txt").exists()
    # a file as the output, with and without --overwrite: one line, the file kept
    paper = tmp_path / "paper.txt"
    paper.write_text("mine", encoding="utf-8")
    for overwrite in (False, True):
        result = runner.invoke(
            app,
            ["import", "bag", str(bag), "--out", str(paper)]
            + (["--overwrite"] if overwrite else []),
        )
        err = result.exception  # the CLI's main prints it as one line
        assert isinstance(err, ImportDataError), result.output
        assert "not a session directory" in str(err) and len(str(err).splitlines()) == 1
    assert paper.read_text(encoding="utf-8") == "mine"
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before


def _report(*args: str) -> object:
    return runner.invoke(app, ["report", *args, "--n-boot", "50"])


@pytest.mark.slow  # four reports: ~10 s
def test_report_overwrite_replaces_and_removes_only_its_own_files(tmp_path: Path) -> None:
    from comgrasp.dataset.trialset import synthetic_trials

    session = record_session(tmp_path / "s", n_trials=2)
    grid = tmp_path / "grid.csv"  # a grid report writes tables and figures a session's lacks
    synthetic_trials(np.random.default_rng(1), n_trials=24, strategy="grid").write_csv(grid)
    out = tmp_path / "rep"
    (out / "figures").mkdir(parents=True)
    (out / "tables").mkdir()
    (out / "figures" / "my_photo.png").write_bytes(b"mine")
    (out / "tables" / "my_notes.csv").write_bytes(b"mine")
    first = _report(str(grid), "--out", str(out), "--overwrite")
    assert first.exit_code == 0, first.output  # type: ignore[attr-defined]
    mark = parse_mark((out / MARK_FILE).read_text())
    listed = {p for p, _ in mark.files}
    assert "tables/grid_train.csv" in listed and "report.md" in listed
    assert not {"figures/my_photo.png", "tables/my_notes.csv"} & listed
    again = _report(str(session), "--out", str(out), "--overwrite")
    assert again.exit_code == 0, again.output  # type: ignore[attr-defined]
    # what the grid report wrote and this one does not is gone; the user's files stay
    assert not (out / "tables" / "grid_train.csv").exists()
    assert (out / "figures" / "my_photo.png").read_bytes() == b"mine"
    assert (out / "tables" / "my_notes.csv").read_bytes() == b"mine"
    now = {p for p, _ in parse_mark((out / MARK_FILE).read_text()).files}
    assert now == {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} - {
        MARK_FILE,
        "figures/my_photo.png",
        "tables/my_notes.csv",
    }
    # report.md edited by the user, naming a file of theirs: it is theirs now, so is the file
    (out / "figures" / "gone.png").write_bytes(b"mine too")
    with (out / "report.md").open("a", encoding="utf-8") as f:
        f.write("\n![gone](figures/gone.png)\n")
    before = _tree(out)
    result = _report(str(session), "--out", str(out), "--overwrite")
    err = result.exception  # type: ignore[attr-defined]
    assert isinstance(err, ComgraspError) and len(str(err).splitlines()) == 1
    assert f"{out / 'report.md'}: exists and was not written by a comgrasp report" in str(err)
    assert _tree(out) == before


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_report_overwrite_refuses_a_folder_of_the_users(tmp_path: Path) -> None:
    """A report.md of the user's that names their files is no list of ours."""
    out = tmp_path / "paper"
    (out / "figures").mkdir(parents=True)
    (out / "tables").mkdir()
    (out / "report.md").write_text("# My paper\n![a](figures/a.png)\n`tables/b.csv`\n")
    (out / "report.html").write_text("<p>my paper</p>")
    (out / "figures" / "a.png").write_bytes(b"my figure")
    (out / "tables" / "b.csv").write_bytes(b"my,table\n")
    before = _tree(out)
    session = record_session(tmp_path / "s", n_trials=2)
    result = _report(str(session), "--out", str(out), "--overwrite")
    err = result.exception  # type: ignore[attr-defined]
    assert isinstance(err, ComgraspError), result.output  # type: ignore[attr-defined]
    assert str(err).startswith(f"{out / 'report.md'}: exists and was not written by a comgrasp")
    assert "(no report mark; 1 more such file(s))" in str(err)
    assert len(str(err).splitlines()) == 1
    assert _tree(out) == before
    # a file of that name that is no mark of ours is never replaced either
    (out / MARK_FILE).write_text("{}")
    result = _report(str(session), "--out", str(out), "--overwrite")
    assert isinstance(result.exception, ComgraspError)  # type: ignore[attr-defined]
    assert "not the mark of a comgrasp report" in str(result.exception)  # type: ignore[attr-defined]


# record --overwrite: a session comgrasp wrote, never a folder that merely looks like one ----


def _record_overwrite(out: Path) -> object:
    return runner.invoke(app, ["record", "--out", str(out), "--trials", "1", "--overwrite"])


ROSBAG2_YAML = """rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  relative_file_paths: [trial_000000.mcap]
  message_count: 0
  topics_with_message_count: []
"""


def test_record_overwrite_refuses_folders_with_session_like_names(tmp_path: Path) -> None:
    session = record_session(tmp_path / "ours", n_trials=2)
    other = record_session(tmp_path / "other", n_trials=1)
    folders = {
        # a rosbag2 metadata.yaml that is not ours, a trial file and a report of the user's
        "not ours": {
            "metadata.yaml": ROSBAG2_YAML.encode(),
            "trial_000000.mcap": b"my measurement",
            "doctor_report.json": b'{"mine": true}',
        },
        # our metadata.yaml, copied beside trial files whose records are not what it lists
        "records differ": {
            "metadata.yaml": (session / "metadata.yaml").read_bytes(),
            "trial_000000.mcap": (other / "trial_000000.mcap").read_bytes(),
            "trial_000001.mcap": (other / "trial_000000.mcap").read_bytes(),
        },
        # a session's mark copied into a folder whose metadata.yaml is not that session's
        "copied mark": {
            MARK_FILE: (session / MARK_FILE).read_bytes(),
            "metadata.yaml": ROSBAG2_YAML.encode(),
            "trial_000000.mcap": b"my measurement",
        },
    }
    reasons = {
        "not ours": "its metadata.yaml was not written by comgrasp",
        "records differ": "its metadata.yaml and trial files do not agree",
        "copied mark": "is the mark of another session",
    }
    for name, files in folders.items():
        out = tmp_path / name.replace(" ", "_")
        out.mkdir()
        for file, data in files.items():
            (out / file).write_bytes(data)
        result = _record_overwrite(out)
        err = result.exception  # type: ignore[attr-defined]
        assert isinstance(err, ComgraspError), (name, result.output)  # type: ignore[attr-defined]
        text = str(err)
        assert text.startswith(f"{out}: not a comgrasp session directory"), text
        assert reasons[name] in text and len(text.splitlines()) == 1, text
        assert {p.name: p.read_bytes() for p in out.iterdir()} == files, name
        assert not layout.incoming_dir(out).exists()


def test_sessions_recorded_before_marks_stay_replaceable_only_when_intact(
    tmp_path: Path,
) -> None:
    session = record_session(tmp_path / "s", n_trials=2)
    assert (session / MARK_FILE).is_file() and not_our_session(session) is None
    (session / MARK_FILE).unlink()  # as recorded before marks existed
    assert not_our_session(session) is None  # every check doctor makes holds
    with SessionRecorder(session, config={"seed": 3}, overwrite=True) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        rec.end_trial(stamp_ns=2)
    assert (session / MARK_FILE).is_file() and len(layout.list_trial_files(session)) == 1
    # unmarked and changed since it was recorded: refused
    (session / MARK_FILE).unlink()
    with (session / "trial_000000.mcap").open("ab") as f:
        f.write(b"appended")
    with pytest.raises(RecorderError, match="not a comgrasp session directory"):
        SessionRecorder(session, config={"seed": 3}, overwrite=True)
    assert (session / "trial_000000.mcap").read_bytes().endswith(b"appended")


def test_a_work_directory_left_before_its_mark_is_cleared(tmp_path: Path) -> None:
    """A replacing recording cut short between locking its work directory and marking it
    leaves that directory holding only the lock file: nothing of anyone's, so the next
    ``--overwrite`` removes it (one holding anything else is still refused)."""
    session = record_session(tmp_path / "s", n_trials=2)
    incoming = layout.incoming_dir(session)
    incoming.mkdir()
    (incoming / layout.LOCK_FILE).write_text("123 host\n")
    assert not_our_session(incoming) is None
    with SessionRecorder(session, config={"seed": 3}, overwrite=True) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        rec.end_trial(stamp_ns=2)
    assert not incoming.exists() and len(layout.list_trial_files(session)) == 1
    incoming.mkdir()
    (incoming / layout.LOCK_FILE).write_text("123 host\n")
    (incoming / "notes.txt").write_text("mine")
    with pytest.raises(RecorderError, match="not a comgrasp session directory"):
        SessionRecorder(session, config={"seed": 3}, overwrite=True)
    assert (incoming / "notes.txt").read_text() == "mine"


def test_doctors_recovered_session_is_marked_and_replaceable(tmp_path: Path) -> None:
    from comgrasp.storage.doctor import recover_session

    session = record_session(tmp_path / "s", n_trials=2)
    recover_session(session, tmp_path / "r")
    mark = parse_mark((tmp_path / "r" / MARK_FILE).read_text())
    assert mark == parse_mark((session / MARK_FILE).read_text())  # the source's fingerprint
    assert not_our_session(tmp_path / "r") is None
    with SessionRecorder(tmp_path / "r", config={"seed": 3}, overwrite=True) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        rec.end_trial(stamp_ns=2)
    assert not (tmp_path / "r" / layout.REPORT_FILE).exists()
