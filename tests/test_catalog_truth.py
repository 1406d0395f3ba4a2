"""Catalogue objects no one tuned the twin for, against its truth (docs/twin.md's table):
a wedge in mm, a long cylinder and a concave notched part with a slot, on their own seeds."""

from __future__ import annotations

import math
from typing import Any

import pytest

from comgrasp.sim.catalog_truth import TRUTH_OBJECTS, TRUTH_SEEDS, make_catalog, truth_table
from comgrasp.sim.cell import TwinConfig, run_twin_session

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def table(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    root = tmp_path_factory.mktemp("catalog_truth")
    catalog = make_catalog(root / "objects", root / "stl")
    paths = [
        run_twin_session(
            TwinConfig(object_id=obj.name, strategy=obj.strategy, trials=25, validate=5,
                       seed=seed, catalog=catalog),
            root / f"{obj.name}_{seed}",
        ).path
        for obj in TRUTH_OBJECTS
        for seed in TRUTH_SEEDS
    ]  # fmt: skip
    return {row["object_id"]: row for row in truth_table(paths).iter_rows(named=True)}


def test_perception_identifies_each_object_among_the_builtins(table: dict[str, Any]) -> None:
    for name, row in table.items():
        assert row["identified"] == row["episodes"] == len(TRUTH_SEEDS), name
        assert row["max_pose_error_deg"] < 1.0, name


def test_the_com_interval_covers_the_truth(table: dict[str, Any]) -> None:
    for name, row in table.items():
        assert row["com_with_interval"] == len(TRUTH_SEEDS), name
        assert row["com_covered"] == row["com_with_interval"], name


def test_measured_pitch_matches_the_truth_on_stable_trials(table: dict[str, Any]) -> None:
    with_stable = [n for n, r in table.items() if r["stable_trials"] >= 10]
    assert {"wedge", "notched"} <= set(with_stable)
    for name in with_stable:
        assert table[name]["median_dtheta_err_stable_deg"] < 0.3, name
    # the round cylinder pitches in flat pads at every grasp: its error over all trials
    assert table["cylinder"]["measured_trials"] >= 10
    assert table["cylinder"]["median_dtheta_err_deg"] < 1.0
    assert table["wedge"]["wrong_face_unflagged"] == table["cylinder"]["wrong_face_unflagged"] == 0


def test_pose_error_of_the_concave_part_is_below_2_mm(table: dict[str, Any]) -> None:
    assert table["notched"]["max_pose_error_mm"] < 2.0


@pytest.mark.xfail(
    strict=True,
    reason="point-to-point ICP on the 4 mm voxel model locks one voxel off along the long axis "
    "on seed 101 (3.7-3.9 mm; docs/twin.md); surface_iterations=10 meets it but is off by "
    "default (it worsens a built-in, docs/perception.md)",
)
def test_pose_error_of_the_long_shapes_is_below_2_mm(table: dict[str, Any]) -> None:
    assert all(table[n]["max_pose_error_mm"] < 2.0 for n in ("wedge", "cylinder"))


def test_no_unflagged_wrong_face_on_the_concave_part(table: dict[str, Any]) -> None:
    """The seed's grasp plane straddling the notch's step (seed 102, trial 2, tilted 9 deg)
    is flagged (docs/stability.md, "Two parallel strips"), not counted as measured."""
    assert table["notched"]["wrong_face_unflagged"] == 0
    assert not math.isnan(table["notched"]["median_dtheta_err_deg"])
