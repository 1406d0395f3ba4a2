"""Learning replay over trial tables and the reward-shaping / learning-rate ablation.

The replay is off-policy: the logged action sequence is fixed, only rewards (other reward
constants) and Q values (other alpha, gamma) change. :func:`replay_table` runs the scalar
:class:`~comgrasp.analysis.learning.qlearning.QTable` path (the one the online loop uses);
:func:`sweep_sequence` runs every configuration at once as numpy vectors over configurations
with the same operations in the same order, so the baseline's Q values match bit for bit.

a*: major-axis = argmax over valid actions of the final Q of the session's first state;
grid = argmax over cells of the slot-0 Q of each cell's state; ties -> lowest index.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import polars as pl

from comgrasp.analysis.learning.qlearning import (
    ReplayResult,
    replay,
)
from comgrasp.analysis.learning.sweep_grammar import parse_sweep, parse_values
from comgrasp.analysis.statistics.stats import Key
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward import (
    classify_arrays,
    compute_rewards,
    reward_arrays,
)
from comgrasp.dataset.reward_constants import (
    RewardConstants,
    field_names,
)
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.trialset import TrialSet, has_outcome
from comgrasp.errors import ReplayError
from comgrasp.grasping.state_keys import GRID_ACTION_SLOT
from comgrasp.progress_types import DoneTotalProgress

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SessionSequence:
    """One session's replayable trial sequence, as arrays (what a Dask worker receives).

    ``choices``: the keys a* is chosen among (valid actions, or cells), with ``choice_state``
    / ``choice_slot`` the Q entry that ranks each.
    """

    session: str
    strategy: str
    states: tuple[str, ...]
    state_index: npt.NDArray[np.int64]
    slots: npt.NDArray[np.int64]
    theta_deg: FloatArray
    z_m: FloatArray
    n_lift: FloatArray
    is_valid: npt.NDArray[np.bool_]
    logged_reward: FloatArray
    trials: npt.NDArray[np.int64]
    choices: tuple[Key, ...]
    choice_state: npt.NDArray[np.int64]
    choice_slot: npt.NDArray[np.int64]

    def __post_init__(self) -> None:
        n = self.slots.shape[0]
        for f in ("state_index", "theta_deg", "z_m", "n_lift", "is_valid", "logged_reward"):
            if getattr(self, f).shape != (n,):
                msg = f"{self.session}: {f} has shape {getattr(self, f).shape}, expected ({n},)"
                raise ValueError(msg)
        if len(self.choices) != self.choice_state.shape[0]:
            msg = f"{self.session}: choices and choice_state differ in length"
            raise ValueError(msg)


def _float(df: pl.DataFrame, name: str) -> FloatArray:
    if name not in df.columns:
        return np.full(df.height, np.nan)
    return np.asarray(df.get_column(name).cast(pl.Float64).fill_null(np.nan).to_numpy(), float)


def _learned(df: pl.DataFrame) -> pl.DataFrame:
    """Trials that took part in learning, in order: every trial with an outcome, except the
    invalid rows of a major-axis log. The seed applies R_invalid in the grid pipeline only
    (4.3); the major-axis node filters invalid actions out before execution, so such a row
    (an imported log's) neither earns a reward nor updates Q."""
    grid = (pl.col("strategy") == "grid").fill_null(False)
    return df.filter(has_outcome() & (pl.col("is_valid").fill_null(True) | grid)).sort(
        "trial", maintain_order=True
    )


def sequence_from_trials(
    trials: pl.DataFrame, *, candidates: pl.DataFrame | None = None
) -> SessionSequence:
    """Arrays of one session's trials (all rows must belong to one session)."""
    sessions = trials.get_column("session").unique().to_list()
    if len(sessions) != 1:
        msg = f"sequence_from_trials needs one session, got {sessions}"
        raise ReplayError(msg)
    session = str(sessions[0])
    df = _learned(trials)
    if df.height == 0:
        msg = f"session {session}: no completed trial to replay"
        raise ReplayError(msg)
    strategies = set(df.get_column("strategy").to_list())
    strategy = "grid" if "grid" in strategies else "major-axis"
    state_list = df.get_column("state_key").to_list()
    states = tuple(dict.fromkeys(state_list))
    index = {s: i for i, s in enumerate(states)}
    state_index = np.array([index[s] for s in state_list], dtype=np.int64)
    is_valid = np.asarray(df.get_column("is_valid").to_numpy(), dtype=bool)
    if strategy == "grid":
        for col in ("cell_i", "cell_j"):
            if df.get_column(col).null_count():
                msg = f"session {session}: grid trials need {col} on every row"
                raise ReplayError(msg)
        slots = np.full(df.height, GRID_ACTION_SLOT, dtype=np.int64)
        cell_of_state: dict[tuple[int, int], int] = {}
        for s, i, j in zip(state_index, df["cell_i"], df["cell_j"], strict=True):
            cell_of_state.setdefault((int(i), int(j)), int(s))
        cells = sorted(cell_of_state)
        choices: tuple[Key, ...] = tuple(cells)
        choice_state = np.array([cell_of_state[c] for c in cells], dtype=np.int64)
        choice_slot = np.full(len(cells), GRID_ACTION_SLOT, dtype=np.int64)
    else:
        slots = np.asarray(df.get_column("action").to_numpy(), dtype=np.int64)
        first_state = states[0]
        first = df.filter(pl.col("state_key") == first_state)
        valid_actions = set(first.filter(pl.col("is_valid"))["action"].to_list())
        if candidates is not None and candidates.height:
            cands = candidates
            if "session" in cands.columns:
                cands = cands.filter(pl.col("session") == session)
            if "episode" in cands.columns and cands.height:
                cands = cands.filter(pl.col("episode") == int(first["episode"][0]))
            valid_actions |= set(cands.filter(pl.col("is_valid"))["action"].to_list())
        acts = sorted(int(a) for a in valid_actions)
        choices = tuple(acts)
        choice_state = np.zeros(len(acts), dtype=np.int64)
        choice_slot = np.array(acts, dtype=np.int64)
    return SessionSequence(
        session=session,
        strategy=strategy,
        states=states,
        state_index=state_index,
        slots=slots,
        theta_deg=_float(df, "theta_deg"),
        z_m=_float(df, "z_m"),
        n_lift=_float(df, "n_lift"),
        is_valid=is_valid,
        logged_reward=_float(df, "reward"),
        trials=np.asarray(df.get_column("trial").to_numpy(), dtype=np.int64),
        choices=choices,
        choice_state=choice_state,
        choice_slot=choice_slot,
    )


def sequences_from_trials(
    trials: pl.DataFrame, *, candidates: pl.DataFrame | None = None
) -> list[SessionSequence]:
    """One :class:`SessionSequence` per session, in the table's session order."""
    names = trials.get_column("session").unique(maintain_order=True).to_list()
    return [
        sequence_from_trials(trials.filter(pl.col("session") == n), candidates=candidates)
        for n in names
    ]


def sequence_rewards(
    seq: SessionSequence,
    constants: RewardConstants | None,
    *,
    min_lift_points: int,
) -> FloatArray:
    """Rewards of the sequence: logged ones when ``constants`` is None (a trial without one
    recomputed under the seed's constants), else recomputed."""
    missing = np.isnan(seq.logged_reward)
    if constants is None and not missing.any():
        return seq.logged_reward
    rewards, _ = compute_rewards(
        seq.theta_deg,
        seq.z_m,
        n_lift=seq.n_lift,
        is_valid=seq.is_valid,
        constants=constants,
        min_lift_points=min_lift_points,
    )
    return rewards if constants is not None else np.where(missing, rewards, seq.logged_reward)


@dataclass(frozen=True)
class LearningReplay:
    """Scalar replay of one session: Q history, final table, a* and its Q."""

    sequence: SessionSequence
    result: ReplayResult
    best: Key | None
    best_q: float | None


def choice_values(seq: SessionSequence, result: ReplayResult) -> FloatArray:
    """Final Q of each of the sequence's choices (the values a* is the argmax of)."""
    return np.array(
        [
            result.table.q(seq.states[int(s)], int(a))
            for s, a in zip(seq.choice_state, seq.choice_slot, strict=True)
        ],
        dtype=np.float64,
    )


def replay_sequence(
    seq: SessionSequence,
    *,
    params: QLearningParams | None = None,
    constants: RewardConstants | None = None,
    min_lift_points: int,
) -> LearningReplay:
    """Scalar replay of one sequence through a fresh QTable."""
    rewards = sequence_rewards(seq, constants, min_lift_points=min_lift_points)
    states = [seq.states[int(i)] for i in seq.state_index]
    result = replay(states, seq.slots, rewards, params=params)
    values = choice_values(seq, result)
    if values.size == 0:
        return LearningReplay(seq, result, None, None)
    k = int(np.argmax(values))  # first maximum = lowest index
    return LearningReplay(seq, result, seq.choices[k], float(values[k]))


def replay_table(
    trials: pl.DataFrame,
    *,
    params: QLearningParams | None = None,
    constants: RewardConstants | None = None,
    candidates: pl.DataFrame | None = None,
    min_lift_points: int,
) -> list[LearningReplay]:
    """Replay every session of a trials table (each from a fresh table, in recorded order)."""
    return [
        replay_sequence(s, params=params, constants=constants, min_lift_points=min_lift_points)
        for s in sequences_from_trials(trials, candidates=candidates)
    ]


# ---------------------------------------------------------------------------- the sweep --


@dataclass(frozen=True)
class AblationGrid:
    """Values to sweep: the Cartesian product of alpha, gamma and reward constants."""

    alpha: tuple[float, ...] = (0.05,)
    gamma: tuple[float, ...] = (0.95,)
    reward: Mapping[str, tuple[float, ...]] | None = None

    @classmethod
    def parse(
        cls,
        *,
        alpha: str | Sequence[float] | None = None,
        gamma: str | Sequence[float] | None = None,
        reward: Sequence[str] | None = None,
    ) -> AblationGrid:
        """A grid from the strings of ``comgrasp ablate``: ``alpha="0.01,0.05"``,
        ``reward=["r_drop=-500,-1000"]`` (numbers are taken as they are); ValueError names
        the bad item. Unset values keep the defaults."""

        def values(v: str | Sequence[float] | None, what: str, default: tuple[float, ...]) -> Any:
            if v is None:
                return default
            if isinstance(v, str):
                return tuple(parse_values(v, what))
            return tuple(float(x) for x in v)

        if isinstance(reward, str):
            reward = [reward]
        sweep = {k: tuple(v) for k, v in parse_sweep(reward, "--reward").items()}
        return cls(
            alpha=values(alpha, "--alpha", cls.alpha),
            gamma=values(gamma, "--gamma", cls.gamma),
            reward=sweep or None,
        )

    def __post_init__(self) -> None:
        if not self.alpha or not self.gamma:
            raise ValueError("alpha and gamma need at least one value each")
        for a in self.alpha:
            QLearningParams(alpha=a)
        for g in self.gamma:
            QLearningParams(gamma=g)
        unknown = sorted(set(self.reward or {}) - set(field_names()))
        if unknown:
            msg = f"unknown reward constant(s) {unknown}; known: {list(field_names())}"
            raise ValueError(msg)
        for name, values in (self.reward or {}).items():
            if not values:
                msg = f"reward constant {name} needs at least one value"
                raise ValueError(msg)

    @property
    def size(self) -> int:
        """Number of configurations."""
        n = len(self.alpha) * len(self.gamma)
        for values in (self.reward or {}).values():
            n *= len(values)
        return n

    def configurations(self, base: RewardConstants | None = None) -> dict[str, FloatArray]:
        """Arrays (C,) of alpha, gamma and every reward constant, one entry per configuration.

        Every combination is checked as a RewardConstants (ValueError names the bad one).
        """
        base = base if base is not None else RewardConstants()
        names = list((self.reward or {}).keys())
        axes: list[Sequence[float]] = [self.alpha, self.gamma, *[self.reward[n] for n in names]]  # type: ignore[index]
        combos = np.array(list(itertools.product(*axes)), dtype=np.float64).reshape(-1, len(axes))
        out: dict[str, FloatArray] = {"alpha": combos[:, 0].copy(), "gamma": combos[:, 1].copy()}
        for f in fields(RewardConstants):
            if f.name in names:
                out[f.name] = combos[:, 2 + names.index(f.name)].copy()
            else:
                out[f.name] = np.full(combos.shape[0], getattr(base, f.name))
        if names:
            uniq = np.unique(np.stack([out[n] for n in names], axis=1), axis=0)
            for row in uniq:
                base.with_values(**{n: float(v) for n, v in zip(names, row, strict=True)})
        return out


def _unique_rewards(
    seq: SessionSequence, configs: Mapping[str, FloatArray], n_cfg: int, min_lift_points: int
) -> tuple[FloatArray, npt.NDArray[np.intp] | None]:
    """Rewards (T, U) of the U distinct reward-constant combinations, and each config's column.

    alpha and gamma do not change rewards, so a sweep over them shares one reward column.
    The second item is None when every configuration has its own column in order.
    """
    names = field_names()
    columns = [np.asarray(configs[n], dtype=np.float64).ravel() for n in names]
    # row-unique via per-column codes combined in mixed radix (much faster than axis=0)
    key: npt.NDArray[np.int64] = np.zeros(n_cfg, dtype=np.int64)
    for c in columns:
        values, col_codes = np.unique(c, return_inverse=True)
        if values.shape[0] > 1:
            combined = key * values.shape[0] + col_codes.ravel().astype(np.int64)
            key = np.unique(combined, return_inverse=True)[1].ravel().astype(np.int64)  # < n_cfg
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    col = {n: columns[k][first][None, :] for k, n in enumerate(names)}
    n_unique = first.shape[0]
    theta, z = seq.theta_deg[:, None], seq.z_m[:, None]
    n_lift, valid = seq.n_lift[:, None], seq.is_valid[:, None]
    codes = classify_arrays(theta, z, n_lift, valid, col, min_lift_points=min_lift_points)
    rewards = reward_arrays(theta, z, codes, col)
    rewards = np.ascontiguousarray(np.broadcast_to(rewards, (seq.slots.shape[0], n_unique)))
    inverse = np.asarray(inverse, dtype=np.intp).ravel()
    if n_unique == n_cfg and np.array_equal(inverse, np.arange(n_cfg)):
        return rewards, None
    return rewards, inverse


def sweep_sequence(
    seq: SessionSequence,
    configs: Mapping[str, FloatArray],
    *,
    q_init: float = 0.0,
    bootstrap: str = "same_state",
    n_actions: int = 5,
    min_lift_points: int,
) -> FloatArray:
    """Final Q of every configuration at once: array (S, A, C) over states, slots, configs.

    The loop runs over trials only; each step updates a (C,) vector with the scalar path's
    operations in the same order ((1 - alpha) * q + alpha * (r + gamma * max_next); IEEE
    addition and multiplication commute exactly), so configuration c equals the scalar
    replay of c bit for bit.
    """
    alpha = np.asarray(configs["alpha"], dtype=np.float64)
    gamma = np.asarray(configs["gamma"], dtype=np.float64)
    n_cfg = alpha.shape[0]
    if seq.slots.size and (seq.slots.min() < 0 or seq.slots.max() >= n_actions):
        msg = f"session {seq.session}: action slot outside 0..{n_actions - 1}"
        raise ReplayError(msg)
    rewards, inverse = _unique_rewards(seq, configs, n_cfg, min_lift_points)
    q = np.full((len(seq.states), n_actions, n_cfg), float(q_init))
    one_minus_alpha = 1.0 - alpha
    terminal = bootstrap == "terminal"
    target = np.zeros(n_cfg)
    kept = np.empty(n_cfg)
    r_t = np.empty(n_cfg)
    state_index = seq.state_index.tolist()
    slots = seq.slots.tolist()
    for t in range(len(slots)):
        row = q[state_index[t]]
        cell = row[slots[t]]
        if inverse is None:
            r_t[:] = rewards[t]
        else:
            rewards[t].take(inverse, out=r_t)
        if terminal:
            target.fill(0.0)
        else:
            row.max(axis=0, out=target)
        np.multiply(gamma, target, out=target)  # gamma * max_next
        np.add(r_t, target, out=target)  # r + gamma * max_next
        np.multiply(alpha, target, out=target)  # alpha * (...)
        np.multiply(one_minus_alpha, cell, out=kept)  # (1 - alpha) * q
        np.add(kept, target, out=cell)
    return q


def kendall_tau_b(x: FloatArray, y: FloatArray) -> FloatArray:
    """Kendall's tau-b of each row of ``x`` (C, K) against ``y`` (K,); NaN when undefined.

    Same value as ``scipy.stats.kendalltau`` (variant b), vectorized over rows.
    """
    k = y.shape[0]
    if k < 2:
        return np.full(x.shape[0], np.nan)
    i, j = np.triu_indices(k, 1)
    sx = np.sign(x[:, i] - x[:, j])
    sy = np.sign(y[i] - y[j])
    num = (sx * sy[None, :]).sum(axis=1)
    n0 = i.shape[0]
    tx = n0 - np.count_nonzero(sx, axis=1)
    ty = n0 - np.count_nonzero(sy)
    den = np.sqrt((n0 - tx) * float(n0 - ty))
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return np.clip(tau, -1.0, 1.0)


def _key_columns(strategy: str, keys: Sequence[Key | None], prefix: str) -> dict[str, list[Any]]:
    if strategy == "grid":
        return {
            f"{prefix}_cell_i": [None if k is None else k[0] for k in keys],  # type: ignore[index]
            f"{prefix}_cell_j": [None if k is None else k[1] for k in keys],  # type: ignore[index]
        }
    return {f"{prefix}_action": list(keys)}


def ablate_sequence(
    seq: SessionSequence,
    grid: AblationGrid,
    *,
    params: QLearningParams | None = None,
    base_constants: RewardConstants | None = None,
    min_lift_points: int,
    chunk_size: int | None = None,
    progress: DoneTotalProgress | None = None,
    baseline: SessionSequence | None = None,
    baseline_min_lift_points: int | None = None,
    logged: SessionSequence | None = None,
) -> pl.DataFrame:
    """Every configuration of ``grid`` on one session: a*, its Q, change and tau vs baseline.

    The baseline is ``params`` with ``base_constants`` (the session's logged constants),
    replayed as an extra column of the same vectorized pass and compared with all others;
    with ``baseline`` (the recorded sequence, when ``seq`` was re-measured under other
    stability parameters) it is replayed on that sequence instead.

    Both baselines are also reported under their own names, whatever the route: ``logged_*``
    (the learning on the recorded metrics: ``baseline``, else ``logged``, the online values a
    replayed table carries, else ``seq`` itself) and ``replayed_*`` (the learning replayed
    on ``seq`` with the recorded parameters), each with ``differs_from_*`` and
    ``kendall_tau_*``.
    """
    params = params if params is not None else QLearningParams()
    base = base_constants if base_constants is not None else RewardConstants()
    configs = grid.configurations(base)
    n_cfg = configs["alpha"].shape[0]
    if chunk_size is None:  # bound the (trials x configurations) reward block to ~128 MB
        chunk_size = max(1024, 2**24 // max(1, seq.slots.shape[0]))
    base_cfg = {"alpha": np.array([params.alpha]), "gamma": np.array([params.gamma])}
    base_cfg.update({n: np.array([getattr(base, n)]) for n in field_names()})
    kw: dict[str, Any] = {
        "q_init": params.q_init,
        "bootstrap": params.bootstrap,
        "n_actions": params.n_actions,
        "min_lift_points": min_lift_points,
    }
    values = np.empty((n_cfg, len(seq.choices)))
    base_vals = np.empty(len(seq.choices))
    if baseline is not None:
        if baseline.choices != seq.choices:
            msg = f"session {seq.session}: re-measured trials choose among other keys"
            raise ReplayError(msg)
        base_kw = dict(kw)
        if baseline_min_lift_points is not None:
            base_kw["min_lift_points"] = baseline_min_lift_points
        q0 = sweep_sequence(baseline, base_cfg, **base_kw)
        base_vals = q0[baseline.choice_state, baseline.choice_slot, 0].copy()
    for start in range(0, n_cfg, chunk_size):
        stop = min(n_cfg, start + chunk_size)
        # the baseline rides along as column 0 of the first chunk
        lead = 1 if start == 0 and baseline is None else 0
        part = {
            k: np.concatenate([base_cfg[k], v[start:stop]]) if lead else v[start:stop]
            for k, v in configs.items()
        }
        q = sweep_sequence(seq, part, **kw)
        chosen = q[seq.choice_state, seq.choice_slot, :].T
        if lead:
            base_vals = chosen[0].copy()
        values[start:stop] = chosen[lead:]
        if progress is not None:
            progress(stop, n_cfg)
    replayed_vals = base_vals
    if baseline is not None:  # the recorded parameters on the re-measured sequence
        mlp = baseline_min_lift_points if baseline_min_lift_points is not None else min_lift_points
        q1 = sweep_sequence(seq, base_cfg, **{**kw, "min_lift_points": mlp})
        replayed_vals = q1[seq.choice_state, seq.choice_slot, 0].copy()
    logged_vals = base_vals
    if baseline is None and logged is not None:
        if logged.choices != seq.choices:
            msg = f"session {seq.session}: the logged trials choose among other keys"
            raise ReplayError(msg)
        q2 = sweep_sequence(logged, base_cfg, **kw)
        logged_vals = q2[logged.choice_state, logged.choice_slot, 0].copy()
    base_best = int(np.argmax(base_vals)) if base_vals.size else -1
    if values.shape[1]:
        best_idx = np.argmax(values, axis=1)
        best_q = values[np.arange(n_cfg), best_idx]
        taus = kendall_tau_b(values, base_vals)
    else:
        best_idx = np.full(n_cfg, -1)
        best_q = np.full(n_cfg, np.nan)
        taus = np.full(n_cfg, np.nan)
    best_keys: list[Key | None] = [seq.choices[i] if i >= 0 else None for i in best_idx]
    base_key = seq.choices[base_best] if base_best >= 0 else None
    data: dict[str, Any] = {
        "session": [seq.session] * n_cfg,
        "strategy": [seq.strategy] * n_cfg,
        "config": np.arange(n_cfg),
        **configs,
        **_key_columns(seq.strategy, best_keys, "best"),
        "best_q": best_q,
        **_key_columns(seq.strategy, [base_key] * n_cfg, "baseline_best"),
        "baseline_best_q": np.full(n_cfg, base_vals[base_best] if base_best >= 0 else np.nan),
        "differs": np.asarray(best_idx != base_best, dtype=bool),
        "kendall_tau": taus,
    }
    for name, vals in (("logged", logged_vals), ("replayed", replayed_vals)):
        data.update(_baseline_columns(seq, name, vals, values, best_idx))
    return pl.DataFrame(data)


def _baseline_columns(
    seq: SessionSequence, name: str, base: FloatArray, values: FloatArray, best_idx: Any
) -> dict[str, Any]:
    """``NAME_best*``, ``NAME_best_q``, ``differs_from_NAME``, ``kendall_tau_NAME`` of one
    baseline's final Q per choice against every configuration's."""
    n_cfg = values.shape[0]
    best = int(np.argmax(base)) if base.size else -1
    key = seq.choices[best] if best >= 0 else None
    taus = kendall_tau_b(values, base) if values.shape[1] else np.full(n_cfg, np.nan)
    return {
        **_key_columns(seq.strategy, [key] * n_cfg, f"{name}_best"),
        f"{name}_best_q": np.full(n_cfg, base[best] if best >= 0 else np.nan),
        f"differs_from_{name}": np.asarray(best_idx != best, dtype=bool),
        f"kendall_tau_{name}": taus,
    }


def _ablate_one(
    seq: SessionSequence,
    grid: AblationGrid,
    params: QLearningParams | None,
    base_constants: RewardConstants | None,
    min_lift_points: int,
    baseline: SessionSequence | None = None,
    baseline_min_lift_points: int | None = None,
    logged: SessionSequence | None = None,
) -> pl.DataFrame:
    return ablate_sequence(
        seq,
        grid,
        params=params,
        base_constants=base_constants,
        min_lift_points=min_lift_points,
        baseline=baseline,
        baseline_min_lift_points=baseline_min_lift_points,
        logged=logged,
    )


def run_ablation(
    trials: pl.DataFrame,
    grid: AblationGrid,
    *,
    params: QLearningParams | None = None,
    base_constants: Mapping[str, RewardConstants] | RewardConstants | None = None,
    candidates: pl.DataFrame | None = None,
    min_lift_points: int,
    scheduler: str | None = None,
    progress: DoneTotalProgress | None = None,
    baseline: Mapping[str, SessionSequence] | None = None,
    baseline_min_lift_points: int | None = None,
    logged: Mapping[str, SessionSequence] | None = None,
) -> pl.DataFrame:
    """Ablation of every session in ``trials``; locally, or spread over a Dask cluster.

    ``base_constants``: one RewardConstants for all sessions or one per session name (the
    logged constants; default the seed's). ``scheduler``: address of a running Dask scheduler
    (``tcp://host:port``); sessions are mapped over its workers, results are identical.
    ``baseline``: per session, the recorded sequence the baseline is replayed on (when
    ``trials`` were re-measured). ``logged``: per session, the sequence of the online
    metrics (a replayed table's ``online_*`` columns) for the ``logged_*`` columns.
    ``progress(done, total)`` counts sessions.
    """
    seqs = sequences_from_trials(trials, candidates=candidates)

    def base_of(name: str) -> RewardConstants | None:
        if isinstance(base_constants, Mapping):
            return base_constants.get(name)
        return base_constants

    def args(seq: SessionSequence) -> tuple[Any, ...]:
        """The positional arguments of :func:`_ablate_one` for ``seq``."""
        ref = None if baseline is None else baseline.get(seq.session)
        mine = None if logged is None else logged.get(seq.session)
        return (
            seq,
            grid,
            params,
            base_of(seq.session),
            min_lift_points,
            ref,
            baseline_min_lift_points,
            mine,
        )

    jobs = [args(seq) for seq in seqs]
    frames: list[pl.DataFrame] = []
    if scheduler is None:
        for done, job in enumerate(jobs, start=1):
            frames.append(_ablate_one(*job))
            if progress is not None:
                progress(done, len(jobs))
    else:
        frames = _run_distributed(jobs, scheduler, progress)
    return pl.concat(frames, how="diagonal_relaxed") if frames else pl.DataFrame()


def _run_distributed(
    jobs: list[tuple[Any, ...]], scheduler: str, progress: DoneTotalProgress | None
) -> list[pl.DataFrame]:
    try:
        from distributed import Client, as_completed
    except ImportError as err:  # pragma: no cover - distributed is a dependency
        raise ReplayError(f"--scheduler needs dask.distributed: {err}") from None
    try:
        client = Client(scheduler, timeout=30)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError) as err:
        raise ReplayError(f"cannot reach the Dask scheduler at {scheduler}: {err}") from None
    try:
        futures = [client.submit(_ablate_one, *job, pure=False) for job in jobs]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[pl.DataFrame | None] = [None] * len(futures)
        for done, fut in enumerate(as_completed(futures), start=1):  # type: ignore[no-untyped-call]
            results[index[fut.key]] = fut.result()
            if progress is not None:
                progress(done, len(futures))
    finally:
        client.close()  # type: ignore[no-untyped-call]
    return [r for r in results if r is not None]


def _parse_overrides(sets: Mapping[str, float] | None) -> dict[str, float]:
    out = dict(sets or {})
    unknown = sorted(set(out) - set(field_names()))
    if unknown:
        msg = f"unknown reward constant(s) {unknown}; known: {list(field_names())}"
        raise ReplayError(msg)
    return out


def replay_trialset(
    trial_set: TrialSet,
    *,
    alpha: float | None = None,
    gamma: float | None = None,
    sets: Mapping[str, float] | None = None,
    min_lift_points: int | None = None,
) -> list[LearningReplay]:
    """Replay each session with its logged settings, overriding alpha, gamma, constants.

    Without ``sets`` the logged rewards are used (so the logged Q values come back exactly);
    with ``sets`` rewards are recomputed from the metrics with the session's constants
    updated by ``sets`` and the session's own ``min_lift_points`` (unless given).
    """
    overrides = _parse_overrides(sets)
    out: list[LearningReplay] = []
    for seq in sequences_from_trials(trial_set.trials, candidates=trial_set.candidates):
        cfg = SessionConfig.from_mapping(
            trial_set.configs.get(seq.session), source=f"session {seq.session}"
        )
        base = cfg.qlearning
        try:
            params = replace(
                base,
                alpha=base.alpha if alpha is None else alpha,
                gamma=base.gamma if gamma is None else gamma,
            )
            constants = cfg.reward.with_values(**overrides) if overrides else None
        except ValueError as err:
            raise ReplayError(f"session {seq.session}: {err}") from None
        out.append(
            replay_sequence(
                seq,
                params=params,
                constants=constants,
                min_lift_points=cfg.min_lift_points if min_lift_points is None else min_lift_points,
            )
        )
    return out


def ablate_trialset(
    trial_set: TrialSet,
    grid: AblationGrid,
    *,
    baseline: TrialSet | None = None,
    scheduler: str | None = None,
    progress: DoneTotalProgress | None = None,
) -> pl.DataFrame:
    """:func:`run_ablation` of each session under its own config (Q-learning settings, reward
    constants, ``min_lift_points``) as its baseline. ``baseline``: the recorded trials when
    ``trial_set`` was re-measured under other stability parameters (the baseline a* and
    ranking are then the recorded ones)."""
    names = trial_set.trials.get_column("session").unique(maintain_order=True).to_list()
    frames: list[pl.DataFrame] = []
    for name in names:
        source = f"session {name}"
        cfg = SessionConfig.from_mapping(trial_set.configs.get(name), source=source)
        part = trial_set.trials.filter(pl.col("session") == name)
        refs: dict[str, SessionSequence] | None = None
        ref_mlp: int | None = None
        online = online_trials(part)
        logged = None
        if baseline is None and online is not None:
            logged = {name: sequence_from_trials(online, candidates=trial_set.candidates)}
        if baseline is not None:
            ref_cfg = SessionConfig.from_mapping(
                baseline.configs.get(name), source=f"session {name}"
            )
            ref_trials = baseline.trials.filter(pl.col("session") == name)
            refs = {name: sequence_from_trials(ref_trials, candidates=baseline.candidates)}
            ref_mlp = ref_cfg.min_lift_points
        frames.append(
            run_ablation(
                part,
                grid,
                params=cfg.qlearning,
                base_constants=(cfg if baseline is None else ref_cfg).reward,
                candidates=trial_set.candidates,
                min_lift_points=cfg.min_lift_points,
                scheduler=scheduler,
                progress=progress,
                baseline=refs,
                baseline_min_lift_points=ref_mlp,
                logged=logged,
            )
        )
    return pl.concat(frames, how="diagonal_relaxed") if frames else pl.DataFrame()


#: The columns a replayed table keeps of the online trial (``online_NAME``) that learning reads.
_ONLINE_LEARNING = ("theta_deg", "z_m", "n_lift", "reward")


def online_trials(trials: pl.DataFrame) -> pl.DataFrame | None:
    """A replayed table's trials with the online (logged) metrics and rewards put back in
    place of the replayed ones; None for a table that is not a replay (it is the log)."""
    names = [f"online_{n}" for n in _ONLINE_LEARNING]
    if not all(n in trials.columns for n in names):
        return None
    return trials.with_columns([pl.col(f"online_{n}").alias(n) for n in _ONLINE_LEARNING])


__all__ = [
    "AblationGrid",
    "LearningReplay",
    "SessionSequence",
    "ablate_sequence",
    "ablate_trialset",
    "choice_values",
    "kendall_tau_b",
    "online_trials",
    "parse_sweep",
    "parse_values",
    "replay_sequence",
    "replay_table",
    "replay_trialset",
    "run_ablation",
    "sequence_from_trials",
    "sequence_rewards",
    "sequences_from_trials",
    "sweep_sequence",
]
