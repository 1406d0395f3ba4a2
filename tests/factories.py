"""Records for tests, built by keyword so that a new field of a record changes one place.

``outcome_record`` is a held, measured trial by default (valid, stable, R = 120, Q 0 -> 6);
``theta_deg`` and ``z_m`` default to the absolute values of the signed metrics, and
``drop``/``stable`` follow ``regime``, as the online loop sets them.
"""

from __future__ import annotations

from comgrasp.records import OutcomeRecord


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
) -> OutcomeRecord:
    """An outcome record with the test's metrics and the usual rest."""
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
    )
