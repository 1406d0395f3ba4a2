"""The report's figures: matplotlib (Agg, no pyplot state), deterministic PNG and SVG bytes.

Each figure function returns :class:`FigureBytes`: the 200-dpi PNG (usable wherever bytes
are, e.g. ``IPython.display.Image``) with the SVG of the same figure for print beside it.
Determinism: a fixed style (DejaVu Sans, which matplotlib ships; fixed DPI and size), no
date or software version in the PNG or SVG metadata, a fixed SVG hash salt, inputs sorted by
the caller. The same arrays give the same bytes with the same matplotlib.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.colors import Normalize, TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray

from comgrasp.analysis.stats import MetricSummary

DPI = 200
STYLE: dict[Any, Any] = {
    "font.family": "DejaVu Sans",
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "svg.hashsalt": "comgrasp",
    "path.simplify": False,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "image.interpolation": "nearest",
    "legend.fontsize": 8.0,
}
PHASE_COLOURS = {"train": "#1f77b4", "validate": "#ff7f0e"}


@contextmanager
def _style() -> Iterator[None]:
    with mpl.rc_context(STYLE):
        yield


class FigureBytes(bytes):
    """PNG bytes of a figure, with the SVG of the same figure as ``.svg``."""

    svg: bytes

    def __new__(cls, png: bytes, svg: bytes) -> FigureBytes:
        out = super().__new__(cls, png)
        out.svg = svg
        return out


def png_bytes(fig: Figure) -> FigureBytes:
    """PNG (200 dpi) and SVG of a figure, without time or version metadata."""
    FigureCanvasAgg(fig)
    png, svg = io.BytesIO(), io.BytesIO()
    with _style():
        fig.savefig(png, format="png", dpi=DPI, metadata={"Software": None})
        fig.savefig(svg, format="svg", metadata={"Date": None, "Creator": None})
    return FigureBytes(png.getvalue(), svg.getvalue())


def _legend_outside(ax: Any, **kwargs: Any) -> None:
    """A legend right of the axes, where it cannot hide a point."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)


def _bar_clipped_at_zero(m: MetricSummary) -> tuple[float, float, float]:
    """:func:`_bar` of an absolute value: the interval does not reach below zero."""
    mean, lower, upper = _bar(m)
    if math.isfinite(mean):
        lower = min(lower, max(0.0, mean))
    return mean, lower, upper


def _figure(width_in: float, height_in: float) -> Figure:
    with _style():
        return Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")


def _bar(m: MetricSummary) -> tuple[float, float, float]:
    """(mean, lower error, upper error): the 95% CI, else ±SE, else no bar."""
    if m.mean is None:
        return (math.nan, 0.0, 0.0)
    if m.ci95 is not None:
        return (m.mean, m.mean - m.ci95[0], m.ci95[1] - m.mean)
    if m.se is not None:
        return (m.mean, m.se, m.se)
    return (m.mean, 0.0, 0.0)


# -- learning curves -------------------------------------------------------------------------


def learning_curves_figure(
    title: str,
    trials: NDArray[np.int64],
    phases: Sequence[str],
    rewards: NDArray[np.float64],
    q_by_choice: Mapping[str, NDArray[np.float64]],
) -> FigureBytes:
    """Reward per trial (by phase) and the Q of each action/cell after every trial (linear
    axes, integer trial ticks, legends beside the axes)."""
    with _style():
        fig = _figure(9.0, 5.0)
        ax_r, ax_q = fig.subplots(2, 1, sharex=True)
        for phase in sorted(set(phases)):
            mask = np.array([p == phase for p in phases], dtype=bool)
            ax_r.scatter(
                trials[mask],
                rewards[mask],
                s=14,
                color=PHASE_COLOURS.get(phase, "#7f7f7f"),
                label=phase,
                zorder=3,
            )
        ax_r.set_ylabel("reward")
        ax_r.set_title(f"{title}: reward per trial")
        _legend_outside(ax_r, title="phase")
        cmap = mpl.colormaps["tab10" if len(q_by_choice) <= 10 else "viridis"]
        for k, (label, q) in enumerate(q_by_choice.items()):
            colour = cmap(k if len(q_by_choice) <= 10 else k / max(1, len(q_by_choice) - 1))
            ax_q.step(trials, q, where="post", color=colour, label=label, linewidth=1.2)
        ax_q.set_xlabel("trial")
        ax_q.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax_q.set_ylabel("Q after the trial")
        ax_q.set_title("Q of each action / cell")
        if q_by_choice:
            _legend_outside(ax_q, title="action / cell", ncols=1 + (len(q_by_choice) - 1) // 12)
        return png_bytes(fig)


# -- stability basin and CoM -----------------------------------------------------------------


@dataclass(frozen=True)
class ComMarks:
    """CoM estimate (with interval) and ground truth on the basin's x axis, each optional."""

    estimate: float | None = None
    interval: tuple[float, float] | None = None
    truth: float | None = None


def _com_lines(ax: object, marks: ComMarks, scale: float = 1.0) -> None:
    from matplotlib.axes import Axes

    assert isinstance(ax, Axes)
    if marks.interval is not None:
        lo, hi = marks.interval
        ax.axvspan(scale * lo, scale * hi, color="#2ca02c", alpha=0.15, label="CoM interval")
    if marks.estimate is not None:
        ax.axvline(scale * marks.estimate, color="#2ca02c", linewidth=1.5, label="CoM estimate")
    if marks.truth is not None:
        ax.axvline(
            scale * marks.truth, color="black", linestyle="--", linewidth=1.2, label="CoM truth"
        )


def basin_figure(
    title: str,
    x_m: NDArray[np.float64],
    labels: Sequence[str],
    theta: Sequence[MetricSummary],
    z: Sequence[MetricSummary],
    marks: ComMarks,
    *,
    xlabel: str = "grasp offset (mm)",
    x_scale: float = 1000.0,
    theta_stab_deg: float = 5.0,
    z_stab_m: float = 0.005,
) -> FigureBytes:
    """Θ and Z (in mm) against the grasp offset (``x_m`` times ``x_scale``: mm by default)
    with 95% interval bars (not below zero: both are absolute values), the stability
    thresholds and the CoM lines."""
    with _style():
        fig = _figure(9.0, 5.2)
        ax_t, ax_z = fig.subplots(2, 1, sharex=True)
        for ax, metrics, name, stab, scale, unit in (
            (ax_t, theta, "Θ = |Δθ| (deg)", theta_stab_deg, 1.0, "deg"),
            (ax_z, z, "Z = |δz| (mm)", z_stab_m, 1000.0, "mm"),
        ):
            bars = scale * np.array(
                [_bar_clipped_at_zero(m) for m in metrics], dtype=np.float64
            ).reshape(-1, 3)
            xs = x_scale * x_m
            ax.errorbar(
                xs,
                bars[:, 0],
                yerr=bars[:, 1:].T,
                fmt="o",
                color="#1f77b4",
                ecolor="#1f77b4",
                capsize=4,
                label="mean, 95% CI",
                zorder=3,
            )
            for x, y, label in zip(xs, bars[:, 0], labels, strict=True):
                if math.isfinite(y):
                    ax.annotate(label, (x, y), textcoords="offset points", xytext=(5, 5))
            ax.axhline(
                scale * stab,
                color="#d62728",
                linestyle=":",
                linewidth=1.0,
                label=f"stable below {scale * stab:g} {unit}",
            )
            _com_lines(ax, marks, x_scale)
            ax.set_ylabel(name)
            top = 1.12 * ax.get_ylim()[1]  # room for the labels above the highest point
            ax.set_ylim(-0.03 * top, top)  # from 0, with room for a marker at 0
            _legend_outside(ax)
        ax_t.set_title(f"{title}: stability basin")
        ax_z.set_xlabel(xlabel)
        return png_bytes(fig)


def com_axis_figure(
    title: str,
    offsets_m: NDArray[np.float64],
    pitch_deg: NDArray[np.float64],
    *,
    slope_deg_per_m: float | None,
    intercept_deg: float | None,
    marks: ComMarks,
) -> FigureBytes:
    """Signed pitch against the grasp offset (mm), the Theil-Sen line and its zero crossing."""
    with _style():
        fig = _figure(9.0, 3.6)
        ax = fig.subplots()
        ok = np.isfinite(offsets_m) & np.isfinite(pitch_deg)
        ax.scatter(
            1000 * offsets_m[ok], pitch_deg[ok], s=14, color="#1f77b4", label="trials", zorder=3
        )
        if slope_deg_per_m is not None and intercept_deg is not None and ok.any():
            lo, hi = float(offsets_m[ok].min()), float(offsets_m[ok].max())
            xs = np.array([lo, hi])
            ax.plot(
                1000 * xs,
                intercept_deg + slope_deg_per_m * xs,
                color="#9467bd",
                label="Theil-Sen",
            )
        ax.axhline(0.0, color="#7f7f7f", linewidth=0.8)
        _com_lines(ax, marks, 1000.0)
        ax.set_xlabel("grasp offset (mm)")
        ax.set_ylabel("signed Δθ (deg)")
        ax.set_title(f"{title}: CoM from the signed pitch")
        _legend_outside(ax)
        return png_bytes(fig)


# -- grid heatmap ----------------------------------------------------------------------------


@dataclass(frozen=True)
class GridCell:
    """One cell of the footprint grid (object frame, metres) and its values."""

    i: int
    j: int
    x0_m: float
    y0_m: float
    width_m: float
    height_m: float
    valid: bool
    success_rate: float | None
    q: float | None
    selected: bool = False


def grid_heatmap_figure(
    title: str,
    cells: Sequence[GridCell],
    outline_xy: NDArray[np.float64] | None,
    *,
    rim_xy: NDArray[np.float64] | None = None,
    com_truth_xy: tuple[float, float] | None = None,
    com_estimate_xy: tuple[float, float] | None = None,
    units: str = "m",
) -> FigureBytes:
    """Success rate and Q per cell over the object's footprint (projected mesh, its rim);
    metres (``units="m"``) are drawn in mm, as every length the report shows."""
    k = 1000.0 if units == "m" else 1.0
    units = "mm" if units == "m" else units
    if outline_xy is not None:
        outline_xy = k * outline_xy
    if rim_xy is not None:
        rim_xy = k * rim_xy
    if com_truth_xy is not None:
        com_truth_xy = (k * com_truth_xy[0], k * com_truth_xy[1])
    if com_estimate_xy is not None:
        com_estimate_xy = (k * com_estimate_xy[0], k * com_estimate_xy[1])
    with _style():
        fig = _figure(9.0, 4.2)
        axes = fig.subplots(1, 2)
        qs = [c.q for c in cells if c.q is not None and c.valid]
        q_lo, q_hi = (min(qs), max(qs)) if qs else (-1.0, 1.0)
        if q_lo >= 0.0:
            q_lo = -1.0
        if q_hi <= 0.0:
            q_hi = 1.0
        panels = (
            ("success rate", mpl.colormaps["RdYlGn"], Normalize(0.0, 1.0), "success_rate"),
            ("final Q", mpl.colormaps["coolwarm_r"], TwoSlopeNorm(0.0, q_lo, q_hi), "q"),
        )
        for ax, (name, cmap, norm, attr) in zip(axes, panels, strict=True):
            if outline_xy is not None and outline_xy.size:
                ax.add_collection(
                    PolyCollection(
                        list(outline_xy), facecolors="#bbbbbb", edgecolors="none", zorder=1
                    )
                )
            for c in cells:
                value = getattr(c, attr)
                if not c.valid:
                    face, hatch = "#ffffff", "xx"
                elif value is None:
                    face, hatch = "#eeeeee", ""
                else:
                    face, hatch = cmap(norm(value)), ""
                ax.add_patch(
                    Rectangle(
                        (k * c.x0_m, k * c.y0_m),
                        k * c.width_m,
                        k * c.height_m,
                        facecolor=face,
                        edgecolor="black" if c.selected else "#555555",
                        linewidth=2.0 if c.selected else 0.6,
                        hatch=hatch,
                        alpha=0.6,
                        zorder=2,
                    )
                )
                text = "invalid" if not c.valid else ("—" if value is None else f"{value:.2g}")
                ax.text(
                    k * (c.x0_m + c.width_m / 2),
                    k * (c.y0_m + c.height_m / 2),
                    f"({c.i},{c.j})\n{text}",
                    ha="center",
                    va="center",
                    fontsize=6.5,
                    zorder=4,
                )
            if rim_xy is not None and rim_xy.size:
                ax.add_collection(
                    LineCollection(list(rim_xy), colors="black", linewidths=1.6, zorder=3)
                )
            if com_truth_xy is not None:
                ax.plot(*com_truth_xy, marker="*", color="black", markersize=11, zorder=5)
            if com_estimate_xy is not None:
                ax.plot(*com_estimate_xy, marker="P", color="#2ca02c", markersize=9, zorder=5)
            sm = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
            fig.colorbar(sm, ax=ax, shrink=0.8, label=name)
            ax.set_aspect("equal")
            ax.autoscale_view()
            ax.set_title(f"{title}: {name}")
            ax.set_xlabel(f"x in object frame ({units})")
            ax.set_ylabel(f"y ({units})")
        return png_bytes(fig)


# -- ablation --------------------------------------------------------------------------------


def ablation_heatmap_figure(
    x_name: str,
    x_values: Sequence[float],
    y_name: str,
    y_values: Sequence[float],
    share: NDArray[np.float64],
) -> FigureBytes:
    """Share of configurations whose a* differs from the baseline, over two swept axes."""
    if share.shape != (len(y_values), len(x_values)):
        msg = f"share has shape {share.shape}, expected ({len(y_values)}, {len(x_values)})"
        raise ValueError(msg)
    with _style():
        fig = _figure(6.5, 4.0)
        ax = fig.subplots()
        ax.grid(False)
        im = ax.imshow(
            share, cmap=mpl.colormaps["magma_r"], vmin=0.0, vmax=1.0, origin="lower", aspect="auto"
        )
        ax.set_xticks(range(len(x_values)), [f"{v:g}" for v in x_values])
        ax.set_yticks(range(len(y_values)), [f"{v:g}" for v in y_values])
        for r in range(share.shape[0]):
            for c in range(share.shape[1]):
                ax.text(
                    c,
                    r,
                    f"{100 * share[r, c]:.0f}%",
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="white" if share[r, c] > 0.5 else "black",
                )
        ax.set_xlabel(x_name)
        ax.set_ylabel(y_name)
        ax.set_title("configurations where a* changes")
        fig.colorbar(im, ax=ax, label="share of configurations")
        return png_bytes(fig)


__all__ = [
    "DPI",
    "STYLE",
    "ComMarks",
    "FigureBytes",
    "GridCell",
    "ablation_heatmap_figure",
    "basin_figure",
    "com_axis_figure",
    "grid_heatmap_figure",
    "learning_curves_figure",
    "png_bytes",
]
