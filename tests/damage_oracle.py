"""The damage oracle: one change to a session, every reading command, compared with the intact run.

The contract (docs/session-format.md, "Damaged sessions"): after any single change to a
session (a flipped byte in any of its files, a truncation, a deleted file, an extra file)
every reading command either prints what it prints for the intact session, or names the
changed file (and, for a trial file, its trial) in a ``problem:`` line and exits non-zero.
With ``--allow-damaged`` it then computes without exactly the named trials and says so: its
output equals that of the intact session with those trials' files deleted. Anything else is a
SILENT DIFFERENCE; an exception escaping a command is a traceback; a run past its time a hang.

Every command runs in this process on the same path (the change is made in place and undone
from the pristine bytes), so outputs compare byte for byte, paths included. Written tables
compare by content, the report by its text files (its provenance section records the sha256
of every input file, which changes with any byte by design) and by what each figure draws:
rasterizing is most of the report's time, so :func:`figure_stub` stands in for the PNG/SVG
writer with a digest of the plotted data.

Shared by ``tests/test_damage_oracle.py`` (the CI run) and ``bench/faults.py`` (counts, memory).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import re
import shutil
import signal
import struct
import sys
import time
import traceback
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from comgrasp import wellknown as wk
from comgrasp.owner_mark import MARK_FILE
from test_stability import in_hand_cloud, tcp_from_camera

#: Seed of every generator here: the same run draws the same changes.
SEED: Final = 20_261_222
#: Seconds one command may take on one changed session before it counts as a hang.
CASE_TIMEOUT_S: Final = 30.0

# --------------------------------------------------------------------------------------------
# The session: 2 episodes, 5 trials, small measurable clouds, an invalid candidate, a CoM truth

S: Final = 1_000_000_000
#: (episode, action) per trial. Action 4 is invalid (out of reach) and never executed.
TRIALS: Final = ((0, 2), (0, 0), (0, 1), (1, 2), (1, 3))
STATE_KEY: Final = "bar_a|yaw=0|off=0"
COM_OFFSET_M: Final = 0.004
#: A D415-like in-hand camera at a quarter of 424 x 240: a few thousand points per cloud.
INTRINSICS: Final = (106, 60, 333.0 / 4, 330.0 / 4, 211.5 / 4, 119.5 / 4)


def record_session(path: Path) -> Path:
    """Record the oracle's session: every value the commands print is measured, logged and
    recomputable (audit clean, replay equal to online), so a changed value shows."""
    from comgrasp.analysis.learning.qlearning import QTable
    from comgrasp.dataset.reward import RewardConstants, compute_reward
    from comgrasp.analysis.stability.measure import measure_stability
    from comgrasp.dataset.stability_params import StabilityParams, stability_rng
    from comgrasp.recorder import SessionRecorder
    from comgrasp.records import ActionRecord, GraspCandidate, OutcomeRecord, Pose, Transform
    from comgrasp.transforms import matrix_from_tq, tq_from_matrix

    params = StabilityParams(floor_frame="optical", min_lift_points=150, min_plane_points=30)
    config = {
        "seed": 7,
        "object_id": "bar_a",
        "strategy": wk.STRATEGY_MAJOR_AXIS,
        "stability": params.to_dict(),
        "reward": RewardConstants().to_dict(),
    }
    obj = {"object_id": "bar_a", "mass_kg": 0.2, "com_axis_offset_m": COM_OFFSET_M}
    candidates = [
        GraspCandidate(
            index=i,
            safe=Pose((0.3, 0.01 * i, 0.2)),
            grasp=Pose((0.3, 0.01 * i, 0.1)),
            yaw_rad=0.0,
            is_valid=i != 4,
            invalid_reason="reach" if i == 4 else "",
            offset_m=0.01 * (i - 2),
        )
        for i in range(5)
    ]
    translation, quat = tq_from_matrix(tcp_from_camera())
    mount = Transform(wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL, translation, quat, 0)
    tcp_cam = matrix_from_tq(translation, quat)
    rng = np.random.default_rng(SEED)
    table = QTable()
    with SessionRecorder(
        path,
        config=config,
        object_info=obj,
        session_info={"created_ns": 1},
        compression="lz4",
        chunk_size=4096,  # several chunks per file: candidates, clouds and events apart
    ) as rec:
        rec.log_tf([mount], static=True)
        episode_open = -1
        t = 0
        for trial, (episode, action) in enumerate(TRIALS):
            t = (trial + 1) * 10 * S
            if episode != episode_open:
                if episode_open >= 0:
                    rec.end_episode(stamp_ns=t - 2 * S)
                rec.begin_episode(episode, stamp_ns=t - S)
                rec.log_candidates(
                    candidates, object_id="bar_a", strategy=wk.STRATEGY_MAJOR_AXIS, stamp_ns=t - S
                )
                episode_open = episode
            rec.begin_trial(episode=episode, stamp_ns=t)
            q_values = tuple(float(q) for q in table.q_values(STATE_KEY))
            rec.log_action(
                ActionRecord(episode, trial, "train", STATE_KEY, action, 0.3, False, q_values),
                stamp_ns=t + 1,
            )
            pitch = math.radians(400.0 * (COM_OFFSET_M - 0.01 * (action - 2)))
            grasp = in_hand_cloud(rng=rng, intrinsics=INTRINSICS)
            lift = in_hand_cloud(
                rng=rng, pitch_rad=pitch, slip_m=0.0005 * trial, intrinsics=INTRINSICS
            )
            optical = wk.FRAME_IN_HAND_OPTICAL
            rec.log_cloud(wk.TOPIC_CLOUD_GRASP, grasp, frame_id=optical, stamp_ns=t + 10)
            rec.log_cloud(wk.TOPIC_CLOUD_LIFT, lift, frame_id=optical, stamp_ns=t + 20)
            m = measure_stability(
                grasp,
                lift,
                tcp_from_camera_grasp=tcp_cam,
                tcp_from_camera_lift=tcp_cam,
                params=params,
                rng=stability_rng(7, episode, trial),
            )
            reward, regime = compute_reward(
                m.theta_deg, m.z_m, n_lift=m.n_lift, min_lift_points=params.min_lift_points
            )
            before, after = table.update(STATE_KEY, action, reward)
            rec.log_outcome(
                OutcomeRecord(
                    episode=episode,
                    trial=trial,
                    action=action,
                    delta_theta_deg=m.delta_theta_deg,
                    delta_z_m=m.delta_z_m,
                    theta_deg=m.theta_deg,
                    z_m=m.z_m,
                    n_lift=m.n_lift,
                    valid=True,
                    drop=regime == "drop",
                    stable=regime == "stable",
                    regime=regime,
                    reward=reward,
                    q_before=before,
                    q_after=after,
                    flag=m.flag,
                ),
                stamp_ns=t + 25,
            )
            rec.end_trial(stamp_ns=t + 30)
        rec.end_episode(stamp_ns=t + 40)
    assert (path / MARK_FILE).is_file(), "the recorder marks the sessions it writes"
    return path


# --------------------------------------------------------------------------------------------
# Changes

FLIP, TRUNCATE, DELETE, EXTRA, EDIT = "flip", "truncate", "delete", "extra", "edit"
#: File kinds counted apart besides each file's own name.
KIND_DELETED, KIND_EXTRA = "deleted file", "extra file"


@dataclass(frozen=True)
class Change:
    """One change to one file of a session: a flipped bit, a cut, a deletion, an extra file,
    or one edited field (``data`` replaces the file)."""

    kind: str
    file: str
    at: int = 0
    bit: int = 0
    data: bytes | None = None
    note: str = ""

    @property
    def file_kind(self) -> str:
        """What the counts group it under: the file's name, or deleted / extra file."""
        if self.kind == DELETE:
            return KIND_DELETED
        if self.kind == EXTRA:
            return KIND_EXTRA
        return self.file

    @property
    def label(self) -> str:
        """One line saying what was done (``flip trial_000001.mcap @1234 bit 3``)."""
        if self.kind == FLIP:
            return f"flip {self.file} @{self.at} bit {self.bit}"
        if self.kind == TRUNCATE:
            return f"truncate {self.file} to {self.at} bytes"
        return f"{self.kind} {self.file}" + (f" ({self.note})" if self.note else "")

    @property
    def trial(self) -> int | None:
        """The trial of the changed file when it is a trial file."""
        from comgrasp.storage.layout import trial_number

        return trial_number(self.file, orphans=True)

    def apply(self, session: Path, pristine: Mapping[str, bytes]) -> None:
        """Make the change in ``session`` (whose files equal ``pristine``)."""
        target = session / self.file
        if self.kind == DELETE:
            target.unlink()
        elif self.kind in (EXTRA, EDIT):
            target.write_bytes(self.data or b"")
        elif self.kind == TRUNCATE:
            target.write_bytes(pristine[self.file][: self.at])
        else:
            data = bytearray(pristine[self.file])
            data[self.at] ^= 1 << self.bit
            target.write_bytes(bytes(data))

    def undo(self, session: Path, pristine: Mapping[str, bytes]) -> None:
        """Put the session back as ``pristine`` holds it."""
        target = session / self.file
        if self.file in pristine:
            target.write_bytes(pristine[self.file])
        else:
            target.unlink(missing_ok=True)


def mcap_records(data: bytes) -> list[int]:
    """Offsets of the top-level records of an intact MCAP file."""
    out, pos = [], 8
    while pos < len(data) - 8:
        out.append(pos)
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        pos += 9 + length
    return out


@dataclass(frozen=True)
class Budget:
    """How many changes of each kind are drawn per file (the CI run's fixed budget)."""

    trial_flips: int = 130
    trial_cuts: int = 22
    text_flips: int = 90
    text_cuts: int = 16
    mark_flips: int = 20
    mark_cuts: int = 5


def _draw(rng: np.random.Generator, pool: Sequence[int], n: int) -> list[int]:
    """``n`` distinct values of ``pool`` drawn by ``rng`` (all of them when fewer), sorted."""
    values = sorted(set(pool))
    if n <= 0:
        return []
    if len(values) <= n:
        return values
    picked = rng.choice(len(values), size=n, replace=False)
    return sorted(values[int(i)] for i in picked)


def _flips(rng: np.random.Generator, name: str, positions: Sequence[int]) -> list[Change]:
    return [Change(FLIP, name, at, int(rng.integers(0, 8))) for at in positions]


def draw_changes(pristine: Mapping[str, bytes], budget: Budget | None = None) -> list[Change]:
    """The seeded changes: per trial file, bit flips at record heads (opcode, length, first
    body byte) and anywhere, and cuts at record boundaries and anywhere; per text file
    (metadata.yaml, trials.jsonl, the mark) flips of any bit (a flipped high bit is no longer
    UTF-8) and cuts at line ends and anywhere; each file deleted; extra files a crash, a copy
    or a user leaves; and a few single edits that put rich markup into printed fields."""
    b = budget or Budget()
    out: list[Change] = []
    names = sorted(pristine)
    trial_files = [n for n in names if n.endswith(".mcap")]
    for index, name in enumerate(names):
        data = pristine[name]
        rng = np.random.default_rng([SEED, index, len(data)])
        if name in trial_files:
            heads = mcap_records(data)
            at_heads = [r + k for r in heads for k in (0, 1, 9)]
            half = b.trial_flips // 2
            flips = _draw(rng, at_heads, half)
            flips = sorted(set(flips) | set(_draw(rng, range(len(data)), b.trial_flips - half)))
            out += _flips(rng, name, flips)
            cuts = _draw(rng, [*heads, len(data) - 1, len(data) - 8], b.trial_cuts // 2)
            cuts = sorted(set(cuts) | set(_draw(rng, range(len(data)), b.trial_cuts - len(cuts))))
            out += [Change(TRUNCATE, name, at) for at in cuts]
            continue
        mark = name == MARK_FILE
        n_flips, n_cuts = (b.mark_flips, b.mark_cuts) if mark else (b.text_flips, b.text_cuts)
        out += _flips(rng, name, _draw(rng, range(len(data)), n_flips))
        line_ends = [m.end() for m in re.finditer(rb"\n", data)][:-1]
        cuts = [0, *_draw(rng, line_ends, n_cuts // 2)]
        if name == "metadata.yaml":
            cuts.append(data.index(b"\n") + 1)  # only the top key left
        cuts = sorted(set(cuts) | set(_draw(rng, range(len(data)), n_cuts - len(cuts))))
        out += [Change(TRUNCATE, name, at) for at in cuts]
    out += [Change(DELETE, name) for name in names]
    out += _extras(pristine, trial_files)
    out += _markup_edits(pristine)
    return out


def _extras(pristine: Mapping[str, bytes], trial_files: Sequence[str]) -> list[Change]:
    """Files a user, a crash or a copy leaves beside a session's own."""
    last = pristine[trial_files[-1]]
    nxt = len(trial_files)
    stale = f"trial_{nxt:06d}.mcap.partial"
    return [
        Change(EXTRA, "notes.txt", data=b"seen on the bench \xff\xfe [/x]\n", note="a user's"),
        Change(EXTRA, ".comgrasp.lock", data=b"4242 lab-pc\n", note="a stale lock"),
        Change(EXTRA, "metadata.yaml.tmp", data=pristine["metadata.yaml"][:100], note="a crash's"),
        Change(EXTRA, stale, data=last[: len(last) // 2], note="cut by a crash"),
        Change(EXTRA, f"trial_{nxt + 4:06d}.mcap", data=last, note=f"a copy of {trial_files[-1]}"),
        Change(EXTRA, f"{trial_files[1]}.partial.orphan", data=last[:999], note="set aside"),
        Change(EXTRA, "doctor_report.json", data=b'{"ok": [/x]', note="not ours"),
    ]


def _markup_edits(pristine: Mapping[str, bytes]) -> list[Change]:
    """Single edits putting rich markup (``[/x]``) into fields the commands print."""
    index = pristine["trials.jsonl"]
    meta = pristine["metadata.yaml"]
    crc = re.search(rb'"crc32": "([0-9a-f]{8})"', index)
    listed = re.search(rb"\n  - trial_000001\.mcap\n", meta)
    assert crc is not None and listed is not None
    return [
        Change(
            EDIT,
            "trials.jsonl",
            data=index[: crc.start(1)] + b"[/x]" + index[crc.end(1) :],
            note="[/x] in a CRC field",
        ),
        Change(
            EDIT,
            "metadata.yaml",
            data=meta.replace(listed.group(0), b"\n  - trial_[/x].mcap\n", 1),
            note="[/x] in a listed file name",
        ),
    ]


# --------------------------------------------------------------------------------------------
# Commands


@dataclass(frozen=True)
class Command:
    """A reading command: how to call it on a session, whether it is costly (run on a seeded
    subset of the changes) and whether it takes ``--allow-damaged``."""

    name: str
    args: tuple[str, ...]
    costly: bool = False
    allows: bool = True

    def argv(self, session: Path, out: Path, *, allow: bool = False) -> list[str]:
        """The command line: ``{s}`` is the session, ``{o}`` the output folder."""
        words = [a.replace("{s}", str(session)).replace("{o}", str(out)) for a in self.args]
        return [*words, "--allow-damaged"] if allow else words


#: Name of the Python API pseudo-command (load_trials, then summarize).
API: Final = "python api"

COMMANDS: Final = (
    Command("info", ("info", "{s}"), allows=False),
    Command("trials", ("trials", "{s}", "--out", "{o}/trials.parquet")),
    Command("summary", ("summary", "{s}")),
    Command("replay learning", ("replay", "learning", "{s}")),
    Command("com", ("com", "{s}", "--n-boot", "50")),
    Command("audit", ("audit", "{s}")),
    Command(API, ()),
    Command(
        "replay stability",
        ("replay", "stability", "{s}", "--out", "{o}/replay.parquet"),
        costly=True,
    ),
    Command(
        "ablate",
        (
            *("ablate", "{s}", "--alpha", "0.05,0.1", "--stability", "sor_k=8"),
            *("--no-cache", "--out", "{o}/ablate.parquet"),
        ),
        costly=True,
    ),
    Command("report", ("report", "{s}", "--out", "{o}/report", "--n-boot", "20"), costly=True),
)


# --------------------------------------------------------------------------------------------
# Running one command


class CaseTimeout(BaseException):
    """A command ran past :data:`CASE_TIMEOUT_S` (a BaseException: no ``except Exception``
    inside the command may take it for damage)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`CaseTimeout` in this (main) thread after ``seconds``; an alarm set
    before (pytest-timeout's) is put back with the time it had left."""

    def expire(signum: int, frame: Any) -> None:
        raise CaseTimeout

    previous = signal.signal(signal.SIGALRM, expire)
    start = time.monotonic()
    earlier, _ = signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if earlier > 0:
            left = earlier - (time.monotonic() - start)
            signal.setitimer(signal.ITIMER_REAL, max(left, 0.001))


@dataclass(frozen=True)
class Outcome:
    """What one run gave: exit code, stdout, stderr, the files it wrote (normalized), and the
    traceback of an exception that escaped it (None when none did)."""

    code: int
    stdout: str
    stderr: str
    files: tuple[tuple[str, str], ...]
    traceback: str | None = None
    hung: bool = False

    def problem_lines(self) -> list[str]:
        """Every ``problem:`` line, stdout (info) and stderr (the others)."""
        text = self.stdout + "\n" + self.stderr
        return [line for line in text.splitlines() if line.startswith("problem:")]

    def named_trial_files(self) -> set[str]:
        """Names of the files of trials named as damaged (``problem: FILE, trial N: ...``)."""
        found = set()
        for line in self.problem_lines():
            m = re.match(r"problem: (.+?), trial (\d+|\?): ", line)
            if m:
                found.add(Path(m.group(1)).name)
        return found

    def missing_note(self) -> str:
        """The ``missing trials:`` sentence of its output ("" when none)."""
        for line in self.stdout.splitlines():
            if "missing trials:" in line:
                return line[line.index("missing trials:") :]
        return ""


def _figure_digest(fig: Any) -> bytes:
    """What a figure draws (texts, line data, markers, bars, images), hashed."""
    h = hashlib.sha256()
    for ax in fig.axes:
        for text in (ax.get_title(), ax.get_xlabel(), ax.get_ylabel(), *ax.get_xlim()):
            h.update(repr(text).encode())
        for line in ax.get_lines():
            h.update(np.asarray(line.get_xydata(), dtype=np.float64).tobytes())
        for coll in ax.collections:
            h.update(np.ma.filled(np.asarray(coll.get_offsets(), np.float64), np.nan).tobytes())
        for patch in ax.patches:
            h.update(np.asarray(patch.get_extents().bounds, dtype=np.float64).tobytes())
        for image in ax.get_images():
            h.update(np.ma.filled(np.asarray(image.get_array(), np.float64), np.nan).tobytes())
        for text in ax.texts:
            h.update(text.get_text().encode())
    return h.hexdigest().encode()


def figure_stub(fig: Any) -> Any:
    """Stands in for ``reports.figures.png_bytes``: a PNG header of the figure's size and the
    digest of its data instead of pixels (and the same as its SVG)."""
    from comgrasp.reports.figures import FigureBytes

    fig.canvas.draw_idle = lambda: None
    width, height = (int(v * 100) for v in fig.get_size_inches())
    head = (
        b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + struct.pack(">II", width, height)
    )
    digest = _figure_digest(fig)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return FigureBytes(head + b"\x08\x02\x00\x00\x00" + digest, b"<svg>" + digest + b"</svg>")


#: The sentence saying which trials an output left out: compared apart (see _differs).
_NOTE = re.compile(r"[Mm]issing trials: [^\n]*")
_NOTED_FILE = re.compile(r"\((trial_[^()]+)\)")


def _without_notes(text: str) -> str:
    """``text`` without its lines holding a ``missing trials:`` sentence."""
    return "\n".join(line for line in text.split("\n") if not _NOTE.search(line))


#: Suffix of an output entry listing the trial files an output says it left out.
LEFT_OUT = "#left out"


def _table_content(path: Path) -> tuple[str, list[str]]:
    """A written table's content (its rows as CSV, schema and the parquet metadata our
    writer adds) without the rows and column naming trials left out, and those trials'
    files: a deleted and a damaged file are left out for different reasons (``detail``),
    and an extra file is left out of a session that never had it."""
    import polars as pl
    import pyarrow.parquet as pq

    frame = pl.read_parquet(path)
    left_out: list[str] = []
    if "status" in frame.columns and "file" in frame.columns:
        damaged = pl.col("status") == "damaged"
        left_out += frame.filter(damaged).get_column("file").to_list()
        frame = frame.filter(~damaged.fill_null(False))
    if "missing_trials" in frame.columns:
        for text in frame.get_column("missing_trials").drop_nulls().to_list():
            left_out += _NOTED_FILE.findall(str(text))
        frame = frame.drop("missing_trials")
    meta = pq.read_metadata(path).metadata or {}
    kept = {k.decode(): v.decode() for k, v in meta.items() if k.startswith(b"comgrasp")}
    schema = ", ".join(f"{n}: {t}" for n, t in frame.schema.items())
    content = f"{schema}\n{json.dumps(kept, sort_keys=True)}\n{frame.write_csv()}"
    return content, sorted(set(left_out))


_PROVENANCE = re.compile(r"\n## Provenance\n.*?(?=\n## |\Z)", re.DOTALL)


def _report_content(folder: Path) -> list[tuple[str, str]]:
    """The report's text files and figure digests; the provenance section left out."""
    out = []
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder).as_posix()
        # provenance.json and the mark (the sha256 of every file written) hash the inputs
        if not path.is_file() or rel in ("provenance.json", "report.html", MARK_FILE):
            continue
        data = path.read_bytes()
        if rel == "report.md":
            text = _PROVENANCE.sub("\n", data.decode())
            notes = _NOTE.findall(text)
            if notes:
                files = sorted({f for n in notes for f in _NOTED_FILE.findall(n)})
                out.append((f"{rel}{LEFT_OUT}", ",".join(files)))
            text = re.sub(r"\n{3,}", "\n\n", _without_notes(text))
        elif path.suffix in (".png", ".svg"):
            text = hashlib.sha256(data).hexdigest()
        else:
            text = data.decode()
        out.append((rel, text))
    return out


#: Normalized content of the tables seen so far, by the sha256 of their bytes.
_TABLES: dict[str, tuple[str, list[str]]] = {}


def collect_outputs(out: Path) -> tuple[tuple[str, str], ...]:
    """What a run wrote under ``out``, normalized for comparison (and anything unexpected)."""
    found: list[tuple[str, str]] = []
    if not out.exists():
        return ()
    for entry in sorted(out.iterdir()):
        if entry.name == "report" and entry.is_dir():
            found += [(f"report/{rel}", text) for rel, text in _report_content(entry)]
        elif entry.suffix == ".parquet":
            digest = hashlib.sha256(entry.read_bytes()).hexdigest()
            if digest not in _TABLES:  # most runs write the intact run's very bytes
                try:
                    _TABLES[digest] = _table_content(entry)
                except Exception as err:  # an unreadable table is a difference too
                    _TABLES[digest] = (f"unreadable: {type(err).__name__}", [])
            content, left_out = _TABLES[digest]
            found.append((entry.name, content))
            if left_out:
                found.append((f"{entry.name}{LEFT_OUT}", ",".join(left_out)))
        else:
            found.append((entry.name, "unexpected file"))
    return tuple(sorted(found))


def _api_text(session: Path, allow: bool) -> str:
    """What the Python API gives: the TrialSet's tables and records and the summary, then
    (when trials were left out) the sentence naming them, built from ``TrialSet.missing``."""
    from comgrasp.analysis import load_trials, summarize
    from comgrasp.dataset.trialset import missing_note

    ts = load_trials(session, allow_damaged=allow)
    summary = summarize(ts)
    if summary.missing != ts.missing:
        return "Summary.missing differs from TrialSet.missing"
    doc = {
        "candidates": None if ts.candidates is None else ts.candidates.write_csv(),
        "configs": ts.configs,
        "objects": ts.objects,
        "summary": {**summary.to_json(), "missing_trials": "<note>"},
        "trials": ts.trials.write_csv(),
    }
    text = json.dumps(doc, sort_keys=True, default=str)
    return f"{text}\n{missing_note(ts.missing)}" if ts.missing else text


@dataclass
class Runner:
    """Runs commands in this process on one session path, its click command built once."""

    session: Path
    out: Path
    timeout_s: float = CASE_TIMEOUT_S
    _click: Any = None

    def __post_init__(self) -> None:
        import typer

        from comgrasp.cli import app

        self._click = typer.main.get_command(app)

    def run(self, command: Command, *, allow: bool = False) -> Outcome:
        """One run of ``command`` (with ``--allow-damaged`` when ``allow``)."""
        from comgrasp.cli.root import run
        from comgrasp.errors import ComgraspError, DamagedSessionError
        from comgrasp.reports import figures

        if self.out.exists() and any(self.out.iterdir()):
            shutil.rmtree(self.out)
        self.out.mkdir(parents=True, exist_ok=True)
        stdout, stderr = io.StringIO(), io.StringIO()
        code, trace, hung = 0, None, False
        real_png = figures.png_bytes
        figures.png_bytes = figure_stub
        try:
            with (
                contextlib.redirect_stdout(stdout),
                contextlib.redirect_stderr(stderr),
                time_limit(self.timeout_s),
            ):
                if command.name == API:
                    try:
                        print(_api_text(self.session, allow))
                    except DamagedSessionError as err:
                        for item in err.damaged:
                            print(f"problem: {item.line()}", file=sys.stderr)
                        code = 2
                    except ComgraspError as err:
                        print(f"error: {err}", file=sys.stderr)
                        code = 2
                else:
                    run(command.argv(self.session, self.out, allow=allow), command=self._click)
        except SystemExit as done:
            code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
        except CaseTimeout:
            hung = True
        except Exception:
            trace = traceback.format_exc()
        finally:
            figures.png_bytes = real_png
        err = stderr.getvalue()
        if trace is None and "Traceback (most recent call last)" in err:
            trace = err
        return Outcome(code, stdout.getvalue(), err, collect_outputs(self.out), trace, hung)


# --------------------------------------------------------------------------------------------
# Classifying

IDENTICAL = "identical"
NAMED = "named-and-nonzero"
ALLOWED = "allowed-and-noted"
SILENT = "SILENT DIFFERENCE"
TRACEBACK = "traceback"
HANG = "hang"
#: Refused (non-zero) without a problem line naming the changed file and its trial.
UNNAMED = "refused-unnamed"
#: Failures: the test fails on any of these.
FAILURES: Final = (SILENT, TRACEBACK, HANG, UNNAMED)


@dataclass(frozen=True)
class Verdict:
    """One command's result on one change."""

    change: Change
    command: str
    category: str
    detail: str = ""

    def line(self) -> str:
        """``command on change: category (detail)``."""
        tail = f": {self.detail}" if self.detail else ""
        return f"{self.command} on {self.change.label}: {self.category}{tail}"


def _differs(a: Outcome, b: Outcome, left_out: frozenset[str] | None = None) -> str:
    """Where ``b`` differs from ``a`` ("" when it does not): exit code, stdout, written files.

    With ``left_out`` (``b`` ran with --allow-damaged, ``a`` on the session without those
    trial files) the sentences and rows naming the trials left out are compared apart: every
    one ``b`` has must name exactly ``left_out``."""
    if a.code != b.code:
        return f"exit {b.code} instead of {a.code}"
    old_out, new_out = a.stdout, b.stdout
    a_files, b_files = dict(a.files), dict(b.files)
    if left_out is not None:
        expected = ",".join(sorted(left_out))
        notes = _NOTE.findall(b.stdout) if b.stdout else []
        if b.stdout and not notes:
            return "no 'missing trials:' note"
        for note in notes:
            if ",".join(sorted(set(_NOTED_FILE.findall(note)))) != expected:
                return f"the note names other trials than {expected}: {note}"
        old_out, new_out = _without_notes(old_out), _without_notes(new_out)
        for name, value in b_files.items():
            if name.endswith(LEFT_OUT) and value != expected:
                return f"{name}: {value} instead of {expected}"
        a_files = {k: v for k, v in a_files.items() if not k.endswith(LEFT_OUT)}
        b_files = {k: v for k, v in b_files.items() if not k.endswith(LEFT_OUT)}
    if old_out != new_out:
        old, new = old_out.splitlines(), new_out.splitlines()
        for i, (x, y) in enumerate(zip(old, new, strict=False)):
            if x != y:
                at = next((k for k, (p, q) in enumerate(zip(x, y, strict=False)) if p != q), 0)
                lo = max(0, at - 60)
                return f"stdout line {i + 1}: {y[lo : at + 60]!r} instead of {x[lo : at + 60]!r}"
        return f"stdout has {len(new)} lines instead of {len(old)}"
    if a_files != b_files:
        names = set(a_files) | set(b_files)
        changed = sorted(n for n in names if a_files.get(n) != b_files.get(n))
        return f"written files differ: {', '.join(changed)}"
    return ""


def _names_change(outcome: Outcome, change: Change) -> bool:
    """Whether a problem line names the changed file (and its trial, for a trial file)."""
    lines = outcome.problem_lines()
    if not any(change.file in line for line in lines):
        return False
    trial = change.trial
    if trial is None or change.kind == EXTRA:
        return True
    return any(f"{change.file}, trial {trial}:" in line for line in lines)


@dataclass
class Oracle:
    """The intact session, its outputs, and the classification of each change."""

    root: Path
    #: The recorded session (:func:`record_session`); copied to ``root / "sess"``.
    source: Path
    commands: Sequence[Command] = COMMANDS
    timeout_s: float = CASE_TIMEOUT_S
    #: Share of refused runs also checked with --allow-damaged (the first of each command,
    #: file kind and named set always is).
    allowed_share: float = 1.0
    session: Path = field(init=False)
    pristine: dict[str, bytes] = field(init=False)
    intact: dict[str, Outcome] = field(init=False)
    runner: Runner = field(init=False)
    _references: dict[tuple[str, frozenset[str]], Outcome] = field(default_factory=dict)
    _allowed_seen: set[tuple[str, str, frozenset[str]]] = field(default_factory=set)
    _rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng([SEED, 1]))

    def __post_init__(self) -> None:
        self.session = self.root / self.source.name
        if not self.session.exists():
            shutil.copytree(self.source, self.session)
        self.pristine = {
            p.name: p.read_bytes() for p in sorted(self.session.iterdir()) if p.is_file()
        }
        self.runner = Runner(self.session, self.root / "out", self.timeout_s)
        self.intact = {c.name: self.runner.run(c) for c in self.commands}

    def intact_problems(self) -> list[str]:
        """Why the intact outputs cannot serve as the oracle ("" each when they can)."""
        bad = []
        for name, o in self.intact.items():
            if o.code != 0 or o.traceback or o.hung or o.problem_lines() or o.missing_note():
                bad.append(f"{name}: exit {o.code}\n{o.stdout[-2000:]}\n{o.stderr[-2000:]}")
        return bad

    def reference(self, command: Command, files: frozenset[str], change: Change) -> Outcome:
        """``command --allow-damaged`` on the intact session without ``files`` (cached).

        Run in place: ``change`` is undone and the files set aside, then both put back, so
        the commands after this one still see the change."""
        key = (command.name, files)
        if key not in self._references:
            change.undo(self.session, self.pristine)
            try:
                for name in files:
                    (self.session / name).unlink(missing_ok=True)
                self._references[key] = self.runner.run(command, allow=True)
            finally:
                for name in files:
                    if name in self.pristine:
                        (self.session / name).write_bytes(self.pristine[name])
                change.apply(self.session, self.pristine)
        return self._references[key]

    def check(self, change: Change, commands: Sequence[Command]) -> list[Verdict]:
        """Apply ``change``, run ``commands``, classify each, undo the change."""
        change.apply(self.session, self.pristine)
        try:
            return [self._classify(change, c) for c in commands]
        finally:
            change.undo(self.session, self.pristine)

    def _classify(self, change: Change, command: Command) -> Verdict:
        got = self.runner.run(command)
        verdict = self._failure(change, command, got)
        if verdict is not None:
            return verdict
        diff = _differs(self.intact[command.name], got)
        if not diff:
            return Verdict(change, command.name, IDENTICAL)
        if got.code == 0:
            return Verdict(change, command.name, SILENT, diff)
        if not _names_change(got, change):
            lines = "; ".join(got.problem_lines()) or got.stderr.strip()[-300:]
            return Verdict(change, command.name, UNNAMED, lines)
        if got.files:
            return Verdict(change, command.name, SILENT, "wrote output although it refused")
        named = frozenset(got.named_trial_files())
        if not command.allows or not named:
            return Verdict(change, command.name, NAMED)
        seen = (command.name, change.file_kind, named)
        if seen in self._allowed_seen and self._rng.random() >= self.allowed_share:
            return Verdict(change, command.name, NAMED)
        self._allowed_seen.add(seen)
        return self._classify_allowed(change, command, named)

    def _classify_allowed(self, change: Change, command: Command, named: frozenset[str]) -> Verdict:
        got = self.runner.run(command, allow=True)
        verdict = self._failure(change, command, got, " (with --allow-damaged)")
        if verdict is not None:
            return verdict
        ref = self.reference(command, named, change)
        diff = _differs(ref, got, named)
        if diff:
            return Verdict(
                change,
                command.name,
                SILENT,
                f"with --allow-damaged, against the session without {sorted(named)}: {diff}",
            )
        return Verdict(change, command.name, ALLOWED)

    def _failure(
        self, change: Change, command: Command, got: Outcome, how: str = ""
    ) -> Verdict | None:
        if got.hung:
            return Verdict(change, command.name, HANG, f"past {self.timeout_s:.0f} s{how}")
        if got.traceback is not None:
            last = got.traceback.strip().splitlines()[-1]
            return Verdict(change, command.name, TRACEBACK, f"{last}{how}")
        return None


# --------------------------------------------------------------------------------------------
# A whole run


@dataclass
class Tally:
    """Counts per file kind and category, the failures, and the cases per kind."""

    cases: Counter[str] = field(default_factory=Counter)
    runs: Counter[tuple[str, str]] = field(default_factory=Counter)
    by_command: Counter[tuple[str, str]] = field(default_factory=Counter)
    failures: list[Verdict] = field(default_factory=list)
    #: Why the intact outputs could not serve (empty when they could).
    baseline: list[str] = field(default_factory=list)

    def add(self, verdicts: Sequence[Verdict]) -> None:
        """Count one change's verdicts."""
        if verdicts:
            self.cases[verdicts[0].change.file_kind] += 1
        for v in verdicts:
            self.runs[(v.change.file_kind, v.category)] += 1
            self.by_command[(v.command, v.category)] += 1
            if v.category in FAILURES:
                self.failures.append(v)

    def merge(self, other: Tally) -> None:
        """Add another worker's counts."""
        self.cases.update(other.cases)
        self.runs.update(other.runs)
        self.by_command.update(other.by_command)
        self.failures.extend(other.failures)
        self.baseline.extend(other.baseline)

    def count(self, category: str) -> int:
        """Runs of that category over every kind."""
        return sum(n for (_, c), n in self.runs.items() if c == category)

    def runs_of(self, command: str) -> int:
        """Runs of one command over every change."""
        return sum(n for (c, _), n in self.by_command.items() if c == command)

    def table(self) -> str:
        """Per file kind: cases, then runs per category."""
        cats = (IDENTICAL, NAMED, ALLOWED, *FAILURES)
        heads = ("identical", "named", "allowed", "SILENT", "traceback", "hang", "unnamed")
        lines = [f"{'file kind':<22}{'cases':>6}" + "".join(f"{h:>10}" for h in heads)]
        for kind in sorted(self.cases):
            row = "".join(f"{self.runs[(kind, c)]:>10}" for c in cats)
            lines.append(f"{kind:<22}{self.cases[kind]:>6}{row}")
        return "\n".join(lines)


def costly_subset(changes: Sequence[Change], per_kind: int, salt: int) -> set[Change]:
    """A seeded ``per_kind`` changes of each file kind for one costly command."""
    by_kind: dict[str, list[Change]] = {}
    for c in changes:
        by_kind.setdefault(c.file_kind, []).append(c)
    rng = np.random.default_rng([SEED, salt])
    picked: set[Change] = set()
    for kind in sorted(by_kind):
        group = by_kind[kind]
        take = min(per_kind, len(group))
        picked.update(group[int(i)] for i in rng.choice(len(group), size=take, replace=False))
    return picked


#: One job: a change and the names of the commands run on it.
Job = tuple[Change, tuple[str, ...]]


def plan(changes: Sequence[Change], costly_per_kind: Mapping[str, int]) -> list[Job]:
    """Every change with the cheap commands, plus each costly command on its seeded subset
    (``costly_per_kind``: command name -> changes per file kind)."""
    subsets = {
        name: costly_subset(changes, n, salt)
        for salt, (name, n) in enumerate(sorted(costly_per_kind.items()), start=2)
    }
    return [
        (
            change,
            tuple(c.name for c in COMMANDS if not c.costly or change in subsets.get(c.name, ())),
        )
        for change in changes
    ]


def run_jobs(root: Path, source: Path, jobs: Sequence[Job], allowed_share: float) -> Tally:
    """One worker: its own copy of the session under ``root``, its own intact outputs."""
    oracle = Oracle(root, source, allowed_share=allowed_share)
    tally = Tally(baseline=oracle.intact_problems())
    by_name = {c.name: c for c in oracle.commands}
    for change, names in jobs:
        tally.add(oracle.check(change, [by_name[n] for n in names]))
    return tally


def run_oracle(
    root: Path,
    source: Path,
    changes: Sequence[Change],
    costly_per_kind: Mapping[str, int],
    *,
    workers: int = 1,
    allowed_share: float = 0.1,
) -> Tally:
    """The whole oracle: the jobs of :func:`plan` dealt round-robin to ``workers`` processes
    (spawned: each imports afresh and copies the session to its own folder, since outputs
    hold the session's path), their tallies merged."""
    jobs = plan(changes, costly_per_kind)
    if workers <= 1:
        return run_jobs(root / "w0", source, jobs, allowed_share)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    tally = Tally()
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context) as pool:
        parts = [
            pool.submit(run_jobs, root / f"w{i}", source, jobs[i::workers], allowed_share)
            for i in range(workers)
        ]
        for part in parts:
            tally.merge(part.result())
    return tally


__all__ = [
    "API",
    "COMMANDS",
    "FAILURES",
    "Budget",
    "Change",
    "Command",
    "Oracle",
    "Outcome",
    "Runner",
    "Tally",
    "draw_changes",
    "mcap_records",
    "plan",
    "record_session",
    "run_jobs",
    "run_oracle",
]
