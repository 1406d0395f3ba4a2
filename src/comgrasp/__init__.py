"""comgrasp: record grasp-stability experiments into MCAP and analyse them offline.

The package has two halves: :mod:`comgrasp.recorder` (the only writer of session
files) and :mod:`comgrasp.analysis` (reading sessions and the pure replay pipeline).
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
