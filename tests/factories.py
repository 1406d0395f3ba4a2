"""Records for tests, built by keyword so that a new field of a record changes one place.

``outcome_record`` is a held, measured trial by default (valid, stable, R = 120, Q 0 -> 6);
``theta_deg`` and ``z_m`` default to the absolute values of the signed metrics, and
``drop``/``stable`` follow ``regime``, as the online loop sets them. ``action_record`` is a
greedy training choice by default; ``bar_candidates`` the major-axis set of a bar lying along
link_base y at x = 0.3 m (offsets 1 cm apart, centred on action 2).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

from comgrasp.records import ActionRecord, GraspCandidate, OutcomeRecord, Pose


def action_record(
    episode: int,
    trial: int,
    action: int,
    *,
    state_key: str = "k",
    phase: str = "train",
    epsilon: float = 0.3,
    explored: bool = False,
    q_values: Sequence[float] = (),
) -> ActionRecord:
    """An action record of the test's choice and the usual rest."""
    return ActionRecord(
        episode=episode,
        trial=trial,
        phase=phase,
        state_key=state_key,
        action=action,
        epsilon=epsilon,
        explored=explored,
        q_values=tuple(q_values),
    )


def bar_candidates(
    n: int = 5,
    *,
    yaw_rad: float = 0.1,
    invalid: Collection[int] = (4,),
    reason: str = "reach",
    grasp_orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
) -> list[GraspCandidate]:
    """``n`` major-axis candidates along y; those in ``invalid`` fail with ``reason``."""
    return [
        GraspCandidate(
            index=i,
            safe=Pose((0.3, 0.01 * i, 0.2)),
            grasp=Pose((0.3, 0.01 * i, 0.1), grasp_orientation_xyzw),
            yaw_rad=yaw_rad,
            is_valid=i not in invalid,
            invalid_reason=reason if i in invalid else "",
            offset_m=0.01 * (i - 2),
        )
        for i in range(n)
    ]


def outcome_record(
    episode: int,
    trial: int,
    action: int,
    *,
    delta_theta_deg: float,
    delta_z_m: float,
    n_lift: int,
    regime: str = "stable",
    reward: float = 120.0,
    q_before: float = 0.0,
    q_after: float = 6.0,
    theta_deg: float | None = None,
    z_m: float | None = None,
    valid: bool = True,
    flag: str = "",
    **axes: tuple[float, float, float],
) -> OutcomeRecord:
    """An outcome record with the test's metrics and the usual rest (``axes``: the fitted
    ``grasp_axis_start`` ... ``lift_axis_end``, NaN when not given)."""
    return OutcomeRecord(
        episode=episode,
        trial=trial,
        action=action,
        delta_theta_deg=delta_theta_deg,
        delta_z_m=delta_z_m,
        theta_deg=abs(delta_theta_deg) if theta_deg is None else theta_deg,
        z_m=abs(delta_z_m) if z_m is None else z_m,
        n_lift=n_lift,
        valid=valid,
        drop=regime == "drop",
        stable=regime == "stable",
        regime=regime,
        reward=reward,
        q_before=q_before,
        q_after=q_after,
        flag=flag,
        **axes,
    )
