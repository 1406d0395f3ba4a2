"""The analysis half of comgrasp: session reading and the pure offline replay pipeline.

The public API, one call chain from recordings to tables::

    from comgrasp.analysis import (
        open_session, load_trials, replay_stability, replay_learning, summarize, ablate,
        estimate_com,
    )
    ts = replay_stability(["sessions/bar_a_right"], stability=["sor_k=16"])   # TrialSet
    replays = replay_learning(ts, alpha=0.1)           # one LearningReplay per session
    table = summarize(ts)                              # Table 5.1 numbers, a* and its ties
    table.to_polars()                                  # the same as a table (dz in mm)

``load_trials`` reads session directories, folders of sessions, trial ``.mcap`` files,
trials tables (``comgrasp trials``, ``comgrasp replay stability --out``) and legacy CSV logs
(one path, or a list) into a :class:`TrialSet`: ``trials`` (one row per trial),
``candidates``, ``configs`` and ``objects`` per session. A trial whose file is missing or
damaged raises :class:`comgrasp.errors.DamagedSessionError` naming each; with
``allow_damaged=True`` those trials are left out and listed in ``TrialSet.missing``. The
trials columns, their types and units are listed by :func:`trials_columns`; the main ones:
``theta_deg`` (Theta = |dtheta|, deg), ``z_m`` (Z = |dz|, m), ``delta_theta_deg`` /
``delta_z_m`` (signed), ``n_lift`` (lift-cloud points), ``regime`` / ``stable`` / ``drop`` /
``reward`` (eq. 4.2, reward units), ``q_before`` / ``q_after`` (the online Q), ``action`` /
``cell_i`` / ``cell_j`` (the choice). A replayed table adds ``online_<col>`` (the logged
value) and ``diff_<col>`` (replay - online). The notebooks find their sessions with
:func:`notebook_sessions`.

Reports are made one layer up, from these tables: ``from comgrasp.reports import
render_report``.

Names are loaded on first use, so importing one submodule stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Public name -> module that defines it.
_EXPORTS: dict[str, str] = {
    "Session": "comgrasp.dataset.session",
    "open_session": "comgrasp.dataset.session",
    "open_sessions": "comgrasp.dataset.session",
    "TrialSet": "comgrasp.dataset.trialset",
    "write_table": "comgrasp.dataset.trialset",
    "SessionConfig": "comgrasp.dataset.session_config",
    "StabilityParams": "comgrasp.dataset.stability_params",
    "RewardConstants": "comgrasp.dataset.reward_constants",
    "QLearningParams": "comgrasp.analysis.learning.qlearning",
    "load_trials": "comgrasp.analysis.pipeline",
    "replay_stability": "comgrasp.analysis.pipeline",
    "replay_learning": "comgrasp.analysis.pipeline",
    "summarize": "comgrasp.analysis.pipeline",
    "estimate_com": "comgrasp.analysis.pipeline",
    "AblationGrid": "comgrasp.analysis.learning.ablation",
    "StabilityGrid": "comgrasp.analysis.learning.sweep",
    "ablate": "comgrasp.analysis.learning.sweep",
    "MeasureCache": "comgrasp.analysis.stability.measure_cache",
    "trials_columns": "comgrasp.dataset.schema",
    "notebook_sessions": "comgrasp.dataset.notebook_paths",
}
#: Public names whose definition has another name in its module.
_RENAMED: dict[str, str] = {
    "load_trials": "load",
    "write_table": "write_trialset",
    "trials_columns": "describe",
}

if TYPE_CHECKING:
    from comgrasp.analysis.learning.ablation import AblationGrid
    from comgrasp.analysis.stability.measure_cache import MeasureCache
    from comgrasp.dataset.notebook_paths import notebook_sessions
    from comgrasp.analysis.pipeline import (
        estimate_com,
        replay_learning,
        replay_stability,
        summarize,
    )
    from comgrasp.analysis.pipeline import load as load_trials
    from comgrasp.dataset.qlearning_params import QLearningParams
    from comgrasp.dataset.reward_constants import RewardConstants
    from comgrasp.dataset.session import Session, open_session, open_sessions
    from comgrasp.dataset.session_config import SessionConfig
    from comgrasp.dataset.stability_params import StabilityParams
    from comgrasp.analysis.learning.sweep import StabilityGrid, ablate
    from comgrasp.dataset.trialset import TrialSet
    from comgrasp.dataset.trialset import write_trialset as write_table
    from comgrasp.dataset.schema import describe as trials_columns


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        msg = f"module 'comgrasp.analysis' has no attribute {name!r}"
        raise AttributeError(msg)
    value = getattr(importlib.import_module(module), _RENAMED.get(name, name))
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


__all__ = [
    "AblationGrid",
    "MeasureCache",
    "QLearningParams",
    "RewardConstants",
    "Session",
    "SessionConfig",
    "StabilityGrid",
    "StabilityParams",
    "TrialSet",
    "ablate",
    "estimate_com",
    "load_trials",
    "notebook_sessions",
    "open_session",
    "open_sessions",
    "replay_learning",
    "replay_stability",
    "summarize",
    "trials_columns",
    "write_table",
]
