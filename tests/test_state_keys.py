"""Q-table state keys follow the seed's bins (yaw 45 deg, offset 5 mm)."""

from __future__ import annotations

import math

import pytest

from comgrasp.grasping.state_keys import grid_key, major_axis_key, offset_bin, yaw_bin


def test_bins() -> None:
    assert yaw_bin(0.0) == 0
    assert yaw_bin(math.radians(44.9)) == 0
    assert yaw_bin(math.radians(45.0)) == 45
    assert yaw_bin(math.radians(-10.0)) == 315
    assert offset_bin(0.0) == 0
    assert offset_bin(0.0049) == 0
    assert offset_bin(0.005) == 5
    assert offset_bin(-0.001) == -5


def test_keys_are_canonical_text() -> None:
    assert major_axis_key("bar", 0.1) == "bar|yaw=0|off=0"
    assert grid_key("tee", 0.0, 2, 1, 4, 3) == "tee|yaw=0|off=0|i=2|j=1|nx=4|ny=3"
    with pytest.raises(ValueError, match="outside"):
        grid_key("tee", 0.0, 4, 1, 4, 3)


def test_centred_yaw_bins_keep_a_noisy_placement_in_one_state() -> None:
    from comgrasp.grasping.state_keys import YAW_BINS_CENTRED

    # the seed's floor splits -0.005 rad and +0.005 rad into yaw=315 and yaw=0
    assert {yaw_bin(-0.005), yaw_bin(0.005)} == {315, 0}
    assert {yaw_bin(-0.005, YAW_BINS_CENTRED), yaw_bin(0.005, YAW_BINS_CENTRED)} == {0}
    assert yaw_bin(math.radians(22.4), YAW_BINS_CENTRED) == 0
    assert yaw_bin(math.radians(22.6), YAW_BINS_CENTRED) == 45
    assert yaw_bin(math.radians(350.0), YAW_BINS_CENTRED) == 0
    assert major_axis_key("b", -0.005, yaw_bins=YAW_BINS_CENTRED) == "b|yaw=0|off=0"
    assert grid_key("t", -0.005, 1, 1, 2, 2, yaw_bins=YAW_BINS_CENTRED).startswith("t|yaw=0|")
    with pytest.raises(ValueError, match="state_yaw_bins"):
        yaw_bin(0.0, "round")
