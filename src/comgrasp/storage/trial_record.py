"""A trial file's ``comgrasp.trial`` record: decoded, or rebuilt from the file's messages.

The recorder writes one record per trial file (the trials-table row of that trial). Readers
take it from the metadata record's canonical ``json`` key; older or imported files may use
other column names (:data:`_ALIASES`) or nest them. A file that lost its record (salvaged,
or a changed record failing its CRC) gets one rebuilt from its small messages.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any, Final

from comgrasp import wellknown as wk
from comgrasp.errors import SessionError
from comgrasp.msgs.convert import candidates_of
from comgrasp.records import (
    ACTION_SUMMARY_FIELDS,
    CANDIDATE_COLUMNS,
    OUTCOME_SUMMARY_FIELDS,
    GraspCandidate,
)
from comgrasp.storage.trial_file import TrialFile

#: Other names a trial record may use for a column (first match wins).
_ALIASES: Final[dict[str, tuple[str, ...]]] = {
    "grasp_offset": ("grasp_offset", "offset_m", "grasp_offset_m", "candidate_offset_m"),
    "is_valid": ("is_valid", "candidate_is_valid"),
    "invalid_reason": ("invalid_reason", "candidate_invalid_reason"),
    "cell_i": ("cell_i", "candidate_cell_i"),
    "cell_j": ("cell_j", "candidate_cell_j"),
    "nx": ("nx", "candidate_nx"),
    "ny": ("ny", "candidate_ny"),
}
_NESTED: Final = ("outcome", "action", "candidate", "chosen_candidate", "trial")


def decode_record_map(record: Mapping[str, str]) -> dict[str, Any]:
    """A comgrasp metadata record's dict: its canonical ``json`` key, else the plain map."""
    text = record.get("json")
    if text is not None:
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            return dict(record)
        if isinstance(value, dict):
            return value
    return dict(record)


def _lookup(record: Mapping[str, Any], column: str) -> Any:
    value = record.get(column)
    if value is not None and not isinstance(value, dict):
        return value
    names = _ALIASES.get(column, (column,))
    for name in names:
        if name in record and not isinstance(record[name], dict):
            return record[name]
    for nest in _NESTED:
        sub = record.get(nest)
        if isinstance(sub, dict):
            for name in (*names, column.removeprefix("candidate_")):
                if name in sub and not isinstance(sub[name], dict):
                    return sub[name]
    return None


def extra_of(record: Mapping[str, Any]) -> dict[str, Any]:
    """The source-specific scalars a trial record carries under ``extra``."""
    extra = record.get("extra")
    if not isinstance(extra, dict):
        return {}
    return {
        str(k): v for k, v in extra.items() if v is None or isinstance(v, bool | int | float | str)
    }


def row_from_record(record: Mapping[str, Any], columns: Iterable[str]) -> dict[str, Any]:
    """The given columns of a trial record (aliases and nested maps looked up)."""
    get = record.get
    out = {}
    for col in columns:
        value = get(col)  # the common case: the column by its name, even when null
        if (value is None and col not in record) or isinstance(value, dict):
            value = _lookup(record, col)  # (the name comes first among its aliases)
        out[col] = value
    return out


def row_from_messages(tf: TrialFile) -> dict[str, Any]:
    """A trial row rebuilt from the small messages of a file that has no trial record."""
    row: dict[str, Any] = {}
    candidates: list[GraspCandidate] = []
    topics = [wk.TOPIC_TRIAL_EVENT, wk.TOPIC_ACTION, wk.TOPIC_OUTCOME, wk.TOPIC_CANDIDATES]
    try:
        for topic, stamp, msg in tf.decoded(topics):
            m: Any = msg
            if topic == wk.TOPIC_TRIAL_EVENT:
                if m.event == wk.EVENT_TRIAL_BEGIN:
                    row.update(episode=m.episode, trial=m.trial, phase=m.phase, start_ns=stamp)
                elif m.event in (wk.EVENT_TRIAL_END, wk.EVENT_TRIAL_ABORTED):
                    row["end_ns"] = stamp
                    row["detail"] = m.detail
            elif topic == wk.TOPIC_CANDIDATES:
                candidates = candidates_of(m)
                row.update(object_id=m.object_id, strategy=m.strategy)
            elif topic == wk.TOPIC_ACTION:
                for name in ("episode", "trial", "phase", *ACTION_SUMMARY_FIELDS):
                    row[name] = getattr(m, name)
            elif topic == wk.TOPIC_OUTCOME:
                for name in OUTCOME_SUMMARY_FIELDS:
                    row[name] = getattr(m, name)
    except SessionError as err:
        tf.problems.append(str(err))
    action = row.get("action")
    chosen = next((c for c in candidates if action is not None and c.index == action), None)
    if chosen is None and action is not None and 0 <= int(action) < len(candidates):
        chosen = candidates[int(action)]
    if chosen is not None:
        for column, name in CANDIDATE_COLUMNS.items():
            row[column] = getattr(chosen, name)
    return row


__all__ = ["decode_record_map", "extra_of", "row_from_messages", "row_from_record"]
