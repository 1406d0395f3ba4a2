"""The one language of trial boundaries and roles, for live capture and for the bag import.

A lab's trial-event topic may name its boundaries ours (``trial_begin`` ... ``trial_end``)
or the usual others (``start``/``stop``, ``begin``/``end``, ``trial_start``/``trial_stop``):
both the live router (:mod:`comgrasp.recorder.ros2_core`) and the bag import
(:mod:`comgrasp.importers.trial_windows`) read them through :func:`canonical_event`, so a
topic that imports from a bag also records live. The bag's topic map and the lab file name
the same roles; :data:`BAG_KEY_ROLE` is the one table between their spellings, and the parts
a trial needs to be ``complete`` are :mod:`comgrasp.recorder.trial_parts`'s, for both.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final

from comgrasp import wellknown as wk

#: Lab spellings of a trial's begin, end and abort, by the canonical event they mean.
EVENT_ALIASES: Final[Mapping[str, str]] = {
    "begin": wk.EVENT_TRIAL_BEGIN,
    "start": wk.EVENT_TRIAL_BEGIN,
    "trial_start": wk.EVENT_TRIAL_BEGIN,
    "end": wk.EVENT_TRIAL_END,
    "stop": wk.EVENT_TRIAL_END,
    "trial_stop": wk.EVENT_TRIAL_END,
    "abort": wk.EVENT_TRIAL_ABORTED,
    "aborted": wk.EVENT_TRIAL_ABORTED,
}
#: Canonical events that open and that end a trial.
BEGIN_EVENTS: Final = frozenset({wk.EVENT_TRIAL_BEGIN})
END_EVENTS: Final = frozenset({wk.EVENT_TRIAL_END, wk.EVENT_TRIAL_ABORTED})
#: Events that change the trial structure (the rest are milestones, kept as sent).
BOUNDARY_EVENTS: Final = frozenset(
    {wk.EVENT_EPISODE_BEGIN, *BEGIN_EVENTS, *END_EVENTS, wk.EVENT_EPISODE_END}
)

#: Topic-map key of a bag import -> the role of the lab file (recorder/ros2_config.ROLES).
BAG_KEY_ROLE: Final[Mapping[str, str]] = {
    "grasp_cloud": "cloud_grasp",
    "lift_cloud": "cloud_lift",
    "scene_cloud": "cloud_scene",
    "tf": "tf",
    "tf_static": "tf_static",
    "trial_events": "trial_event",
    "action": "action",
    "outcome": "outcome",
}


def canonical_event(name: str) -> str:
    """The canonical name of a lab's event (case and blanks ignored); a milestone or an
    unknown name is returned as written, stripped."""
    key = name.strip()
    return EVENT_ALIASES.get(key.lower(), key.lower() if key.lower() in BOUNDARY_EVENTS else key)


__all__ = [
    "BAG_KEY_ROLE",
    "BEGIN_EVENTS",
    "BOUNDARY_EVENTS",
    "END_EVENTS",
    "EVENT_ALIASES",
    "canonical_event",
]
