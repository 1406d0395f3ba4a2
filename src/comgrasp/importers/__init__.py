"""Bring existing data in: the seed stack's legacy CSV logs and ROS 1 / ROS 2 bags.

Every importer checks its whole input first and writes nothing on error; sessions are
written through :class:`comgrasp.recorder.SessionRecorder` only.
"""

from __future__ import annotations

from comgrasp.dataset.legacy_files import is_legacy_csv, read_legacy_csv
from comgrasp.dataset.legacy_log import LegacyLog
from comgrasp.importers.legacy_session import ImportResult, import_legacy_csv

__all__ = ["ImportResult", "LegacyLog", "import_legacy_csv", "is_legacy_csv", "read_legacy_csv"]
