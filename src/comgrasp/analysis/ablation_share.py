"""How often a* changes across an ablation table (``comgrasp ablate --out``), per swept value.

The report's ablation section reads a written ablation table back: the swept axes (at most
two, in grid order), the share of configurations whose a* differs from the logged settings'
a* per value, and that share as a matrix over the two axes (the heatmap).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl
from numpy.typing import NDArray

from comgrasp.dataset.reward import field_names
from comgrasp.errors import ReplayError


@dataclass(frozen=True)
class ShareGrid:
    """``share[r, c]``: share of a* changes at ``y_values[r]``, ``x_values[c]`` (NaN: none)."""

    x_name: str
    x_values: tuple[float, ...]
    y_name: str
    y_values: tuple[float, ...]
    share: NDArray[np.float64]


def best_change_share(df: pl.DataFrame) -> tuple[list[str], pl.DataFrame]:
    """The swept axes (at most two, in grid order) and the share of a* changes per value."""
    if "differs" not in df.columns:
        msg = "ablation table has no 'differs' column (write it with `comgrasp ablate`)"
        raise ReplayError(msg)
    candidates = [c for c in ("alpha", "gamma", *field_names()) if c in df.columns]
    varying = [c for c in candidates if df[c].n_unique() > 1]
    axes = (varying or candidates[:1] or ["config"])[:2]
    summary = (
        df.group_by(axes)
        .agg(
            pl.len().alias("configs"),
            pl.col("differs").cast(pl.Float64).mean().alias("differs_share"),
        )
        .sort(axes)
    )
    return axes, summary


def share_grid(summary: pl.DataFrame, axes: list[str]) -> ShareGrid:
    """The shares of :func:`best_change_share` as a matrix over its one or two axes."""
    x_name = axes[0]
    x_values = sorted(float(v) for v in summary[x_name].unique().to_list())
    if len(axes) > 1:
        y_name = axes[1]
        y_values = sorted(float(v) for v in summary[y_name].unique().to_list())
    else:
        y_name, y_values = "(all)", [0.0]
    share = np.full((len(y_values), len(x_values)), np.nan)
    for row in summary.iter_rows(named=True):
        c = x_values.index(float(row[x_name]))
        r = y_values.index(float(row[y_name])) if len(axes) > 1 else 0
        share[r, c] = float(row["differs_share"])
    return ShareGrid(x_name, tuple(x_values), y_name, tuple(y_values), share)


def changed_fraction(df: pl.DataFrame) -> float:
    """Share of all configuration rows whose a* differs (a missing value counts as not)."""
    return float(np.mean(df["differs"].cast(pl.Float64).fill_null(0.0).to_numpy()))


__all__ = ["ShareGrid", "best_change_share", "changed_fraction", "share_grid"]
