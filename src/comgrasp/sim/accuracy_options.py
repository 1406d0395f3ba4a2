"""The default study of ``comgrasp sim accuracy`` apart from its numpy code: which seeds, how
many trials per session and which estimators.

Numpy-free so that the CLI shows these defaults in its help without loading the study;
:func:`comgrasp.sim.accuracy.run_study` takes its own from :data:`ACCURACY_DEFAULTS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from comgrasp.dataset.stability_params import ESTIMATORS


@dataclass(frozen=True, slots=True)
class AccuracyStudy:
    """The study's seeds (one session per object and seed), trials per session, and the
    stability estimators compared (every one the measurement knows)."""

    seeds: tuple[int, ...] = (1, 2)
    trials: int = 8
    estimators: tuple[str, ...] = ESTIMATORS


#: The study ``comgrasp sim accuracy`` records (or reuses) when given no sessions.
ACCURACY_DEFAULTS: Final = AccuracyStudy()


__all__ = ["ACCURACY_DEFAULTS", "AccuracyStudy"]
