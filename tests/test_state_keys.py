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
