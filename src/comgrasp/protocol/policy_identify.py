"""An exploration that identifies the CoM on purpose (beyond the thesis's epsilon-greedy).

Every trial is a lift of a real object by a real arm, so the next one should be the grasp
whose outcome says the most about the CoM. Along the major axis the pitch's sign says on
which side of the grasp the CoM lies (seed file 000_9de0d789c8269500.txt, 4.3 and 5.2;
:func:`comgrasp.analysis.com.axis.sign_bracket`): the policy keeps that bracket and
measures the untried offset that halves it (the largest expected shrink of the CoM
interval), then repeats the offsets left inside the bracket until each has ``repeats``
trials (separating a* from the offsets it ties with), then exploits: the offset of least
median |pitch| (the one nearest the CoM), which is also the one the seed's rule (5.2)
should validate. Deterministic given the outcomes: no random draw, so a replay of the
logged outcomes makes the same choices (:func:`replay_choices`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from comgrasp.dataset.session import open_session
from comgrasp.protocol.policy_params import POLICIES, POLICY_EPSILON_GREEDY, POLICY_IDENTIFY


@dataclass(frozen=True, slots=True)
class IdentifyParams:
    """``held_deg``: a |pitch| at or below it says the CoM is near (no side); ``repeats``:
    trials each offset left in the bracket gets before the policy exploits."""

    held_deg: float = 2.0
    repeats: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.held_deg) and self.held_deg >= 0.0):
            msg = f"identify held_deg must be >= 0 and finite, got {self.held_deg!r}"
            raise ValueError(msg)
        if self.repeats < 1:
            msg = f"identify repeats must be >= 1, got {self.repeats!r}"
            raise ValueError(msg)

    def to_dict(self) -> dict[str, float | int]:
        """The config's ``policy`` entries of this policy."""
        return {"held_deg": self.held_deg, "repeats": self.repeats}


@dataclass(frozen=True, slots=True)
class Observation:
    """One executed trial as the policy sees it: the action and its signed pitch (NaN when
    not measured, e.g. a drop), already multiplied by the side convention (+: the grasp lies
    beyond the CoM along +offset)."""

    action: int
    signed_pitch_deg: float


@dataclass(frozen=True, slots=True)
class IdentifyChoice:
    """One decision and the step it came from (``bisect``, ``separate``, ``exploit``)."""

    index: int
    step: str


def choose(
    offsets_m: Sequence[float],
    allowed: Sequence[int],
    seen: Sequence[Observation],
    params: IdentifyParams,
) -> IdentifyChoice:
    """The next action among ``allowed`` (indices into ``offsets_m``) given ``seen``."""
    idx = sorted(int(i) for i in allowed)
    if not idx:
        msg = "no allowed action to choose from"
        raise ValueError(msg)
    off = {i: float(offsets_m[i]) for i in idx}
    counts = dict.fromkeys(idx, 0)
    pitches: dict[int, list[float]] = {i: [] for i in idx}
    for obs in seen:
        if obs.action in counts:
            counts[obs.action] += 1
            if math.isfinite(obs.signed_pitch_deg):
                pitches[obs.action].append(obs.signed_pitch_deg)
    median = {i: float(np.median(p)) for i, p in pitches.items() if p}
    lo, hi = _bracket(off, median, params.held_deg)
    inside = [i for i in idx if lo < off[i] < hi]  # the ends pitched: they are known
    untried = [i for i in inside if counts[i] == 0]
    if untried:  # halve the bracket: the untried offset nearest its middle
        if math.isinf(lo) or math.isinf(hi):
            finite = [off[i] for i in inside]
            mid = 0.5 * (max(lo, min(finite)) + min(hi, max(finite)))
        else:
            mid = 0.5 * (lo + hi)
        best = min(untried, key=lambda i: (abs(off[i] - mid), i))
        return IdentifyChoice(best, "bisect")
    short = [i for i in inside if counts[i] < params.repeats]
    if short:  # the ties of a*: the least-tried first, the nearest to held first
        best = min(short, key=lambda i: (counts[i], abs(median.get(i, math.inf)), i))
        return IdentifyChoice(best, "separate")
    measured = [i for i in idx if i in median]
    if not measured:  # nothing measured at all (every pitch lost): the least tried
        return IdentifyChoice(min(idx, key=lambda i: (counts[i], i)), "separate")
    best = min(measured, key=lambda i: (abs(median[i]), i))
    return IdentifyChoice(best, "exploit")


def _bracket(off: dict[int, float], median: dict[int, float], held: float) -> tuple[float, float]:
    """The offsets the CoM lies between by the signs: above the farthest offset that pitched
    as "before the CoM", below the nearest that pitched as "beyond"; a held offset is a
    bracket of its own neighbours. Unbounded sides are infinite."""
    before = [off[i] for i, p in median.items() if p < -held]
    beyond = [off[i] for i, p in median.items() if p > held]
    lo = max(before) if before else -math.inf
    hi = min(beyond) if beyond else math.inf
    if lo >= hi:  # the signs disagree: the whole axis is open again
        return -math.inf, math.inf
    return lo, hi


def replay_choices(
    offsets_m: Sequence[float],
    allowed: Sequence[int],
    actions: Sequence[int],
    signed_pitch_deg: Sequence[float],
    params: IdentifyParams,
) -> list[int]:
    """The choices the policy makes on a logged sequence of outcomes (what ``replay
    learning`` compares with the logged actions)."""
    seen: list[Observation] = []
    out: list[int] = []
    for action, pitch in zip(actions, signed_pitch_deg, strict=True):
        out.append(choose(offsets_m, allowed, seen, params).index)
        seen.append(Observation(int(action), float(pitch)))
    return out


def replay_policy_choices(
    paths: Iterable[str | os.PathLike[str]], configs: dict[str, Any]
) -> dict[str, tuple[int, int]]:
    """Per session directory recorded with ``policy identify``: (re-made, choices) of the
    policy re-run on its logged outcomes. ``configs``: the loaded sessions' configs (name ->
    config); tables hold no candidate offsets, so they are left out."""
    wanted = {n for n, c in configs.items() if params_of(c.get("policy")) is not None}
    if not wanted:
        return {}
    out: dict[str, tuple[int, int]] = {}
    for path in map(Path, paths):
        if not path.is_dir():
            continue
        session = open_session(path)
        params = params_of(session.config.get("policy"))
        if session.name in wanted and params is not None:
            out[session.name] = replay_session_choices(session, params)
    return out


__all__ = [
    "POLICIES",
    "POLICY_EPSILON_GREEDY",
    "POLICY_IDENTIFY",
    "IdentifyChoice",
    "IdentifyParams",
    "Observation",
    "choose",
    "params_of",
    "replay_choices",
    "replay_policy_choices",
    "replay_session_choices",
]


def params_of(policy: Mapping[str, Any] | None) -> IdentifyParams | None:
    """The identify parameters of a config's ``policy`` section; None for another policy."""
    if not policy or policy.get("name") != POLICY_IDENTIFY:
        return None
    return IdentifyParams(
        held_deg=float(policy.get("held_deg", 2.0)), repeats=int(policy.get("repeats", 2))
    )


def replay_session_choices(session: Any, params: IdentifyParams) -> tuple[int, int]:
    """(re-made, training choices) of a recorded identify session: the policy re-run on its
    logged outcomes, episode by episode, against the logged actions. ``session``: an
    :class:`comgrasp.dataset.session.Session` (its candidate sets give every offset)."""
    import polars as pl

    trials = session.trials.filter(pl.col("phase") == "train").sort("trial")
    same = total = 0
    for episode in trials.get_column("episode").unique(maintain_order=True).to_list():
        part = trials.filter(pl.col("episode") == episode)
        if not part.height:
            continue
        cands = session.candidates(int(part["trial"][0]))
        offsets = [c.offset_m for c in sorted(cands, key=lambda c: c.index)]
        allowed = [c.index for c in cands if c.is_valid]
        yaw = part["grasp_yaw_obj_rad"].cast(pl.Float64).fill_null(np.nan).to_numpy()
        cos = float(np.cos(yaw[np.isfinite(yaw)][0])) if np.isfinite(yaw).any() else 0.0
        side = 1.0 if abs(cos) < 0.5 else -math.copysign(1.0, cos)
        pitch = part["delta_theta_deg"].cast(pl.Float64).fill_null(np.nan).to_numpy()
        measured = part["valid"].fill_null(False).to_numpy() if "valid" in part.columns else None
        actions = [int(a) for a in part["action"].to_list()]
        seen: list[Observation] = []
        for k, action in enumerate(actions):
            same += int(choose(offsets, allowed, seen, params).index == action)
            total += 1
            if measured is None or bool(measured[k]):
                seen.append(Observation(action, side * float(pitch[k])))
    return same, total
