"""Load PATH... arguments (trial tables and session directories) into one checked trials table.

A trial table is what ``comgrasp trials`` writes (.parquet or .csv, one row per trial, the
columns of ``Session.trials``); a session directory is read through
:mod:`comgrasp.dataset.session`. Every source ends in the same polars schema, so the
learning replay, statistics and CoM estimates also serve imported logs.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from comgrasp.dataset.legacy_files import is_legacy_csv, read_legacy_csv
from comgrasp.dataset.legacy_log import legacy_candidates_table, legacy_trials_table
from comgrasp.dataset.schema import DEFAULTS, REQUIRED, SCHEMA, UNIT_RENAMES, validate
from comgrasp.errors import (
    NO_SUCH_PATH,
    DamagedSessionError,
    DamagedTrial,
    ImportDataError,
    SessionError,
)
from comgrasp.wellknown import TABLE_SUFFIXES

#: Columns every trial table must have, with their polars types (see trials_schema).
REQUIRED_COLUMNS: dict[str, pl.DataType] = {n: SCHEMA[n]() for n in REQUIRED}

#: Other columns of the schema, added as null (or their default) when a source lacks them.
OPTIONAL_COLUMNS: dict[str, tuple[pl.DataType, Any]] = {
    n: (t(), DEFAULTS.get(n)) for n, t in SCHEMA.items() if n not in REQUIRED
}

#: Status of a written table's row standing for a trial whose file is missing or damaged
#: (left out at the user's request): ``detail`` says why, ``flag`` is ``unreadable``.
STATUS_DAMAGED = "damaged"

#: Trial statuses that took no (or no whole) part in learning: left out of every analysis.
#: ``incomplete``: the lab ended the trial but a part (action, outcome) never arrived.
SKIPPED_STATUSES = ("aborted", "incomplete", STATUS_DAMAGED)

_log = logging.getLogger("comgrasp.analysis")


@dataclass(frozen=True)
class TrialSet:
    """Trials of every PATH plus what the sessions carry beside them.

    ``candidates``: one row per (session, episode, candidate) with ``action``, ``cell_i``,
    ``cell_j``, ``is_valid``, ``invalid_reason`` (None when no source had candidates).
    ``configs`` / ``objects``: the ``comgrasp.config`` / ``comgrasp.object`` dict per session.
    """

    trials: pl.DataFrame
    candidates: pl.DataFrame | None = None
    configs: dict[str, dict[str, Any]] = field(default_factory=dict)
    objects: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: Trials left out and why (also logged as warnings, which the CLI prints).
    notes: tuple[str, ...] = ()
    #: Trials left out because their file is missing or damaged (only where the caller
    #: allowed it, ``allow_damaged=True``): file, trial and reason of each.
    missing: tuple[DamagedTrial, ...] = ()
    #: The paths the trials were read from (a stability sweep re-opens them for the clouds).
    sources: tuple[Path, ...] = ()

    def __repr__(self) -> str:
        """One line: how many trials of how many sessions, and what is missing."""
        names = (
            self.trials.get_column("session").unique(maintain_order=True).to_list()
            if "session" in self.trials.columns
            else []
        )
        shown = ", ".join(str(n) for n in names[:3]) + (", ..." if len(names) > 3 else "")
        lost = f"; {len(self.missing)} trial(s) missing (damaged files)" if self.missing else ""
        return (
            f"<TrialSet: {self.trials.height} trials of {len(names)} session(s)"
            f"{f' ({shown})' if shown else ''}{lost}>"
        )


def as_paths(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> list[Path]:
    """One path (str or Path) or several as a list of Paths: ``load_trials("sessions/x")``
    must not read the string as a sequence of one-letter paths."""
    if isinstance(paths, str | os.PathLike):
        return [Path(paths)]
    return [Path(p) for p in paths]


def refuse_damaged(missing: Sequence[DamagedTrial], *, allow_damaged: bool) -> None:
    """The one rule: trials with a missing or damaged file stop an analysis (a
    :class:`~comgrasp.errors.DamagedSessionError` naming each) unless the caller allowed
    leaving them out; then each is logged as a warning and the result lists them."""
    if not missing:
        return
    if not allow_damaged:
        raise DamagedSessionError(missing)
    for item in missing:
        _log.warning("left out: %s", item.line())


def missing_item(m: DamagedTrial) -> str:
    """``SESSION trial N (FILE)``: one missing trial as every output names it."""
    return f"{m.session} trial {'?' if m.trial is None else m.trial} ({m.file.name})"


def missing_note(missing: Sequence[DamagedTrial] | Sequence[str]) -> str:
    """The sentence every output carries when trials were left out ("" when none): how
    many, and which (session, trial, file; or the items as :func:`missing_item` gives
    them), so no one takes the numbers for all trials."""
    if not missing:
        return ""
    items = [m if isinstance(m, str) else missing_item(m) for m in missing]
    n = len(items)
    which = (
        f"{n} trials left out because their files are"
        if n > 1
        else "1 trial left out because its file is"
    )
    return f"missing trials: {which} missing or damaged: {'; '.join(items)}"


def without_trials(trials: pl.DataFrame, missing: Sequence[DamagedTrial]) -> pl.DataFrame:
    """``trials`` without the rows of the ``missing`` trials (matched by session and file)."""
    if not missing or trials.height == 0 or "file" not in trials.columns:
        return trials
    drop = pl.DataFrame(
        {"session": [m.session for m in missing], "file": [m.file.name for m in missing]},
        schema={"session": pl.String, "file": pl.String},
    )
    return trials.join(drop, on=["session", "file"], how="anti", nulls_equal=False)


def damaged_rows(missing: Sequence[DamagedTrial]) -> pl.DataFrame:
    """One trials-table row per missing trial, as a written table carries them: status
    ``damaged``, the reason in ``detail``, flag ``unreadable`` and every metric NaN (not
    measured), so pandas and polars users see what is missing and why."""
    from comgrasp.dataset.flags import FLAG_UNREADABLE
    from comgrasp.dataset.schema import MEASURED, build_row, frame

    rows = []
    for m in missing:
        row = build_row(
            {
                "session": m.session,
                "trial": m.trial,
                "status": STATUS_DAMAGED,
                "detail": m.reason,
                "flag": FLAG_UNREADABLE,
                "file": m.file.name,
            }
        )
        row.update({n: math.nan for n in MEASURED if SCHEMA[n] is pl.Float64})
        rows.append(row)
    return frame(rows)


def _split_damaged(df: pl.DataFrame, path: Path) -> tuple[pl.DataFrame, tuple[DamagedTrial, ...]]:
    """A read table's rows of missing trials (status ``damaged``) apart from the others."""
    if "status" not in df.columns or df.get_column("status").dtype != pl.String:
        return df, ()
    hit = pl.col("status") == STATUS_DAMAGED
    bad = df.filter(hit)
    if bad.height == 0:
        return df, ()
    out = []
    for row in bad.iter_rows(named=True):
        trial = row.get("trial")
        session = str(row.get("session") or path.stem)
        out.append(
            DamagedTrial(
                session,
                Path(session) / str(row.get("file") or "?"),  # the session's file, as named
                None if trial is None else int(trial),
                str(row.get("detail") or "file missing or damaged"),
            )
        )
    return df.filter(~hit.fill_null(False)), tuple(out)


def _incomplete_notes(df: pl.DataFrame, name: str) -> list[str]:
    """One note per incomplete trial of a session (the analysis skips it)."""
    if "status" not in df.columns or df.height == 0:
        return []
    bad = df.filter(pl.col("status") == "incomplete")
    detail = bad["detail"] if "detail" in bad.columns else pl.Series([""] * bad.height)
    return [
        f"{name}: trial {trial} skipped: incomplete ({why or 'parts missing'})"
        for trial, why in zip(bad["trial"].to_list(), detail.to_list(), strict=True)
    ]


def check_columns(
    df: pl.DataFrame, *, source: str | Path, session: str | None = None
) -> pl.DataFrame:
    """Validate and normalize a trials table (:func:`comgrasp.dataset.schema.validate`)."""
    return validate(df, source=source, session=session)


def has_outcome() -> pl.Expr:
    """Rows that count as executed: not aborted, and with an outcome (or penalized as invalid).

    A trial without any of reward, theta_deg, z_m (null, not NaN: NaN is a measured failure,
    a drop) never finished its measurement and took no part in learning.
    """
    measured = (
        pl.col("reward").is_not_null()
        | pl.col("theta_deg").is_not_null()
        | pl.col("z_m").is_not_null()
        | ~pl.col("is_valid")
    )
    return ~pl.col("status").fill_null("complete").is_in(list(SKIPPED_STATUSES)) & measured


#: Key of a parquet trials table's file metadata holding what the sessions carry beside
#: their trials (configs, objects, candidates), so a table file reads back as its sessions.
PARQUET_TRIALSET_KEY = "comgrasp.trialset"


def _metadata_json(ts: TrialSet) -> str:
    cands = None if ts.candidates is None else ts.candidates.to_dicts()
    payload = {"configs": ts.configs, "objects": ts.objects, "candidates": cands}
    return json.dumps(payload, sort_keys=True, allow_nan=True, default=str)


def _from_metadata(text: str | None, path: Path) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    if not text:
        return None, {}, {}
    try:
        payload = json.loads(text)
        configs = {str(k): dict(v) for k, v in dict(payload.get("configs") or {}).items()}
        objects = {str(k): dict(v) for k, v in dict(payload.get("objects") or {}).items()}
        rows = payload.get("candidates")
        cands = pl.DataFrame(rows, infer_schema_length=None) if rows else None
    except (ValueError, TypeError, AttributeError) as err:
        msg = f"unreadable {PARQUET_TRIALSET_KEY} metadata ({type(err).__name__})"
        raise ImportDataError(msg, path=path) from None
    return cands, configs, objects


def write_trialset(ts: TrialSet, out: str | Path) -> Path:
    """Write a trials table by suffix with deterministic bytes; a parquet file also carries
    the configs, objects and candidates (a .csv holds the rows only: its readers fall back
    on the seed's constants)."""
    target = Path(out)
    suffix = target.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise ImportDataError(f"output must end in {' or '.join(TABLE_SUFFIXES)}", path=target)
    target.parent.mkdir(parents=True, exist_ok=True)
    trials = ts.trials
    if ts.missing:  # the trials left out travel with the table, one row each
        trials = pl.concat([trials, damaged_rows(ts.missing)], how="diagonal_relaxed")
        trials = trials.sort(["session", "trial"], nulls_last=True, maintain_order=True)
    if suffix == ".parquet":
        trials.write_parquet(
            target,
            compression="zstd",
            statistics=True,
            metadata={PARQUET_TRIALSET_KEY: _metadata_json(ts)},
        )
    else:
        trials.write_csv(target, float_precision=None)
    return target


def read_trialset(path: str | Path) -> TrialSet:
    """Read one .parquet/.csv trials table, checked, with what its file metadata carries.

    Rows of trials the table's writer left out (status ``damaged``) come back as
    ``missing``, not as trials."""
    p = Path(path)
    meta: str | None = None
    try:
        if p.suffix == ".parquet":
            df = pl.read_parquet(p)
            meta = pl.read_parquet_metadata(p).get(PARQUET_TRIALSET_KEY)
        elif p.suffix == ".csv":
            df = pl.read_csv(p, infer_schema_length=None)
        else:
            msg = f"not a trials table (expected {TABLE_SUFFIXES})"
            raise ImportDataError(msg, path=p)
    except ImportDataError:
        raise
    except OSError as err:
        raise ImportDataError(f"cannot read: {err}", path=p) from None
    except Exception as err:  # polars' parse errors share no base
        raise ImportDataError(f"cannot parse: {err}", path=p) from None
    cands, configs, objects = _from_metadata(meta, p)
    df, missing = _split_damaged(df, p)
    return TrialSet(check_columns(df, source=p), cands, configs, objects, missing=missing)


def read_table(path: str | Path) -> pl.DataFrame:
    """Read one .parquet/.csv trials table and check it (ImportDataError names the file)."""
    return read_trialset(path).trials


def _candidate_rows(session: Any) -> list[dict[str, Any]]:
    """The candidate set of each episode, from the first of its trial files (in trial order)
    that is not damaged and carries one: the set is latched, so every file of an episode
    holds a copy. A file found damaged on the way is named in ``session.damaged``."""
    rows: list[dict[str, Any]] = []
    trials: pl.DataFrame = session.trials
    if trials.height == 0:
        return rows
    known = trials.filter(pl.col("episode").is_not_null() & pl.col("trial").is_not_null())
    by_episode = known.sort("trial").group_by("episode", maintain_order=True).agg(pl.col("trial"))
    for episode, episode_trials in by_episode.iter_rows():
        cands = None
        for trial in episode_trials:
            if _is_damaged(session, int(trial)):
                continue
            try:
                cands = session.candidates(int(trial))
            except SessionError:  # damaged (the session names it from now on), or none
                continue  # logged in this file: the next file of the episode holds a copy
            break
        for c in cands or ():
            rows.append(
                {
                    "session": session.name,
                    "episode": int(episode),
                    "action": int(c.index),
                    "cell_i": int(c.cell_i),
                    "cell_j": int(c.cell_j),
                    "is_valid": bool(c.is_valid),
                    "invalid_reason": str(c.invalid_reason),
                }
            )
    return rows


def _is_damaged(session: Any, trial: int) -> bool:
    """Whether the file of ``trial`` is one of the session's damaged ones (read last, never
    for what the intact files hold)."""
    damaged = {d.file for d in getattr(session, "damaged", ())}
    if not damaged:
        return False
    try:
        return bool(session.trial_file(trial).path in damaged)
    except SessionError:
        return True


def session_extras(sessions: Sequence[Any]) -> TrialSet:
    """What opened sessions carry beside their trials (candidates, configs, objects); the
    ``trials`` of the result is empty."""
    cand_rows: list[dict[str, Any]] = []
    configs: dict[str, dict[str, Any]] = {}
    objects: dict[str, dict[str, Any]] = {}
    for session in sessions:
        cand_rows.extend(_candidate_rows(session))
        configs[session.name] = dict(session.config)
        objects[session.name] = dict(session.metadata.get("comgrasp.object", {}))
    candidates = pl.DataFrame(cand_rows) if cand_rows else None
    return TrialSet(pl.DataFrame(), candidates, configs, objects)


def load_session_set(sessions: Sequence[Any]) -> TrialSet:
    """Opened sessions as one checked TrialSet (trials, candidates, configs, objects).

    The trials of damaged files (``Session.damaged``) are left out and listed in
    ``missing``; whether that is allowed is the caller's to decide
    (:func:`refuse_damaged`)."""
    extras = session_extras(sessions)  # reading the candidates may find damage: first
    missing = tuple(d for s in sessions for d in getattr(s, "damaged", ()))
    tables = [
        check_columns(
            without_trials(s.trials, getattr(s, "damaged", ())), source=s.path, session=s.name
        )
        for s in sessions
    ]
    trials = pl.concat(tables, how="diagonal_relaxed") if tables else pl.DataFrame()
    notes = tuple(n for s in sessions for n in _incomplete_notes(s.trials, s.name))
    return replace(extras, trials=trials, notes=notes, missing=missing)


def _load_sessions(
    paths: Sequence[Path],
) -> tuple[list[pl.DataFrame], list[dict[str, Any]], TrialSet]:
    from comgrasp.dataset.session import open_sessions

    ts = load_session_set(open_sessions(paths))
    rows = [] if ts.candidates is None else ts.candidates.to_dicts()
    return [ts.trials], rows, ts


def _read_legacy(path: Path) -> TrialSet:
    """A legacy per-episode CSV (seed 4.2) mapped in memory, as its import would record it."""
    log = read_legacy_csv(path)
    trials = check_columns(legacy_trials_table(log), source=path, session=log.session)
    return TrialSet(trials, legacy_candidates_table(log), {log.session: dict(log.config)}, {})


def load_trials(
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    *,
    allow_damaged: bool = False,
) -> TrialSet:
    """Load every PATH (trial table file, session directory, folder of sessions, .mcap file);
    one path may be given alone.

    A ``.csv`` in the legacy per-episode layout (:mod:`comgrasp.dataset.legacy_log`) is mapped
    in memory exactly as ``comgrasp import csv`` would record it. A trial whose file is
    missing or damaged (or that a table says was left out) raises
    :class:`~comgrasp.errors.DamagedSessionError` naming each, unless ``allow_damaged``:
    then those trials are left out and listed in ``missing``.
    """
    path_list = as_paths(paths)
    if not path_list:
        raise ImportDataError("no input path given")
    tables: list[pl.DataFrame] = []
    cand_rows: list[dict[str, Any]] = []
    configs: dict[str, dict[str, Any]] = {}
    objects: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    missing: list[DamagedTrial] = []
    for p in path_list:
        if not p.exists():
            raise ImportDataError(NO_SUCH_PATH, path=p)
        if p.is_file() and p.suffix.lower() == ".csv" and is_legacy_csv(p):
            legacy = _read_legacy(p)
            tables.append(legacy.trials)
            if legacy.candidates is not None:
                cand_rows.extend(legacy.candidates.to_dicts())
            configs.update(legacy.configs)
            continue
        if p.is_file() and p.suffix in TABLE_SUFFIXES:
            table = read_trialset(p)
            notes.extend(_incomplete_notes(table.trials, p.stem))
            tables.append(table.trials)
            if table.candidates is not None:
                cand_rows.extend(table.candidates.to_dicts())
            configs.update(table.configs)
            objects.update(table.objects)
            missing.extend(table.missing)
            continue
        t, c, extra = _load_sessions([p])
        tables.extend(t)
        cand_rows.extend(c)
        configs.update(extra.configs)
        objects.update(extra.objects)
        notes.extend(extra.notes)
        missing.extend(extra.missing)
    refuse_damaged(missing, allow_damaged=allow_damaged)
    if not tables:
        raise ImportDataError("no trials found", path=path_list[0])
    trials = pl.concat(tables, how="diagonal_relaxed")
    candidates = pl.DataFrame(cand_rows) if cand_rows else None
    for note in notes:
        _log.warning("note: %s", note)
    return TrialSet(
        trials, candidates, configs, objects, tuple(notes), tuple(missing), tuple(path_list)
    )


def synthetic_trials(
    rng: np.random.Generator,
    *,
    n_trials: int = 25,
    strategy: str = "major-axis",
    session: str = "synthetic",
    com_m: tuple[float, float] = (0.01, 0.0),
    offsets_m: tuple[float, ...] = (-0.04, -0.02, 0.0, 0.02, 0.04),
    valid_actions: tuple[int, ...] = (0, 1, 2, 3, 4),
    grid_shape: tuple[int, int] = (4, 3),
    cell_m: float = 0.025,
    invalid_cells: tuple[tuple[int, int], ...] = (),
    k_deg_per_m: float = 400.0,
    noise_deg: float = 0.5,
    n_validate: int = 0,
    dead_zone_m: float | None = None,
) -> pl.DataFrame:
    """A trials table with the reader's schema from a simple gravity-torque model.

    Signed pitch = k (c - p) . x_g + noise; with ``dead_zone_m`` the friction-limited pivot
    instead (docs/learning.md, "CoM estimates": creep of 20 deg/m inside the dead zone, the
    turn acos(d0 / |arm|) beyond it); the logged reward, regime and Q come from this
    package's reward and Q-learning code (seed constants, alpha 0.05, gamma 0.95), so the
    table looks like a twin session. For tests, benchmarks and examples.
    """
    from comgrasp.analysis.learning.qlearning import QTable
    from comgrasp.dataset.reward import compute_reward
    from comgrasp.grasping.state_keys import GRID_ACTION_SLOT, grid_key, major_axis_key

    rows: list[dict[str, Any]] = []
    table = QTable()
    nx, ny = grid_shape
    cells = [(i, j) for i in range(nx) for j in range(ny)]
    for t in range(n_trials + n_validate):
        phase = "train" if t < n_trials else "validate"
        row: dict[str, Any] = {"session": session, "episode": 0, "trial": t, "phase": phase}
        row.update(object_id="synthetic_object", strategy=strategy, status="complete")
        if strategy == "grid":
            i, j = cells[t % len(cells)] if phase == "train" else cells[0]
            yaw = 0.0 if (t // len(cells)) % 2 == 0 else math.pi / 2
            px = (i - (nx - 1) / 2) * cell_m + rng.uniform(-0.4, 0.4) * cell_m
            py = (j - (ny - 1) / 2) * cell_m + rng.uniform(-0.4, 0.4) * cell_m
            state = grid_key("synthetic_object", 0.0, i, j, nx, ny)
            slot = GRID_ACTION_SLOT
            valid = (i, j) not in invalid_cells
            lever = (com_m[0] - px) * math.cos(yaw) + (com_m[1] - py) * math.sin(yaw)
            row.update(cell_i=i, cell_j=j, nx=nx, ny=ny, grasp_offset=None)
            row.update(grasp_x_obj_m=px, grasp_y_obj_m=py, grasp_yaw_obj_rad=yaw)
        else:
            slot = valid_actions[t % len(valid_actions)] if phase == "train" else valid_actions[0]
            state = major_axis_key("synthetic_object", 0.0)
            valid = True
            lever = com_m[0] - offsets_m[slot]
            row.update(cell_i=None, cell_j=None, nx=None, ny=None, grasp_offset=offsets_m[slot])
        if dead_zone_m is None:
            ideal = k_deg_per_m * lever
        elif abs(lever) <= dead_zone_m:
            ideal = 20.0 * lever
        else:
            ideal = math.copysign(math.degrees(math.acos(dead_zone_m / abs(lever))), lever)
        pitch = float(np.clip(ideal + rng.normal(0.0, noise_deg), -90.0, 90.0))
        dz = float(abs(pitch) * 2e-4 * rng.uniform(0.5, 1.5) + rng.normal(0.0, 2e-4))
        n_lift = 5000
        if not valid:
            pitch, dz, n_lift = math.nan, math.nan, 0
        elif abs(pitch) > 60.0 and rng.random() < 0.5:
            pitch, dz, n_lift = math.nan, math.nan, 100
        reward, regime = compute_reward(abs(pitch), abs(dz), n_lift=n_lift, is_valid=valid)
        before, after = table.update(state, slot, reward)
        row.update(
            action=slot, state_key=state, is_valid=valid, invalid_reason="" if valid else "ik"
        )
        row.update(theta_deg=abs(pitch), z_m=abs(dz), delta_theta_deg=pitch, delta_z_m=dz)
        row.update(
            n_lift=float(n_lift), regime=regime, reward=reward, q_before=before, q_after=after
        )
        row.update(drop=regime == "drop", stable=regime == "stable")
        rows.append(row)
    return check_columns(pl.DataFrame(rows, infer_schema_length=None), source=f"<{session}>")


__all__ = [
    "OPTIONAL_COLUMNS",
    "PARQUET_TRIALSET_KEY",
    "REQUIRED_COLUMNS",
    "SKIPPED_STATUSES",
    "STATUS_DAMAGED",
    "TABLE_SUFFIXES",
    "UNIT_RENAMES",
    "TrialSet",
    "as_paths",
    "check_columns",
    "damaged_rows",
    "has_outcome",
    "load_session_set",
    "load_trials",
    "missing_item",
    "missing_note",
    "read_table",
    "read_trialset",
    "refuse_damaged",
    "session_extras",
    "synthetic_trials",
    "without_trials",
    "write_trialset",
]
