"""The keywords of a replay, defined once: what every entry point that re-measures accepts.

``replay_sessions``, ``remeasure_table``, ``pipeline.replay_stability``,
``pipeline.load_trials`` and ``ablate`` take them as typed ``**options``
(``Unpack[ReplayOptions]``), so a notebook still writes ``replay_stability(paths,
stability=[...], workers=2)`` and a new option is added here only. Each is read (and given its
default) where it is used. Kept apart from :mod:`comgrasp.analysis.stability.replay` so the
loaders can check the keywords without importing the measuring code (numba, scipy).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Final, TypedDict

from comgrasp.progress_types import DoneTotalProgress

if TYPE_CHECKING:  # an annotation only: the cache brings the measuring code
    from comgrasp.analysis.stability.measure_cache import MeasureCache


class MeasureOptions(TypedDict, total=False):
    """Where the clouds are measured: keywords of every call that re-measures (the replay's,
    ``ablate``'s). Absent: in this process, nothing cached."""

    #: Local processes, one task per trial file (1: in this process).
    workers: int
    #: Address of a running Dask scheduler (``tcp://host:port``) instead of local processes.
    scheduler: str | None
    #: Measurements done before (a ``MeasureCache``): skipped, and new ones stored.
    cache: MeasureCache | None


class ReplayOptions(MeasureOptions, total=False):
    """The replay keywords: :class:`MeasureOptions` and what is measured and scored. Absent:
    each session's recorded parameters and constants."""

    #: ``NAME=VALUE`` updates of each session's stability parameters (the clouds' measurement).
    stability: Sequence[str]
    #: ``NAME=VALUE`` updates of each session's reward constants (the outcomes' scoring).
    reward: Sequence[str]
    #: ``progress(done, total)``: trial files measured (or found in the cache) so far.
    progress: DoneTotalProgress | None


#: The keywords of each (every one optional), for :func:`check_options`.
MEASURE_KEYS: Final[frozenset[str]] = MeasureOptions.__optional_keys__
REPLAY_KEYS: Final[frozenset[str]] = ReplayOptions.__optional_keys__


def check_options(function: str, options: Mapping[str, object], keys: frozenset[str]) -> None:
    """TypeError for a keyword not in ``keys``, as Python says it for a named parameter:
    typed ``**options`` would otherwise let a misspelt ``worker=2`` pass unnoticed where no
    type checker runs (a notebook)."""
    for name in options:
        if name not in keys:
            msg = f"{function}() got an unexpected keyword argument {name!r}"
            raise TypeError(msg)


__all__ = ["MEASURE_KEYS", "REPLAY_KEYS", "MeasureOptions", "ReplayOptions", "check_options"]
