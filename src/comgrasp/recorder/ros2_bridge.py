"""``comgrasp record --ros2``: an rclpy node beside the lab's stack that records each trial.

Two halves. :class:`~comgrasp.recorder.ros2_core.BridgeCore` is plain Python (tested without
ROS 2): it decodes each message, keeps the trial boundaries and calls
:class:`SessionRecorder`. :func:`record_ros2` is the node: it waits briefly for the lab's
publishers, subscribes with the QoS of the lab file (adapted to latched publishers, mismatches
named: one line per topic, as ``ros2 bag record`` prints), and its raw subscriptions
(``raw=True``: the serialized bytes, no rclpy message object) only put ``(role, bytes,
receive time)`` on a queue whose bytes are bounded (``max_cache_mb``; beyond it bulk messages
are dropped and counted). The main thread decodes and routes; the recorder's writer thread
does all disk work, flushing the open trial's ``.partial`` file every ``flush_interval_s``.
rclpy is imported lazily, so comgrasp works without it.

Stopping: the first SIGINT/SIGTERM prints what is still to be written and keeps taking what
DDS already delivered for a moment; a second stops receiving at once but still writes every
message received; a trial the lab had ended is closed as it ended, the trial in flight as
aborted with the signal's name (a marked trial file, never a half-written one); a third
names every trial it abandons (finished trial files stay). The Fast DDS segments the
participant creates are removed at the end, or by the next start after a crash
(:mod:`comgrasp.recorder.dds_shm`).
"""

from __future__ import annotations

import contextlib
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

from comgrasp.errors import RecorderError
from comgrasp.recorder.dds_shm import SegmentLedger
from comgrasp.recorder.ros2_config import EXTRA_ROLE_PREFIX, LabConfig, TopicSub
from comgrasp.recorder.ros2_core import CUSTOM_ROS2_COUNTS, BridgeCore, BridgeStats, ReceiveCache
from comgrasp.recorder.ros2_env import use_large_data_profile
from comgrasp.recorder.session_recorder import SessionRecorder

#: After a stop signal, keep taking what is already on its way for this long.
STOP_GRACE_S: Final = 0.3
#: Longest wait for the node and context to be destroyed once the session is closed.
TEARDOWN_TIMEOUT_S: Final = 10.0
#: Commands the session writer may queue: small, so that memory stays bounded by
#: ``max_cache_mb`` (a full writer blocks the routing thread; the cache then drops, counted).
WRITER_QUEUE: Final = 8
#: The open trial file is synced to disk every this many bytes: the page cache holds little
#: unwritten data, so the file of a trial is finished (fsync) within moments of its end.
SYNC_EVERY_BYTES: Final = 64 * 1024 * 1024
#: Longest time spent taking what the middleware still holds once the recording stops.
DRAIN_MAX_S: Final = 5.0
#: How often topics of ``topics_extra`` are looked for in the ROS graph.
EXTRA_SCAN_S: Final = 1.0
#: Types whose messages are MB each (clouds, images): the middleware's queue of such a topic
#: is memory too (depth x size: 100 x 4.9 MB for a 640x480 cloud), so its depth is capped
#: here and reserved from ``max_cache_mb`` (:meth:`ReceiveCache.set_queue_depth`); what it
#: cannot hold is counted as lost in transport.
LARGE_TYPES: Final = frozenset(
    {"sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"}
)
LARGE_DEPTH: Final = 4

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
def _stop_on_signals(
    stop: threading.Event, names: list[str], hurry: threading.Event | None = None
) -> Iterator[Callable[[], None]]:
    """SIGINT/SIGTERM set ``stop``; a second one sets ``hurry`` (stop receiving, still write
    what was received); a third interrupts at once. Restored on exit.

    Two paths, so that a stop request cannot be lost among the middleware's threads: the
    Python handler, and the signals blocked in this thread (and in every thread it starts
    from here on, DDS's included) so that one nobody took stays pending for the poll this
    yields, which the recording loop calls on every turn.
    """
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        names.append(signal.Signals(signum).name)
        if len(names) == 1:
            stop.set()
        elif len(names) == 2 and hurry is not None:
            hurry.set()
        else:
            raise KeyboardInterrupt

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


# --------------------------------------------------------------------------------------------
# Subscriptions: discovery, QoS adaptation, the lines ros2 bag record users read


def _qos_text(profile: Any) -> str:
    rel = getattr(profile.reliability, "name", str(profile.reliability)).lower()
    dur = getattr(profile.durability, "name", str(profile.durability)).lower()
    return f"{rel} {dur}"


def _publishers(node: Any, topic: str) -> list[Any]:
    try:
        return list(node.get_publishers_info_by_topic(topic))
    except Exception:  # graph queries can fail while the middleware starts; none known then
        return []


def _adapt(sub: TopicSub, offered: list[Any]) -> tuple[TopicSub, str]:
    """Durability raised to transient local when every publisher offers it (and delivers
    reliably), as rosbag2 adapts: a latched candidate set or static transform published
    before the recorder started still arrives. Returns the subscription and why it changed."""
    qos = importlib.import_module("rclpy.qos")
    if (
        offered
        and sub.durability == "volatile"
        and sub.reliability == "reliable"
        and all(p.qos_profile.durability == qos.DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
        and all(p.qos_profile.reliability == qos.ReliabilityPolicy.RELIABLE for p in offered)
    ):
        adapted = replace(sub, durability="transient_local")
        return adapted, " (transient_local: every publisher is latched)"
    return sub, ""


def _mismatches(sub: TopicSub, offered: list[Any]) -> list[str]:
    """One line per publisher whose QoS cannot match the subscription."""
    qos = importlib.import_module("rclpy.qos")
    wanted = _qos(sub)
    lines = []
    for pub in offered:
        compat, reason = qos.qos_check_compatible(pub.qos_profile, wanted)
        if compat == qos.QoSCompatibility.ERROR:
            where = "topics_extra" if sub.extra else f"topics.{sub.role}"
            lines.append(
                f"QoS mismatch on {sub.topic}: {pub.node_name or 'a node'} offers "
                f"{_qos_text(pub.qos_profile)}, the recorder asks {sub.describe()}: nothing "
                f"will arrive from it ({reason.strip()}; set {where} or qos_overrides)"
            )
    return lines


class _SequenceGaps:
    """Messages the middleware lost before the recorder took them, from gaps in the
    publisher's sequence numbers (a best-effort sample dropped, a reader history that
    overflowed while the recorder was busy): counted per role, so no loss goes unreported.
    Only while a topic has one publisher (two would interleave their numbers)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last: dict[str, int] = {}
        self.single: dict[str, bool] = {}
        self._lost: dict[str, int] = {}

    def publishers(self, role: str, count: int) -> None:
        """The matched publishers of ``role`` now (from the middleware's matched event)."""
        with self._lock:
            self.single[role] = count == 1
            if count != 1:
                self._last.pop(role, None)  # numbers interleave: start again when one is left

    def seen(self, role: str, info: Any) -> None:
        """Called by the middleware's thread with each message's info."""
        seq = int(info.get("publication_sequence_number") or 0) if info else 0
        if seq <= 0:
            return  # the middleware does not number its samples
        with self._lock:
            last = self._last.get(role)
            self._last[role] = seq
            if last is not None and seq > last + 1 and self.single.get(role, False):
                self._lost[role] = self._lost.get(role, 0) + seq - last - 1

    def numbered(self, role: str) -> bool:
        """True once a numbered sample of ``role`` arrived (gaps then count its losses)."""
        with self._lock:
            return role in self._last

    def take(self) -> dict[str, int]:
        """Messages lost since the last call, by role."""
        with self._lock:
            out, self._lost = self._lost, {}
        return out


@dataclass
class _Subscriptions:
    """The node's subscriptions and what their middleware events reported (thread-safe)."""

    node: Any
    callback_for: Callable[[str], Callable[[Any, Any], None]]
    say: Callable[[str], None]
    cache: ReceiveCache | None = None
    gaps: _SequenceGaps = field(default_factory=_SequenceGaps)
    subs: dict[str, TopicSub] = field(default_factory=dict)
    handles: dict[str, Any] = field(default_factory=dict)
    lost: dict[str, int] = field(default_factory=dict)
    notices: queue.SimpleQueue[str] = field(default_factory=queue.SimpleQueue)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def subscribe(self, sub: TopicSub, msg_class: Any) -> None:
        """Subscribe (QoS adapted to the publishers seen) and say so in one line."""
        events = importlib.import_module("rclpy.event_handler")
        offered = _publishers(self.node, sub.topic)
        sub, why = _adapt(sub, offered)
        if sub.spec.typename in LARGE_TYPES:
            if sub.depth > LARGE_DEPTH:
                sub = replace(sub, depth=LARGE_DEPTH)
                why += f" (depth {LARGE_DEPTH}: large messages queue in the recorder's cache)"
            if self.cache is not None:  # the middleware's queue counts against max_cache_mb
                self.cache.set_queue_depth(sub.role, sub.depth)
        role = sub.role

        def matched(info: Any) -> None:
            self.gaps.publishers(role, int(info.current_count))
            if getattr(info, "current_count_change", 0) > 0:
                self.notices.put(f"matched {sub.topic}: {info.current_count} publisher(s)")

        def incompatible(info: Any) -> None:
            policy = str(getattr(info.last_policy_kind, "name", info.last_policy_kind))
            policy = policy.rsplit("_POLICY_", 1)[-1].lower()
            self.notices.put(
                f"QoS mismatch on {sub.topic}: a publisher's {policy} is incompatible with "
                f"{sub.describe()} ({info.total_count} so far): its messages will not arrive"
            )

        def lost(info: Any) -> None:
            with self._lock:
                self.lost[role] = self.lost.get(role, 0) + int(info.total_count_change)

        callbacks = events.SubscriptionEventCallbacks(
            matched=matched, incompatible_qos=incompatible, message_lost=lost
        )
        self.handles[role] = self.node.create_subscription(
            msg_class,
            sub.topic,
            self.callback_for(role),
            _qos(sub),
            raw=True,
            event_callbacks=callbacks,
        )
        self.subs[role] = sub
        typename = sub.spec.typename
        count = len(offered)
        who = f"{count} publisher(s)" if count else "no publisher yet"
        self.say(f"subscribed {sub.topic} [{typename}] {sub.describe()}{why}: {who}")
        for line in _mismatches(sub, offered):
            self.say(line)

    def take_lost(self) -> dict[str, int]:
        """Losses since the last call, by role: sequence gaps where the middleware numbers
        its samples, else what its message-lost events reported."""
        gaps = self.gaps.take()
        with self._lock:
            events, self.lost = dict(self.lost), {}
        out = {role: n for role, n in gaps.items() if n}
        for role, n in events.items():
            if n and not self.gaps.numbered(role):
                out[role] = out.get(role, 0) + n
        return out


def _wait_for_publishers(node: Any, topics: list[str], timeout_s: float) -> None:
    """Return once every topic has a publisher, or after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if all(_publishers(node, t) for t in topics):
            return
        time.sleep(0.05)


def _extra_topics(node: Any, config: LabConfig, known: set[str]) -> list[TopicSub]:
    """Topics of ``topics_extra`` now in the graph (or named with a type) not yet subscribed."""
    extra = config.extra_topics
    if not extra.names and not extra.regex:
        return []
    try:
        graph = dict(node.get_topic_names_and_types())
    except Exception:  # the graph may not be readable yet; try again at the next scan
        graph = {}
    found: list[TopicSub] = []
    candidates = set(graph) | set(extra.names)
    for topic in sorted(candidates - known):
        if not extra.wants(topic):
            continue
        types = graph.get(topic) or []
        typename = extra.types.get(topic) or (types[0] if types else "")
        if not typename:
            continue  # named, not yet published, type unknown: wait for it to appear
        found.append(
            TopicSub(
                role=EXTRA_ROLE_PREFIX + topic,
                topic=topic,
                reliability=extra.reliability,
                durability=extra.durability,
                depth=extra.depth,
                typename=typename,
            )
        )
    return found


# --------------------------------------------------------------------------------------------
# The recording


def _default_say(text: str) -> None:
    print(text, flush=True)


def record_ros2(
    config: LabConfig,
    out: str | Path,
    *,
    overwrite: bool = False,
    duration_s: float | None = None,
    progress: Callable[[BridgeStats], None] | None = None,
    ready: Callable[[], None] | None = None,
    say: Callable[[str], None] | None = None,
) -> BridgeStats:
    """Record a live ROS 2 session into ``out`` until SIGINT/SIGTERM or ``duration_s``.

    ``ready`` is called once every subscription exists (tests and benches wait on it);
    ``say`` prints the subscribe lines, middleware notices and stop messages (stdout).
    """
    say = say or _default_say
    if config.fastdds_large_data:
        env = dict(os.environ)
        use_large_data_profile(env, Path(tempfile.gettempdir()), receiver=True)
        os.environ.update(env)  # read by Fast DDS when the participant is created
    rclpy = _import_rclpy()
    executors = importlib.import_module("rclpy.executors")
    signals_mod = importlib.import_module("rclpy.signals")

    classes = {sub.role: _msg_class(sub.spec.typename) for sub in config.topics}
    inbox: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()
    cache = ReceiveCache(int(config.max_cache_mb * 1_000_000))
    stop, hurry = threading.Event(), threading.Event()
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
        queue_size=WRITER_QUEUE,
        flush_interval_s=config.flush_interval_s,
        sync_every_bytes=SYNC_EVERY_BYTES,
        # clouds in the session's layout are logged as received: no packing, no numba
        warm_up=False,
    )
    context: Any = None
    node: Any = None
    stats = BridgeStats()
    ledger = SegmentLedger()
    try:
        with recorder, _stop_on_signals(stop, signals, hurry) as poll_signals:
            core: BridgeCore | None = None
            try:
                core = BridgeCore(recorder, config, cache=cache, clock=time.time_ns, say=say)
                stats = core.stats
                context = rclpy.Context()
                init_kwargs: dict[str, Any] = {
                    "context": context,
                    "signal_handler_options": signals_mod.SignalHandlerOptions.NO,
                }
                if config.domain_id is not None:
                    init_kwargs["domain_id"] = config.domain_id
                ledger.sweep(say)  # what an earlier recorder's crash left in /dev/shm
                rclpy.init(**init_kwargs)
                node = rclpy.create_node(config.node_name, context=context)
                ledger.claim()
                executor = executors.SingleThreadedExecutor(context=context)
                spinner: threading.Thread | None = None

                taken = [0]  # messages the middleware handed over (read by the final drain)

                gaps = _SequenceGaps()

                def callback_for(role: str) -> Callable[[Any, Any], None]:
                    def callback(data: bytes, info: Any) -> None:
                        taken[0] += 1
                        gaps.seen(role, info)
                        if cache.admit(role, len(data)):
                            inbox.put((role, data, time.time_ns()))

                    return callback

                halt = threading.Event()

                def spin() -> None:
                    while not halt.is_set() and context.ok():
                        executor.spin_once(timeout_sec=0.05)

                subs = _Subscriptions(node, callback_for, say, cache=cache, gaps=gaps)
                try:
                    _wait_for_publishers(node, [s.topic for s in config.topics], config.discovery_s)
                    for sub in config.topics:
                        subs.subscribe(sub, classes[sub.role])
                    scan = _ExtraScan(node, config, subs, core)
                    scan.run()
                    executor.add_node(node)
                    spinner = threading.Thread(target=spin, name="comgrasp-ros2", daemon=True)
                    spinner.start()
                    if ready is not None:
                        ready()

                    def housekeeping() -> None:
                        scan.maybe_run()
                        _notices(subs, core, say)

                    _loop(
                        core,
                        inbox,
                        _Stopping(stop, hurry, signals, say),
                        duration_s,
                        progress,
                        poll_signals,
                        housekeeping=housekeeping,
                    )
                finally:
                    halt.set()
                    if spinner is not None:
                        spinner.join(timeout=2.0)
                    if spinner is None or not spinner.is_alive():
                        _take_delivered(executor, taken)
                    with contextlib.suppress(Exception):
                        executor.shutdown(timeout_sec=2.0)
                # what the callbacks had already queued belongs to the session
                _drain(core, inbox)
                _notices(subs, core, say)
                core.stats.stopped_by = signals[0] if signals else "duration"
                reason = f"{signals[0]} received" if signals else "recording stopped (duration)"
                core.finish(reason)
            except KeyboardInterrupt:
                if core is not None:
                    _name_abandoned(core, inbox, recorder, say)
                raise
    finally:
        # the session is closed and durable here, whatever the middleware does next
        if context is not None:
            _tear_down(node, context, stats)
            if not stats.teardown_hung:
                ledger.release()
    if progress is not None:
        progress(stats)
    return stats


@dataclass
class _ExtraScan:
    """Subscribes topics of ``topics_extra`` as they appear in the graph."""

    node: Any
    config: LabConfig
    subs: _Subscriptions
    core: BridgeCore
    next_s: float = 0.0

    def run(self) -> None:
        known = {s.topic for s in self.subs.subs.values()}
        for sub in _extra_topics(self.node, self.config, known):
            try:
                msg_class = _msg_class(sub.typename)
                self.core.add_extra(sub)
                self.subs.subscribe(sub, msg_class)
            except (RecorderError, KeyError, ValueError) as err:
                self.core.stats.problem(f"{sub.topic}: not recorded: {err}")
                self.subs.say(f"not subscribed {sub.topic} [{sub.typename}]: {err}")
                self.subs.subs[sub.role] = sub  # do not try again
        self.next_s = time.monotonic() + EXTRA_SCAN_S

    def maybe_run(self) -> None:
        """Scan again when due (cheap otherwise)."""
        extra = self.config.extra_topics
        if (extra.names or extra.regex) and time.monotonic() >= self.next_s:
            self.run()


def _notices(subs: _Subscriptions, core: BridgeCore, say: Callable[[str], None]) -> None:
    """Print what the middleware reported; count its losses and the cache's refusals."""
    while True:
        try:
            line = subs.notices.get_nowait()
        except queue.Empty:
            break
        say(line)
        if line.startswith("QoS mismatch"):
            core.stats.problem(line)
    core.count_refused(subs.take_lost())


@dataclass
class _Stopping:
    """Stop requests and the lines that answer them."""

    stop: threading.Event
    hurry: threading.Event
    signals: list[str]
    say: Callable[[str], None]
    told: int = 0

    def tell(self, core: BridgeCore, waiting: int) -> None:
        """One line per stop request: what is still to be written."""
        asked = (1 if self.stop.is_set() else 0) + (1 if self.hurry.is_set() else 0)
        if asked <= self.told:
            return
        self.told = asked
        n = core.held_messages + waiting
        mb = core.cache.used_bytes / 1e6
        if asked == 1:
            self.say(
                f"stopping ({self.signals[0] if self.signals else 'stop'}): draining {n} messages "
                f"({mb:.1f} MB); Ctrl-C again to stop receiving at once"
            )
        else:
            self.say(
                f"stopping now: writing the {n} messages ({mb:.1f} MB) already received, then "
                "exiting (a third Ctrl-C abandons them)"
            )


def _take_delivered(executor: Any, taken: list[int]) -> None:
    """Take what the middleware already holds for the subscriptions (a reliable message the
    lab saw acknowledged is received, even when the stop came a moment after it): spin until
    two turns in a row hand over nothing, for at most ``DRAIN_MAX_S``."""
    end = time.monotonic() + DRAIN_MAX_S
    quiet = 0
    while quiet < 2 and time.monotonic() < end:
        before = taken[0]
        try:
            executor.spin_once(timeout_sec=0.02)
        except Exception:  # a context already shut down: nothing more to take
            return
        quiet = quiet + 1 if taken[0] == before else 0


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


def _name_abandoned(
    core: BridgeCore,
    inbox: queue.SimpleQueue[tuple[str, bytes, int]],
    recorder: SessionRecorder,
    say: Callable[[str], None],
) -> None:
    """A third stop signal: say which trials are not recorded (finished trial files are on
    disk), and keep the same lines in the session's notes."""
    backlog = []
    while True:
        try:
            role, data, _ = inbox.get_nowait()
        except queue.Empty:
            break
        backlog.append((role, data))
    lines = core.abandoned(backlog)
    say("interrupted: trial files already finished are kept; not recorded:")
    for line in lines or ["nothing (every trial received was finished)"]:
        say(f"  {line}")
        core.stats.problem(f"interrupted (third stop signal): {line}")
    with contextlib.suppress(Exception):
        recorder.set_custom_data(CUSTOM_ROS2_COUNTS, core.counts_json())


def _drain(core: BridgeCore, inbox: queue.SimpleQueue[tuple[str, bytes, int]]) -> None:
    while True:
        try:
            role, data, recv_ns = inbox.get_nowait()
        except queue.Empty:
            return
        core.handle(role, data, now_ns=recv_ns, admitted=True)


def _loop(
    core: BridgeCore,
    inbox: queue.SimpleQueue[tuple[str, bytes, int]],
    stopping: _Stopping,
    duration_s: float | None,
    progress: Callable[[BridgeStats], None] | None,
    poll_signals: Callable[[], None] = lambda: None,
    housekeeping: Callable[[], None] = lambda: None,
) -> None:
    end = None if duration_s is None else time.monotonic() + duration_s
    next_report = 0.0
    grace_end: float | None = None
    while grace_end is None or time.monotonic() < grace_end:
        poll_signals()
        if stopping.stop.is_set() or stopping.hurry.is_set():
            stopping.tell(core, inbox.qsize())
            if stopping.hurry.is_set():
                return  # stop receiving; the caller writes what was received
            if grace_end is None:
                # what DDS already delivered to the executor belongs to the session
                grace_end = time.monotonic() + STOP_GRACE_S
        try:
            role, data, recv_ns = inbox.get(timeout=0.05)
        except queue.Empty:
            pass
        else:
            core.handle(role, data, now_ns=recv_ns, admitted=True)
        if inbox.empty():  # settle and idle times count from what is received, not backlog
            core.tick(time.time_ns())
        now = time.monotonic()
        if now >= next_report:
            housekeeping()
            if progress is not None:
                progress(core.stats)
            next_report = now + 0.25
        if end is not None and now >= end:
            return


__all__ = ["BridgeCore", "BridgeStats", "record_ros2", "teardown_hung"]
