"""Routing a bag's messages, in time order, into trials through the session recorder.

The trial windows say which trial a message belongs to
(:class:`~comgrasp.importers.trial_windows.WindowCursor`); the topic map's role of its topic
says what it becomes (:mod:`comgrasp.importers.bag_records`): a session cloud, recorder TF,
an action or outcome record, or a copy under its own name and type. Writes only through
:class:`~comgrasp.recorder.SessionRecorder`; reads nothing.

An in-hand cloud topic (one camera for both moments) gives the trial's first cloud as the
grasp cloud and its last as the lift cloud; the ones between are copied under their topic.
Messages after the last window are counted in ``dropped``, messages of a topic whose type
does not decode in ``skipped`` (the topic named once in ``problems``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from comgrasp import wellknown as wk
from comgrasp.errors import ImportDataError
from comgrasp.importers.bag_records import CLOUD_TARGETS, MessageConverter, SessionClock
from comgrasp.importers.topic_map import TopicMap
from comgrasp.importers.trial_windows import Step, TrialWindow, WindowCursor
from comgrasp.msgs.convert import action_of, outcome_of
from comgrasp.msgs.pointcloud2 import cloud_views
from comgrasp.recorder import SessionRecorder
from comgrasp.records import ActionRecord


class TrialRouter:
    """Walks the bag's messages in time order and drives the recorder trial by trial."""

    def __init__(
        self,
        rec: SessionRecorder,
        conv: MessageConverter,
        tmap: TopicMap,
        windows: Sequence[TrialWindow],
        *,
        problems: Sequence[str] = (),
    ) -> None:
        self.rec = rec
        self.conv = conv
        self.roles = tmap.role_of()
        self.cursor = WindowCursor(windows)
        self.episode: int | None = None
        self.trial = -1
        self.in_hand: list[tuple[int, Any, str]] = []
        self.clouds = 0
        self.dropped = 0
        self.skipped = 0
        self.problems: list[str] = list(problems)
        self.copied: set[str] = set()
        self.skipped_topics: set[str] = set()
        self.clock = SessionClock(self.problems)

    @property
    def trials(self) -> int:
        """Trials begun so far (every window is one once :meth:`finish` ran)."""
        return self.cursor.begun

    def _apply(self, steps: list[Step]) -> None:
        for kind, w in steps:
            if kind == "begin":
                self._begin(w)
            else:
                self._close(w)

    def _begin(self, w: TrialWindow) -> None:
        if self.episode != w.episode:
            if self.episode is not None:
                self.rec.end_episode(stamp_ns=w.start_ns)
            self.rec.begin_episode(w.episode, stamp_ns=w.start_ns)
            self.episode = w.episode
        self.trial = self.rec.begin_trial(episode=w.episode, phase=w.phase, stamp_ns=w.start_ns)
        if w.action is not None:
            self.rec.log_action(
                ActionRecord(
                    episode=w.episode,
                    trial=self.trial,
                    phase=w.phase,
                    state_key=w.state_key,
                    action=w.action,
                    epsilon=math.nan,
                    explored=False,
                ),
                stamp_ns=w.start_ns,
            )

    def _close(self, w: TrialWindow) -> None:
        self._flush_in_hand()
        detail = "trial_aborted event in the bag" if w.aborted else ""
        self.rec.end_trial(stamp_ns=w.end_ns, aborted=w.aborted, detail=detail)

    def _flush_in_hand(self) -> None:
        clouds, self.in_hand = self.in_hand, []
        if not clouds:
            return
        picks = [(clouds[0], wk.TOPIC_CLOUD_GRASP)]
        if len(clouds) > 1:
            picks.append((clouds[-1], wk.TOPIC_CLOUD_LIFT))
        for (stamp, msg, _), topic in picks:
            self._cloud(topic, msg, stamp, wk.FRAME_IN_HAND_OPTICAL)
        for stamp, msg, source in clouds[1:-1]:
            self.rec.log_message(source, wk.TYPE_POINTCLOUD2, msg, stamp_ns=stamp)

    def _cloud(self, topic: str, msg: Any, bag_ns: int, default_frame: str) -> None:
        try:
            cloud = cloud_views(msg)  # log_cloud copies it once
        except ValueError as err:
            raise ImportDataError(f"cloud at {bag_ns} ns: {err}", column=topic) from None
        frame, stamp = self.clock.cloud(msg, bag_ns, default_frame)
        self.rec.log_cloud(topic, cloud.points, rgb=cloud.rgb, frame_id=frame, stamp_ns=stamp)
        self.clouds += 1

    def finish(self) -> None:
        """Close the open trial, write the windows no message reached, end the episode."""
        self._apply(self.cursor.finish())
        if self.episode is not None and self.trial >= 0:
            self.rec.end_episode(stamp_ns=self.cursor.windows[-1].end_ns)

    def handle(self, topic: str, msgtype: str, stamp: int, raw: bytes | memoryview) -> None:
        """Place one message received at ``stamp`` (bag time ns)."""
        self._apply(self.cursor.advance(stamp))
        if self.cursor.exhausted:
            self.dropped += 1
            return
        role = self.roles.get(topic)
        if role == "trial_events":
            return  # events are consumed as boundaries; our own events replace them
        if topic in self.skipped_topics:
            self.skipped += 1
            return
        try:
            msg = self.conv.message(raw, msgtype)
        except ImportDataError:
            raise
        except Exception as err:  # rosbags raises several types for unknown or bad types
            reason = f"{type(err).__name__}: {err}".splitlines()[0]
            if role is not None:
                raise ImportDataError(f"{msgtype} undecodable ({reason})", column=topic) from None
            self.skipped_topics.add(topic)
            self.skipped += 1
            self.problems.append(f"{topic}: type {msgtype} cannot be decoded ({reason}); skipped")
            return
        if role in CLOUD_TARGETS and msgtype == wk.TYPE_POINTCLOUD2:
            target, frame = CLOUD_TARGETS[role]
            self._cloud(target, msg, stamp, frame)
        elif role == "in_hand_cloud" and msgtype == wk.TYPE_POINTCLOUD2:
            if self.cursor.open is None:
                self.rec.log_message(topic, msgtype, msg, stamp_ns=stamp)
            else:
                self.in_hand.append((stamp, msg, topic))
        elif role in ("tf", "tf_static") and hasattr(msg, "transforms"):  # tf2 or ROS 1 tf
            transforms = self.clock.tf(msg, stamp)
            if transforms:
                self.rec.log_tf(transforms, static=role == "tf_static")
        elif role in ("action", "outcome"):
            self._learning(role, msg, stamp, topic)
        else:
            self.rec.log_message(topic, msgtype, msg, stamp_ns=stamp)
            self.copied.add(topic)

    def _learning(self, role: str, msg: Any, stamp: int, topic: str) -> None:
        w = self.cursor.open
        if w is None:
            self.problems.append(f"{topic}: {role} at {stamp} ns outside any trial; skipped")
            return
        try:
            if role == "action":
                action = action_of(
                    msg, episode=w.episode, trial=self.trial, phase=w.phase, partial=True
                )
                self.rec.log_action(action, stamp_ns=stamp)
            else:
                outcome = outcome_of(msg, episode=w.episode, trial=self.trial, partial=True)
                self.rec.log_outcome(outcome, stamp_ns=stamp)
        except (AttributeError, TypeError, ValueError) as err:
            raise ImportDataError(f"{role} message at {stamp} ns: {err}", column=topic) from None


__all__ = ["TrialRouter"]
