"""Per-action / per-cell statistics and the tie-aware best-action rule.

Seed file 000_9de0d789c8269500.txt, section 5.2: N, success rate, mean reward, mean dz, mean
dpitch; sample variance, SE = s / sqrt(N), 95% Student-t CI when N >= 3. Added here: a Wilson
interval for the success rate (a t-interval on a 0/1 variable collapses at small N) and the
set of actions whose Wilson intervals overlap the chosen one ("cannot be told apart").

Conventions: success = regime "stable"; ``dz`` = signed ``delta_z_m`` (m), hence the |.| in
the rule; ``dpitch`` = ``theta_deg`` = |dtheta| (deg). Metric means skip NaN (a drop has no
dz); N counts every trial of the key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import polars as pl
from scipy import stats as sps

from comgrasp.dataset.reward import REGIME_STABLE, REGIMES, compute_rewards
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.trialset import has_outcome
from comgrasp.errors import DamagedTrial, ReplayError

Key = int | tuple[int, int]
By = Literal["action", "cell"]


@dataclass(frozen=True, slots=True)
class MetricSummary:
    """Mean, sample variance, SE and Student-t CI of one metric (NaN values skipped)."""

    n: int
    mean: float | None
    var: float | None
    se: float | None
    ci95: tuple[float, float] | None

    def __post_init__(self) -> None:
        if self.n < 0:
            msg = f"n must be non-negative, got {self.n}"
            raise ValueError(msg)


def mean_ci(values: npt.ArrayLike, *, level: float = 0.95, min_n: int = 3) -> MetricSummary:
    """Mean, variance (ddof 1), SE and t-interval; the CI is None below ``min_n`` values."""
    if not (0.0 < level < 1.0):
        msg = f"level must lie in (0, 1), got {level}"
        raise ValueError(msg)
    x = np.asarray(values, dtype=np.float64).ravel()
    x = x[~np.isnan(x)]
    n = int(x.size)
    if n == 0:
        return MetricSummary(0, None, None, None, None)
    mean = float(x.mean())
    if n == 1:
        return MetricSummary(1, mean, None, None, None)
    var = float(x.var(ddof=1))
    se = math.sqrt(var / n)
    ci: tuple[float, float] | None = None
    if n >= min_n:
        t = float(sps.t.ppf(0.5 + level / 2.0, n - 1))
        ci = (mean - t * se, mean + t * se)
    return MetricSummary(n, mean, var, se, ci)


def wilson_interval(successes: int, n: int, *, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (well behaved at 0%, 100% and small N).

    At 0 successes the lower end is exactly 0 and at n successes the upper end exactly 1 (the
    formula's centre - half cancels there only up to rounding, e.g. 5.6e-17)."""
    if n <= 0 or not (0 <= successes <= n):
        msg = f"need 0 <= successes <= n and n > 0, got successes={successes}, n={n}"
        raise ValueError(msg)
    z = float(sps.norm.ppf(0.5 + level / 2.0))
    p = successes / n
    z2n = z * z / n
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n)) / (1.0 + z2n)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


@dataclass(frozen=True, slots=True)
class GroupStats:
    """Statistics of one action (major-axis) or cell (grid)."""

    key: Key
    n: int
    valid: bool
    invalid_reason: str
    successes: int
    success_rate: float | None
    success_wilson95: tuple[float, float] | None
    reward: MetricSummary
    dz: MetricSummary
    dpitch: MetricSummary

    def to_json(self) -> dict[str, Any]:
        """The row of ``comgrasp summary --json``."""
        key: Any = list(self.key) if isinstance(self.key, tuple) else self.key
        return {
            "key": key,
            "n": self.n,
            "valid": self.valid,
            "invalid_reason": self.invalid_reason,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "success_wilson95": _pair(self.success_wilson95),
            "reward_mean": self.reward.mean,
            "reward_var": self.reward.var,
            "reward_se": self.reward.se,
            "reward_ci95": _pair(self.reward.ci95),
            "dz_mean": self.dz.mean,
            "dz_se": self.dz.se,
            "dz_ci95": _pair(self.dz.ci95),
            "dpitch_mean": self.dpitch.mean,
            "dpitch_se": self.dpitch.se,
            "dpitch_ci95": _pair(self.dpitch.ci95),
        }


def _pair(p: tuple[float, float] | None) -> list[float] | None:
    return None if p is None else [p[0], p[1]]


@dataclass(frozen=True, slots=True)
class Summary:
    """Rows per key, the chosen a* and the keys that cannot be told apart from it.

    ``missing``: trials left out because their file is missing or damaged (empty unless
    the caller allowed it); the statistics are of the other trials.
    """

    by: By
    phase: str | None
    rows: tuple[GroupStats, ...]
    best: Key | None
    indistinguishable: tuple[Key, ...]
    missing: tuple[DamagedTrial, ...] = ()

    def __repr__(self) -> str:
        """One line: grouping, phase, keys, trials, a* and its ties (no arrays)."""

        def text(key: Key | None) -> str:
            return "none" if key is None else str(key)

        ties = ", ".join(text(k) for k in self.indistinguishable) or "none"
        lost = f"; {len(self.missing)} trial(s) missing (damaged files)" if self.missing else ""
        return (
            f"<Summary by {self.by} ({self.phase or 'every phase'}): {len(self.rows)} "
            f"{self.by}s, {sum(r.n for r in self.rows)} trials, a* = {text(self.best)}, "
            f"cannot be told apart from a*: {ties}{lost}>"
        )

    def to_json(self) -> dict[str, Any]:
        """The object ``comgrasp summary --json`` prints."""

        def k(key: Key | None) -> Any:
            return list(key) if isinstance(key, tuple) else key

        return {
            "by": self.by,
            "phase": self.phase,
            "best": k(self.best),
            "indistinguishable": [k(x) for x in self.indistinguishable],
            "rows": [r.to_json() for r in self.rows],
            "missing_trials": [m.to_json() for m in self.missing],
        }

    def to_polars(self) -> pl.DataFrame:
        """One row per key, units in the column names (dz in mm, pitch in deg): the table a
        notebook shows. ``best`` / ``indistinguishable`` mark a* and its ties; a value not
        measured is null."""
        key_cols: dict[str, list[Any]]
        if self.by == "cell":
            key_cols = {
                "cell_i": [r.key[0] if isinstance(r.key, tuple) else None for r in self.rows],
                "cell_j": [r.key[1] if isinstance(r.key, tuple) else None for r in self.rows],
            }
        else:
            key_cols = {"action": [r.key for r in self.rows]}

        def pick(values: list[Any]) -> list[Any]:
            return [
                None if v is None or (isinstance(v, float) and math.isnan(v)) else v for v in values
            ]

        def scaled(m: list[MetricSummary], attr: str, scale: float) -> list[Any]:
            return pick([None if getattr(x, attr) is None else scale * getattr(x, attr) for x in m])

        def ends(pairs: list[tuple[float, float] | None], i: int, scale: float = 1.0) -> list[Any]:
            return pick([None if p is None else scale * p[i] for p in pairs])

        rows = self.rows
        ties = set(self.indistinguishable)
        data: dict[str, list[Any]] = {
            **key_cols,
            "n": [r.n for r in rows],
            "valid": [r.valid for r in rows],
            "invalid_reason": [r.invalid_reason for r in rows],
            "successes": [r.successes for r in rows],
            "success_rate": pick([r.success_rate for r in rows]),
            "success_wilson95_lo": ends([r.success_wilson95 for r in rows], 0),
            "success_wilson95_hi": ends([r.success_wilson95 for r in rows], 1),
            "reward_mean": scaled([r.reward for r in rows], "mean", 1.0),
            "reward_se": scaled([r.reward for r in rows], "se", 1.0),
            "reward_ci95_lo": ends([r.reward.ci95 for r in rows], 0),
            "reward_ci95_hi": ends([r.reward.ci95 for r in rows], 1),
            "dz_mean_mm": scaled([r.dz for r in rows], "mean", 1000.0),
            "dz_se_mm": scaled([r.dz for r in rows], "se", 1000.0),
            "dpitch_mean_deg": scaled([r.dpitch for r in rows], "mean", 1.0),
            "dpitch_se_deg": scaled([r.dpitch for r in rows], "se", 1.0),
            "best": [r.key == self.best for r in rows],
            "indistinguishable": [r.key in ties for r in rows],
        }
        types: dict[str, Any] = {"valid": pl.Boolean, "invalid_reason": pl.String}
        types.update(dict.fromkeys(("best", "indistinguishable"), pl.Boolean))
        types.update(dict.fromkeys((*key_cols, "n", "successes"), pl.Int64))
        schema = {c: types.get(c, pl.Float64) for c in data}
        return pl.DataFrame(data, schema=schema)

    def to_pandas(self) -> Any:
        """:meth:`to_polars` as a pandas DataFrame (needs pandas and pyarrow)."""
        return self.to_polars().to_pandas()


def _neg_inf_if_none(x: float | None) -> float:
    return -math.inf if x is None or math.isnan(x) else x


def selection_key(row: GroupStats) -> tuple[float, float, float, float]:
    """Lexicographic key of the rule: (success rate, mean R, -|mean dz|, -mean dpitch)."""
    dz = row.dz.mean
    dp = row.dpitch.mean
    return (
        _neg_inf_if_none(row.success_rate),
        _neg_inf_if_none(row.reward.mean),
        -math.inf if dz is None or math.isnan(dz) else -abs(dz),
        -math.inf if dp is None or math.isnan(dp) else -dp,
    )


def select_best(rows: Sequence[GroupStats]) -> Key | None:
    """a* = argmax of :func:`selection_key` over valid, executed keys; full ties -> lowest key."""
    best: GroupStats | None = None
    for row in sorted((r for r in rows if r.valid and r.n > 0), key=lambda r: _sort_key(r.key)):
        if best is None or selection_key(row) > selection_key(best):
            best = row
    return None if best is None else best.key


def indistinguishable_from(rows: Sequence[GroupStats], best: Key | None) -> tuple[Key, ...]:
    """Valid executed keys other than ``best`` whose Wilson intervals overlap best's."""
    if best is None:
        return ()
    by_key = {r.key: r for r in rows}
    ref = by_key[best].success_wilson95
    if ref is None:
        return ()
    out: list[Key] = []
    for r in sorted(rows, key=lambda r: _sort_key(r.key)):
        if r.key == best or not r.valid or r.success_wilson95 is None:
            continue
        lo, hi = r.success_wilson95
        if lo <= ref[1] and ref[0] <= hi:
            out.append(r.key)
    return tuple(out)


def _sort_key(key: Key) -> tuple[int, int]:
    return key if isinstance(key, tuple) else (key, 0)


def _recomputed(
    trials: pl.DataFrame, configs: Mapping[str, Mapping[str, Any]] | None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """(reward, regime code) of every row under its session's constants (``configs``: the
    TrialSet's, one reading rule; a session without one, or no configs: the seed's)."""
    rewards = np.full(trials.height, np.nan)
    codes = np.zeros(trials.height, dtype=np.int64)
    if "session" in trials.columns:
        sessions = trials.get_column("session")
    else:
        sessions = pl.Series("session", [None] * trials.height, dtype=pl.String)
    for name in sessions.unique(maintain_order=True).to_list():
        same = sessions.is_null() if name is None else sessions == name
        rows = np.flatnonzero(same.fill_null(False).to_numpy())
        part = trials[rows]
        config = SessionConfig.from_mapping(
            (configs or {}).get(str(name)), source=f"session {name}"
        )
        r, c = compute_rewards(
            _float_col(part, "theta_deg"),
            _float_col(part, "z_m"),
            n_lift=_float_col(part, "n_lift"),
            is_valid=part.get_column("is_valid").to_numpy(),
            constants=config.reward,
            min_lift_points=config.min_lift_points,
        )
        rewards[rows], codes[rows] = r, c
    return rewards, codes


def success_flags(
    trials: pl.DataFrame, configs: Mapping[str, Mapping[str, Any]] | None = None
) -> npt.NDArray[np.bool_]:
    """Success of each trial: regime == "stable"; recomputed under the session's constants
    (:func:`_recomputed`) where the regime is absent."""
    regime = trials.get_column("regime") if "regime" in trials.columns else None
    if regime is not None and regime.null_count() == 0:
        return np.asarray((regime == REGIME_STABLE).to_numpy(), dtype=bool)
    _, codes = _recomputed(trials, configs)
    computed = np.array([REGIMES[int(c)] for c in codes], dtype=object)
    if regime is not None:
        logged = np.array(regime.to_list(), dtype=object)
        computed = np.where(regime.is_null().to_numpy(), computed, logged)
    return np.asarray(computed == REGIME_STABLE, dtype=bool)


def _float_col(df: pl.DataFrame, name: str) -> npt.NDArray[np.float64]:
    if name not in df.columns:
        return np.full(df.height, np.nan)
    return np.asarray(df.get_column(name).cast(pl.Float64).fill_null(np.nan).to_numpy(), float)


def rewards_of(
    trials: pl.DataFrame, configs: Mapping[str, Mapping[str, Any]] | None = None
) -> npt.NDArray[np.float64]:
    """Logged rewards; rows without one are recomputed under the session's constants."""
    logged = _float_col(trials, "reward")
    if not np.isnan(logged).any():
        return logged
    recomputed, _ = _recomputed(trials, configs)
    return np.where(np.isnan(logged), recomputed, logged)


def executed(trials: pl.DataFrame, phase: str | None) -> pl.DataFrame:
    """Trials that count: executed (``has_outcome``), and of ``phase`` (None = every phase)."""
    out = trials.filter(has_outcome())
    if phase is not None:
        out = out.filter(pl.col("phase") == phase)
    return out


def _keys(df: pl.DataFrame, by: By, *, what: str) -> list[Key]:
    if by == "action":
        return [int(a) for a in df.get_column("action").to_list()]
    for col in ("cell_i", "cell_j"):
        if col not in df.columns or df.get_column(col).null_count():
            msg = f"{what}: grouping by cell needs {col} on every row (is this a grid session?)"
            raise ReplayError(msg)
    return [(int(i), int(j)) for i, j in zip(df["cell_i"], df["cell_j"], strict=True)]


def summarize_table(
    trials: pl.DataFrame,
    *,
    by: By = "action",
    phase: str | None = "train",
    candidates: pl.DataFrame | None = None,
    level: float = 0.95,
    configs: Mapping[str, Mapping[str, Any]] | None = None,
) -> Summary:
    """Statistics per action or cell of one phase, a* and the keys indistinguishable from it.

    ``configs`` (a TrialSet's): the constants under which a row without a logged outcome is
    recomputed (else the seed's).

    ``candidates`` (columns action or cell_i/cell_j, is_valid, invalid_reason) adds keys that
    were never executed, shown as invalid with N = 0, and marks a key valid only if some
    candidate of it was valid (else from the trials' ``is_valid``).
    """
    if by not in ("action", "cell"):
        msg = f"by must be 'action' or 'cell', got {by!r}"
        raise ValueError(msg)
    df = executed(trials, phase)
    keys = _keys(df, by, what="trials table")
    success = success_flags(df, configs) if df.height else np.zeros(0, bool)
    reward = rewards_of(df, configs) if df.height else np.zeros(0)
    dz = _float_col(df, "delta_z_m")
    dpitch = _float_col(df, "theta_deg")
    trial_valid = df.get_column("is_valid").to_numpy() if df.height else np.zeros(0, bool)
    reasons_col = df.get_column("invalid_reason").to_list() if df.height else []

    valid_by_key: dict[Key, bool] = {}
    reason_by_key: dict[Key, str] = {}
    for k, v, why in zip(keys, trial_valid, reasons_col, strict=True):
        valid_by_key[k] = valid_by_key.get(k, False) or bool(v)
        if why and k not in reason_by_key:
            reason_by_key[k] = str(why)
    if candidates is not None and candidates.height:
        cand_keys = _keys(candidates, by, what="candidates table")
        cand_valid: dict[Key, bool] = {}
        for k, v, why in zip(
            cand_keys,
            candidates.get_column("is_valid").to_list(),
            candidates.get_column("invalid_reason").to_list()
            if "invalid_reason" in candidates.columns
            else [""] * candidates.height,
            strict=True,
        ):
            cand_valid[k] = cand_valid.get(k, False) or bool(v)
            if why and k not in reason_by_key:
                reason_by_key[k] = str(why)
        for k, v in cand_valid.items():
            valid_by_key[k] = valid_by_key.get(k, False) or v

    key_arr = np.array([_sort_key(k) for k in keys], dtype=np.int64).reshape(-1, 2)
    rows: list[GroupStats] = []
    for k in sorted(valid_by_key, key=_sort_key):
        mask = np.all(key_arr == np.array(_sort_key(k)), axis=1) if keys else np.zeros(0, bool)
        n = int(mask.sum())
        s = int(success[mask].sum()) if n else 0
        valid = valid_by_key[k]
        rows.append(
            GroupStats(
                key=k,
                n=n,
                valid=valid,
                invalid_reason="" if valid else reason_by_key.get(k, "invalid"),
                successes=s,
                success_rate=s / n if n else None,
                success_wilson95=wilson_interval(s, n, level=level) if n else None,
                reward=mean_ci(reward[mask], level=level),
                dz=mean_ci(dz[mask], level=level),
                dpitch=mean_ci(dpitch[mask], level=level),
            )
        )
    best = select_best(rows)
    return Summary(by, phase, tuple(rows), best, indistinguishable_from(rows, best))


__all__ = [
    "GroupStats",
    "Key",
    "MetricSummary",
    "Summary",
    "executed",
    "indistinguishable_from",
    "mean_ci",
    "rewards_of",
    "select_best",
    "selection_key",
    "success_flags",
    "summarize_table",
    "wilson_interval",
]
