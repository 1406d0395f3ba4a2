"""``--overwrite`` replaces only what comgrasp wrote: every single-file output, each format.

For each command and format, our own earlier output is replaced, and a user's file of the same
name survives ``--overwrite`` byte for byte with a one-line refusal naming it.
"""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp.cli import app
from comgrasp.cli.output_marks import DETECTION_COLUMNS, HISTORY_COLUMNS, not_ours
from comgrasp.cli.outputs import OutputError, check_output
from comgrasp.errors import ComgraspError
from conftest import FIXTURES
from test_session_reader import record_session

runner = CliRunner()

#: command (with {s} for the session, {o} for the output) -> the suffixes it writes
COMMANDS: list[tuple[str, str]] = [
    ("trials {s} --out {o}", ".csv"),
    ("trials {s} --out {o}", ".parquet"),
    ("trials {s} --units --out {o}", ".csv"),
    ("trials {s} --units --out {o}", ".parquet"),
    ("replay stability {s} --out {o}", ".csv"),
    ("replay stability {s} --out {o}", ".parquet"),
    ("replay learning {s} --out {o}", ".csv"),
    ("replay learning {s} --out {o}", ".parquet"),
    ("ablate {s} --alpha 0.05,0.1 --out {o}", ".csv"),
    ("ablate {s} --alpha 0.05,0.1 --out {o}", ".parquet"),
    ("view {s} --save {o}", ".rrd"),
    # these need a twin session (a mesh, a real scene cloud): a committed fixture
    ("replay perception {f} --out {o}", ".csv"),
    ("grasps export {f} --out {o}", ".json"),
]
FIXTURE = FIXTURES / "major_axis_bar_a_right"


def _user_file(path: Path) -> bytes:
    """A file of the user's under ``path``, in the format its suffix names."""
    if path.suffix == ".parquet":
        pl.DataFrame({"session": ["mine"], "trial": [1]}).write_parquet(path)
    elif path.suffix == ".rrd":
        import rerun as rr

        rec = rr.RecordingStream("someone_else", recording_id="x", send_properties=False)
        rec.save(path)
        rec.log("a", rr.Points3D([[0.0, 0.0, 0.0]]))
        rec.flush()
        rec.disconnect()
    elif path.suffix == ".json":
        path.write_bytes(b'{"format": "mine", "objects": {}}\n')
    else:
        path.write_bytes(b"session,trial,note\nmine,1,keep me\n")
    return path.read_bytes()


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("marks") / "s", n_trials=2)


def _run(command: str, session: Path, out: Path, *extra: str) -> object:
    args = [a.format(s=session, o=out, f=FIXTURE) for a in command.split()]
    return runner.invoke(app, [*args, *extra])


@pytest.mark.parametrize(("command", "suffix"), COMMANDS)
def test_overwrite_replaces_our_output_and_keeps_the_users(
    session: Path, tmp_path: Path, command: str, suffix: str
) -> None:
    if "{f}" in command and not FIXTURE.is_dir():
        pytest.skip("no fixture sessions")
    ours = tmp_path / f"ours{suffix}"
    for extra in ((), ("--overwrite",)):
        result = _run(command, session, ours, *extra)
        assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
        assert not_ours(ours) is None
    user = tmp_path / f"notes{suffix}"
    before = _user_file(user)
    result = _run(command, session, user, "--overwrite")
    err = result.exception  # type: ignore[attr-defined]
    assert isinstance(err, ComgraspError), result.output  # type: ignore[attr-defined]
    text = str(err)
    assert "was not written by comgrasp" in text and str(user) in text
    assert len(text.splitlines()) == 1
    assert user.read_bytes() == before


def test_each_format_names_why_a_file_is_not_ours(tmp_path: Path) -> None:
    cases = {
        "other.csv": b"a,b\n1,2\n",
        "binary.csv": b"\xff\xfe\x00\n",
        "empty.csv": b"",
        "other.json": b"[1, 2]",
        "bad.json": b"{not json",
        "bad.parquet": b"PAR1 not really",
        "bad.rrd": b"RRF",
        "other.txt": b"x",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        assert not_ours(tmp_path / name), name
        with pytest.raises(OutputError, match="refusing to replace it"):
            check_output(tmp_path / name, overwrite=True)
        assert (tmp_path / name).read_bytes() == data
    # the tables we write, by their columns; a trials table's extra columns are fine
    pl.DataFrame({c: [1] for c in HISTORY_COLUMNS}).write_csv(tmp_path / "q.csv")
    pl.DataFrame({c: [1] for c in DETECTION_COLUMNS}).write_parquet(tmp_path / "d.parquet")
    pl.DataFrame({c: [1] for c in (*HISTORY_COLUMNS, "x")}).write_csv(tmp_path / "q2.csv")
    assert not_ours(tmp_path / "q.csv") is None
    assert not_ours(tmp_path / "d.parquet") is None
    assert not_ours(tmp_path / "q2.csv")
    (tmp_path / "g.json").write_text('{"format": "comgrasp.grasps/1", "objects": {}}')
    assert not_ours(tmp_path / "g.json") is None
    # a link to our own file is not replaced through
    (tmp_path / "link.csv").symlink_to(tmp_path / "q.csv")
    assert not_ours(tmp_path / "link.csv") == "it is a symbolic link"
