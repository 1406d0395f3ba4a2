"""The Session API: a recorded session's trials table, metadata, and clouds, TF and messages
of each trial on demand.

Trial files are opened by the storage layer (:mod:`comgrasp.storage.reader`): listing trials
reads, per file, only its index (or its ``trials.jsonl`` line), never a cloud payload; a
damaged file is salvaged by a linear scan and what was lost is listed in ``Session.problems``.
A trial whose file is missing or lost data is also named in ``Session.damaged``: every
analysis refuses it unless told to leave it out (``allow_damaged``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from functools import cached_property
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import polars as pl
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.dataset import schema as trials_schema
from comgrasp.dataset.tf_buffer import TfBuffer, TransformLookupError
from comgrasp.errors import DamagedFileError, DamagedTrial, SessionError
from comgrasp.msgs.convert import candidates_of, transforms_of
from comgrasp.msgs.pointcloud2 import CloudMessage, cloud_of
from comgrasp.records import GraspCandidate
from comgrasp.storage import layout
from comgrasp.storage.reader import open_trial_file, open_trial_files
from comgrasp.storage.trial_file import TrialFile
from comgrasp.storage.trial_record import (
    decode_record_map,
    extra_of,
    row_from_messages,
    row_from_record,
)

#: Columns of ``Session.trials`` and their types: the one trials-table schema.
TRIAL_SCHEMA: Final = trials_schema.SCHEMA


def _extra_column(name: str, values: list[Any]) -> pl.Series:
    """An extra column: Float64 when every value is a number (NaN kept), else String."""
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pl.Series(name, values, dtype=pl.Boolean)
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        floats = [None if v is None else float(v) for v in values]
        return pl.Series(name, floats, dtype=pl.Float64, nan_to_null=False)
    return pl.Series(name, [None if v is None else str(v) for v in values], dtype=pl.String)


def _tf_buffer_of(tf_file: TrialFile) -> TfBuffer:
    """Static and dynamic TF of one trial file."""
    buffer = TfBuffer()
    for topic, _, msg in tf_file.decoded([wk.TOPIC_TF, wk.TOPIC_TF_STATIC]):
        for tf in transforms_of(msg):
            try:
                buffer.add(tf, static=topic == wk.TOPIC_TF_STATIC)
            except ValueError as err:
                raise SessionError(str(err), path=tf_file.path, trial=tf_file.trial) from None
    return buffer


def _empty_trials() -> pl.DataFrame:
    return pl.DataFrame(schema=TRIAL_SCHEMA)


def _without_file(line: str, path: Path) -> str:
    """A reader's problem line without the file name it starts with (the caller names it)."""
    for lead in (f"{path}: ", f"{path}, "):
        if line.startswith(lead):
            return line[len(lead) :]
    return line


# --------------------------------------------------------------------------------------------
# The session


class Session:
    """A recorded session: the trials table, session metadata, and lazy access to each trial.

    Attributes:
        trials: polars DataFrame, one row per trial (columns, types and units:
            ``comgrasp.analysis.trials_columns()``), read from the trial records only.
        config: the ``comgrasp.config`` record (seed, stability, reward, qlearning, policy,
            twin settings); :class:`comgrasp.analysis.SessionConfig` reads it.
        metadata: every session-level metadata record by name (``comgrasp.session``,
            ``comgrasp.config``, ``comgrasp.calibration``, ``comgrasp.object``).
        name: the session name (its directory name); path: its directory.
        problems: what could not be read (one line each, naming the file).
        damaged: the trials whose file is missing or lost data (file, trial, reason); their
            rows, where any survived, are salvaged and must not be taken at face value.

    Clouds, TF and messages are read on demand: :meth:`cloud`, :meth:`tf`,
    :meth:`candidates`, :meth:`messages`.
    """

    def __init__(
        self,
        path: Path,
        files: list[TrialFile],
        problems: list[str],
        missing: Sequence[tuple[Path, str]] = (),
    ) -> None:
        self.path = path
        self._files = files
        self._by_trial: dict[int, TrialFile] = {}
        self._tf_buffers: dict[Path, TfBuffer] = {}
        #: Why a file is damaged beyond what its salvage lost: a changed trial record, a
        #: name that disagrees with its record, a bad chunk found while reading it.
        self._hurt: dict[Path, list[str]] = {}
        self._listing = list(problems)
        self._notes: list[str] = []
        self._missing = list(missing)
        for index, tf in enumerate(files):
            if tf.trial is None:
                tf.trial = index
        self.metadata = self._read_metadata()
        self.config: dict[str, Any] = dict(self.metadata.get(wk.METADATA_CONFIG, {}))
        info = self.metadata.get(wk.METADATA_SESSION, {})
        default = path.stem if path.suffix == ".mcap" else path.name
        name = next((info[k] for k in ("name", "session", "session_id") if info.get(k)), default)
        self.name = str(name)
        self.trials = self._build_trials()
        for tf in self._files:
            if tf.trial is not None:
                self._by_trial.setdefault(tf.trial, tf)

    def __repr__(self) -> str:
        """One line: name, trials, episodes, strategy, path and damage (no arrays)."""
        episodes = self.trials["episode"].drop_nulls().n_unique() if self.trials.height else 0
        strategy = self.config.get("strategy")
        kind = f", {strategy}" if strategy else ""
        hurt = f", {len(self.damaged)} damaged trial file(s)" if self.damaged else ""
        return (
            f"<Session {self.name!r}: {self.trials.height} trials in {episodes} "
            f"episode(s){kind}{hurt}; {self.path}>"
        )

    @property
    def problems(self) -> list[str]:
        """What could not be read, one line each naming the file: the listing's, each trial
        file's (those opened since the session was, too) and the session's own."""
        return [*self._listing, *(line for tf in self._files for line in tf.problems), *self._notes]

    @property
    def damaged(self) -> list[DamagedTrial]:
        """Trials whose file is missing, lost data in a salvage, had its record changed or
        renamed, or was found damaged while read (so far: reading more may find more)."""
        missing = self._missing
        out = [DamagedTrial(self.name, p, layout.trial_number(p.name), why) for p, why in missing]
        for tf in self._files:
            reasons: list[str] = []
            if tf.salvaged and tf.scan is not None and not tf.scan.ok:
                reasons.extend(_without_file(line, tf.path) for line in tf.problems)
            reasons.extend(self._hurt.get(tf.path, ()))
            if reasons:
                named = layout.trial_number(tf.path.name, orphans=True)
                trial = tf.trial if named is None else named
                out.append(DamagedTrial(self.name, tf.path, trial, "; ".join(reasons)))
        return sorted(out, key=lambda d: (-1 if d.trial is None else d.trial, str(d.file)))

    def found_damaged(self, err: SessionError, path: Path | None = None) -> None:
        """Name a trial file found damaged while it was read (a bad chunk, a changed record):
        its trial is damaged from now on, whatever its index row says."""
        where = err.path if path is None else path
        if where is None:
            return
        reasons = self._hurt.setdefault(where, [])
        if err.reason not in reasons:
            reasons.append(err.reason)

    @contextmanager
    def _reading(self, tf: TrialFile) -> Iterator[None]:
        """Whatever damage reading ``tf`` finds is also noted in :attr:`damaged`."""
        try:
            yield
        except DamagedFileError as err:
            self.found_damaged(err, tf.path)
            raise

    @property
    def trial_files(self) -> list[Path]:
        """Trial files in trial order (``.partial`` ones included, salvaged)."""
        return [tf.path for tf in self._files]

    def trial_file(self, trial: int) -> TrialFile:
        """The file of one trial; SessionError if the session has no such trial."""
        tf = self._by_trial.get(int(trial))
        if tf is None:
            known = ", ".join(str(t) for t in sorted(self._by_trial)) or "none"
            raise SessionError(f"no trial {trial} (trials: {known})", path=self.path, trial=trial)
        return tf

    def _read_metadata(self) -> dict[str, dict[str, Any]]:
        """Each session record from the first file holding an intact copy of it.

        Every trial file carries the session records, so a damaged copy costs nothing: a
        copy that fails its CRC is read from the next file (the file is named damaged), and
        files that lost data in a salvage (which may lack records) are read last.
        """
        out: dict[str, dict[str, Any]] = {}
        wanted: set[str] = set()
        lossy: list[TrialFile] = []
        for tf in self._files:
            if out and wanted <= set(out):
                break
            try:
                names = [n for n in tf.metadata_names() if n != wk.METADATA_TRIAL]
            except DamagedFileError as err:
                self.found_damaged(err, tf.path)
                continue
            if tf.salvaged and tf.scan is not None and not tf.scan.ok:
                lossy.append(tf)
                continue
            self._read_records(tf, names, out)
            wanted.update(names)
        for tf in lossy:
            if not out or not wanted <= set(out):
                names = [n for n in tf.metadata_names() if n != wk.METADATA_TRIAL]
                self._read_records(tf, names, out)
                wanted.update(names)
        return out

    def _read_records(self, tf: TrialFile, names: list[str], out: dict[str, Any]) -> None:
        """The records ``names`` of ``tf`` not yet in ``out``, each whose copy is intact."""
        for name in names:
            if name in out:
                continue
            try:
                raw = tf.metadata_record(name)
            except SessionError as err:
                self._notes.append(f"{err}; session records read from another file")
                self.found_damaged(err, tf.path)
                continue
            if raw is not None:
                out[name] = decode_record_map(raw)

    @cached_property
    def attachments(self) -> dict[str, bytes]:
        """Session-level attachments (object meshes) by name, from the first file holding any."""
        for tf in self._files:
            found = tf.attachments()
            if found:
                return {name: att.data for name, att in found.items()}
        return {}

    def _build_trials(self) -> pl.DataFrame:
        rows: list[tuple[dict[str, Any], dict[str, Any]]] = []  # (schema row, its extras)
        extra_names: set[str] = set()
        default_object = self.config.get("object_id")
        default_strategy = self.config.get("strategy")
        for tf in self._files:
            try:
                raw = tf.metadata_record(wk.METADATA_TRIAL, only="json")
            except SessionError as err:  # a changed record: rebuilt from the messages
                self._notes.append(f"{err}; trial row rebuilt from its messages")
                self._hurt.setdefault(tf.path, []).append(
                    f"{err.reason}; trial row rebuilt from its messages"
                )
                raw = None
            record = decode_record_map(raw) if raw is not None else None  # decoded once
            row = row_from_record(record, TRIAL_SCHEMA) if record is not None else {}
            if raw is None or row.get("trial") is None:
                fallback = row_from_messages(tf)
                row = {**fallback, **{k: v for k, v in row.items() if v is not None}}
            if row.get("trial") is None:
                row["trial"] = tf.trial
            elif tf.trial is not None and int(row["trial"]) != tf.trial:
                why = f"file name says trial {tf.trial}, its record says {row['trial']}"
                self._notes.append(f"{tf.path}: {why}")
                self._hurt.setdefault(tf.path, []).append(why)  # two files may claim one trial
            tf.trial = int(row["trial"])
            row.setdefault("object_id", None)
            if row.get("object_id") is None:
                row["object_id"] = default_object
            if row.get("strategy") is None:
                row["strategy"] = default_strategy
            if tf.salvaged and not (tf.scan is not None and tf.scan.ok):
                row["status"] = "salvaged"
            elif row.get("status") is None:
                row["status"] = "complete" if raw is not None else "salvaged"
            row["session"] = self.name
            row["file"] = tf.path.name
            out = trials_schema.build_row(row)
            extra = extra_of(record) if record is not None else {}
            extra_names.update(name for name in extra if name not in out)
            rows.append((out, extra))
        if not rows:
            return _empty_trials()
        rows.sort(key=lambda r: r[0]["trial"])  # stable, and cheaper than sorting the table
        table = trials_schema.frame([out for out, _ in rows])
        for name in sorted(extra_names):
            table = table.with_columns(_extra_column(name, [extra.get(name) for _, extra in rows]))
        return table

    # -- per-trial access -----------------------------------------------------------------

    def messages(
        self, trial: int, topics: Sequence[str] | None = None
    ) -> Iterator[tuple[str, int, object]]:
        """(topic, log_time_ns, decoded message) of one trial's file, in log-time order."""
        tf = self.trial_file(trial)  # an unknown trial is refused at once

        def read() -> Iterator[tuple[str, int, object]]:
            with self._reading(tf):
                yield from tf.decoded(topics)

        return read()

    def cloud_message(self, trial: int, phase: str) -> CloudMessage:
        """The cloud of one trial and phase (grasp, lift, scene) with colours, frame and stamp."""
        topic = wk.CLOUD_TOPIC_BY_PHASE.get(phase)
        if topic is None:
            known = ", ".join(wk.CLOUD_TOPIC_BY_PHASE)
            raise SessionError(f"unknown cloud phase {phase!r} (one of {known})", trial=trial)
        for tf in self._cloud_files(trial, phase):
            with self._reading(tf):
                for _, _, msg in tf.decoded([topic]):
                    try:
                        return cloud_of(msg)
                    except ValueError as err:
                        raise SessionError(str(err), path=tf.path, trial=trial) from None
        raise SessionError(
            f"no {phase} cloud on {topic}", path=self.trial_file(trial).path, trial=trial
        )

    def _cloud_files(self, trial: int, phase: str) -> list[TrialFile]:
        """The trial's file and, for the scene cloud, earlier files of the same episode."""
        own = self.trial_file(trial)
        if phase != "scene":
            return [own]
        episode = self.trials.filter(pl.col("trial") == trial)["episode"].to_list()
        if not episode or episode[0] is None:
            return [own]
        same = self.trials.filter((pl.col("episode") == episode[0]) & (pl.col("trial") <= trial))
        earlier = [
            self._by_trial[t] for t in reversed(same["trial"].to_list()) if t in self._by_trial
        ]
        return earlier or [own]

    def cloud(self, trial: int, phase: Literal["grasp", "lift", "scene"]) -> NDArray[np.float32]:
        """Points of one trial's cloud: float32 (H, W, 3) organized or (N, 3), NaN holes."""
        return self.cloud_message(trial, phase).points

    def candidates(self, trial: int) -> list[GraspCandidate]:
        """The candidate set in force for a trial (the last one logged in its file)."""
        found: list[GraspCandidate] | None = None
        for _, _, msg in self.messages(trial, [wk.TOPIC_CANDIDATES]):
            found = candidates_of(msg)
        if found is None:
            raise SessionError(
                "no candidates logged", path=self.trial_file(trial).path, trial=trial
            )
        return found

    def tf_buffer(self, trial: int) -> TfBuffer:
        """The TF buffer (static + dynamic) of one trial's file (read once, then kept)."""
        tf_file = self.trial_file(trial)
        buffer = self._tf_buffers.get(tf_file.path)
        if buffer is None:
            with self._reading(tf_file):
                buffer = self._tf_buffers[tf_file.path] = _tf_buffer_of(tf_file)
        return buffer

    def _trial_at(self, stamp_ns: int) -> int:
        rows = self.trials.filter(
            (pl.col("start_ns") <= stamp_ns) & (pl.col("end_ns") >= stamp_ns)
        )["trial"].to_list()
        if rows:
            return int(rows[0])
        if len(self._by_trial) == 1:
            return next(iter(self._by_trial))
        raise SessionError(f"no trial spans stamp {stamp_ns} ns; pass trial=", path=self.path)

    def tf(
        self, target: str, source: str, stamp_ns: int, *, trial: int | None = None
    ) -> NDArray[np.float64]:
        """4 x 4 ``target_from_source`` at a stamp, from the TF of the trial spanning it."""
        t = self._trial_at(stamp_ns) if trial is None else trial
        tf_file = self.trial_file(t)
        try:
            return self.tf_buffer(t).lookup(target, source, stamp_ns)
        except TransformLookupError as err:
            raise SessionError(err.reason, path=tf_file.path, trial=t) from None

    # -- summary --------------------------------------------------------------------------

    def info(self) -> dict[str, Any]:
        """What ``comgrasp info`` prints: format, trials, episodes, topics, size, duration."""
        topics: dict[str, dict[str, Any]] = {}
        ranges: list[tuple[int, int]] = []
        for tf in self._files:
            types = tf.topic_types()
            for topic, n in tf.topic_counts().items():
                entry = topics.setdefault(topic, {"type": types.get(topic, ""), "count": 0})
                entry["count"] += n
            span = tf.time_range_ns()
            if span is not None:
                ranges.append(span)
        start = min((r[0] for r in ranges), default=0)
        end = max((r[1] for r in ranges), default=0)
        session_meta = self.metadata.get(wk.METADATA_SESSION, {})
        episodes = self.trials["episode"].drop_nulls().unique().to_list()
        statuses = self.trials["status"].value_counts(sort=True)
        return {
            "path": str(self.path),
            "name": self.name,
            "format_version": session_meta.get("format_version"),
            "software_version": session_meta.get("software_version"),
            "trials": self.trials.height,
            "episodes": len(episodes),
            "status": {str(s): int(c) for s, c in statuses.iter_rows()},
            "files": len(self._files),
            "size_bytes": sum(tf.size_bytes for tf in self._files),
            "start_ns": start,
            "end_ns": end,
            "duration_s": (end - start) / 1e9,
            "topics": dict(sorted(topics.items())),
            "problems": list(self.problems),
            "damaged_trials": [d.to_json() for d in self.damaged],
        }


# --------------------------------------------------------------------------------------------
# Opening


def open_session(path: str | Path) -> Session:
    """Open a session directory (or a single trial ``.mcap``) and list its trials."""
    root = Path(path)
    if root.is_file():
        return Session(root, [open_trial_file(root)], [])
    missing: list[tuple[Path, str]] = []
    files, problems = open_trial_files(root, missing)
    return Session(root, files, problems, missing)


def open_sessions(paths: Iterable[str | Path]) -> list[Session]:
    """Open several sessions: each path a session dir, a folder of session dirs, or one .mcap."""
    sessions: list[Session] = []
    for item in paths:
        p = Path(item)
        if p.is_dir() and not layout.is_session_dir(p):
            subdirs = sorted(d for d in p.iterdir() if d.is_dir() and layout.is_session_dir(d))
            if not subdirs:
                raise SessionError("folder holds no sessions", path=p)
            sessions.extend(open_session(d) for d in subdirs)
        else:
            sessions.append(open_session(p))
    return sessions


def trials_table(sessions: Sequence[Session]) -> pl.DataFrame:
    """The trials of several sessions in one table (session, then trial order)."""
    if not sessions:
        return _empty_trials()
    return pl.concat([s.trials for s in sessions], how="diagonal_relaxed")


def sessions_trialset(sessions: Sequence[Session], *, allow_damaged: bool = False) -> Any:
    """Every trial of opened sessions (aborted ones too, unchecked) with what the sessions
    carry beside them: the TrialSet ``comgrasp trials`` writes. Trials of damaged files
    raise :class:`~comgrasp.errors.DamagedSessionError` unless ``allow_damaged``; then
    they are left out and listed in ``missing``."""
    from comgrasp.dataset.trialset import refuse_damaged, session_extras, without_trials

    extras = session_extras(sessions)  # reading the candidates may find damage: first
    missing = [d for s in sessions for d in s.damaged]
    refuse_damaged(missing, allow_damaged=allow_damaged)
    kept = [without_trials(s.trials, s.damaged) for s in sessions]
    trials = pl.concat(kept, how="diagonal_relaxed") if kept else _empty_trials()
    return replace(extras, trials=trials, missing=tuple(missing))


def write_trials(
    sessions: Sequence[Session], out: str | Path, *, allow_damaged: bool = False
) -> Path:
    """Write the trials table as parquet or csv by suffix (deterministic bytes); a parquet
    file also carries the sessions' configs, objects and candidates. A trial left out with
    ``allow_damaged`` is one row with status ``damaged`` and the reason in ``detail``."""
    from comgrasp.dataset.trialset import write_trialset

    target = Path(out)
    if target.suffix.lower() not in (".parquet", ".csv"):
        raise SessionError("output must end in .parquet or .csv", path=target)
    return write_trialset(sessions_trialset(sessions, allow_damaged=allow_damaged), target)


__all__ = [
    "TRIAL_SCHEMA",
    "Session",
    "open_session",
    "open_sessions",
    "sessions_trialset",
    "trials_table",
    "write_trials",
]
