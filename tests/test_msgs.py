"""Our message definitions: registered, serializable, and embedded as rosbag2-style schemas."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from comgrasp import wellknown
from comgrasp.msgs import MESSAGE_NAMES, msg_text, schema_text, typestore
from comgrasp.msgs.convert import action_of, outcome_of, stamp_ns, transforms_of


def test_every_topic_type_is_known_to_the_typestore() -> None:
    store = typestore()
    for typename in wellknown.TOPIC_TYPES.values():
        assert typename in store.types, typename


def test_outcome_round_trips_through_cdr() -> None:
    store = typestore()
    types = store.types
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=5), frame_id="link_tcp"
    )
    point = types["geometry_msgs/msg/Point"]
    outcome = types[wellknown.TYPE_OUTCOME](
        header=header,
        episode=1,
        trial=4,
        action=2,
        delta_theta_deg=-3.5,
        delta_z_m=0.001,
        theta_deg=3.5,
        z_m=0.001,
        n_lift=2500,
        valid=True,
        drop=False,
        stable=True,
        regime="stable",
        flag="",
        reward=120.0,
        q_before=6.0,
        q_after=11.985,
        grasp_axis_start=point(x=0.0, y=0.0, z=0.2),
        grasp_axis_end=point(x=0.1, y=0.0, z=0.2),
        lift_axis_start=point(x=0.0, y=0.0, z=0.2),
        lift_axis_end=point(x=0.1, y=0.0, z=0.21),
    )
    data = store.serialize_cdr(outcome, wellknown.TYPE_OUTCOME)
    back = store.deserialize_cdr(bytes(data), wellknown.TYPE_OUTCOME)
    assert back.q_after == 11.985
    assert back.regime == "stable"
    assert np.isclose(back.lift_axis_end.z, 0.21)


def test_schema_text_embeds_dependencies() -> None:
    text = schema_text(wellknown.TYPE_CANDIDATE_ARRAY)
    assert "MSG: comgrasp_msgs/GraspCandidate" in text
    assert "MSG: geometry_msgs/Pose" in text
    for name in MESSAGE_NAMES:
        assert msg_text(name).strip()


def _ns(**kw: object) -> SimpleNamespace:
    return SimpleNamespace(**kw)


def test_stamp_fallback_for_missing_or_unset_stamps() -> None:
    header = _ns(stamp=_ns(sec=2, nanosec=5))
    assert stamp_ns(header) == stamp_ns(header, fallback=9) == 2_000_000_005
    assert stamp_ns(_ns(stamp=_ns(sec=1, nsec=7)), fallback=9) == 1_000_000_007  # ROS 1 name
    assert stamp_ns(_ns(stamp=_ns(sec=0, nanosec=0)), fallback=9) == 9
    assert stamp_ns(None, fallback=9) == 9
    with pytest.raises(AttributeError):
        stamp_ns(None)


def test_transforms_of_ros1_frames_and_unset_stamps() -> None:
    ts = _ns(
        header=_ns(frame_id="/world", stamp=_ns(sec=0, nanosec=0)),
        child_frame_id="/link_base",
        transform=_ns(
            translation=_ns(x=1.0, y=2.0, z=3.0), rotation=_ns(x=0.0, y=0.0, z=0.0, w=1.0)
        ),
    )
    (kept,) = transforms_of(_ns(transforms=[ts]))
    assert (kept.parent, kept.child, kept.stamp_ns) == ("/world", "/link_base", 0)
    (bag,) = transforms_of(_ns(transforms=[ts]), fallback_ns=42, strip_slash=True)
    assert (bag.parent, bag.child, bag.stamp_ns) == ("world", "link_base", 42)
    assert bag.translation == (1.0, 2.0, 3.0) and bag.rotation_xyzw == (0.0, 0.0, 0.0, 1.0)


def test_partial_action_and_outcome_of_a_labs_own_type() -> None:
    msg = _ns(action=3, reward=5.0, grasp_axis_start=_ns(x=0.0, y=0.0, z=1.0))
    with pytest.raises(AttributeError):
        action_of(msg)  # our own type must carry every field
    action = action_of(msg, episode=1, trial=4, phase="validate", partial=True)
    assert (action.episode, action.trial, action.phase, action.action) == (1, 4, "validate", 3)
    assert math.isnan(action.epsilon) and action.q_values == () and not action.explored
    outcome = outcome_of(msg, episode=1, trial=4, partial=True)
    assert (outcome.episode, outcome.trial, outcome.action, outcome.reward) == (1, 4, 3, 5.0)
    assert outcome.grasp_axis_start == (0.0, 0.0, 1.0)
    assert all(math.isnan(v) for v in (*outcome.lift_axis_end, outcome.delta_theta_deg))
    assert (outcome.n_lift, outcome.valid, outcome.drop, outcome.flag) == (0, True, False, "")
    with pytest.raises(AttributeError):
        outcome_of(_ns(reward=1.0), episode=0, trial=0, partial=True)  # no action: nothing said
