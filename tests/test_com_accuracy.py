"""The CoM calibration study's bookkeeping: coverage, the a* map of cells into the object frame."""

from __future__ import annotations

import math

import polars as pl
import pytest

from comgrasp.sim.com_accuracy import (
    _place,
    com_figures,
    com_table,
    markdown_table,
    rule_figures,
)


def test_table_counts_points_errors_and_coverage() -> None:
    rows = pl.DataFrame(
        {
            "session": ["a", "b", "c", "d"],
            "object_id": ["bar", "bar", "bar", "tee"],
            "strategy": ["major-axis", "major-axis", "major-axis", "grid"],
            "seed": [24, 25, 26, 24],
            "point": [True, True, False, False],
            "reason": ["", "", "one side", "one direction"],
            "error_mm": [1.0, 3.0, None, None],
            "covered": [True, False, True, None],
            "width_mm": [10.0, 12.0, None, 80.0],
            "bound": ["two-sided"] * 3 + ["pivot model"],
        }
    )
    table = com_table(rows)
    bar = table.filter(pl.col("object_id") == "bar").row(0, named=True)
    assert (bar["sessions"], bar["points"], bar["covered"], bar["with_interval"]) == (3, 2, 2, 3)
    assert bar["median_abs_error_mm"] == pytest.approx(2.0)
    assert bar["median_width_mm"] == pytest.approx(11.0)  # of the point estimates only
    grid = com_figures(table)["grid"]
    assert grid["points"] == 0 and grid["median_abs_error_mm"] is None  # NaN -> null
    assert "| major-axis | bar | 3 | 2 | 2.0 mm | 3.0 mm | 2/3 | 11.0 mm |" in markdown_table(table)


def test_cells_are_placed_by_the_rigid_map_of_the_tried_ones() -> None:
    angle, shift = 0.7, (0.3, -0.1)

    def to_obj(p: tuple[float, float]) -> tuple[float, float]:
        c, s = math.cos(angle), math.sin(angle)
        return (c * p[0] - s * p[1] + shift[0], s * p[0] + c * p[1] + shift[1])

    base = {(0, 0): (0.5, 0.0), (0, 1): (0.52, 0.03), (1, 0): (0.47, -0.02), (2, 2): (0.4, 0.1)}
    tried = {k: to_obj(base[k]) for k in ((0, 0), (0, 1), (1, 0))}
    placed = _place(base, tried)
    assert placed[(2, 2)] == pytest.approx(to_obj(base[(2, 2)]), abs=1e-12)
    assert _place(base, {(0, 0): tried[(0, 0)]}) == {(0, 0): tried[(0, 0)]}


def test_rule_figures_size_every_region_not_the_points_only() -> None:
    rows = pl.DataFrame(
        {
            "session": ["g1", "g2", "g3", "g4"],
            "strategy": ["grid"] * 4,
            "point": [True, False, False, False],
            "error_mm": [5.0, None, None, None],
            "covered": [True, False, True, None],
            "width_mm": [20.0, 60.0, 160.0, None],
            "area_mm2": [300.0, 2400.0, 16000.0, None],
        }
    )
    grid = rule_figures(rows)["grid"]
    assert (grid["with_interval"], grid["covered"], grid["points"]) == (3, 2, 1)
    assert grid["median_width_mm"] == pytest.approx(60.0)  # over the three regions
    assert grid["median_area_mm2"] == pytest.approx(2400.0)
    assert grid["misses"] == ["g2"]
    assert grid["median_abs_error_mm"] == grid["max_abs_error_mm"] == pytest.approx(5.0)
