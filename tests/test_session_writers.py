"""Sessions on shared disks: one writer per session, links and permissions, a torn index tail.

Each test drives the library and the real CLI (``CliRunner``, or ``main()`` in a child process
where the exit status and stderr are what is checked).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import comgrasp
from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.cli import app
from comgrasp.errors import ComgraspError, DamagedSessionError, RecorderError
from comgrasp.recorder import SessionRecorder
from comgrasp.storage import layout
from comgrasp.storage.doctor import check_session, recover_session
from comgrasp.storage.trial_index import read_trial_index

runner = CliRunner()
CONFIG = {"seed": 1}
#: Children import this checkout, wherever they run.
ENV = {
    **os.environ,
    "PYTHONUNBUFFERED": "1",
    "PYTHONPATH": os.pathsep.join(
        [str(Path(comgrasp.__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")]
    ),
}
#: The real command line, as the ``comgrasp`` script runs it (errors as one line on stderr).
CLI = [sys.executable, "-c", "from comgrasp.cli import main; main()"]


def _record(path: Path, trials: int, *, first: int = 0, **kwargs: Any) -> Path:
    """A small session: ``trials`` trials of one episode (events only)."""
    with SessionRecorder(path, config=CONFIG, compression="none", **kwargs) as rec:
        rec.begin_episode(first, stamp_ns=1000 * first)
        for i in range(trials):
            rec.begin_trial(episode=first, stamp_ns=1000 * first + 10 * i + 1)
            rec.log_event(wk.EVENT_GRASP_CLOSED, stamp_ns=1000 * first + 10 * i + 2)
            rec.end_trial(stamp_ns=1000 * first + 10 * i + 3)
    return path


def _files(path: Path) -> dict[str, bytes]:
    """Every file of a directory and its bytes."""
    return {p.name: p.read_bytes() for p in sorted(path.iterdir()) if p.is_file()}


def _one_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    assert "Traceback" not in text
    return lines[0]


# one writer per session ------------------------------------------------------------------------

#: Child: a recorder holding ``argv[1]``: trial 0 finished, trial 1 in flight (its .partial
#: written); prints READY, finishes trial 1 and closes once a line arrives on stdin.
HOLDER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from comgrasp import wellknown as wk
    from comgrasp.recorder import SessionRecorder

    path = Path(sys.argv[1])
    with SessionRecorder(path, config={"seed": 1}, compression="none") as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        rec.end_trial(stamp_ns=2)
        rec.begin_trial(episode=0, stamp_ns=3)
        partial = path / "trial_000001.mcap.partial"
        for _ in range(1000):  # let the writer thread open the trial's file
            if partial.exists() and partial.stat().st_size > 0:
                break
            time.sleep(0.01)
        print("READY", flush=True)
        sys.stdin.readline()
        rec.log_event(wk.EVENT_GRASP_CLOSED, stamp_ns=4)
        rec.end_trial(stamp_ns=5)
    print("DONE", flush=True)
    """
)


def _start_holder(path: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(path)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if line.strip() != "READY":
        proc.kill()
        _, err = proc.communicate(timeout=30)
        pytest.fail(f"holder did not start: {line!r} {err}")
    return proc


@pytest.fixture
def holder(tmp_path: Path) -> Iterator[subprocess.Popen[str]]:
    """A live recorder (another process) writing ``tmp_path / "s"``."""
    proc = _start_holder(tmp_path / "s")
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=30)


@pytest.mark.slow
def test_a_second_writer_gets_the_holders_pid_and_touches_nothing(
    tmp_path: Path, holder: subprocess.Popen[str]
) -> None:
    session = tmp_path / "s"
    pid = f"pid {holder.pid}"
    before = _files(session)
    # the library: resume (which would set the live .partial aside), new, overwrite
    for kwargs in ({"resume": True}, {}, {"overwrite": True}):
        with pytest.raises(RecorderError) as refused:
            SessionRecorder(session, config=CONFIG, **kwargs)
        assert pid in _one_line(str(refused.value)), kwargs
        assert "is writing this session" in str(refused.value)
    assert "trial_000001.mcap.partial" in before  # the trial in flight, not set aside
    assert before[layout.LOCK_FILE].split()[0] == str(holder.pid).encode()
    # the CLI: one line naming the holder, exit status not 0
    args = ["record", "--out", str(session), "--trials", "1", "--validate", "0"]
    result = runner.invoke(app, [*args, "--resume"])
    assert isinstance(result.exception, ComgraspError), result.output
    assert pid in _one_line(str(result.exception))
    proc = subprocess.run([*CLI, *args, "--resume"], capture_output=True, text=True, env=ENV)
    assert proc.returncode != 0
    assert pid in _one_line(proc.stderr) and proc.stderr.startswith("error: ")
    # readers never take the lock and are never blocked by it
    live = open_session(session)
    assert live.trials["trial"].to_list()[0] == 0
    assert _files(session) == before
    assert not list(tmp_path.glob("s.*"))  # no work directory either
    # the holder, untouched, finishes its trial in flight
    out, err = holder.communicate("go\n", timeout=60)
    assert holder.returncode == 0, err
    assert "DONE" in out
    assert [p.name for p in layout.list_trial_files(session)] == [
        "trial_000000.mcap",
        "trial_000001.mcap",
    ]
    assert (session / "trial_000000.mcap").read_bytes() == before["trial_000000.mcap"]
    assert not (session / layout.LOCK_FILE).exists()  # a clean close removes it
    report = check_session(session)
    assert report.ok, report.all_problems()


def test_the_lock_of_a_killed_writer_is_released_by_the_kernel(
    tmp_path: Path, holder: subprocess.Popen[str]
) -> None:
    session = tmp_path / "s"
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=30)
    stale = session / layout.LOCK_FILE
    assert stale.read_text().split()[0] == str(holder.pid)  # left behind, no longer held
    partial = (session / "trial_000001.mcap.partial").read_bytes()
    with SessionRecorder(session, config=CONFIG, resume=True) as rec:
        assert (session / layout.LOCK_FILE).read_text().split()[0] == str(os.getpid())
        rec.begin_episode(1, stamp_ns=100)
        assert rec.begin_trial(episode=1, stamp_ns=101) == 2
        rec.end_trial(stamp_ns=102)
    assert (session / "trial_000001.mcap.partial.orphan").read_bytes() == partial
    assert not stale.exists()


@pytest.mark.parametrize("kwargs", [{}, {"resume": True}], ids=["new", "resume"])
def test_a_session_made_between_the_look_and_the_mkdir_is_not_shared(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kwargs: dict[str, bool]
) -> None:
    """Creation is a claim: a rival that makes the session just after this recorder found
    nothing there (and before its ``mkdir``) keeps it to itself."""
    out = tmp_path / "s"
    real_mkdir = Path.mkdir
    rivals: list[subprocess.Popen[str]] = []

    def mkdir_after_a_rival(self: Path, *args: Any, **kw: Any) -> None:
        if self == out and not rivals:
            rivals.append(_start_holder(out))  # makes, locks and writes the session now
        real_mkdir(self, *args, **kw)

    monkeypatch.setattr(Path, "mkdir", mkdir_after_a_rival)
    try:
        with pytest.raises(RecorderError) as refused:
            SessionRecorder(out, config=CONFIG, **kwargs).close()
        monkeypatch.undo()
        assert rivals, "the recorder never made the directory"
        assert f"pid {rivals[0].pid}" in _one_line(str(refused.value))
        before = _files(out)
        _, err = rivals[0].communicate("go\n", timeout=60)
        assert rivals[0].returncode == 0, err
        assert before["trial_000000.mcap"] == (out / "trial_000000.mcap").read_bytes()
        assert check_session(out).ok
    finally:
        for rival in rivals:
            if rival.poll() is None:
                rival.kill()
                rival.communicate(timeout=30)


#: Child: waits for a common start time, then opens a recorder on ``argv[1]``; its ``mkdir``
#: is slowed so that every racer has looked before any has created the directory.
RACER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from comgrasp.errors import RecorderError
    from comgrasp.recorder import SessionRecorder

    out, start_at, seed = Path(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    real_mkdir = Path.mkdir

    def slow_mkdir(self, *args, **kwargs):
        time.sleep(0.5)
        return real_mkdir(self, *args, **kwargs)

    Path.mkdir = slow_mkdir
    while time.time() < start_at:
        time.sleep(0.005)
    try:
        rec = SessionRecorder(out, config={"seed": seed}, compression="none")
    except RecorderError as err:
        print("REFUSED", err, flush=True)
        sys.exit(3)
    print("OPEN", flush=True)
    with rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        time.sleep(1.0)
        rec.end_trial(stamp_ns=2)
    """
)


@pytest.mark.slow
def test_racing_recorders_on_a_new_out_one_proceeds(tmp_path: Path) -> None:
    out = tmp_path / "deep" / "s"
    start_at = time.time() + 6.0  # after every child has imported the recorder
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", RACER, str(out), str(start_at), str(seed)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
        )
        for seed in range(3)
    ]
    results = [(proc.communicate(timeout=120), proc.returncode) for proc in procs]
    opened = [out for (out, _), code in results if out.startswith("OPEN")]
    assert len(opened) == 1, results
    for (text, err), code in results:
        if not text.startswith("OPEN"):
            assert code == 3 and "Traceback" not in err, (text, err)
            line = _one_line(text)
            assert "is writing this session" in line or "already exists" in line, line
        else:
            assert code == 0, err
    assert [p.name for p in layout.list_trial_files(out)] == ["trial_000000.mcap"]
    assert check_session(out).ok


def test_doctor_recover_locks_its_output(tmp_path: Path) -> None:
    source = _record(tmp_path / "src", 2)
    out = tmp_path / "rec"
    out.mkdir()
    # another writer holds the (empty) output directory: plain flock, as any writer takes it
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, os, sys\n"
            "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)\n"
            "fcntl.flock(fd, fcntl.LOCK_EX)\n"
            "os.write(fd, f'{os.getpid()} host\\n'.encode())\n"
            "print('READY', flush=True)\n"
            "sys.stdin.readline()\n",
            str(out / layout.LOCK_FILE),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "READY"
        result = runner.invoke(app, ["doctor", str(source), "--recover", str(out)])
        assert isinstance(result.exception, ComgraspError), result.output
        assert f"pid {child.pid}" in _one_line(str(result.exception))
        assert sorted(p.name for p in out.iterdir()) == [layout.LOCK_FILE]
    finally:
        child.communicate("go\n", timeout=30)
    # once free, the recovery goes through, and leaves no lock file behind
    report = recover_session(source, out)
    assert report.ok, report.all_problems()
    assert layout.LOCK_FILE not in {p.name for p in out.iterdir()}
    assert [p.name for p in layout.list_trial_files(out)] == [
        "trial_000000.mcap",
        "trial_000001.mcap",
    ]


# links ---------------------------------------------------------------------------------------


def test_a_symlinked_trial_file_is_read_by_no_reader(tmp_path: Path) -> None:
    other = _record(tmp_path / "other", 2, first=5)
    session = _record(tmp_path / "s", 1)
    link = session / "trial_000001.mcap"
    link.symlink_to(other / "trial_000001.mcap")
    theirs = _files(other)
    problem = f"{link}: is a symbolic link; not read"
    # the listing and the session reader
    assert layout.list_trial_files(session) == [session / "trial_000000.mcap"]
    opened = open_session(session)
    assert opened.trials["trial"].to_list() == [0]
    assert problem in opened.problems
    # the CLI's readers
    info = runner.invoke(app, ["info", str(session), "--json"])
    assert info.exit_code == 1, info.output  # it lists a problem
    summary = json.loads(info.output)
    assert summary["trials"] == 1 and problem in summary["problems"]
    table = tmp_path / "t.csv"
    listed = runner.invoke(app, ["trials", str(session), "--out", str(table)])
    # a trial it cannot read: refused (main() turns the error into problem lines and exit 2)
    assert isinstance(listed.exception, DamagedSessionError) and not table.exists()
    listed = runner.invoke(app, ["trials", str(session), "--out", str(table), "--allow-damaged"])
    assert listed.exit_code == 0, listed.output
    rows = table.read_text().splitlines()
    assert len(rows) == 3 and "damaged" in rows[2]  # header, trial 0, trial 1 named as left out
    # doctor, and doctor --recover, which copies nothing of it
    report = check_session(session)
    assert not report.ok and problem in report.all_problems()
    assert [f.path.name for f in report.files] == ["trial_000000.mcap"]
    out = tmp_path / "rec"
    result = runner.invoke(app, ["doctor", str(session), "--recover", str(out)])
    assert result.exit_code == 1, result.output
    assert f"problem: {problem}" in result.output.splitlines()
    assert [p.name for p in layout.list_trial_files(out)] == ["trial_000000.mcap"]
    assert not (out / "trial_000001.mcap").exists()
    # resume never lists it, nor reuses its index
    with SessionRecorder(session, config=CONFIG, resume=True) as rec:
        rec.begin_episode(1, stamp_ns=100)
        assert rec.begin_trial(episode=1, stamp_ns=101) == 2
        rec.end_trial(stamp_ns=102)
    meta = (session / layout.METADATA_FILE).read_text()
    assert "trial_000001.mcap" not in meta
    assert link.is_symlink() and _files(other) == theirs


# permissions -----------------------------------------------------------------------------------


def test_an_out_below_a_file_is_one_line(tmp_path: Path) -> None:
    source = _record(tmp_path / "src", 1)
    blocker = tmp_path / "notes.txt"
    blocker.write_text("mine\n", encoding="utf-8")
    for out in (blocker / "s", blocker / "deeper" / "s"):
        why = f"{out}: cannot create the session directory ({blocker} is a file)"
        result = runner.invoke(app, ["record", "--out", str(out), "--trials", "1"])
        assert isinstance(result.exception, ComgraspError), result.output
        assert _one_line(str(result.exception)) == why
        result = runner.invoke(app, ["doctor", str(source), "--recover", str(out)])
        assert isinstance(result.exception, ComgraspError), result.output
        assert _one_line(str(result.exception)) == why
    assert blocker.read_text(encoding="utf-8") == "mine\n"


def _modes_bind(probe: Path) -> list[str]:
    """A command prefix under which file modes bind, tried on the read-only ``probe``.

    As root, reads and writes pass any mode (CAP_DAC_OVERRIDE): the command then runs under
    ``setpriv`` without CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH, as an ordinary user would.
    """
    prefix: list[str] = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root, where chmod stops nothing, and setpriv is absent")
        caps = "-dac_override,-dac_read_search"
        prefix = [setpriv, f"--inh-caps={caps}", f"--bounding-set={caps}"]
    check = "import os, sys; sys.exit(os.access(sys.argv[1], os.W_OK))"
    if subprocess.run([*prefix, sys.executable, "-c", check, str(probe)]).returncode != 0:
        pytest.skip("file modes do not bind here even without CAP_DAC_OVERRIDE")
    return prefix


@pytest.mark.slow
def test_read_only_out_and_read_only_session_are_one_line(tmp_path: Path) -> None:
    shelf = tmp_path / "shelf"
    shelf.mkdir()
    session = _record(shelf / "s", 1)
    before = _files(session)
    session.chmod(0o555)
    shelf.chmod(0o555)
    try:
        prefix = _modes_bind(shelf)
        args = ["record", "--trials", "1", "--validate", "0"]
        new = subprocess.run(
            [*prefix, *CLI, *args, "--out", str(shelf / "new")],
            capture_output=True,
            text=True,
            env=ENV,
        )
        assert new.returncode != 0
        assert _one_line(new.stderr) == (
            f"error: {shelf / 'new'}: cannot create the session directory (Permission denied)"
        )
        resumed = subprocess.run(
            [*prefix, *CLI, *args, "--out", str(session), "--resume"],
            capture_output=True,
            text=True,
            env=ENV,
        )
        assert resumed.returncode != 0
        assert _one_line(resumed.stderr) == (
            f"error: {session}: cannot write into this directory (Permission denied)"
        )
    finally:
        shelf.chmod(0o755)
        session.chmod(0o755)
    assert sorted(p.name for p in shelf.iterdir()) == ["s"]
    assert _files(session) == before


#: Child: resume ``argv[1]`` (mounted read-only); prints the refusal.
RESUME = textwrap.dedent(
    """
    import sys
    from comgrasp.errors import RecorderError
    from comgrasp.recorder import SessionRecorder

    try:
        SessionRecorder(sys.argv[1], config={"seed": 1}, resume=True).close()
    except RecorderError as err:
        print("REFUSED", err)
    """
)


def test_resume_on_a_read_only_file_system_is_one_line(tmp_path: Path) -> None:
    session = _record(tmp_path / "s", 1)
    before = _files(session)
    unshare = shutil.which("unshare")
    if unshare is None:
        pytest.skip("unshare (util-linux) is absent: no private read-only bind mount")
    script = 'd=$1; shift; mount --bind "$d" "$d" && mount -o remount,ro,bind "$d" || exit 97\n'
    script += 'exec "$@"'
    mount = [unshare, "--mount", "--propagation", "private", "sh", "-c", script, "sh"]
    proc = subprocess.run(
        [*mount, str(session), sys.executable, "-c", RESUME, str(session)],
        capture_output=True,
        text=True,
        env=ENV,
    )
    if proc.returncode == 97:
        pytest.skip(f"no private read-only bind mount here: {proc.stderr.strip()[:200]}")
    assert _one_line(proc.stdout) == (
        f"REFUSED {session}: cannot write into this directory (Read-only file system)"
    )
    assert _files(session) == before


@pytest.mark.slow
def test_an_unreadable_trial_file_is_one_problem_line(tmp_path: Path) -> None:
    session = _record(tmp_path / "s", 3)
    victim = session / "trial_000001.mcap"
    victim.chmod(0o000)
    try:
        prefix = _modes_bind(victim)
        info = subprocess.run(
            [*prefix, *CLI, "info", str(session), "--json"], capture_output=True, text=True, env=ENV
        )
        assert info.returncode == 1, info.stderr  # it lists a problem
        summary = json.loads(info.stdout)
        assert summary["trials"] == 2
        assert summary["problems"] == [f"{victim}: cannot read file (permission denied); not read"]
        out = tmp_path / "rec"
        doctor = subprocess.run(
            [*prefix, *CLI, "doctor", str(session), "--recover", str(out)],
            capture_output=True,
            text=True,
            env=ENV,
        )
    finally:
        victim.chmod(0o644)
    assert doctor.returncode == 1 and "Traceback" not in doctor.stderr, doctor.stderr
    problems = [line for line in doctor.stdout.splitlines() if line.startswith("problem:")]
    assert problems == [f"problem: {victim}: cannot read file: Permission denied; not read"]
    assert [p.name for p in layout.list_trial_files(out)] == [
        "trial_000000.mcap",
        "trial_000002.mcap",
    ]


# a torn index tail -----------------------------------------------------------------------------


def _tear_last_line(session: Path) -> bytes:
    """Cut the last trials.jsonl line in half, as a crash mid-append leaves it; the fragment."""
    index = session / layout.TRIAL_INDEX_FILE
    data = index.read_bytes()
    start = data.rstrip(b"\n").rfind(b"\n") + 1
    fragment = data[start : start + (len(data) - start) // 2]
    index.write_bytes(data[:start] + fragment)
    return fragment


def test_a_torn_index_tail_is_ended_before_the_next_append(tmp_path: Path) -> None:
    session = _record(tmp_path / "s", 2)
    index = session / layout.TRIAL_INDEX_FILE
    fragment = _tear_last_line(session)
    torn = open_session(session)
    assert torn.trials["trial"].to_list() == [0, 1]  # trial 1 read from its own file
    assert f"{index}: line 2: torn last line (cut by a crash mid-append); " in "".join(
        torn.problems
    )
    assert any(f"{index}: line 2: torn last line" in p for p in check_session(session).problems)
    _record(session, 1, first=1, resume=True)
    lines = index.read_bytes().split(b"\n")
    assert lines[1] == fragment and lines[-1] == b""  # kept, on a line of its own
    assert json.loads(lines[2])["file"] == "trial_000002.mcap"
    problems: list[str] = []
    assert sorted(read_trial_index(session, problems)) == [
        "trial_000000.mcap",
        "trial_000002.mcap",
    ]
    assert problems == [f"{index}: line 2: unreadable line; that trial read from its file"]
    assert open_session(session).trials["trial"].to_list() == [0, 1, 2]


@pytest.mark.slow
def test_record_resume_after_a_torn_index_tail(tmp_path: Path) -> None:
    out = tmp_path / "s"
    args = ["record", "--out", str(out), "--trials", "1", "--validate", "0"]
    assert runner.invoke(app, args).exit_code == 0
    fragment = _tear_last_line(out)
    resumed = runner.invoke(app, [*args, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    lines = (out / layout.TRIAL_INDEX_FILE).read_bytes().split(b"\n")
    assert lines[0] == fragment
    assert json.loads(lines[1])["file"] == "trial_000001.mcap"
    info = runner.invoke(app, ["info", str(out), "--json"])
    summary = json.loads(info.output)
    assert summary["trials"] == 2
    assert [p for p in summary["problems"] if "line 1: unreadable line" in p]
