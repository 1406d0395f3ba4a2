"""``comgrasp record --ros2``: an rclpy node beside the lab's stack that records each trial.

Two halves. :class:`BridgeCore` is plain Python (tested without ROS 2): it takes a role and the
CDR bytes of one message, decodes them (:mod:`comgrasp.recorder.ros2_convert`), keeps the
trial boundaries (trial-event topic, or a begin/end rule) and calls :class:`SessionRecorder`.
:func:`record_ros2` is the node: raw subscriptions (``raw=True``: rclpy hands over the
serialized bytes, so no rclpy message object is built), whose callbacks only put
``(role, bytes, receive time)`` on a queue; the main thread decodes and logs (clouds in the
session's layout as received, others converted); the recorder's writer thread does all disk
work. rclpy is imported lazily, so comgrasp works without it.

Stopping: SIGINT/SIGTERM end the loop; the trial in flight is closed as aborted with the
signal's name (a marked trial file, never a half-written one). A lab node that dies mid-trial
leaves the trial open and silent: after ``trials.idle_timeout_s`` without any message it is
closed as aborted, so the session stays complete and readable.
"""

from __future__ import annotations

import collections
import contextlib
import heapq
import importlib
import os
import queue
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import FrameType
from typing import Any, Final

from comgrasp import wellknown as wk
from comgrasp.errors import RecorderError
from comgrasp.recorder import ros2_convert as cv
from comgrasp.recorder.ros2_config import CLOUD_ROLES, IN_TRIAL_ROLES, ROLES, LabConfig
from comgrasp.recorder.ros2_env import use_large_data_profile
from comgrasp.recorder.session_recorder import SessionRecorder

_NS_PER_S: Final = 1_000_000_000
#: Roles the recorder latches per episode: held while no episode is open, logged after it opens.
EPISODE_LATCHED_ROLES: Final = frozenset({"candidates", "object_pose", "detection"})
#: Roles whose message, outside a trial, starts a new episode in ``rule`` mode.
_EPISODE_ROLES: Final = frozenset({"candidates", "cloud_scene"})
_PHASES: Final = frozenset({wk.PHASE_TRAIN, wk.PHASE_VALIDATE})
#: After a stop signal, keep taking what is already on its way for this long.
STOP_GRACE_S: Final = 0.3
#: Longest wait for the node and context to be destroyed once the session is closed.
TEARDOWN_TIMEOUT_S: Final = 10.0
#: Most problems kept verbatim in the stats (the count goes on).
_MAX_PROBLEMS: Final = 50


@dataclass
class BridgeStats:
    """What the bridge saw and did; shown live by the CLI and returned at the end."""

    received: dict[str, int] = field(default_factory=dict)
    logged: dict[str, int] = field(default_factory=dict)
    bad: int = 0
    trials_complete: int = 0
    trials_aborted: int = 0
    problems: list[str] = field(default_factory=list)
    stopped_by: str = ""
    #: The middleware did not shut down in time; the process should exit without finalizers.
    teardown_hung: bool = False

    @property
    def received_total(self) -> int:
        """Messages received on every subscription."""
        return sum(self.received.values())

    def problem(self, text: str) -> None:
        """Remember a problem that did not stop the recording (bad message, odd event order)."""
        if len(self.problems) < _MAX_PROBLEMS:
            self.problems.append(text)


@dataclass(frozen=True, slots=True)
class _Item:
    role: str
    msg: Any
    stamp_ns: int
    data: bytes | memoryview = b""


@dataclass(frozen=True, slots=True)
class _PendingEnd:
    stamp_ns: int
    aborted: bool
    detail: str
    deadline_ns: int


def _stamp_of(role: str, msg: Any, fallback_ns: int) -> int:
    if not hasattr(msg, "header") and not hasattr(msg, "transforms"):
        return fallback_ns
    if role in ("tf", "tf_static"):
        stamps = [cv.stamp_ns(ts.header) for ts in msg.transforms]
        stamp = max(stamps) if stamps else 0
    else:
        stamp = cv.stamp_ns(msg.header)
    return stamp if stamp > 0 else fallback_ns


class BridgeCore:
    """Routes decoded lab messages into a :class:`SessionRecorder`, trial by trial.

    Not thread-safe: one thread calls :meth:`handle`, :meth:`tick` and :meth:`finish`.
    """

    def __init__(self, recorder: SessionRecorder, config: LabConfig) -> None:
        self._rec = recorder
        self._config = config
        self._rule = config.trials
        self._settle_ns = int(self._rule.settle_s * _NS_PER_S)
        self._reorder_ns = int(self._rule.reorder_s * _NS_PER_S)
        # The reorder buffer: a heap by (stamp, arrival number), and the arrivals in order so
        # that the oldest one bounds every hold (a late small stamp cannot hold it longer).
        self._held: list[tuple[int, int, int, _Item]] = []
        self._arrival_order: collections.deque[tuple[int, int]] = collections.deque()
        self._routed_early: set[int] = set()
        self._arrivals = 0
        self._idle_ns = int(self._rule.idle_timeout_s * _NS_PER_S)
        self.stats = BridgeStats(received={s.role: 0 for s in config.topics})
        self._episode: int | None = None
        self._episode_trials = 0
        self._next_episode = 0
        self._trial_open = False
        self._last_trial_stamp_ns = 0
        self._last_msg_ns = 0
        self._now_ns = 0
        self._source_ns = 0
        self._pending: _PendingEnd | None = None
        self._after_end: list[_Item] = []
        self._for_trial: list[_Item] = []
        self._for_episode: list[_Item] = []
        self._trial_roles: set[str] = set()  # in-trial roles the open trial already has

    @property
    def trial_open(self) -> bool:
        """True while a trial file is open."""
        return self._trial_open

    # entry points ----------------------------------------------------------------------------

    def handle(self, role: str, data: bytes | memoryview, *, now_ns: int) -> None:
        """Decode one received message and queue it for routing; a bad one is counted.

        Messages are routed in stamp order once they have been held ``trials.reorder_s``
        (DDS orders each topic, never topics against each other); equal stamps keep their
        arrival order.
        """
        self.stats.received[role] = self.stats.received.get(role, 0) + 1
        self._last_msg_ns = self._now_ns = now_ns
        spec = ROLES[role]
        try:
            msg = cv.decode(data, spec.typename)
            # headerless messages get the source's latest stamp (its clock may be simulated)
            stamp = _stamp_of(role, msg, self._source_ns or now_ns)
            self._source_ns = max(self._source_ns, stamp)
        except (ValueError, AttributeError) as err:
            self.stats.bad += 1
            self.stats.problem(f"{role}: {err}")
            return
        self._arrivals += 1
        heapq.heappush(self._held, (stamp, self._arrivals, now_ns, _Item(role, msg, stamp, data)))
        self._arrival_order.append((now_ns, self._arrivals))
        self._release(now_ns)

    def _release(self, now_ns: int | None) -> None:
        """Route what is due (everything when ``now_ns`` is None), in stamp order.

        When the oldest arrival has been held ``reorder_s``, it and every message stamped
        before it are routed: no message is held longer than that, whatever the stamps.
        """
        held, arrivals, early = self._held, self._arrival_order, self._routed_early
        while arrivals and (now_ns is None or arrivals[0][0] + self._reorder_ns <= now_ns):
            arrived_ns, oldest = arrivals.popleft()
            if oldest in early:  # already routed behind a smaller stamp
                early.discard(oldest)
                continue
            while held:
                _, number, _, item = heapq.heappop(held)
                self._route(item, arrived_ns if now_ns is None else now_ns)
                if number == oldest:
                    break
                early.add(number)

    def tick(self, now_ns: int) -> None:
        """Route what is due; close a settled trial end; abort a trial whose sources fell silent."""
        self._now_ns = now_ns
        self._release(now_ns)
        if self._pending is not None and now_ns >= self._pending.deadline_ns:
            self._flush_end()
        if (
            self._trial_open
            and self._pending is None
            and self._last_msg_ns
            and now_ns - self._last_msg_ns > self._idle_ns
        ):
            idle_s = (now_ns - self._last_msg_ns) / _NS_PER_S
            self._end_trial(
                self._last_trial_stamp_ns,
                aborted=True,
                detail=f"no message for {idle_s:.1f} s: a lab node stopped mid-trial",
            )

    def finish(self, reason: str) -> None:
        """End of recording: close a settled end normally, the trial in flight as aborted."""
        self._release(None)
        if self._pending is not None:
            self._flush_end()
        if self._trial_open:
            self._end_trial(self._last_trial_stamp_ns, aborted=True, detail=reason)
        for held, where in ((self._for_trial, "trial"), (self._for_episode, "episode")):
            if held:
                roles = sorted({item.role for item in held})
                self.stats.problem(
                    f"{len(held)} message(s) ({', '.join(roles)}) arrived outside any "
                    f"{where} and were not recorded"
                )
                held.clear()

    # routing ---------------------------------------------------------------------------------

    def _route(self, item: _Item, now_ns: int) -> None:
        if item.role == "trial_event" and self._rule.boundaries == "events":
            self._on_event(item, now_ns)
            return
        if self._rule.boundaries == "rule":
            if item.role == self._rule.begin_on:
                self._flush_if_pending()
                if self._trial_open:
                    self._end_trial(
                        self._last_trial_stamp_ns,
                        aborted=True,
                        detail=f"{item.role} arrived again before {self._rule.end_on}",
                    )
                self._rule_begin(item)
            elif (
                item.role in _EPISODE_ROLES
                and not self._trial_open
                and self._pending is None
                and self._episode is not None
                and self._episode_trials > 0
            ):
                self._rec.end_episode(stamp_ns=item.stamp_ns)
                self._episode = None
        if self._pending is not None:
            # after the end, or a second action/outcome at the end's very stamp: the next trial's
            if item.stamp_ns > self._pending.stamp_ns or item.role in self._trial_roles:
                self._after_end.append(item)
                return
            # a late message of the closing trial: wait as long again for the next one
            self._pending = replace(self._pending, deadline_ns=now_ns + self._settle_ns)
        if item.role in IN_TRIAL_ROLES and not self._trial_open:
            self._for_trial.append(item)
            return
        if item.role in EPISODE_LATCHED_ROLES and self._episode is None:
            self._for_episode.append(item)  # begin_episode would drop it from the latched set
            return
        self._log(item)
        if (
            self._rule.boundaries == "rule"
            and item.role == self._rule.end_on
            and self._trial_open
            and self._pending is None
        ):
            self._pending = _PendingEnd(item.stamp_ns, False, "", now_ns + self._settle_ns)

    def _rule_begin(self, item: _Item) -> None:
        if self._episode is None:
            self._begin_episode(self._next_episode, item.stamp_ns)
        self._begin_trial(self._rule.phase, item.stamp_ns)

    def _on_event(self, item: _Item, now_ns: int) -> None:
        msg = item.msg
        event, detail = str(msg.event), str(msg.detail)
        if event == wk.EVENT_EPISODE_BEGIN:
            self._flush_if_pending()
            if self._trial_open:
                self._end_trial(item.stamp_ns, aborted=True, detail="episode_begin during trial")
            if self._episode is not None:
                self._rec.end_episode(stamp_ns=item.stamp_ns)
            self._begin_episode(int(msg.episode), item.stamp_ns)
        elif event == wk.EVENT_TRIAL_BEGIN:
            self._flush_if_pending()
            if self._trial_open:
                self._end_trial(item.stamp_ns, aborted=True, detail="trial_begin before trial_end")
            episode = int(msg.episode)
            if self._episode != episode:
                if self._episode is not None:
                    self._rec.end_episode(stamp_ns=item.stamp_ns)
                self._begin_episode(episode, item.stamp_ns)
            phase = str(msg.phase) if str(msg.phase) in _PHASES else wk.PHASE_TRAIN
            self._begin_trial(phase, item.stamp_ns)
        elif event in (wk.EVENT_TRIAL_END, wk.EVENT_TRIAL_ABORTED):
            if not self._trial_open or self._pending is not None:
                self.stats.problem(f"{event} at {item.stamp_ns} ns without an open trial")
                return
            aborted = event == wk.EVENT_TRIAL_ABORTED
            self._pending = _PendingEnd(item.stamp_ns, aborted, detail, now_ns + self._settle_ns)
        elif event == wk.EVENT_EPISODE_END:
            self._flush_if_pending()
            if self._episode is not None:
                self._rec.end_episode(stamp_ns=item.stamp_ns)
                self._episode = None
        elif self._pending is not None and item.stamp_ns > self._pending.stamp_ns:
            self._after_end.append(item)
        else:  # grasp_closed, lift_done and any milestone of the lab's own
            self._rec.log_event(event, stamp_ns=item.stamp_ns, detail=detail)
            self._count(item.role)

    def _flush_if_pending(self) -> None:
        if self._pending is not None:
            self._flush_end()

    def _flush_end(self) -> None:
        pending, self._pending = self._pending, None
        if pending is None:
            return
        if self._trial_open:
            self._end_trial(pending.stamp_ns, aborted=pending.aborted, detail=pending.detail)
        held, self._after_end = self._after_end, []
        for item in held:
            self._route(item, self._now_ns)

    # recorder calls --------------------------------------------------------------------------

    def _begin_episode(self, episode: int, stamp_ns: int) -> None:
        self._rec.begin_episode(episode, stamp_ns=stamp_ns)
        self._episode = episode
        self._episode_trials = 0
        self._next_episode = episode + 1
        held, self._for_episode = self._for_episode, []
        for item in held:
            self._log(item)

    def _begin_trial(self, phase: str, stamp_ns: int) -> None:
        assert self._episode is not None
        self._rec.begin_trial(episode=self._episode, phase=phase, stamp_ns=stamp_ns)
        self._trial_open = True
        self._trial_roles.clear()
        self._episode_trials += 1
        self._last_trial_stamp_ns = stamp_ns
        held, self._for_trial = self._for_trial, []
        for item in held:
            self._log(item)

    def _end_trial(self, stamp_ns: int, *, aborted: bool, detail: str) -> None:
        stamp_ns = max(stamp_ns, self._last_trial_stamp_ns)
        self._rec.end_trial(stamp_ns=stamp_ns, aborted=aborted, detail=detail)
        self._trial_open = False
        if aborted:
            self.stats.trials_aborted += 1
        else:
            self.stats.trials_complete += 1

    def _count(self, role: str) -> None:
        self.stats.logged[role] = self.stats.logged.get(role, 0) + 1

    def _log(self, item: _Item) -> None:
        role, msg, stamp = item.role, item.msg, item.stamp_ns
        topic = ROLES[role].session_topic
        rec = self._rec
        try:
            if role in ("tf", "tf_static"):
                transforms = cv.transforms_of(msg)
                if not transforms:
                    self.stats.problem(f"{role}: empty TFMessage at {stamp} ns")
                    return
                rec.log_tf(transforms, static=role == "tf_static")
            elif role in CLOUD_ROLES:
                size = cv.session_layout_size(msg, item.data)
                if size is not None:  # already in the session's layout: keep the bytes
                    data = item.data if size == len(item.data) else memoryview(item.data)[:size]
                    rec.log_raw(topic, wk.TYPE_POINTCLOUD2, data, stamp_ns=stamp)
                else:
                    views = cv.cloud_views(msg)
                    rec.log_cloud(
                        topic, views.points, frame_id=views.frame_id, stamp_ns=stamp, rgb=views.rgb
                    )
            elif role == "object_pose":
                rec.log_pose(
                    topic, cv.pose_of(msg.pose), frame_id=str(msg.header.frame_id), stamp_ns=stamp
                )
            elif role == "candidates":
                rec.log_candidates(
                    cv.candidates_of(msg),
                    object_id=str(msg.object_id),
                    strategy=str(msg.strategy),
                    stamp_ns=stamp,
                )
            elif role == "action":
                rec.log_action(cv.action_of(msg), stamp_ns=stamp)
            elif role == "outcome":
                rec.log_outcome(cv.outcome_of(msg), stamp_ns=stamp)
            elif role == "detection":
                rec.log_message(topic, ROLES[role].typename, msg, stamp_ns=stamp, latched=True)
            elif role == "trial_event":  # rule mode: the lab's events are milestones only
                rec.log_event(str(msg.event), stamp_ns=stamp, detail=str(msg.detail))
        except ValueError as err:
            self.stats.bad += 1
            self.stats.problem(f"{role} at {stamp} ns: {err}")
            return
        if self._trial_open:
            self._last_trial_stamp_ns = max(self._last_trial_stamp_ns, stamp)
            if role in IN_TRIAL_ROLES:
                self._trial_roles.add(role)
        self._count(role)


# --------------------------------------------------------------------------------------------
# The rclpy node


def _import_rclpy() -> Any:
    try:
        return importlib.import_module("rclpy")
    except ImportError as err:
        msg = (
            f"record --ros2 needs rclpy ({err}); source a ROS 2 workspace, or see "
            "docs/ros2-lab-guide.md for the PyPI wheels"
        )
        raise RecorderError(msg) from None


def _msg_class(typename: str) -> Any:
    package, _, name = typename.partition("/msg/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as err:
        msg = (
            f"no ROS 2 Python type support for {typename} ({err}); build the {package} "
            "package in your workspace and source it (docs/ros2-lab-guide.md)"
        )
        raise RecorderError(msg) from None


def _qos(sub: Any) -> Any:
    qos = importlib.import_module("rclpy.qos")
    reliable = sub.reliability == "reliable"
    latched = sub.durability == "transient_local"
    return qos.QoSProfile(
        history=qos.HistoryPolicy.KEEP_LAST,
        depth=sub.depth,
        reliability=qos.ReliabilityPolicy.RELIABLE
        if reliable
        else qos.ReliabilityPolicy.BEST_EFFORT,
        durability=qos.DurabilityPolicy.TRANSIENT_LOCAL
        if latched
        else qos.DurabilityPolicy.VOLATILE,
    )


_STOP_SIGNALS: Final = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _stop_on_signals(stop: threading.Event, names: list[str]) -> Iterator[Callable[[], None]]:
    """SIGINT/SIGTERM set ``stop`` (a second one interrupts at once); restored on exit.

    Two paths, so that a stop request cannot be lost among the middleware's threads: the
    Python handler, and the signals blocked in this thread (and in every thread it starts
    from here on, DDS's included) so that one nobody took stays pending for the poll this
    yields, which the recording loop calls on every turn.
    """
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        names.append(signal.Signals(signum).name)
        stop.set()

    def poll() -> None:
        taken = signal.sigtimedwait(_STOP_SIGNALS, 0)
        if taken is not None:
            handler(taken.si_signo, None)

    previous = {s: signal.signal(s, handler) for s in _STOP_SIGNALS}
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        yield poll
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        for signum, old in previous.items():
            signal.signal(signum, old)


def record_ros2(
    config: LabConfig,
    out: str | Path,
    *,
    overwrite: bool = False,
    duration_s: float | None = None,
    progress: Callable[[BridgeStats], None] | None = None,
    ready: Callable[[], None] | None = None,
) -> BridgeStats:
    """Record a live ROS 2 session into ``out`` until SIGINT/SIGTERM or ``duration_s``.

    ``ready`` is called once every subscription exists (tests and benches wait on it).
    """
    if config.fastdds_large_data:
        env = dict(os.environ)
        use_large_data_profile(env, Path(tempfile.gettempdir()))
        os.environ.update(env)  # read by Fast DDS when the participant is created
    rclpy = _import_rclpy()
    executors = importlib.import_module("rclpy.executors")
    signals_mod = importlib.import_module("rclpy.signals")

    classes = {sub.role: _msg_class(sub.spec.typename) for sub in config.topics}
    inbox: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()
    stop = threading.Event()
    signals: list[str] = []
    info = {"name": config.session_name, "source": "ros2"} if config.session_name else {}
    info = info or {"source": "ros2"}
    recorder = SessionRecorder(
        out,
        config=config.session_config,
        object_info=config.object_info,
        calibration=config.calibration,
        session_info=info,
        compression=config.compression,
        overwrite=overwrite,
    )
    context: Any = None
    node: Any = None
    stats = BridgeStats()
    try:
        with recorder, _stop_on_signals(stop, signals) as poll_signals:
            core = BridgeCore(recorder, config)
            stats = core.stats
            context = rclpy.Context()
            init_kwargs: dict[str, Any] = {
                "context": context,
                "signal_handler_options": signals_mod.SignalHandlerOptions.NO,
            }
            if config.domain_id is not None:
                init_kwargs["domain_id"] = config.domain_id
            rclpy.init(**init_kwargs)
            node = rclpy.create_node(config.node_name, context=context)
            executor = executors.SingleThreadedExecutor(context=context)
            spinner: threading.Thread | None = None
            try:
                for sub in config.topics:

                    def callback(data: bytes, role: str = sub.role) -> None:
                        inbox.put((role, data, time.time_ns()))

                    node.create_subscription(
                        classes[sub.role], sub.topic, callback, _qos(sub), raw=True
                    )
                executor.add_node(node)
                spinner = threading.Thread(target=executor.spin, name="comgrasp-ros2", daemon=True)
                spinner.start()
                if ready is not None:
                    ready()
                _loop(core, inbox, stop, duration_s, progress, poll_signals)
            finally:
                with contextlib.suppress(Exception):
                    executor.shutdown(timeout_sec=2.0)
                if spinner is not None:
                    spinner.join(timeout=2.0)
            # what the callbacks had already queued belongs to the session
            _drain(core, inbox)
            core.stats.stopped_by = signals[0] if signals else "duration"
            reason = f"{signals[0]} received" if signals else "recording stopped (duration)"
            core.finish(reason)
    finally:
        # the session is closed and durable here, whatever the middleware does next
        if context is not None:
            _tear_down(node, context, stats)
    if progress is not None:
        progress(stats)
    return stats


def _tear_down(node: Any, context: Any, stats: BridgeStats) -> None:
    """Destroy the node and the context, giving up after ``TEARDOWN_TIMEOUT_S``.

    DDS teardown has been seen to hang (a participant waiting on a peer's shared memory);
    the session is already closed, so the recorder must not hang with it.
    """

    def work() -> None:
        if node is not None:
            with contextlib.suppress(Exception):
                node.destroy_node()
        with contextlib.suppress(Exception):
            context.try_shutdown()

    worker = threading.Thread(target=work, name="comgrasp-ros2-teardown", daemon=True)
    worker.start()
    try:
        worker.join(TEARDOWN_TIMEOUT_S)
    except BaseException:  # Ctrl-C while waiting: the teardown may never finish either
        _TEARDOWN_HUNG.set()
        raise
    if worker.is_alive():
        _TEARDOWN_HUNG.set()
        stats.teardown_hung = True
        stats.problem(
            f"ROS 2 teardown did not finish within {TEARDOWN_TIMEOUT_S:.0f} s "
            "(the session was already complete)"
        )


#: Set once a teardown was left unfinished in this process (see :func:`teardown_hung`).
_TEARDOWN_HUNG = threading.Event()


def teardown_hung() -> bool:
    """True when a ROS 2 teardown of this process was given up: exit without finalizers
    (``os._exit``), since the interpreter's exit would run the hung middleware's destructors.
    """
    return _TEARDOWN_HUNG.is_set()


def _drain(core: BridgeCore, inbox: queue.SimpleQueue[tuple[str, bytes, int]]) -> None:
    while True:
        try:
            role, data, recv_ns = inbox.get_nowait()
        except queue.Empty:
            return
        core.handle(role, data, now_ns=recv_ns)


def _loop(
    core: BridgeCore,
    inbox: queue.SimpleQueue[tuple[str, bytes, int]],
    stop: threading.Event,
    duration_s: float | None,
    progress: Callable[[BridgeStats], None] | None,
    poll_signals: Callable[[], None] = lambda: None,
) -> None:
    end = None if duration_s is None else time.monotonic() + duration_s
    next_report = 0.0
    grace_end: float | None = None
    while grace_end is None or time.monotonic() < grace_end:
        if grace_end is None:
            poll_signals()
        if grace_end is None and stop.is_set():
            # what DDS already delivered to the executor belongs to the session
            grace_end = time.monotonic() + STOP_GRACE_S
        try:
            role, data, recv_ns = inbox.get(timeout=0.05)
        except queue.Empty:
            pass
        else:
            core.handle(role, data, now_ns=recv_ns)
        if inbox.empty():  # settle and idle times count from what is received, not backlog
            core.tick(time.time_ns())
        now = time.monotonic()
        if progress is not None and now >= next_report:
            progress(core.stats)
            next_report = now + 0.25
        if end is not None and now >= end:
            return


__all__ = ["BridgeCore", "BridgeStats", "record_ros2", "teardown_hung"]
