"""The identify policy's choices (bisect the sign bracket, separate the ties, exploit)."""

from __future__ import annotations

import math

import pytest

from comgrasp.protocol.policy_identify import (
    IdentifyParams,
    Observation,
    choose,
    params_of,
    replay_choices,
)

OFFSETS = [-0.04, -0.02, 0.0, 0.02, 0.04]
ALL = [0, 1, 2, 3, 4]


def test_bisects_then_separates_then_exploits() -> None:
    params = IdentifyParams(held_deg=2.0, repeats=2)
    assert choose(OFFSETS, ALL, [], params) == choose(OFFSETS, ALL, [], params)
    first = choose(OFFSETS, ALL, [], params)
    assert (first.index, first.step) == (2, "bisect")  # the middle of the axis
    # offset 0 pitched "beyond": the CoM lies below 0; the untried middle of what is left
    seen = [Observation(2, 12.0)]
    nxt = choose(OFFSETS, ALL, seen, params)
    assert nxt.step == "bisect" and nxt.index == 1
    seen.append(Observation(1, -8.0))  # -0.02 before it: the CoM is in (-0.02, 0)
    # no offset strictly inside: nothing to bisect or separate, exploit the least pitch
    out = choose(OFFSETS, ALL, seen, params)
    assert (out.index, out.step) == (1, "exploit")
    # a held offset in the bracket is repeated before it is exploited
    seen = [Observation(2, 10.0), Observation(0, -9.0), Observation(1, 0.5)]
    sep = choose(OFFSETS, ALL, seen, params)
    assert (sep.index, sep.step) == (1, "separate")
    seen.append(Observation(1, 0.7))
    assert choose(OFFSETS, ALL, seen, params) == choose(OFFSETS, ALL, seen, params)
    assert choose(OFFSETS, ALL, seen, params).step == "exploit"


def test_unmeasured_trials_and_contradicting_signs() -> None:
    params = IdentifyParams()
    # a drop (NaN pitch) counts as tried, tells no side
    seen = [Observation(2, math.nan)]
    assert choose(OFFSETS, ALL, seen, params).index != 2
    # signs that disagree open the whole axis again (no crash, still a valid choice)
    seen = [Observation(0, 9.0), Observation(4, -9.0)]
    assert choose(OFFSETS, ALL, seen, params).index in (1, 2, 3)
    with pytest.raises(ValueError, match="no allowed"):
        choose(OFFSETS, [], [], params)
    with pytest.raises(ValueError, match="repeats"):
        IdentifyParams(repeats=0)


def test_replay_and_config() -> None:
    params = IdentifyParams()
    pitches = {0: -20.0, 1: -9.0, 2: 0.4, 3: 9.0, 4: 20.0}
    actions: list[int] = []
    seen: list[Observation] = []
    for _ in range(8):
        a = choose(OFFSETS, ALL, seen, params).index
        actions.append(a)
        seen.append(Observation(a, pitches[a]))
    assert replay_choices(OFFSETS, ALL, actions, [pitches[a] for a in actions], params) == actions
    assert actions[-1] == 2 and len(set(actions)) < 5
    assert params_of({"name": "identify", "held_deg": 3.0, "repeats": 1}) == IdentifyParams(3.0, 1)
    assert params_of({"epsilon": 1.0}) is None


def test_the_session_config_names_a_non_default_policy_and_yaw_bins_only() -> None:
    from comgrasp.sim.cell import TwinConfig

    seed = TwinConfig().to_config()
    assert "name" not in seed["policy"] and "state_yaw_bins" not in seed  # the seed's bytes
    cfg = TwinConfig(exploration="identify", state_yaw_bins="centred").to_config()
    assert cfg["policy"]["name"] == "identify" and cfg["state_yaw_bins"] == "centred"
    assert params_of(cfg["policy"]) == IdentifyParams()
    assert TwinConfig(state_yaw_bins="centred").settings().state_yaw_bins == "centred"
    with pytest.raises(ValueError, match="major axis"):
        TwinConfig(exploration="identify", strategy="grid")
