"""What a report reads besides the trials: the sessions' attachments and an ablation table.

The trials come through :func:`comgrasp.analysis.pipeline.load`; the meshes the figures
draw come from the sessions' attachments; ``--ablation`` names a table written by
``comgrasp ablate``. Reading stays here, the arranging in :mod:`comgrasp.reports.render`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_sessions
from comgrasp.dataset.trialset import TABLE_SUFFIXES
from comgrasp.errors import ReplayError
from comgrasp.reports.mesh import with_catalog_mesh


@dataclass(frozen=True)
class SessionExtras:
    """A session's attachments (meshes by name) and its object record."""

    attachments: Mapping[str, bytes]
    objects: Mapping[str, Any]


def session_extras(
    paths: Sequence[Path], catalog: str | Path | None = None
) -> dict[str, SessionExtras]:
    """Attachments (meshes) of every session among ``paths`` (tables have none); a session
    attaching no mesh gets its object's from the catalogue, by hash."""
    dirs = [p for p in paths if not (p.is_file() and p.suffix in TABLE_SUFFIXES)]
    if not dirs:
        return {}
    out: dict[str, SessionExtras] = {}
    for s in open_sessions(dirs):
        obj = dict(s.metadata.get(wk.METADATA_OBJECT, {}))
        out[s.name] = SessionExtras(dict(with_catalog_mesh(s.attachments, obj, catalog)), obj)
    return out


def read_ablation_table(path: Path) -> pl.DataFrame:
    """The table of ``comgrasp ablate --out`` (.parquet, else CSV); empty is refused."""
    try:
        df = pl.read_parquet(path) if path.suffix == ".parquet" else pl.read_csv(path)
    except Exception as err:  # polars' read errors share no base
        raise ReplayError(f"{path}: cannot read the ablation table: {err}") from None
    if not df.height:
        raise ReplayError(f"{path}: the ablation table is empty")
    return df


__all__ = ["SessionExtras", "read_ablation_table", "session_extras"]
