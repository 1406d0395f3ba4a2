"""Commands never replace or delete what they did not write.

Outputs that exist are replaced only with ``--overwrite``; an output that is its own input
is refused always; an import replaces only a session, never the bag it reads.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from comgrasp.cli import app
from comgrasp.cli.outputs import OutputError, check_output
from comgrasp.errors import ComgraspError, ImportDataError
from comgrasp.importers.bag import import_bag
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


@pytest.mark.slow  # three reports: ~8 s
def test_report_overwrite_keeps_the_users_files_in_its_folders(tmp_path: Path) -> None:
    session = record_session(tmp_path / "s", n_trials=2)
    out = tmp_path / "rep"
    (out / "figures").mkdir(parents=True)
    (out / "tables").mkdir()
    (out / "figures" / "my_photo.png").write_bytes(b"mine")
    (out / "tables" / "my_notes.csv").write_bytes(b"mine")
    for _ in range(2):
        result = runner.invoke(app, ["report", str(session), "--out", str(out), "--overwrite"])
        assert result.exit_code == 0, result.output
    assert (out / "figures" / "my_photo.png").read_bytes() == b"mine"
    assert (out / "tables" / "my_notes.csv").read_bytes() == b"mine"
    # a figure an earlier report wrote (its report.md names it) and this one does not: removed
    (out / "figures" / "gone.png").write_bytes(b"old")
    with (out / "report.md").open("a", encoding="utf-8") as f:
        f.write("\n![gone](figures/gone.png)\n")
    result = runner.invoke(app, ["report", str(session), "--out", str(out), "--overwrite"])
    assert result.exit_code == 0, result.output
    assert not (out / "figures" / "gone.png").exists()
    assert (out / "figures" / "my_photo.png").read_bytes() == b"mine"
