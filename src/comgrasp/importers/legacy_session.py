"""Write a checked legacy CSV log as a comgrasp session, through the recorder only.

One trial file per CSV row: the row's object pose, the episode's candidate set (with this
row's candidate at the chosen position), the action, the outcome and the row verbatim (JSON
on :data:`~comgrasp.dataset.legacy_log.TOPIC_LEGACY_ROW`). No clouds and no TF: the
stability replay marks these trials ``missing_cloud``. The Q table, when given, is attached
(``legacy/qtable.csv`` as read, ``legacy/qtable.json`` canonical).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from comgrasp import wellknown as wk
from comgrasp.dataset.legacy_files import read_legacy_csv
from comgrasp.dataset.legacy_log import (
    TOPIC_LEGACY_ROW,
    LegacyLog,
    extra_column_name,
)
from comgrasp.msgs import typestore
from comgrasp.progress_types import DoneTotalProgress
from comgrasp.recorder import SessionRecorder

TYPE_STRING = "std_msgs/msg/String"


@dataclass(frozen=True)
class ImportResult:
    """What an import wrote: the session directory, trial and episode counts."""

    path: Path
    trials: int
    episodes: int
    source: str

    def __post_init__(self) -> None:
        if self.trials < 0 or self.episodes < 0:
            msg = f"counts must be non-negative, got {self.trials}, {self.episodes}"
            raise ValueError(msg)


def write_legacy_session(
    log: LegacyLog,
    out: str | Path,
    *,
    overwrite: bool = False,
    progress: DoneTotalProgress | None = None,
) -> ImportResult:
    """Record a parsed legacy log into ``out`` (one trial file per row)."""
    string_type = typestore().types[TYPE_STRING]
    session_info = {"created_ns": 0, "source": log.config["source"]}
    object_info = {"object_id": log.config["object_id"]}
    total = len(log.trials)
    episodes: set[int] = set()
    with SessionRecorder(
        out,
        config=log.config,
        object_info=object_info,
        session_info=session_info,
        overwrite=overwrite,
    ) as rec:
        if log.qtable is not None and log.qtable_bytes is not None:
            rec.attach("legacy/qtable.csv", log.qtable_bytes, media_type="text/csv")
            canonical = json.dumps(
                {k: list(v) for k, v in log.qtable.items()}, sort_keys=True, separators=(",", ":")
            )
            rec.attach("legacy/qtable.json", canonical.encode(), media_type="application/json")
        open_episode: int | None = None
        for done, t in enumerate(log.trials):
            stamp = t.start_ns
            if open_episode != t.episode:
                if open_episode is not None:
                    rec.end_episode(stamp_ns=stamp - 2)
                rec.begin_episode(t.episode, stamp_ns=stamp - 2)
                open_episode = t.episode
                episodes.add(t.episode)
            rec.log_pose(
                wk.TOPIC_OBJECT_POSE, t.object_pose, frame_id=wk.FRAME_BASE, stamp_ns=stamp - 1
            )
            rec.log_candidates(
                t.candidates, object_id=t.object_id, strategy=t.strategy, stamp_ns=stamp - 1
            )
            rec.begin_trial(episode=t.episode, phase=t.phase, stamp_ns=stamp)
            row_text = json.dumps({"line": t.line, **t.raw}, sort_keys=True)
            rec.log_message(
                TOPIC_LEGACY_ROW, TYPE_STRING, string_type(data=row_text), stamp_ns=stamp
            )
            rec.log_action(t.action, stamp_ns=stamp)
            rec.log_outcome(t.outcome, stamp_ns=t.end_ns)
            # the CSV's extra columns become extra columns of the session's trials table
            rec.end_trial(
                stamp_ns=t.end_ns,
                extra={extra_column_name(k): v for k, v in t.extras.items()},
            )
            if progress is not None:
                progress(done + 1, total)
        if open_episode is not None:
            rec.end_episode(stamp_ns=log.trials[-1].end_ns)
    return ImportResult(Path(out), total, len(episodes), str(log.path))


def import_legacy_csv(
    path: str | Path,
    out: str | Path,
    *,
    qtable: str | Path | None = None,
    strategy: str | None = None,
    overwrite: bool = False,
    progress: DoneTotalProgress | None = None,
) -> ImportResult:
    """Check every row of a legacy CSV (and Q table), then write the session; nothing on error."""
    log = read_legacy_csv(path, strategy=strategy, qtable=qtable)
    return write_legacy_session(log, out, overwrite=overwrite, progress=progress)


__all__ = ["ImportResult", "import_legacy_csv", "write_legacy_session"]
