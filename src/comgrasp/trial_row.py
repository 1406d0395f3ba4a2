"""The one trial-row builder: a trial's ``comgrasp.trial`` record from (candidates, action,
outcome) and the ids its source knows.

The recorder writes this row into every trial file, a file that lost it gets it rebuilt from
its messages (:mod:`comgrasp.storage.trial_record`), and a legacy CSV log's rows are built the
same way (:mod:`comgrasp.dataset.legacy_log`), so a column means one thing whatever wrote it.
A shared module: the storage layer, the dataset layer and the recorder all build rows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from comgrasp.records import (
    ACTION_SUMMARY_FIELDS,
    CANDIDATE_COLUMNS,
    OUTCOME_SUMMARY_FIELDS,
    ActionRecord,
    GraspCandidate,
    OutcomeRecord,
)


def chosen_candidate(
    candidates: Sequence[GraspCandidate], index: int | None
) -> GraspCandidate | None:
    """The candidate an action index names: the one at that place when its index agrees, else
    the one carrying that index, else the one at that place (None when there is none)."""
    if index is None:
        return None
    placed = candidates[index] if 0 <= index < len(candidates) else None
    if placed is not None and placed.index == index:
        return placed
    named = next((c for c in candidates if c.index == index), None)
    return named if named is not None else placed


def trial_row(
    ids: Mapping[str, Any],
    *,
    action: ActionRecord | None,
    outcome: OutcomeRecord | None,
    candidates: Sequence[GraspCandidate] = (),
) -> dict[str, Any]:
    """The trials-table row of one trial: ``ids`` (session, episode, trial, phase, start_ns,
    end_ns, status, detail, file, object_id, strategy: what the source knows) then the
    action's choice, the outcome's summary and the chosen candidate's columns (None where a
    part is missing: a value not recorded is never made up)."""
    row: dict[str, Any] = dict(ids)
    row.update({name: getattr(action, name) if action else None for name in ACTION_SUMMARY_FIELDS})
    row["q_values"] = list(action.q_values) if action else None
    summary = OUTCOME_SUMMARY_FIELDS
    row.update({name: getattr(outcome, name) if outcome else None for name in summary})
    index = outcome.action if outcome else (action.action if action else None)
    chosen = chosen_candidate(candidates, index)
    row["candidate_index"] = chosen.index if chosen else None
    row.update(
        {col: getattr(chosen, name) if chosen else None for col, name in CANDIDATE_COLUMNS.items()}
    )
    row["yaw_rad"] = chosen.yaw_rad if chosen else None
    return row


__all__ = ["chosen_candidate", "trial_row"]
