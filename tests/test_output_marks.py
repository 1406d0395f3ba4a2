"""``--overwrite`` replaces only what comgrasp wrote: every single-file output, each format.

For each command and format, our own earlier output is replaced, and a user's file of the same
name survives ``--overwrite`` byte for byte with a one-line refusal naming it: a file of the
user's own, and a copy of our output the user annotated (judged by the mark beside the file,
never by its name, columns or format key).
"""

from __future__ import annotations

import json
from pathlib import Path

import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp.dataset.schema import COLUMNS
from comgrasp.cli import app
from comgrasp.cli.output_marks import not_ours
from comgrasp.cli.outputs import OutputError, check_output, mark_output
from comgrasp.errors import ComgraspError
from comgrasp.owner_mark import sidecar_of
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


def _annotate(path: Path) -> bytes:
    """What a user does to our output: a column (or key) of notes added, saved in place."""
    if path.suffix == ".json":
        doc = json.loads(path.read_bytes())
        doc["notes"] = "keep me"
        path.write_text(json.dumps(doc))
    else:
        read = pl.read_parquet if path.suffix == ".parquet" else pl.read_csv
        table = read(path).with_columns(pl.lit("keep me").alias("note"))
        if path.suffix == ".parquet":
            table.write_parquet(path)
        else:
            table.write_csv(path)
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
    marks = []
    for extra in ((), ("--overwrite",)):
        result = _run(command, session, ours, *extra)
        assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
        assert not_ours(ours) is None
        if suffix != ".rrd":
            marks.append(sidecar_of(ours).read_bytes())
    assert len(set(marks)) <= 1  # the same output, the same mark: nothing random in it
    users = [tmp_path / f"notes{suffix}"]
    befores = [_user_file(users[0])]
    if suffix != ".rrd":  # our own output, annotated by the user: no longer ours
        users.append(ours)
        befores.append(_annotate(ours))
    for user, before in zip(users, befores, strict=True):
        result = _run(command, session, user, "--overwrite")
        err = result.exception  # type: ignore[attr-defined]
        assert isinstance(err, ComgraspError), result.output  # type: ignore[attr-defined]
        text = str(err)
        assert "was not written by comgrasp" in text and str(user) in text
        assert len(text.splitlines()) == 1
        assert user.read_bytes() == before
    if suffix != ".rrd":
        assert "its bytes changed since comgrasp wrote it" in str(err)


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
    # a user's table with exactly the columns comgrasp writes, a grasps file with our format
    # key: neither carries a mark, neither is ours
    pl.DataFrame({c.name: [None] for c in COLUMNS}).write_csv(tmp_path / "trials.csv")
    pl.DataFrame({c.name: [None] for c in COLUMNS}).write_parquet(tmp_path / "trials.parquet")
    (tmp_path / "g.json").write_text('{"format": "comgrasp.grasps/1", "objects": {}}')
    for name in ("trials.csv", "trials.parquet", "g.json"):
        assert not_ours(tmp_path / name) == (
            f"it carries no comgrasp mark (no .{name}.comgrasp-owner.json beside it)"
        )
    # marked: ours while unchanged
    mark_output(tmp_path / "trials.csv")
    assert not_ours(tmp_path / "trials.csv") is None
    with (tmp_path / "trials.csv").open("a") as f:
        f.write("1,2,3\n")
    assert "its bytes changed since comgrasp wrote it" in str(not_ours(tmp_path / "trials.csv"))
    # a mark edited by hand, or a mark of another file, marks nothing
    mark_output(tmp_path / "g.json")
    sidecar = sidecar_of(tmp_path / "g.json")
    sidecar.write_text(sidecar.read_text().replace("g.json", "h.json"))
    assert "not a comgrasp mark (its id is not the one derived" in str(
        not_ours(tmp_path / "g.json")
    )
    sidecar.write_bytes(sidecar_of(tmp_path / "trials.csv").read_bytes())
    assert not_ours(tmp_path / "g.json") == ".g.json.comgrasp-owner.json marks another file"
    # a link to our own file is not replaced through
    mark_output(tmp_path / "trials.parquet")
    (tmp_path / "link.parquet").symlink_to(tmp_path / "trials.parquet")
    assert not_ours(tmp_path / "link.parquet") == "it is a symbolic link"


def test_a_mark_never_replaces_a_file_of_the_users(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "t.csv"
    sidecar = sidecar_of(out)
    sidecar.write_bytes(b"my notes")
    result = runner.invoke(app, ["trials", str(session), "--out", str(out)])
    err = result.exception
    assert isinstance(err, OutputError), result.output
    assert str(sidecar) in str(err) and len(str(err).splitlines()) == 1
    assert sidecar.read_bytes() == b"my notes" and not out.exists()
