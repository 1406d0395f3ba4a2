"""The progress callbacks that long library calls accept: one name per argument order.

Each name spells the order of its arguments, so a caller cannot pass a ``(label, done,
total)`` callback where ``(done, total, label)`` is called. A shared contract: every package
may import it; the CLI adapts each to one bar (``comgrasp.cli.progress``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeAlias

#: ``progress(done, total, label)``: e.g. trial 3 of 20 and what happened in it.
DoneTotalLabelProgress: TypeAlias = Callable[[int, int, str], None]

#: ``progress(done, total)``: e.g. sessions or messages read so far of all.
DoneTotalProgress: TypeAlias = Callable[[int, int], None]

#: ``progress(label, done, total)``: the step's name first (a report, a sweep).
LabelDoneTotalProgress: TypeAlias = Callable[[str, int, int], None]

#: ``progress(done)``: a count with no total known in advance (clouds imported).
DoneProgress: TypeAlias = Callable[[int], None]

__all__ = [
    "DoneProgress",
    "DoneTotalLabelProgress",
    "DoneTotalProgress",
    "LabelDoneTotalProgress",
]
