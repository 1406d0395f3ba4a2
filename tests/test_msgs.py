"""Our message definitions: registered, serializable, and embedded as rosbag2-style schemas."""

from __future__ import annotations

import numpy as np

from comgrasp import wellknown
from comgrasp.msgs import MESSAGE_NAMES, msg_text, schema_text, typestore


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
