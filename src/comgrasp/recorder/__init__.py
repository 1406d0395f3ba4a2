"""The recording half of comgrasp: :class:`SessionRecorder` is the only writer of session files."""

from __future__ import annotations

from comgrasp.recorder.session_recorder import SessionRecorder
from comgrasp.recorder.tuning import tune_allocator

__all__ = ["SessionRecorder", "tune_allocator"]
