"""Read the per-episode and Q-table CSV logs of the seed's earlier C++/ROS stack.

Seed file 000_9de0d789c8269500.txt, section 4.2 ("Persistence and logging"): one row per
grasp attempt with ``episode, object_id, action, grasp_offset, success, delta_z,
delta_pitch, reward, pose_x .. pose_qw``; grid logs add ``cell_i, cell_j, nx, ny, is_valid``.
Every row is checked before anything is built (:class:`~comgrasp.errors.ImportDataError`
names file, line and column), then mapped to the records the recorder takes
(:class:`LegacyTrial`). The log is one more format of trial data, parsed here beside the
trials tables and sessions (bytes to records, no file touched; the files are read by
:mod:`comgrasp.dataset.legacy_files`): the importer
(:mod:`comgrasp.importers.legacy_session`, ``comgrasp import csv``) writes those records
through the recorder and :func:`legacy_trials_table` turns the very same records into the
trials table, so a CSV used directly and its imported session give the same rows.

Units of the legacy columns: ``grasp_offset`` and ``delta_z`` in metres, ``delta_pitch`` in
degrees (signed as logged; Theta = |delta_pitch|, Z = |delta_z|), pose in ``link_base``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import polars as pl

from comgrasp import wellknown as wk
from comgrasp.dataset import schema as trials_schema
from comgrasp.dataset.reward import (
    CODE_DROP,
    MIN_LIFT_POINTS,
    REGIME_DROP,
    REGIME_INVALID,
    REGIME_STABLE,
    REGIME_UNSTABLE,
    RewardConstants,
    compute_rewards,
)
from comgrasp.errors import ImportDataError
from comgrasp.grasping.state_keys import (
    GRID_ACTION_SLOT,
    NUM_GRASP_ACTIONS,
    grid_key,
    major_axis_key,
)
from comgrasp.records import ActionRecord, GraspCandidate, OutcomeRecord, Pose

#: Columns of every per-episode log (seed 4.2).
BASE_COLUMNS: Final = (
    "episode",
    "object_id",
    "action",
    "grasp_offset",
    "success",
    "delta_z",
    "delta_pitch",
    "reward",
    "pose_x",
    "pose_y",
    "pose_z",
    "pose_qx",
    "pose_qy",
    "pose_qz",
    "pose_qw",
)
#: Columns grid logs add.
GRID_COLUMNS: Final = ("cell_i", "cell_j", "nx", "ny", "is_valid")
#: Optional columns with a meaning; any other column is kept as an extra column.
OPTIONAL_COLUMNS: Final = ("phase", "is_valid", "n_lift")

SOURCE: Final = "legacy-csv"
#: Topic carrying each CSV row verbatim (JSON in ``std_msgs/msg/String``) in imported trials.
TOPIC_LEGACY_ROW: Final = "/comgrasp/legacy/csv_row"
#: Invalid reason of a candidate the log marks ``is_valid = 0`` (the log gives no reason).
REASON_LOGGED_INVALID: Final = "logged_invalid"
#: Invalid reason of a major-axis action slot that no row of the episode shows.
REASON_NOT_LOGGED: Final = "not_logged"
#: Synthetic clock of imported trials: trial k spans [(k + 1) s, (k + 1) s + 0.5 s].
TRIAL_PERIOD_NS: Final = 1_000_000_000
TRIAL_DURATION_NS: Final = 500_000_000

#: Columns of ``Session.trials`` (kept here to avoid importing the session reader).
_TRIAL_COLUMNS: Final = (
    "session",
    "episode",
    "trial",
    "object_id",
    "strategy",
    "phase",
    "action",
    "state_key",
    "grasp_offset",
    "cell_i",
    "cell_j",
    "nx",
    "ny",
    "is_valid",
    "invalid_reason",
    "theta_deg",
    "z_m",
    "delta_theta_deg",
    "delta_z_m",
    "n_lift",
    "drop",
    "stable",
    "reward",
    "q_before",
    "q_after",
    "start_ns",
    "end_ns",
    "epsilon",
    "explored",
    "regime",
    "flag",
    "valid",
    "status",
    "detail",
    "file",
)
_TRUE: Final = frozenset({"1", "true", "yes", "y", "t"})
_FALSE: Final = frozenset({"0", "false", "no", "n", "f"})


@dataclass(frozen=True)
class LegacyTrial:
    """One CSV row as the records the recorder takes (what an imported trial file holds)."""

    line: int
    episode: int
    trial: int
    phase: str
    object_id: str
    strategy: str
    object_pose: Pose
    candidates: tuple[GraspCandidate, ...]
    action: ActionRecord
    outcome: OutcomeRecord
    extras: dict[str, str]
    raw: dict[str, str]

    def __post_init__(self) -> None:
        if not 0 <= self.outcome.action < len(self.candidates):
            msg = f"line {self.line}: action {self.outcome.action} has no candidate"
            raise ValueError(msg)

    @property
    def start_ns(self) -> int:
        """Synthetic begin stamp (the legacy logs carry no time)."""
        return (self.trial + 1) * TRIAL_PERIOD_NS

    @property
    def end_ns(self) -> int:
        """Synthetic end stamp."""
        return self.start_ns + TRIAL_DURATION_NS


@dataclass(frozen=True)
class LegacyLog:
    """A checked legacy log: its trials, Q table (if given) and the config it implies."""

    path: Path
    sha256: str
    strategy: str
    trials: tuple[LegacyTrial, ...]
    extra_columns: tuple[str, ...]
    config: dict[str, Any]
    qtable: dict[str, tuple[float, ...]] | None = None
    qtable_path: Path | None = None
    qtable_bytes: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.strategy not in (wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID):
            msg = f"strategy must be major-axis or grid, got {self.strategy!r}"
            raise ValueError(msg)

    @property
    def session(self) -> str:
        """Session name of the direct use: the file stem."""
        return self.path.stem


# ---------------------------------------------------------------------------------------------
# Parsing


def _decode(data: bytes, path: Path) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ImportDataError(f"not UTF-8 text ({err.reason})", path=path) from None


def _rows(path: Path, text: str) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """Normalized header (stripped, lower case) and (line, cells) of the non-empty rows."""
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    rows: list[tuple[int, list[str]]] = []
    try:
        for cells in reader:
            if not any(c.strip() for c in cells):
                continue
            if header is None:
                header = [c.strip().lower() for c in cells]
                continue
            rows.append((reader.line_num, cells))
    except csv.Error as err:
        raise ImportDataError(f"malformed CSV: {err}", path=path, line=reader.line_num) from None
    if header is None:
        raise ImportDataError("empty file (no header)", path=path)
    seen: set[str] = set()
    for name in header:
        if not name:
            raise ImportDataError("empty column name in the header", path=path, line=1)
        if name in seen:
            raise ImportDataError("duplicate column in the header", path=path, line=1, column=name)
        seen.add(name)
    return header, rows


class _Cells:
    """Typed access to one row's cells; every failure names file, line and column."""

    def __init__(self, path: Path, line: int, values: Mapping[str, str]) -> None:
        self.path = path
        self.line = line
        self.values = values

    def fail(self, column: str, reason: str) -> ImportDataError:
        return ImportDataError(reason, path=self.path, line=self.line, column=column)

    def text(self, column: str) -> str:
        return self.values.get(column, "").strip()

    def empty(self, column: str) -> bool:
        return self.text(column) == ""

    def number(self, column: str, *, nan_ok: bool = False) -> float:
        raw = self.text(column)
        if raw == "":
            raise self.fail(column, "empty value")
        try:
            value = float(raw)
        except ValueError:
            raise self.fail(column, f"not a number: {raw!r}") from None
        if math.isnan(value) and nan_ok:
            return value
        if not math.isfinite(value):
            raise self.fail(column, f"not a finite number: {raw!r}")
        return value

    def integer(self, column: str, *, minimum: int | None = None) -> int:
        value = self.number(column)
        if value != math.floor(value):
            raise self.fail(column, f"not an integer: {self.text(column)!r}")
        out = int(value)
        if minimum is not None and out < minimum:
            raise self.fail(column, f"impossible value {out} (must be >= {minimum})")
        return out

    def flag(self, column: str) -> bool:
        raw = self.text(column).lower()
        if raw in _TRUE:
            return True
        if raw in _FALSE:
            return False
        try:
            value = float(raw)
        except ValueError:
            raise self.fail(column, f"not a 0/1 flag: {self.text(column)!r}") from None
        if value in (0.0, 1.0):
            return value == 1.0
        raise self.fail(column, f"not a 0/1 flag: {self.text(column)!r}")


@dataclass(frozen=True)
class _Row:
    """The checked values of one CSV row."""

    line: int
    episode: int
    object_id: str
    action: int
    grasp_offset_m: float | None
    success: bool
    delta_z_m: float
    delta_pitch_deg: float
    reward: float | None
    position: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    is_valid: bool
    phase: str
    cell: tuple[int, int, int, int] | None
    n_lift: int | None
    raw: dict[str, str]


def _yaw_rad(q: Sequence[float]) -> float:
    """Yaw (about z, ZYX convention) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _check_row(
    cells: _Cells, *, strategy: str, has_valid: bool, has_phase: bool, has_nlift: bool
) -> _Row:
    episode = cells.integer("episode", minimum=0)
    object_id = cells.text("object_id")
    if not object_id:
        raise cells.fail("object_id", "empty value")
    action = cells.integer("action", minimum=0)
    if action >= NUM_GRASP_ACTIONS and strategy == wk.STRATEGY_MAJOR_AXIS:
        raise cells.fail(
            "action", f"impossible value {action} (actions are 0..{NUM_GRASP_ACTIONS - 1})"
        )
    is_valid = cells.flag("is_valid") if has_valid and not cells.empty("is_valid") else True
    if has_valid and cells.empty("is_valid"):
        raise cells.fail("is_valid", "empty value")
    if strategy == wk.STRATEGY_GRID or (cells.empty("grasp_offset") and not is_valid):
        offset = None if cells.empty("grasp_offset") else cells.number("grasp_offset")
    else:
        offset = cells.number("grasp_offset")
    # invalid candidates were not executed: metrics, reward and success may be empty
    may_skip = not is_valid
    success = False if may_skip and cells.empty("success") else cells.flag("success")
    dz = math.nan if may_skip and cells.empty("delta_z") else cells.number("delta_z", nan_ok=True)
    skip_pitch = may_skip and cells.empty("delta_pitch")
    pitch = math.nan if skip_pitch else cells.number("delta_pitch", nan_ok=True)
    if abs(pitch) > 180.0:
        raise cells.fail("delta_pitch", f"impossible pitch change {pitch} deg (beyond 180)")
    reward = None if may_skip and cells.empty("reward") else cells.number("reward")
    position = (cells.number("pose_x"), cells.number("pose_y"), cells.number("pose_z"))
    quat = tuple(cells.number(c) for c in ("pose_qx", "pose_qy", "pose_qz", "pose_qw"))
    norm = math.sqrt(sum(v * v for v in quat))
    if norm < 1e-9:
        raise cells.fail("pose_qw", "quaternion has zero norm")
    q = (quat[0] / norm, quat[1] / norm, quat[2] / norm, quat[3] / norm)
    phase = cells.text("phase").lower() if has_phase else ""
    phase = phase or wk.PHASE_TRAIN
    if phase not in (wk.PHASE_TRAIN, wk.PHASE_VALIDATE):
        raise cells.fail("phase", f"must be train or validate, got {cells.text('phase')!r}")
    cell = None
    if strategy == wk.STRATEGY_GRID:
        nx = cells.integer("nx", minimum=1)
        ny = cells.integer("ny", minimum=1)
        i = cells.integer("cell_i", minimum=0)
        j = cells.integer("cell_j", minimum=0)
        if i >= nx:
            raise cells.fail("cell_i", f"impossible value {i} (grid has nx = {nx})")
        if j >= ny:
            raise cells.fail("cell_j", f"impossible value {j} (grid has ny = {ny})")
        cell = (i, j, nx, ny)
    n_lift = None
    if has_nlift and not cells.empty("n_lift"):
        n_lift = cells.integer("n_lift", minimum=0)
    return _Row(
        line=cells.line,
        episode=episode,
        object_id=object_id,
        action=action,
        grasp_offset_m=offset,
        success=success,
        delta_z_m=dz,
        delta_pitch_deg=pitch,
        reward=reward,
        position=position,
        quat_xyzw=q,
        is_valid=is_valid,
        phase=phase,
        cell=cell,
        n_lift=n_lift,
        raw=dict(cells.values),
    )


# ---------------------------------------------------------------------------------------------
# Mapping to records


def _candidate(row: _Row, index: int, yaw: float) -> GraspCandidate:
    pose = Pose(row.position, row.quat_xyzw)
    i, j, nx, ny = row.cell if row.cell is not None else (-1, -1, 0, 0)
    return GraspCandidate(
        index=index,
        safe=pose,
        grasp=pose,
        yaw_rad=yaw,
        is_valid=row.is_valid,
        invalid_reason="" if row.is_valid else REASON_LOGGED_INVALID,
        offset_m=0.0 if row.grasp_offset_m is None else row.grasp_offset_m,
        cell_i=i,
        cell_j=j,
        nx=nx,
        ny=ny,
    )


def _placeholder(index: int) -> GraspCandidate:
    nan = math.nan
    pose = Pose((nan, nan, nan), (0.0, 0.0, 0.0, 1.0))
    return GraspCandidate(index, pose, pose, nan, False, REASON_NOT_LOGGED)


def _regime(row: _Row, n_lift: int, constants: RewardConstants) -> str:
    """Regime that agrees with the logged verdict: success wins, then the logged reward."""
    if not row.is_valid:
        return REGIME_INVALID
    if row.success:
        return REGIME_STABLE
    if row.reward is not None and row.reward == constants.r_drop:
        return REGIME_DROP
    _, codes = compute_rewards(
        abs(row.delta_pitch_deg), abs(row.delta_z_m), n_lift=float(n_lift), constants=constants
    )
    return REGIME_DROP if int(codes) == CODE_DROP else REGIME_UNSTABLE


def _n_lift(row: _Row) -> int:
    """The logged n_lift, else the threshold when metrics were measured (object in hand), else 0."""
    if row.n_lift is not None:
        return row.n_lift
    measured = row.is_valid and math.isfinite(row.delta_z_m) and math.isfinite(row.delta_pitch_deg)
    return MIN_LIFT_POINTS if measured else 0


def _episode_candidates(rows: Sequence[_Row], strategy: str) -> dict[int, list[GraspCandidate]]:
    """The candidate set of each episode: major-axis by action slot, grid by distinct cell."""
    out: dict[int, list[GraspCandidate]] = {}
    by_episode: dict[int, list[_Row]] = {}
    for row in rows:
        by_episode.setdefault(row.episode, []).append(row)
    for episode, members in by_episode.items():
        yaw = _yaw_rad(members[0].quat_xyzw)
        if strategy == wk.STRATEGY_GRID:
            seen: dict[tuple[int, int, int, int], GraspCandidate] = {}
            for row in members:
                assert row.cell is not None
                if row.cell not in seen:
                    seen[row.cell] = _candidate(row, len(seen), _yaw_rad(row.quat_xyzw))
                elif row.is_valid and not seen[row.cell].is_valid:
                    seen[row.cell] = _candidate(row, seen[row.cell].index, _yaw_rad(row.quat_xyzw))
            out[episode] = list(seen.values())
        else:
            slots: dict[int, GraspCandidate] = {}
            for row in members:
                old = slots.get(row.action)
                if old is None or (row.is_valid and not old.is_valid):
                    slots[row.action] = _candidate(row, row.action, yaw)
            n = max(slots) + 1
            out[episode] = [slots.get(a, _placeholder(a)) for a in range(n)]
    return out


def _state_key(row: _Row, strategy: str, yaw: float) -> str:
    if strategy == wk.STRATEGY_GRID and row.cell is not None:
        i, j, nx, ny = row.cell
        return grid_key(row.object_id, yaw, i, j, nx, ny)
    return major_axis_key(row.object_id, yaw)


def _map_rows(
    rows: Sequence[_Row],
    strategy: str,
    extra_columns: Sequence[str],
    qtable: Mapping[str, tuple[float, ...]] | None,
) -> tuple[LegacyTrial, ...]:
    # here, not at the top: the measuring module brings numba and scipy, which listing a
    # session (every loader imports this module) never needs
    from comgrasp.dataset.flags import FLAG_NOT_EXECUTED

    constants = RewardConstants()
    episode_cands = _episode_candidates(rows, strategy)
    episode_yaw: dict[int, float] = {}
    for row in rows:
        episode_yaw.setdefault(row.episode, _yaw_rad(row.quat_xyzw))
    states: list[str] = []
    slots: list[int] = []
    for row in rows:
        states.append(_state_key(row, strategy, episode_yaw[row.episode]))
        slots.append(GRID_ACTION_SLOT if strategy == wk.STRATEGY_GRID else row.action)
    last_visit: dict[tuple[str, int], int] = {}
    for k, key in enumerate(zip(states, slots, strict=True)):
        last_visit[key] = k
    trials: list[LegacyTrial] = []
    for k, row in enumerate(rows):
        base = episode_cands[row.episode]
        if strategy == wk.STRATEGY_GRID:
            position = next(c.index for c in base if (c.cell_i, c.cell_j, c.nx, c.ny) == row.cell)
        else:
            position = row.action
        own = _candidate(row, position, base[position].yaw_rad)
        cands = tuple(own if c.index == position else c for c in base)
        n_lift = _n_lift(row)
        regime = _regime(row, n_lift, constants)
        q_after = math.nan
        state, slot = states[k], slots[k]
        if qtable is not None and state in qtable and last_visit[(state, slot)] == k:
            q_after = float(qtable[state][slot])
        extras = {name: row.raw.get(name, "") for name in extra_columns}
        if strategy == wk.STRATEGY_GRID:
            extras["legacy_action"] = str(row.action)
        trials.append(
            LegacyTrial(
                line=row.line,
                episode=row.episode,
                trial=k,
                phase=row.phase,
                object_id=row.object_id,
                strategy=strategy,
                object_pose=Pose(row.position, row.quat_xyzw),
                candidates=cands,
                action=ActionRecord(
                    episode=row.episode,
                    trial=k,
                    phase=row.phase,
                    state_key=state,
                    action=position,
                    epsilon=math.nan,
                    explored=False,
                ),
                outcome=OutcomeRecord(
                    episode=row.episode,
                    trial=k,
                    action=position,
                    delta_theta_deg=row.delta_pitch_deg,
                    delta_z_m=row.delta_z_m,
                    theta_deg=abs(row.delta_pitch_deg),
                    z_m=abs(row.delta_z_m),
                    n_lift=n_lift,
                    valid=row.is_valid,
                    drop=regime == REGIME_DROP,
                    stable=row.success,
                    regime=regime,
                    reward=math.nan if row.reward is None else row.reward,
                    q_before=math.nan,
                    q_after=q_after,
                    flag="" if row.is_valid else FLAG_NOT_EXECUTED,
                ),
                extras=extras,
                raw=row.raw,
            )
        )
    return tuple(trials)


# ---------------------------------------------------------------------------------------------
# Q table


def _qtable_key(parts: Sequence[str]) -> str:
    """Our canonical state key from the legacy key columns (1, 3 or 7 of them)."""
    p = [s.strip() for s in parts]
    if len(p) == 1:
        return p[0]
    if len(p) == 3:
        return f"{p[0]}|yaw={_int_text(p[1])}|off={_int_text(p[2])}"
    if len(p) == 7:
        tail = "|".join(
            f"{n}={_int_text(v)}" for n, v in zip(("i", "j", "nx", "ny"), p[3:], strict=True)
        )
        return f"{p[0]}|yaw={_int_text(p[1])}|off={_int_text(p[2])}|{tail}"
    return "|".join(p)


def _int_text(text: str) -> str:
    try:
        value = float(text)
    except ValueError:
        return text
    return str(int(value)) if value == math.floor(value) and math.isfinite(value) else text


def parse_qtable_csv(data: bytes, *, path: Path) -> dict[str, tuple[float, ...]]:
    """State key -> (Q0..Q4) of a legacy Q-table CSV's bytes (``path`` names it in errors).

    The key is the leading column(s): one column is taken as the key text; three
    (object_id, yaw_bin, offset_bin) or seven (+ i, j, nx, ny) become our canonical key
    (:mod:`comgrasp.grasping.state_keys`). A header is optional; repeated states (the grid
    node appends row-wise updates) keep the last row.
    """
    p = path
    text = _decode(data, p)
    reader = csv.reader(io.StringIO(text, newline=""))
    table: dict[str, tuple[float, ...]] = {}
    n = NUM_GRASP_ACTIONS
    first = True
    try:
        for cells in reader:
            if not any(c.strip() for c in cells):
                continue
            line = reader.line_num
            if len(cells) < n + 1:
                msg = f"expected a state key and Q0..Q{n - 1}, got {len(cells)} column(s)"
                raise ImportDataError(msg, path=p, line=line)
            try:
                values = tuple(float(c) for c in cells[-n:])
            except ValueError:
                if first:  # a header row
                    first = False
                    continue
                bad = next(c for c in cells[-n:] if not _is_float(c))
                col = f"Q{cells[-n:].index(bad)}"
                msg = f"not a number: {bad!r}"
                raise ImportDataError(msg, path=p, line=line, column=col) from None
            first = False
            if not all(math.isfinite(v) for v in values):
                raise ImportDataError("Q values must be finite", path=p, line=line)
            table[_qtable_key(cells[:-n])] = values
    except csv.Error as err:
        raise ImportDataError(f"malformed CSV: {err}", path=p, line=reader.line_num) from None
    if not table:
        raise ImportDataError("no Q-table rows", path=p)
    return table


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------------
# Public entry points


def legacy_config(
    *,
    path: Path,
    sha256: str,
    strategy: str,
    object_ids: Sequence[str],
    qtable_path: Path | None = None,
    qtable_sha256: str | None = None,
) -> dict[str, Any]:
    """The session config of an imported log: source, input digests and assumed constants."""
    unique = sorted(set(object_ids))
    return {
        "source": SOURCE,
        "input": {"file": path.name, "sha256": sha256},
        "qtable_input": (
            None if qtable_path is None else {"file": qtable_path.name, "sha256": qtable_sha256}
        ),
        "strategy": strategy,
        "object_id": unique[0] if len(unique) == 1 else None,
        "object_ids": unique,
        "seed": 0,
        "reward": RewardConstants().to_dict(),
        "qlearning": {"alpha": 0.05, "gamma": 0.95, "q_init": 0.0, "bootstrap": "same_state"},
        "assumed": "seed constants (eq. 4.1, 4.2); units m and deg; no clouds, no TF",
    }


def parse_legacy_csv(
    data: bytes,
    *,
    path: Path,
    strategy: str | None = None,
    qtable: tuple[Path, bytes] | None = None,
) -> LegacyLog:
    """Parse and check a legacy per-episode CSV's bytes (and a Q-table CSV's, with its path).

    ``path`` names the file in errors and in the config. ``strategy`` None picks grid when
    the grid columns are present. Raises ImportDataError naming file, line and column for
    the first bad value.
    """
    p = path
    text = _decode(data, p)
    header, raw_rows = _rows(p, text)
    cols = set(header)
    if strategy is None:
        strategy = wk.STRATEGY_GRID if {"cell_i", "cell_j"} <= cols else wk.STRATEGY_MAJOR_AXIS
    if strategy not in (wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID):
        msg = f"strategy must be major-axis or grid, got {strategy!r}"
        raise ImportDataError(msg, path=p)
    required = list(BASE_COLUMNS) + (list(GRID_COLUMNS) if strategy == wk.STRATEGY_GRID else [])
    for name in required:
        if name not in cols:
            raise ImportDataError(
                f"missing required column (has {header})", path=p, line=1, column=name
            )
    known = set(BASE_COLUMNS) | set(GRID_COLUMNS) | set(OPTIONAL_COLUMNS)
    extras = tuple(c for c in header if c not in known)
    if not raw_rows:
        raise ImportDataError("no data rows", path=p)
    checked: list[_Row] = []
    for line, cells in raw_rows:
        if len(cells) != len(header):
            msg = f"{len(cells)} cells, the header has {len(header)} columns"
            raise ImportDataError(msg, path=p, line=line)
        values = dict(zip(header, cells, strict=True))
        checked.append(
            _check_row(
                _Cells(p, line, values),
                strategy=strategy,
                has_valid="is_valid" in cols,
                has_phase="phase" in cols,
                has_nlift="n_lift" in cols,
            )
        )
    table = None
    q_path, q_bytes = (None, None) if qtable is None else qtable
    if q_path is not None and q_bytes is not None:
        table = parse_qtable_csv(q_bytes, path=q_path)
    trials = _map_rows(checked, strategy, _extra_names(extras), table)
    config = legacy_config(
        path=p,
        sha256=hashlib.sha256(data).hexdigest(),
        strategy=strategy,
        object_ids=[r.object_id for r in checked],
        qtable_path=q_path,
        qtable_sha256=None if q_bytes is None else hashlib.sha256(q_bytes).hexdigest(),
    )
    return LegacyLog(
        path=p,
        sha256=config["input"]["sha256"],
        strategy=strategy,
        trials=trials,
        extra_columns=tuple(extras),
        config=config,
        qtable=table,
        qtable_path=q_path,
        qtable_bytes=q_bytes,
    )


def _extra_names(extras: Sequence[str]) -> list[str]:
    return list(extras)


def extra_column_name(name: str) -> str:
    """Name of an extra CSV column in the trials table (``legacy_<name>`` on a clash)."""
    return f"legacy_{name}" if name in _TRIAL_COLUMNS else name


def trial_row(trial: LegacyTrial, *, session: str, file: str) -> dict[str, Any]:
    """The trials-table row of one legacy trial, as the recorder's ``comgrasp.trial`` record."""
    out, act = trial.outcome, trial.action
    chosen = trial.candidates[out.action]
    return {
        "session": session,
        "episode": trial.episode,
        "trial": trial.trial,
        "object_id": trial.object_id,
        "strategy": trial.strategy,
        "phase": trial.phase,
        "action": act.action,
        "state_key": act.state_key,
        "grasp_offset": chosen.offset_m,
        "cell_i": chosen.cell_i,
        "cell_j": chosen.cell_j,
        "nx": chosen.nx,
        "ny": chosen.ny,
        "is_valid": chosen.is_valid,
        "invalid_reason": chosen.invalid_reason,
        "theta_deg": out.theta_deg,
        "z_m": out.z_m,
        "delta_theta_deg": out.delta_theta_deg,
        "delta_z_m": out.delta_z_m,
        "n_lift": out.n_lift,
        "drop": out.drop,
        "stable": out.stable,
        "reward": out.reward,
        "q_before": out.q_before,
        "q_after": out.q_after,
        "start_ns": trial.start_ns,
        "end_ns": trial.end_ns,
        "epsilon": act.epsilon,
        "explored": act.explored,
        "regime": out.regime,
        "flag": out.flag,
        "valid": out.valid,
        "status": "complete",
        "detail": "",
        "file": file,
    }


_SCHEMA: Final[dict[str, pl.DataType]] = {n: t() for n, t in trials_schema.SCHEMA.items()}


def legacy_trials_table(log: LegacyLog, *, session: str | None = None) -> pl.DataFrame:
    """The trials table of a legacy log (direct use): trial columns plus the extra columns."""
    name = session if session is not None else log.session
    rows = []
    for t in log.trials:
        row = trials_schema.build_row(trial_row(t, session=name, file=f"{log.path.name}:{t.line}"))
        for col, value in t.extras.items():
            row[extra_column_name(col)] = value
        rows.append(row)
    schema: dict[str, pl.DataType] = {}
    for col in rows[0]:
        schema[col] = _SCHEMA.get(col, pl.Float64() if _is_float_col(col) else pl.String())
    return pl.DataFrame(rows, schema=schema, orient="row")


def _is_float_col(col: str) -> bool:
    return col in {
        "grasp_offset",
        "theta_deg",
        "z_m",
        "delta_theta_deg",
        "delta_z_m",
        "reward",
        "q_before",
        "q_after",
        "epsilon",
    }


def legacy_candidates_table(log: LegacyLog, *, session: str | None = None) -> pl.DataFrame:
    """Candidates per episode as the session reader lists them (first trial of each episode)."""
    name = session if session is not None else log.session
    rows: list[dict[str, Any]] = []
    done: set[int] = set()
    for t in log.trials:
        if t.episode in done:
            continue
        done.add(t.episode)
        for c in t.candidates:
            rows.append(
                {
                    "session": name,
                    "episode": t.episode,
                    "action": c.index,
                    "cell_i": c.cell_i,
                    "cell_j": c.cell_j,
                    "is_valid": c.is_valid,
                    "invalid_reason": c.invalid_reason,
                }
            )
    return pl.DataFrame(rows)


__all__ = [
    "BASE_COLUMNS",
    "GRID_COLUMNS",
    "SOURCE",
    "TOPIC_LEGACY_ROW",
    "LegacyLog",
    "LegacyTrial",
    "extra_column_name",
    "legacy_candidates_table",
    "legacy_config",
    "legacy_trials_table",
    "parse_legacy_csv",
    "parse_qtable_csv",
    "trial_row",
]
