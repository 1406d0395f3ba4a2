"""The report's figures: matplotlib (Agg, no pyplot state), deterministic PNG and SVG bytes.

Each figure function returns :class:`FigureBytes`: the 200-dpi PNG (usable wherever bytes
are, e.g. ``IPython.display.Image``) with the SVG of the same figure for print beside it.
Determinism: a fixed style (DejaVu Sans, which matplotlib ships; fixed DPI and size), no
date or software version in the PNG or SVG metadata, a fixed SVG hash salt, inputs sorted by
the caller. The same arrays give the same bytes with the same matplotlib.
"""

from __future__ import annotations

import io
import itertools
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
from matplotlib.text import Text
from matplotlib.ticker import MaxNLocator
from matplotlib.transforms import Bbox
from numpy.typing import NDArray

from comgrasp.analysis.statistics.stats import MetricSummary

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
#: Colour maps readable with red-green colour blindness: a perceptually uniform sequential
#: map for shares and rates, a purple-orange diverging map (white at 0) for signed Q.
SEQUENTIAL_CMAP = "viridis"
DIVERGING_CMAP = "PuOr"
#: The HTML report shows a figure at this fraction of its PNG's pixels (200 dpi shown at 100
#: CSS px per inch, sharp on high-density screens), so a figure's text reads like the page's.
DISPLAY_SCALE = 0.5
#: The smallest text a figure draws (8 pt shows at 11 CSS px at ``DISPLAY_SCALE``).
MIN_FONT_PT = 8.0
INVALID_COLOUR = "#7f7f7f"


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
        fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)  # a renderer, so labels can be measured before saving
    return fig


def _text_colour(rgba: tuple[float, float, float, float]) -> str:
    """Black on light faces, white on dark ones (relative luminance of the sRGB face)."""

    def linear(c: float) -> float:
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (linear(float(c)) for c in rgba[:3])
    return "black" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.18 else "white"


@dataclass
class _CellLabel:
    """A label drawn in a cell (its data-coordinate box ``x0, y0, x1, y1``) and the shorter
    texts to fall back to when it does not fit."""

    text: Text
    cell: tuple[float, float, float, float]
    shorter: tuple[str, ...] = ()


def _fit_labels(fig: Figure, labels: Sequence[_CellLabel]) -> None:
    """Shorten every label that overflows its cell, and drop it when even the shortest does
    (the number stays in the table): no label covers another or its neighbour's cell."""
    if not labels:
        return
    fig.draw_without_rendering()  # runs the layout: the extents below are the saved ones
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    for label in labels:
        x0, y0, x1, y1 = label.cell
        assert label.text.axes is not None
        box = Bbox(label.text.axes.transData.transform([[x0, y0], [x1, y1]]))
        for fallback in (*label.shorter, None):
            ext = label.text.get_window_extent(renderer)
            inside = ext.x0 >= box.x0 and ext.x1 <= box.x1 and ext.y0 >= box.y0 and ext.y1 <= box.y1
            if inside:
                break
            if fallback is None:
                label.text.remove()
                break
            label.text.set_text(fallback)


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


def _reward_window(
    rewards: NDArray[np.float64], invalid: NDArray[np.bool_]
) -> tuple[float, float, float] | None:
    """(bottom, top, pad) of a reward axis set by the executed trials, when an invalid
    trial's R_invalid lies outside their range (else None: every point is drawn to scale)."""
    shown = rewards[~invalid & np.isfinite(rewards)]
    off = rewards[invalid & np.isfinite(rewards)]
    if not shown.size or not off.size:
        return None
    lo, hi = float(shown.min()), float(shown.max())
    if ((off >= lo) & (off <= hi)).all():
        return None
    pad = 0.08 * max(hi - lo, 0.1 * max(abs(lo), abs(hi)), 1.0)
    return lo - 2.0 * pad, hi + 2.0 * pad, pad


def _plot_rewards(
    ax: Any,
    trials: NDArray[np.int64],
    phases: Sequence[str],
    rewards: NDArray[np.float64],
    invalid: NDArray[np.bool_],
) -> None:
    """Rewards by phase; invalid trials (R_invalid, no grasp) as grey triangles, at the
    axis's edge with an "off scale" legend entry when their reward would stretch it."""
    for phase in sorted(set(phases)):
        mask = np.array([p == phase for p in phases], dtype=bool) & ~invalid
        if mask.any():
            ax.scatter(
                trials[mask],
                rewards[mask],
                s=14,
                color=PHASE_COLOURS.get(phase, "#7f7f7f"),
                label=phase,
                zorder=3,
            )
    if not invalid.any():
        return
    window = _reward_window(rewards, invalid)
    values = ", ".join(f"{v:g}" for v in sorted(set(rewards[invalid].tolist())))
    ys = rewards[invalid]
    label = f"invalid (R = {values})"
    if window is not None:
        lo, hi, pad = window
        ys = np.clip(ys, lo + pad, hi - pad)  # a band at the edge, apart from the data
        label = f"invalid (R = {values}),\ndrawn at the edge:\noff scale"
        ax.set_ylim(lo, hi)
    ax.scatter(trials[invalid], ys, s=22, marker="v", color=INVALID_COLOUR, label=label, zorder=3)


def draw_learning_curves(
    title: str,
    trials: NDArray[np.int64],
    phases: Sequence[str],
    rewards: NDArray[np.float64],
    q_by_choice: Mapping[str, NDArray[np.float64]],
    *,
    invalid: Sequence[bool] | None = None,
) -> Figure:
    """Reward per trial (by phase) and the Q of each action/cell after every trial (linear
    axes, integer trial ticks, legends beside the axes). ``invalid``: trials of an invalid
    choice, whose R_invalid is marked apart so that it does not set the reward axis."""
    mask = np.zeros(len(trials), dtype=bool) if invalid is None else np.asarray(invalid, bool)
    with _style():
        fig = _figure(9.0, 5.0)
        ax_r, ax_q = fig.subplots(2, 1, sharex=True)
        _plot_rewards(ax_r, trials, phases, rewards, mask)
        ax_r.set_ylabel("reward")
        ax_r.set_title(f"{title}: reward per trial")
        _legend_outside(ax_r, title="phase")
        cmap = mpl.colormaps["tab10" if len(q_by_choice) <= 10 else SEQUENTIAL_CMAP]
        for k, (label, q) in enumerate(q_by_choice.items()):
            colour = cmap(k if len(q_by_choice) <= 10 else k / max(1, len(q_by_choice) - 1))
            ax_q.step(trials, q, where="post", color=colour, label=label, linewidth=1.2)
        ax_q.set_xlabel("trial")
        ax_q.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax_q.set_ylabel("Q after the trial")
        ax_q.set_title("Q of each action / cell")
        if q_by_choice:
            _legend_outside(ax_q, title="action / cell", ncols=1 + (len(q_by_choice) - 1) // 12)
        return fig


def learning_curves_figure(
    title: str,
    trials: NDArray[np.int64],
    phases: Sequence[str],
    rewards: NDArray[np.float64],
    q_by_choice: Mapping[str, NDArray[np.float64]],
    *,
    invalid: Sequence[bool] | None = None,
) -> FigureBytes:
    """:func:`draw_learning_curves` as PNG and SVG bytes."""
    return png_bytes(
        draw_learning_curves(title, trials, phases, rewards, q_by_choice, invalid=invalid)
    )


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


#: Half the x range (m) of a basin whose choices all grasp at one offset: 10 mm.
SINGLE_POINT_HALF_SPAN_M = 0.01


def _cover_x(
    ax: Any, xs: NDArray[np.float64], span: tuple[float, float] | None, half: float
) -> None:
    """Widen the x axis to ``span`` (e.g. the grid's extent), and never let it shrink to one
    point: with one distinct x and no wider span, ``half`` either side of it."""
    lo, hi = (float(v) for v in ax.get_xlim())
    finite = np.unique(xs[np.isfinite(xs)])
    if span is not None:
        lo, hi = min(lo, span[0]), max(hi, span[1])
    if finite.size < 2 and hi - lo < 2 * half:
        centre = float(finite[0]) if finite.size else 0.5 * (lo + hi)
        lo, hi = min(lo, centre - half), max(hi, centre + half)
    ax.set_xlim(lo, hi)


def draw_basin(
    title: str,
    x_m: NDArray[np.float64],
    labels: Sequence[str],
    theta: Sequence[MetricSummary],
    z: Sequence[MetricSummary],
    marks: ComMarks,
    *,
    xlabel: str = "grasp offset (mm)",
    x_scale: float = 1000.0,
    x_span_m: tuple[float, float] | None = None,
    theta_stab_deg: float = 5.0,
    z_stab_m: float = 0.005,
) -> Figure:
    """Θ and Z (in mm) against the grasp offset (``x_m`` times ``x_scale``: mm by default)
    with 95% interval bars (not below zero: both are absolute values), the stability
    thresholds and the CoM lines. ``x_span_m``: the range the x axis covers at least (the
    grid's extent), so a single measured column is shown where it lies on the object."""
    xs = x_scale * np.asarray(x_m, dtype=np.float64)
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
        span = None if x_span_m is None else (x_scale * x_span_m[0], x_scale * x_span_m[1])
        _cover_x(ax_z, xs, span, x_scale * SINGLE_POINT_HALF_SPAN_M)
        ax_t.set_title(f"{title}: stability basin")
        ax_z.set_xlabel(xlabel)
        return fig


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
    x_span_m: tuple[float, float] | None = None,
    theta_stab_deg: float = 5.0,
    z_stab_m: float = 0.005,
) -> FigureBytes:
    """:func:`draw_basin` as PNG and SVG bytes."""
    fig = draw_basin(
        title,
        x_m,
        labels,
        theta,
        z,
        marks,
        xlabel=xlabel,
        x_scale=x_scale,
        x_span_m=x_span_m,
        theta_stab_deg=theta_stab_deg,
        z_stab_m=z_stab_m,
    )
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


#: Size of the labels in heatmap cells (the smallest text of the report's figures).
CELL_FONT_PT = MIN_FONT_PT


def _extent(
    cells: Sequence[GridCell], k: float, outline_xy: NDArray[np.float64] | None
) -> tuple[float, float]:
    """(width, height) of what a heatmap panel draws, in the drawn units."""
    xs = [k * c.x0_m for c in cells] + [k * (c.x0_m + c.width_m) for c in cells]
    ys = [k * c.y0_m for c in cells] + [k * (c.y0_m + c.height_m) for c in cells]
    if outline_xy is not None and outline_xy.size:
        pts = outline_xy.reshape(-1, 2)
        xs += [float(pts[:, 0].min()), float(pts[:, 0].max())]
        ys += [float(pts[:, 1].min()), float(pts[:, 1].max())]
    if not xs:
        return 1.0, 1.0
    return max(max(xs) - min(xs), 1e-9), max(max(ys) - min(ys), 1e-9)


def _heatmap_cell(
    ax: Any, c: GridCell, k: float, value: float | None, face: Any, hatch: str
) -> _CellLabel:
    """One cell: its rectangle and its label ("(i,j)" over the value, or the value alone)."""
    rect = Rectangle(
        (k * c.x0_m, k * c.y0_m),
        k * c.width_m,
        k * c.height_m,
        facecolor=face,
        edgecolor="black" if c.selected else "#555555",
        linewidth=2.0 if c.selected else 0.6,
        hatch=hatch,
        zorder=2,
    )
    ax.add_patch(rect)
    text = "invalid" if not c.valid else ("—" if value is None else f"{value:.2g}")
    behind = {"boxstyle": "square,pad=0.1", "facecolor": "white", "edgecolor": "none"}
    label = ax.text(
        k * (c.x0_m + c.width_m / 2),
        k * (c.y0_m + c.height_m / 2),
        f"({c.i},{c.j})\n{text}",
        ha="center",
        va="center",
        fontsize=CELL_FONT_PT,
        color="black" if hatch else _text_colour(mpl.colors.to_rgba(face)),
        bbox=behind if hatch else None,
        zorder=4,
    )
    x0, y0 = k * c.x0_m, k * c.y0_m
    return _CellLabel(label, (x0, y0, x0 + k * c.width_m, y0 + k * c.height_m), (text,))


def draw_grid_heatmap(
    title: str,
    cells: Sequence[GridCell],
    outline_xy: NDArray[np.float64] | None,
    *,
    rim_xy: NDArray[np.float64] | None = None,
    com_truth_xy: tuple[float, float] | None = None,
    com_estimate_xy: tuple[float, float] | None = None,
    units: str = "m",
) -> Figure:
    """Success rate over Q per cell, on the object's footprint (projected mesh, its rim);
    metres (``units="m"``) are drawn in mm, as every length the report shows.

    The two panels are stacked, each as wide as the page allows, so the cells are large
    enough for their labels; a label that does not fit its cell is shortened to the value,
    else left out (Table 5.2 has every number). Colour maps: ``SEQUENTIAL_CMAP`` for the
    success rate, ``DIVERGING_CMAP`` (white at 0) for Q; both readable without red-green
    vision."""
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
    width, height = _extent(cells, k, outline_xy)
    panel_in = min(max(6.4 * height / width, 1.8), 4.0) + 1.1  # axes + title and x label
    with _style():
        fig = _figure(9.0, 2 * panel_in)
        axes = fig.subplots(2, 1)
        qs = [c.q for c in cells if c.q is not None and c.valid]
        q_lo, q_hi = (min(qs), max(qs)) if qs else (-1.0, 1.0)
        if q_lo >= 0.0:
            q_lo = -1.0
        if q_hi <= 0.0:
            q_hi = 1.0
        panels = (
            ("success rate", mpl.colormaps[SEQUENTIAL_CMAP], Normalize(0.0, 1.0), "success_rate"),
            ("final Q", mpl.colormaps[DIVERGING_CMAP], TwoSlopeNorm(0.0, q_lo, q_hi), "q"),
        )
        labels: list[_CellLabel] = []
        for ax, (name, cmap, norm, attr) in zip(axes, panels, strict=True):
            ax.grid(False)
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
                labels.append(_heatmap_cell(ax, c, k, value, face, hatch))
            if rim_xy is not None and rim_xy.size:
                ax.add_collection(
                    LineCollection(list(rim_xy), colors="black", linewidths=1.6, zorder=3)
                )
            if com_truth_xy is not None:
                ax.plot(*com_truth_xy, marker="*", color="black", markersize=11, zorder=5)
            if com_estimate_xy is not None:
                ax.plot(*com_estimate_xy, marker="P", color="#e66101", markersize=9, zorder=5)
            sm = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
            fig.colorbar(sm, ax=ax, shrink=0.9, label=name)
            ax.set_aspect("equal")
            ax.autoscale_view()
            ax.set_title(f"{title}: {name}")
            ax.set_xlabel(f"x in object frame ({units})")
            ax.set_ylabel(f"y ({units})")
        _fit_labels(fig, labels)
        return fig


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
    """:func:`draw_grid_heatmap` as PNG and SVG bytes."""
    fig = draw_grid_heatmap(
        title,
        cells,
        outline_xy,
        rim_xy=rim_xy,
        com_truth_xy=com_truth_xy,
        com_estimate_xy=com_estimate_xy,
        units=units,
    )
    return png_bytes(fig)


# -- ablation --------------------------------------------------------------------------------


def _untangle_ticks(fig: Figure, ax: Any) -> None:
    """Turn the x tick labels upright when any two of them overlap (many or long swept
    values)."""
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels() if t.get_text()]
    if any(a.x1 > b.x0 for a, b in itertools.pairwise(boxes)):
        for t in ax.get_xticklabels():
            t.set_rotation(90)


def draw_ablation_heatmap(
    x_name: str,
    x_values: Sequence[float],
    y_name: str,
    y_values: Sequence[float],
    share: NDArray[np.float64],
) -> Figure:
    """Share of configurations whose a* differs from the baseline, over two swept axes
    (``SEQUENTIAL_CMAP``; a cell's percentage where it fits, else only its colour)."""
    if share.shape != (len(y_values), len(x_values)):
        msg = f"share has shape {share.shape}, expected ({len(y_values)}, {len(x_values)})"
        raise ValueError(msg)
    with _style():
        fig = _figure(6.5, 4.0)
        ax = fig.subplots()
        ax.grid(False)
        cmap = mpl.colormaps[SEQUENTIAL_CMAP]
        im = ax.imshow(share, cmap=cmap, vmin=0.0, vmax=1.0, origin="lower", aspect="auto")
        ax.set_xticks(range(len(x_values)), [f"{v:g}" for v in x_values])
        ax.set_yticks(range(len(y_values)), [f"{v:g}" for v in y_values])
        labels: list[_CellLabel] = []
        for r in range(share.shape[0]):
            for c in range(share.shape[1]):
                value = share[r, c]
                text = ax.text(
                    c,
                    r,
                    "—" if not math.isfinite(value) else f"{100 * value:.0f}%",
                    ha="center",
                    va="center",
                    fontsize=CELL_FONT_PT,
                    color=_text_colour(cmap(value)) if math.isfinite(value) else "black",
                )
                labels.append(_CellLabel(text, (c - 0.5, r - 0.5, c + 0.5, r + 0.5)))
        ax.set_xlabel(x_name)
        ax.set_ylabel(y_name)
        ax.set_title("configurations where a* changes")
        fig.colorbar(im, ax=ax, label="share of configurations")
        _untangle_ticks(fig, ax)
        _fit_labels(fig, labels)
        return fig


def ablation_heatmap_figure(
    x_name: str,
    x_values: Sequence[float],
    y_name: str,
    y_values: Sequence[float],
    share: NDArray[np.float64],
) -> FigureBytes:
    """:func:`draw_ablation_heatmap` as PNG and SVG bytes."""
    return png_bytes(draw_ablation_heatmap(x_name, x_values, y_name, y_values, share))


__all__ = [
    "DISPLAY_SCALE",
    "DIVERGING_CMAP",
    "DPI",
    "MIN_FONT_PT",
    "SEQUENTIAL_CMAP",
    "STYLE",
    "ComMarks",
    "FigureBytes",
    "GridCell",
    "ablation_heatmap_figure",
    "basin_figure",
    "com_axis_figure",
    "draw_ablation_heatmap",
    "draw_basin",
    "draw_grid_heatmap",
    "draw_learning_curves",
    "grid_heatmap_figure",
    "learning_curves_figure",
    "png_bytes",
]
