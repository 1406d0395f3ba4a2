"""Lab behaviours the ROS 2 bridge must record right, as scripts of messages.

A :class:`LabScript` is what a lab's nodes publish: (publish time, topic, type, CDR bytes).
The same script is fed to :class:`~comgrasp.recorder.ros2_core.BridgeCore` offline (arrival
time = publish time) and published live by ``tests/ros2_publisher.py script``.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comgrasp import wellknown as wk
from comgrasp.recorder import ros_messages as rm
from comgrasp.records import Transform
from factories import action_record, bar_candidates, outcome_record

NS = 1_000_000_000
BASE_NS = 1_700_000_000 * NS
OBJECT = "bar_a"
CANDIDATES = bar_candidates(invalid=())


def reward_of(trial: int) -> float:
    """The reward the scripted learning node reports for a trial's action (distinct)."""
    return 100.0 + trial


@dataclass
class LabScript:
    """Messages a lab publishes, in publish order."""

    lines: list[tuple[float, str, str, bytes, str]] = field(default_factory=list)

    def add(self, t: float, topic: str, typename: str, msg: Any, *, checkpoint: str = "") -> None:
        """Publish ``msg`` (a typestore message or CDR bytes) at ``t`` s."""
        data = msg if isinstance(msg, bytes) else bytes(rm.serialize(msg, typename))
        self.lines.append((t, topic, typename, data, checkpoint))

    def event(
        self,
        t: float,
        name: str,
        trial: int,
        *,
        episode: int = 0,
        detail: str = "",
        stamp_t: float | None = None,
        checkpoint: str = "",
    ) -> None:
        """A TrialEvent stamped ``stamp_t`` (default ``t``)."""
        msg = rm.event_msg(
            name,
            episode=episode,
            trial=trial,
            phase=wk.PHASE_TRAIN,
            detail=detail,
            stamp_ns=stamp(stamp_t if stamp_t is not None else t),
        )
        self.add(t, wk.TOPIC_TRIAL_EVENT, wk.TYPE_TRIAL_EVENT, msg, checkpoint=checkpoint)

    def sorted(self) -> list[tuple[float, str, str, bytes, str]]:
        """The lines by publish time (stable)."""
        return sorted(self.lines, key=lambda line: line[0])

    def write(self, path: Path) -> Path:
        """The script file ``ros2_publisher.py script`` reads."""
        with path.open("w", encoding="utf-8") as out:
            for t, topic, typename, data, checkpoint in self.sorted():
                line = {"t": t, "topic": topic, "type": typename}
                line["cdr"] = base64.b64encode(data).decode("ascii")
                if checkpoint:
                    line["checkpoint"] = checkpoint
                out.write(json.dumps(line) + "\n")
        return path

    @property
    def topics(self) -> set[str]:
        """Every topic the script publishes on."""
        return {line[1] for line in self.lines}


def stamp(t: float) -> int:
    """Header stamp of a message published at ``t`` s of a script."""
    return BASE_NS + round(t * NS)


def _cloud(seed: int, t: float) -> bytes:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.05, 0.25, (12, 16, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
    cloud = rm.cloud_cdr(
        rm.copy_cloud(pts, rgb), frame_id=wk.FRAME_IN_HAND_OPTICAL, stamp_ns=stamp(t)
    )
    return bytes(cloud)


def _action(trial: int, t: float, *, action: int, episode: int = 0) -> Any:
    record = action_record(episode, trial, action, phase=wk.PHASE_TRAIN, state_key=f"{OBJECT}|0|0")
    return rm.action_msg(record, stamp_ns=stamp(t))


def _outcome(trial: int, t: float, *, action: int, episode: int = 0) -> Any:
    """The outcome of the trial whose action was ``action`` (its reward tells them apart)."""
    record = outcome_record(
        episode,
        trial,
        action,
        delta_theta_deg=2.0,
        delta_z_m=0.001,
        n_lift=2500,
        reward=reward_of(action),
    )
    return rm.outcome_msg(record, stamp_ns=stamp(t))


def _tf(t: float) -> Any:
    tf = Transform(wk.FRAME_BASE, wk.FRAME_TCP, (0.3, 0.0, 0.2), (0, 0, 0, 1), stamp(t))
    return rm.tf_message([tf])


#: A topic beyond the roles (``topics_extra``) in the quirky lab: joint states at 10 Hz.
JOINT_STATES = "/joint_states"
TYPE_JOINT_STATE = "sensor_msgs/msg/JointState"


def _joint_state(t: float) -> Any:
    from comgrasp.msgs import typestore

    store = typestore()
    return store.types[TYPE_JOINT_STATE](
        header=rm.header(stamp(t), ""),
        name=["joint1", "joint2"],
        position=np.array([0.1, t], dtype=np.float64),
        velocity=np.zeros(2, dtype=np.float64),
        effort=np.zeros(0, dtype=np.float64),
    )


def quirky_expected() -> dict[str, list[Any]]:
    """What a recorder must make of :func:`quirky_lab`, per trial: its status, action and
    reward (trial 2 has no action, trial 4 is aborted by the idle timeout)."""
    return {
        "status": ["complete", "complete", "incomplete", "complete", "aborted"],
        "action": [0, 1, None, 3, 4],
        "reward": [reward_of(k) for k in range(4)] + [None],
    }


def quirky_lab(*, ids: bool = True, tf_after_s: float = 4.5) -> LabScript:
    """Five trials of a lab that is not the happy path (issue 19, cases 1, 2, 3 and 10).

    - every outcome comes from a learning node 150 ms after the executor's ``trial_end``,
      after the next trial's ``trial_begin`` and action (trials 0, 1, 3);
    - trial 2 has no action; trial 3 begins twice;
    - in trial 4 the grasp executor dies after the grasp cloud while /tf goes on;
    - the candidate set is in frame ``world``; milestones carry their own trial and detail.

    ``ids=False``: a lab that leaves every trial id at 0 (assignment by stamp).
    """
    script = LabScript()
    tid = (lambda k: k) if ids else (lambda k: 0)
    script.event(0.0, wk.EVENT_EPISODE_BEGIN, 0)
    cands = rm.candidate_array(
        CANDIDATES,
        object_id=OBJECT,
        strategy=wk.STRATEGY_MAJOR_AXIS,
        stamp_ns=stamp(0.02),
        frame_id="world",
    )
    script.add(0.02, wk.TOPIC_CANDIDATES, wk.TYPE_CANDIDATE_ARRAY, cands)
    end_t = 0.0
    for k in range(5):
        start = 0.1 + 0.4 * k
        script.event(start, wk.EVENT_TRIAL_BEGIN, tid(k))
        if k == 3:
            script.event(start + 0.02, wk.EVENT_TRIAL_BEGIN, tid(k))
        if k != 2:
            script.add(
                start + 0.03,
                wk.TOPIC_ACTION,
                wk.TYPE_ACTION,
                _action(tid(k), start + 0.03, action=k),
            )
        script.add(start + 0.08, wk.TOPIC_CLOUD_GRASP, wk.TYPE_POINTCLOUD2, _cloud(k, start + 0.08))
        script.event(start + 0.08, wk.EVENT_GRASP_CLOSED, tid(k), detail=f"closed {k}")
        if k == 4:
            end_t = start + 0.08 + tf_after_s  # the executor died; /tf goes on
            break
        script.add(
            start + 0.2, wk.TOPIC_CLOUD_LIFT, wk.TYPE_POINTCLOUD2, _cloud(10 + k, start + 0.2)
        )
        script.event(start + 0.2, wk.EVENT_LIFT_DONE, tid(k))
        script.event(start + 0.3, wk.EVENT_TRIAL_END, tid(k))
        script.add(
            start + 0.45,
            wk.TOPIC_OUTCOME,
            wk.TYPE_OUTCOME,
            _outcome(tid(k), start + 0.45, action=k),
        )
    t = 0.0
    while t <= end_t:
        script.add(t, wk.TOPIC_TF, wk.TYPE_TFMESSAGE, _tf(t))
        if round(t * 50) % 5 == 0:
            script.add(t, JOINT_STATES, TYPE_JOINT_STATE, _joint_state(t))
        t = round(t + 0.02, 6)
    return script


def late_start_lab(*, checkpoint: str = "", end_checkpoint: str = "") -> tuple[LabScript, float]:
    """Three trials; a recorder that starts during trial 1 (at the returned time) sees the
    rest of trial 1 (lift cloud, milestone, outcome, trial_end) before trial 2 begins.

    ``checkpoint``: the script pauses there (the live test starts the recorder meanwhile);
    ``end_checkpoint``: it pauses again after trial 2's trial_end. The candidate set is
    published once, at the start (a latched publisher in the live test).
    """
    script = LabScript()
    script.event(0.0, wk.EVENT_EPISODE_BEGIN, 0)
    cands = rm.candidate_array(
        CANDIDATES, object_id=OBJECT, strategy=wk.STRATEGY_MAJOR_AXIS, stamp_ns=stamp(0.02)
    )
    script.add(0.02, wk.TOPIC_CANDIDATES, wk.TYPE_CANDIDATE_ARRAY, cands)
    start_at = 0.0
    for k in range(3):
        start = 0.1 + 0.5 * k
        script.event(start, wk.EVENT_TRIAL_BEGIN, k)
        script.add(
            start + 0.03, wk.TOPIC_ACTION, wk.TYPE_ACTION, _action(k, start + 0.03, action=k)
        )
        mark = checkpoint if k == 1 else ""
        script.add(
            start + 0.08,
            wk.TOPIC_CLOUD_GRASP,
            wk.TYPE_POINTCLOUD2,
            _cloud(k, start + 0.08),
            checkpoint=mark,
        )
        if k == 1:
            start_at = start + 0.1
        script.add(
            start + 0.2, wk.TOPIC_CLOUD_LIFT, wk.TYPE_POINTCLOUD2, _cloud(10 + k, start + 0.2)
        )
        script.event(start + 0.2, wk.EVENT_LIFT_DONE, k)
        script.add(
            start + 0.3, wk.TOPIC_OUTCOME, wk.TYPE_OUTCOME, _outcome(k, start + 0.3, action=k)
        )
        script.event(
            start + 0.35, wk.EVENT_TRIAL_END, k, checkpoint=end_checkpoint if k == 2 else ""
        )
    for i in range(90):
        t = round(0.02 * i, 6)
        script.add(t, wk.TOPIC_TF, wk.TYPE_TFMESSAGE, _tf(t))
    return script, start_at


def default_ids_lab(
    *,
    trials: int = 5,
    tf: bool = True,
    begin: str = wk.EVENT_TRIAL_BEGIN,
    end: str = wk.EVENT_TRIAL_END,
) -> LabScript:
    """A lab numbering trials from 0 whose learning node leaves the outcome's ids at their
    defaults (0, 0): trial 0's outcome matches by chance, the others do not (issue 26).

    Each outcome comes 0.15 s after its trial_end, before the next trial_begin; ``tf=False``
    publishes no /tf (every trial then lacks it); ``begin``/``end``: the lab's names of the
    trial boundaries (``start``/``stop`` in labs whose bags import with them).
    """
    script = LabScript()
    script.event(0.0, wk.EVENT_EPISODE_BEGIN, 0)
    cands = rm.candidate_array(
        CANDIDATES, object_id=OBJECT, strategy=wk.STRATEGY_MAJOR_AXIS, stamp_ns=stamp(0.02)
    )
    script.add(0.02, wk.TOPIC_CANDIDATES, wk.TYPE_CANDIDATE_ARRAY, cands)
    for k in range(trials):
        start = 0.1 + 0.6 * k
        script.event(start, begin, k)
        script.add(
            start + 0.03, wk.TOPIC_ACTION, wk.TYPE_ACTION, _action(k, start + 0.03, action=k)
        )
        script.add(start + 0.08, wk.TOPIC_CLOUD_GRASP, wk.TYPE_POINTCLOUD2, _cloud(k, start + 0.08))
        script.event(start + 0.08, wk.EVENT_GRASP_CLOSED, k)
        script.add(
            start + 0.2, wk.TOPIC_CLOUD_LIFT, wk.TYPE_POINTCLOUD2, _cloud(10 + k, start + 0.2)
        )
        script.event(start + 0.2, wk.EVENT_LIFT_DONE, k)
        script.event(start + 0.3, end, k)
        outcome = _outcome(0, start + 0.45, action=k)  # ids left at (0, 0)
        script.add(start + 0.45, wk.TOPIC_OUTCOME, wk.TYPE_OUTCOME, outcome)
    t = 0.0
    while tf and t <= 0.1 + 0.6 * trials:
        script.add(t, wk.TOPIC_TF, wk.TYPE_TFMESSAGE, _tf(t))
        t = round(t + 0.02, 6)
    return script
