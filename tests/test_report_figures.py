"""The report's figures read well: colour maps a red-green colour-blind reader can use, text
large enough at the size the HTML report shows it, no label over another, no basin axis
squeezed onto one point, no reward axis set by the one R_invalid of an invalid trial."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest
from matplotlib.cm import ScalarMappable
from matplotlib.figure import Figure
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from comgrasp.analysis.statistics.stats import mean_ci
from comgrasp.reports import figures as figs

#: Colour maps whose ends or steps a red-green colour-blind reader cannot tell apart
#: (red-yellow-green and the rainbows). Reversed ("_r") names count as their base.
RED_GREEN_MAPS = frozenset(
    {
        "RdYlGn",
        "Spectral",
        "brg",
        "flag",
        "gist_ncar",
        "gist_rainbow",
        "gist_stern",
        "hsv",
        "jet",
        "nipy_spectral",
        "prism",
        "rainbow",
        "turbo",
    }
)
#: The smallest text (CSS px) that reads at 100 % zoom in the HTML report.
MIN_CSS_PX = 11.0


def _hammer_like_cells(nx: int = 6, ny: int = 5, width_m: float = 0.23) -> list[figs.GridCell]:
    """A grid over a hammer-sized footprint: invalid cells, untried ones, Q of both signs."""
    cx, cy = width_m / nx, 0.115 / ny
    rng = np.random.default_rng(4)
    cells = []
    for i in range(nx):
        for j in range(ny):
            valid = (i + j) % 4 != 1
            tried = valid and (i * ny + j) % 3 != 0
            cells.append(
                figs.GridCell(
                    i,
                    j,
                    -width_m / 2 + i * cx,
                    -0.0575 + j * cy,
                    cx,
                    cy,
                    valid,
                    float(rng.uniform()) if tried else None,
                    float(rng.uniform(-250.0, 80.0)) if tried else None,
                    selected=(i, j) == (nx - 2, ny - 2),
                )
            )
    return cells


HEATMAPS = ("grid 6x5", "grid 14x10", "ablation", "ablation, many values")


@functools.cache
def _heatmaps() -> dict[str, Figure]:
    """Each heatmap once per test run (the tests only read them)."""
    share = np.array([[0.0, 0.25, 1.0], [0.5, 0.0, np.nan]])
    return {
        "grid 6x5": figs.draw_grid_heatmap(
            "hammer_a", _hammer_like_cells(), None, com_truth_xy=(0.07, 0.0)
        ),
        "grid 14x10": figs.draw_grid_heatmap(
            "dense", _hammer_like_cells(14, 10, 0.12), None, com_estimate_xy=(0.01, 0.0)
        ),
        "ablation": figs.draw_ablation_heatmap(
            "alpha", [0.01, 0.05, 0.1], "r_drop", [-2000.0, -500.0], share
        ),
        "ablation, many values": figs.draw_ablation_heatmap(
            "r_stable_bonus",
            [float(v) for v in range(-2000, 2001, 250)],
            "gamma",
            [0.0, 0.5, 0.95],
            np.linspace(0.0, 1.0, 51).reshape(3, 17),
        ),
    }


def _texts(fig: Figure) -> list[Text]:
    """The texts a saved figure shows (tick labels out of view have no finite extent)."""
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    found = fig.findobj(lambda a: isinstance(a, Text) and a.get_visible() and bool(a.get_text()))
    return [
        t
        for t in found
        if isinstance(t, Text) and np.isfinite(t.get_window_extent(renderer).get_points()).all()
    ]


def _base(name: str) -> str:
    return name.removesuffix("_r")


def _colour_maps(fig: Figure) -> set[str]:
    """The colour maps of everything the figure colours by value (cells, images, bars)."""
    found = fig.findobj(lambda a: isinstance(a, ScalarMappable) and a.get_array() is not None)
    return {m.get_cmap().name for m in found if isinstance(m, ScalarMappable)}


def test_the_report_colour_maps_are_not_red_green() -> None:
    assert _base(figs.SEQUENTIAL_CMAP) not in RED_GREEN_MAPS
    assert _base(figs.DIVERGING_CMAP) not in RED_GREEN_MAPS
    for name, fig in _heatmaps().items():
        used = _colour_maps(fig)
        assert used, name
        assert {_base(m) for m in used}.isdisjoint(RED_GREEN_MAPS), (name, used)
    grid = _colour_maps(_heatmaps()["grid 6x5"])
    assert grid == {figs.SEQUENTIAL_CMAP, figs.DIVERGING_CMAP}


@pytest.mark.parametrize("name", HEATMAPS)
def test_heatmap_text_reads_at_the_size_the_report_shows_it(name: str) -> None:
    fig = _heatmaps()[name]
    for text in _texts(fig):
        css_px = text.get_fontsize() / 72.0 * figs.DPI * figs.DISPLAY_SCALE
        assert css_px >= MIN_CSS_PX, (name, text.get_text(), text.get_fontsize())


@pytest.mark.parametrize("name", HEATMAPS)
def test_heatmap_labels_do_not_overlap(name: str) -> None:
    fig = _heatmaps()[name]
    texts = _texts(fig)
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts]
    overlapping = [
        (a, b)
        for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2)
        if Bbox.intersection(box_a.shrunk(0.98, 0.98), box_b.shrunk(0.98, 0.98)) is not None
    ]
    assert overlapping == [], name


def test_grid_labels_stay_inside_their_cells() -> None:
    cells = _hammer_like_cells(14, 10, 0.12)
    fig = figs.draw_grid_heatmap("dense", cells, None)
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    for ax in fig.axes[:2]:
        assert ax.texts, "no cell label at all"
        boxes = [
            Bbox(
                ax.transData.transform(
                    [
                        [1000 * c.x0_m, 1000 * c.y0_m],
                        [1000 * (c.x0_m + c.width_m), 1000 * (c.y0_m + c.height_m)],
                    ]
                )
            )
            for c in cells
        ]
        for text in ax.texts:
            ext = text.get_window_extent(renderer)
            assert any(
                b.x0 <= ext.x0 and ext.x1 <= b.x1 and b.y0 <= ext.y0 and ext.y1 <= b.y1
                for b in boxes
            ), text.get_text()


def test_a_basin_of_one_grasp_point_gets_a_readable_x_range() -> None:
    theta, z = [mean_ci([2.0, 2.2, 1.9])], [mean_ci([6e-4, 7e-4, 5e-4])]
    one = figs.draw_basin("one", np.array([0.0575]), ["i=4"], theta, z, figs.ComMarks())
    lo, hi = one.axes[1].get_xlim()
    assert hi - lo >= 2 * 1000 * figs.SINGLE_POINT_HALF_SPAN_M  # mm, not a one-point axis
    assert lo < 57.5 < hi
    grid = figs.draw_basin(
        "grid",
        np.array([0.0575]),
        ["i=4"],
        theta,
        z,
        figs.ComMarks(),
        x_span_m=(-0.115, 0.115),
    )
    lo, hi = grid.axes[1].get_xlim()
    assert lo <= -115.0 and hi >= 115.0  # the grid's whole width, where the column lies


def test_one_invalid_trial_does_not_set_the_reward_axis() -> None:
    trials = np.arange(8, dtype=np.int64)
    rewards = np.array([-1000.0, 120.0, 120.0, -5000.0, 120.0, -1000.0, 120.0, 120.0])
    invalid = [False, False, False, True, False, False, False, False]
    fig = figs.draw_learning_curves(
        "s", trials, ["train"] * 8, rewards, {"(0,1)": np.zeros(8)}, invalid=invalid
    )
    ax_r = fig.axes[0]
    lo, hi = ax_r.get_ylim()
    assert -1500.0 < lo < -1000.0 and 120.0 < hi < 500.0  # set by the executed trials
    legend = ax_r.get_legend()
    assert legend is not None
    notes = [t.get_text() for t in legend.get_texts() if "invalid" in t.get_text()]
    assert notes and "-5000" in notes[0] and "off scale" in notes[0]
    # without invalid trials every reward is drawn to scale
    plain = figs.draw_learning_curves("s", trials, ["train"] * 8, rewards, {"(0,1)": np.zeros(8)})
    assert plain.axes[0].get_ylim()[0] < -5000.0
