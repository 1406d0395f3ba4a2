"""The dataset layer: what a recorded session means, below the recorder and the analysis.

One door per concept::

    from comgrasp.dataset import open_session, load, TrialSet, SessionConfig, columns
    session = open_session("sessions/bar_a_right")   # Session: trials, clouds, TF, config
    ts = load(["sessions/bar_a_right", "old.csv"])    # TrialSet of sessions, tables, CSV logs
    ts.trials                                         # one row per trial (``columns()``)
    SessionConfig.from_mapping(ts.configs["bar_a_right"])  # every constant, checked
    write(ts, "trials.parquet")                       # the one writer (configs carried)

Here live the trials schema (``schema``, ``flags``), the constants a session records
(``stability_params``, ``reward_constants``, ``qlearning_params``) and the session config
that holds them (``session_config``), the reward of eq. 4.2 that gives a row its outcome
(``reward``, ``outcomes``), the one trial-row builder (``trial_row``), the session reader
(``session``, ``tf_buffer``), the TrialSet with its reader and writer (``trialset``), the
one loader (``load``) and the legacy CSV format it also reads (``legacy_log``,
``legacy_files``). Names are loaded on first use, so the recorder's import of one module
stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Public name -> (module that defines it, its name there).
_EXPORTS: dict[str, tuple[str, str]] = {
    "open_session": ("comgrasp.dataset.session", "open_session"),
    "open_sessions": ("comgrasp.dataset.session", "open_sessions"),
    "Session": ("comgrasp.dataset.session", "Session"),
    "load": ("comgrasp.dataset.loader", "load"),
    "load_sessions": ("comgrasp.dataset.loader", "load_sessions"),
    "TrialSet": ("comgrasp.dataset.trialset", "TrialSet"),
    "read": ("comgrasp.dataset.trialset", "read_trialset"),
    "write": ("comgrasp.dataset.trialset", "write_trialset"),
    "SessionConfig": ("comgrasp.dataset.session_config", "SessionConfig"),
    "columns": ("comgrasp.dataset.schema", "describe"),
}

if TYPE_CHECKING:
    from comgrasp.dataset.loader import load, load_sessions
    from comgrasp.dataset.schema import describe as columns
    from comgrasp.dataset.session import Session, open_session, open_sessions
    from comgrasp.dataset.session_config import SessionConfig
    from comgrasp.dataset.trialset import TrialSet
    from comgrasp.dataset.trialset import read_trialset as read
    from comgrasp.dataset.trialset import write_trialset as write


def __getattr__(name: str) -> Any:
    entry = _EXPORTS.get(name)
    if entry is None:
        msg = f"module 'comgrasp.dataset' has no attribute {name!r}"
        raise AttributeError(msg)
    value = getattr(importlib.import_module(entry[0]), entry[1])
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


__all__ = [
    "Session",
    "SessionConfig",
    "TrialSet",
    "columns",
    "load",
    "load_sessions",
    "open_session",
    "open_sessions",
    "read",
    "write",
]
