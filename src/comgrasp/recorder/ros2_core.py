"""Trial routing of ``record --ros2``, in plain Python (tested without ROS 2).

:class:`BridgeCore` takes a role and the CDR bytes of one message, decodes them
(:mod:`comgrasp.recorder.ros2_convert`) and routes them into a :class:`SessionRecorder`:

- **Order.** Every message is held ``trials.reorder_s`` after it arrives and handed on in
  header-stamp order (DDS orders each topic, never topics against each other). A message that
  arrives later than that behind a later-stamped one is routed as it comes, its stamp kept,
  and counted in a note.
- **Trials.** Actions, outcomes and milestone events carry the lab's (episode, trial): they
  go to the trial with that id (``trials.assign``; stamps only where the ids are absent or
  do not match the trial events). A trial the lab ended stays open ``trials.settle_s`` for
  late messages, and up to ``trials.outcome_grace_s`` while its action or outcome is missing;
  the next trial's messages wait meanwhile. A trial that ends without them is recorded as
  ``incomplete`` with the reason; a message that no trial can take is counted and named.
- **Accounting.** Per role: received, written into a trial file, dropped (and why); the
  bytes received and not yet handed to the writer are bounded (:class:`ReceiveCache`).
"""

from __future__ import annotations

import collections
import contextlib
import functools
import heapq
import json
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Final

from comgrasp import wellknown as wk
from comgrasp.msgs.pointcloud2 import cloud_views
from comgrasp.recorder import ros2_convert as cv
from comgrasp.recorder.ros2_config import (
    CLOUD_ROLES,
    ESSENTIAL_ROLES,
    IN_TRIAL_ROLES,
    KEYED_ROLES,
    PROTOCOL_ROLES,
    REQUIRED_PARTS,
    ROLES,
    LabConfig,
    TopicSub,
)
from comgrasp.recorder.session_recorder import SessionRecorder
from comgrasp.recorder.trial_parts import TrialParts
from comgrasp.recorder.trial_vocabulary import BOUNDARY_EVENTS, canonical_event

_NS_PER_S: Final = 1_000_000_000
#: Roles the recorder latches per episode: held while no episode is open, logged after it opens.
EPISODE_LATCHED_ROLES: Final = frozenset({"candidates", "object_pose", "detection"})
#: Roles the session writer repeats into later trial files (never held between trials).
_LATCHED_ROLES: Final = EPISODE_LATCHED_ROLES | {"tf_static"}
#: Roles a lab publishes once per episode, before its trials (a recorder started later
#: cannot receive them from a volatile publisher).
_EPISODE_LEVEL_ROLES: Final = frozenset({"candidates", "cloud_scene", "object_pose", "detection"})
#: Roles whose message, outside a trial, starts a new episode in ``rule`` mode.
_EPISODE_ROLES: Final = frozenset({"candidates", "cloud_scene"})
_PHASES: Final = frozenset({wk.PHASE_TRAIN, wk.PHASE_VALIDATE})
_BOUNDARY_EVENTS: Final = BOUNDARY_EVENTS
#: A stream (a role that delivered at least this many messages, the last one less than
#: ``_STREAM_QUIET_S`` ago: /tf, a camera at rate) keeps an ended trial open until it has
#: delivered a message stamped after the end.
_STREAM_MIN_MESSAGES: Final = 3
_STREAM_QUIET_S: Final = 2.0
#: Longest such wait after the lab's end, beyond ``settle_s`` (a recorder lagging that much
#: behind its subscriptions closes the trial and counts what comes later).
_STREAM_WAIT_S: Final = 10.0
#: A trial file finished later than this after the lab's trial_end is said (the machine is
#: busy; the recorder is behind its subscriptions).
FINISH_LAG_S: Final = 2.0
#: Most notes kept verbatim in the stats (the count goes on).
_MAX_PROBLEMS: Final = 50
#: Lab trial ids remembered as closed (a late message for one of them cannot be placed).
_CLOSED_KEYS_KEPT: Final = 10_000
#: custom_data key of metadata.yaml holding the per-topic counts (JSON).
CUSTOM_ROS2_COUNTS: Final = "comgrasp.ros2.topics"

# Why a message was not written (keys of TopicCounts.dropped).
DROP_CACHE: Final = "cache full"
DROP_BAD: Final = "undecodable"
DROP_UNPLACED: Final = "no trial to place it in"
DROP_OUTSIDE: Final = "outside any trial"
DROP_DUPLICATE: Final = "duplicate"
DROP_TRANSPORT: Final = "lost in transport"

Key = tuple[int, int]  # the lab's (episode, trial)


@dataclass
class TopicCounts:
    """One topic's messages: received, written into a trial file, dropped by reason."""

    topic: str
    received: int = 0
    written: int = 0
    dropped: dict[str, int] = field(default_factory=dict)

    @property
    def dropped_total(self) -> int:
        """Messages of this topic that are in no trial file."""
        return sum(self.dropped.values())

    def drop(self, reason: str, n: int = 1) -> None:
        """Count ``n`` messages not written, for ``reason``."""
        self.dropped[reason] = self.dropped.get(reason, 0) + n

    def to_json(self) -> dict[str, Any]:
        """The counts as a JSON-ready dict."""
        return {
            "topic": self.topic,
            "received": self.received,
            "written": self.written,
            "dropped": dict(sorted(self.dropped.items())),
        }


@dataclass
class BridgeStats:
    """What the bridge saw and did; shown live by the CLI and returned at the end."""

    topics: dict[str, TopicCounts] = field(default_factory=dict)
    bad: int = 0
    trials_complete: int = 0
    trials_aborted: int = 0
    trials_incomplete: int = 0
    problems: list[str] = field(default_factory=list)
    #: Notes beyond the first ``_MAX_PROBLEMS`` (counted, not kept).
    problems_dropped: int = 0
    stopped_by: str = ""
    #: Peak bytes received and not yet written, plus what is reserved for the middleware's
    #: queues of large topics (:class:`ReceiveCache`).
    cache_peak_bytes: int = 0
    #: Of ``max_cache_mb``, what the middleware's queues of large topics may hold.
    cache_reserved_bytes: int = 0
    #: The middleware did not shut down in time; the process should exit without finalizers.
    teardown_hung: bool = False
    #: Topics published before the recorder started (in the episode it joined) and never
    #: received.
    missed_before_start: list[str] = field(default_factory=list)
    #: Per trial the lab ended, seconds from its trial_end's arrival to its finished file.
    finish_lag_s: list[float] = field(default_factory=list)

    def counts(self, role: str) -> TopicCounts:
        """The counts of ``role`` (created on first use, named after the role)."""
        found = self.topics.get(role)
        if found is None:
            topic = ROLES[role].session_topic if role in ROLES else role.partition(":")[2]
            found = self.topics[role] = TopicCounts(topic)
        return found

    @property
    def received(self) -> dict[str, int]:
        """Messages received, by role."""
        return {role: c.received for role, c in self.topics.items()}

    @property
    def logged(self) -> dict[str, int]:
        """Messages written into trial files, by role."""
        return {role: c.written for role, c in self.topics.items()}

    @property
    def received_total(self) -> int:
        """Messages received on every subscription."""
        return sum(c.received for c in self.topics.values())

    @property
    def dropped_total(self) -> int:
        """Messages received (or known lost) that are in no trial file."""
        return sum(c.dropped_total for c in self.topics.values())

    def problem(self, text: str) -> None:
        """Remember a note: something did not stop the recording but must be known."""
        if len(self.problems) < _MAX_PROBLEMS:
            self.problems.append(text)
        else:
            self.problems_dropped += 1

    def table(self) -> list[str]:
        """Per-topic lines: received, written, dropped with the reasons."""
        width = max((len(c.topic) for c in self.topics.values()), default=10)
        lines = []
        for c in sorted(self.topics.values(), key=lambda c: c.topic):
            why = ", ".join(f"{n} {reason}" for reason, n in sorted(c.dropped.items()))
            lines.append(
                f"{c.topic:<{width}}  received {c.received:6d}  written {c.written:6d}  "
                f"dropped {c.dropped_total:5d}" + (f" ({why})" if why else "")
            )
        return lines

    def to_json(self) -> dict[str, Any]:
        """Everything a session's metadata keeps of the recording."""
        return {
            "topics": {
                c.topic: c.to_json() | {"role": role} for role, c in sorted(self.topics.items())
            },
            "trials": {
                "complete": self.trials_complete,
                "incomplete": self.trials_incomplete,
                "aborted": self.trials_aborted,
            },
            "undecodable": self.bad,
            "cache_peak_mb": round(self.cache_peak_bytes / 1e6, 1),
            "cache_reserved_mb": round(self.cache_reserved_bytes / 1e6, 1),
            "notes": [*self.problems]
            + ([f"... and {self.problems_dropped} more"] if self.problems_dropped else []),
            "stopped_by": self.stopped_by,
            "missed_before_start": list(self.missed_before_start),
            "finish_lag_s": list(self.finish_lag_s[-_MAX_PROBLEMS:]),
        }


class ReceiveCache:
    """Bytes received and not yet handed to the session writer, bounded like rosbag2's
    ``max_cache_size``: beyond the limit a bulk message (cloud, /tf, extra topic) is refused
    and counted; the trial protocol's small messages are always taken. Thread-safe: the
    middleware's callbacks admit, the routing thread releases.

    The middleware's own queue of a topic of large messages is memory of the process too:
    for a topic given a queue depth (:meth:`set_queue_depth`), ``(depth + 1)`` times its
    largest message so far (the queue and the copy being handed over) is reserved from the
    limit, so that ``max_cache_mb`` bounds what the middleware and the recorder hold together.
    """

    def __init__(self, limit_bytes: int | None) -> None:
        self.limit_bytes = limit_bytes
        self._lock = threading.Lock()
        self.used_bytes = 0
        self.peak_bytes = 0
        self._dropped: collections.Counter[str] = collections.Counter()
        self._depth: dict[str, int] = {}
        self._reserved: dict[str, int] = {}
        self.reserved_bytes = 0

    def set_queue_depth(self, role: str, depth: int) -> None:
        """The middleware queues up to ``depth`` messages of ``role`` for the recorder."""
        with self._lock:
            self._depth[role] = max(int(depth), 0)

    def _reserve(self, role: str, nbytes: int) -> None:
        depth = self._depth.get(role)
        if depth is None:
            return
        want = (depth + 1) * nbytes
        had = self._reserved.get(role, 0)
        if want > had:
            self._reserved[role] = want
            self.reserved_bytes += want - had

    def admit(self, role: str, nbytes: int) -> bool:
        """Take a message of ``nbytes`` (True), or refuse it when the cache is full."""
        with self._lock:
            self._reserve(role, nbytes)
            limit = self.limit_bytes
            full = limit is not None and self.used_bytes + nbytes + self.reserved_bytes > limit
            if full and self.used_bytes > 0 and role not in ESSENTIAL_ROLES:
                self._dropped[role] += 1
                return False
            self.used_bytes += nbytes
            self.peak_bytes = max(self.peak_bytes, self.used_bytes + self.reserved_bytes)
            return True

    def add(self, nbytes: int) -> None:
        """Take a message whatever the limit (one already received)."""
        with self._lock:
            self.used_bytes += nbytes
            self.peak_bytes = max(self.peak_bytes, self.used_bytes + self.reserved_bytes)

    def release(self, nbytes: int) -> None:
        """Give back the bytes of a message written, held no longer, or dropped."""
        with self._lock:
            self.used_bytes -= nbytes

    def take_dropped(self) -> dict[str, int]:
        """Messages refused since the last call, by role."""
        with self._lock:
            out, self._dropped = dict(self._dropped), collections.Counter()
        return out


@dataclass(frozen=True, slots=True)
class _Item:
    role: str
    msg: Any
    stamp_ns: int
    data: bytes | memoryview = b""
    arrived_ns: int = 0
    #: a marker of messages lost on arrival (``lost`` of them, for ``reason``), routed in
    #: arrival order so that the trial open when they arrived is the one that lost them
    lost: int = 0
    reason: str = ""

    @property
    def nbytes(self) -> int:
        return len(self.data)

    @property
    def key(self) -> Key | None:
        """The lab's (episode, trial) of an action, outcome or event."""
        if self.role not in KEYED_ROLES:
            return None
        return (int(self.msg.episode), int(self.msg.trial))

    @property
    def event(self) -> str:
        """The canonical event (``start`` is ``trial_begin``, as in a bag import)."""
        return canonical_event(str(self.msg.event)) if self.role == "trial_event" else ""


def _one_by_one(items: list[_Item] | collections.deque[_Item]) -> Iterator[_Item]:
    """Each of ``items`` in order, forgotten before the next is handed out (``items`` is
    emptied): a message held back (between trials, after a trial's end) leaves memory once
    the writer is done with it, not once the whole backlog is, since the cache counts its
    bytes only until then."""
    pending = collections.deque(items)
    items.clear()
    while pending:
        yield pending.popleft()


@dataclass(frozen=True, slots=True)
class _End:
    """The lab's end of the open trial, and how long the trial stays open after it."""

    stamp_ns: int
    aborted: bool
    detail: str
    arrived_ns: int
    settle_until_ns: int
    grace_until_ns: int


@dataclass
class _Trial:
    """The trial whose file is open in the recorder."""

    key: Key | None
    episode: int
    begin_ns: int
    last_stamp_ns: int
    parts: TrialParts = field(default_factory=TrialParts)
    end: _End | None = None
    #: The stamp the trial was closed with (once closed).
    closed_ns: int | None = None

    @property
    def roles(self) -> set[str]:
        """Roles written into the trial's file so far."""
        return self.parts.roles


def _stamp_of(role: str, msg: Any, fallback_ns: int) -> int:
    if not hasattr(msg, "header") and not hasattr(msg, "transforms"):
        return fallback_ns
    if role in ("tf", "tf_static"):
        stamps = [cv.stamp_ns(ts.header) for ts in msg.transforms]
        stamp = max(stamps) if stamps else 0
    else:
        stamp = cv.stamp_ns(msg.header)
    return stamp if stamp > 0 else fallback_ns


def _is_little_endian_cdr(data: bytes | memoryview) -> bool:
    return len(data) >= 4 and data[1] == 1


class BridgeCore:
    """Routes decoded lab messages into a :class:`SessionRecorder`, trial by trial.

    Not thread-safe: one thread calls :meth:`handle`, :meth:`tick` and :meth:`finish`
    (:meth:`ReceiveCache.admit` is the only part the middleware's threads call).
    """

    def __init__(
        self,
        recorder: SessionRecorder,
        config: LabConfig,
        *,
        cache: ReceiveCache | None = None,
        extra: Iterable[TopicSub] = (),
        clock: Callable[[], int] | None = None,
        say: Callable[[str], None] | None = None,
    ) -> None:
        """``clock``: wall time in ns (live: ``time.time_ns``), to time how long after the
        lab's trial_end a trial file is finished; ``say``: prints that lag live when it is
        over ``FINISH_LAG_S``."""
        self._rec = recorder
        self._clock = clock
        self._say = say
        self._config = config
        self._rule = config.trials
        self._settle_ns = int(self._rule.settle_s * _NS_PER_S)
        self._grace_ns = int(self._rule.outcome_grace_s * _NS_PER_S)
        self._reorder_ns = int(self._rule.reorder_s * _NS_PER_S)
        self._idle_ns = int(self._rule.idle_timeout_s * _NS_PER_S)
        self.cache = cache if cache is not None else ReceiveCache(None)
        self._subscribed = {s.role for s in config.topics}
        self._extra: dict[str, TopicSub] = {s.role: s for s in extra}
        # The reorder buffer: a heap by (stamp, arrival number), and the arrivals in order so
        # that the oldest one bounds every hold (a late small stamp cannot hold it longer).
        self._held: list[tuple[int, int, _Item]] = []
        self._arrival_order: collections.deque[tuple[int, int]] = collections.deque()
        self._routed_early: set[int] = set()
        self._arrivals = 0
        self._routed_max_ns = 0
        self._out_of_order: collections.Counter[str] = collections.Counter()
        self.stats = BridgeStats()
        for sub in (*config.topics, *self._extra.values()):
            self.stats.counts(sub.role).topic = sub.topic
        self._episode: int | None = None
        self._episode_trials = 0
        self._episode_has_candidates = False
        self._next_episode = 0
        self._episodes_begun = 0
        self._joined_episode = False  # the first episode began before the recorder started
        self._episode_roles: set[str] = set()
        self._trial: _Trial | None = None
        self._closed_keys: set[Key] = set()
        self._closed_order: collections.deque[Key] = collections.deque()
        self._last_closed: _Trial | None = None
        self._ids_unique = self._rule.assign != "stamp"
        self._trusted: set[str] = set()  # roles whose ids have changed with the trials
        #: per role, the trials (lab ids) its ids matched while that trial was open
        self._matched: dict[str, set[Key]] = collections.defaultdict(set)
        #: per role, the lab ids of the messages written into a trial (a repeat is noticed)
        self._placed_keys: dict[str, set[Key]] = collections.defaultdict(set)
        self._by_stamp: set[str] = set()  # roles whose ids repeat or stay at a default
        self._last_protocol_ns = 0
        self._now_ns = 0
        self._source_ns = 0
        self._after_end: list[_Item] = []  # routed while the closing trial waits
        self._for_trial: list[_Item] = []  # actions (and keyed messages) for a later trial
        self._for_episode: list[_Item] = []
        self._between: collections.deque[_Item] = collections.deque()  # no trial open
        self._between_bytes = 0
        self._unfiled: collections.Counter[str] = collections.Counter()  # latched, no file yet
        self._late_by_id: list[float] = []  # seconds after the lab's trial_end
        self._too_late: collections.Counter[str] = collections.Counter()  # by topic
        #: messages lost while no trial was open: (topic, reason) -> count
        self._lost_between: collections.Counter[tuple[str, str]] = collections.Counter()
        #: (begin, end) stamps of the last closed trials: a stream message stamped inside
        #: one that arrives after it closed is that trial's, not the next one's
        self._closed_spans: collections.deque[tuple[int, int]] = collections.deque(maxlen=64)
        #: per role, the latest stamp routed: DDS orders each topic, so a stream whose mark
        #: passed a trial's end has delivered everything it stamped inside that trial
        self._routed_mark: dict[str, int] = {}
        self._routed_at: dict[str, int] = {}  # per role, the arrival of the last one routed
        self._routed_count: collections.Counter[str] = collections.Counter()
        self._stream_wait_ns = int(max(_STREAM_WAIT_S, self._rule.settle_s) * _NS_PER_S)

    def add_extra(self, sub: TopicSub) -> None:
        """Record a topic of ``topics_extra`` (found in the graph after start-up)."""
        self._extra[sub.role] = sub
        self.stats.counts(sub.role).topic = sub.topic

    @property
    def trial_open(self) -> bool:
        """True while a trial file is open."""
        return self._trial is not None

    @property
    def held_messages(self) -> int:
        """Messages received and not yet handed to the recorder."""
        return (
            len(self._held)
            + len(self._after_end)
            + len(self._for_trial)
            + len(self._for_episode)
            + len(self._between)
        )

    # entry points ----------------------------------------------------------------------------

    def handle(
        self, role: str, data: bytes | memoryview, *, now_ns: int, admitted: bool = False
    ) -> None:
        """Decode one received message and queue it for routing; a bad one is counted.

        ``admitted``: its bytes were already taken into :attr:`cache` (by the middleware's
        callback, :meth:`ReceiveCache.admit`); otherwise they are taken now, unconditionally.
        """
        if not admitted:
            self.cache.add(len(data))
        counts = self.stats.counts(role)
        counts.received += 1
        self._now_ns = now_ns
        if role in PROTOCOL_ROLES:
            self._last_protocol_ns = now_ns
        typename = ROLES[role].typename if role in ROLES else self._extra[role].typename
        try:
            msg = cv.decode(data, typename)
            # headerless messages get the source's latest stamp (its clock may be simulated)
            stamp = _stamp_of(role, msg, self._source_ns or now_ns)
            self._source_ns = max(self._source_ns, stamp)
        except (ValueError, AttributeError) as err:
            self.cache.release(len(data))
            self.stats.bad += 1
            counts.drop(DROP_BAD)
            self._lost_on_arrival(role, DROP_BAD, 1)
            self.stats.problem(f"{role}: {err}")
            return
        self._enqueue(_Item(role, msg, stamp, data, now_ns), now_ns)
        self._release(now_ns)

    def _enqueue(self, item: _Item, now_ns: int) -> None:
        self._arrivals += 1
        heapq.heappush(self._held, (item.stamp_ns, self._arrivals, item))
        self._arrival_order.append((now_ns, self._arrivals))

    def admit(self, role: str, data: bytes | memoryview, *, now_ns: int) -> None:
        """:meth:`handle` for callers that do not admit bytes themselves (tests, replays):
        a message the cache refuses is counted as dropped."""
        if self.cache.admit(role, len(data)):
            self.handle(role, data, now_ns=now_ns, admitted=True)
        else:
            self.count_refused()

    def count_refused(self, lost: dict[str, int] | None = None) -> None:
        """Add what the cache refused (and ``lost``: losses the middleware reported)."""
        for role, n in self.cache.take_dropped().items():
            counts = self.stats.counts(role)
            counts.received += n
            counts.drop(DROP_CACHE, n)
            self._lost_on_arrival(role, DROP_CACHE, n)
        for role, n in (lost or {}).items():
            self.stats.counts(role).drop(DROP_TRANSPORT, n)
            self._lost_on_arrival(role, DROP_TRANSPORT, n)
        self.stats.cache_peak_bytes = max(self.stats.cache_peak_bytes, self.cache.peak_bytes)
        self.stats.cache_reserved_bytes = self.cache.reserved_bytes

    def _lost_on_arrival(self, role: str, reason: str, n: int) -> None:
        """Messages lost as they arrived: a marker waits in the reorder buffer like a message
        (stamped with the source's latest stamp), so that the trial open at their arrival,
        not the one routing has reached, is the one that lost them."""
        stamp = self._source_ns or self._now_ns
        self._enqueue(_Item(role, None, stamp, lost=n, reason=reason), self._now_ns)

    def _lost_in_trial(self, role: str, reason: str, n: int, stamp_ns: int | None = None) -> None:
        """A loss while a trial is open is that trial's: it cannot count as complete. One
        between trials is noted (it may have been the next trial's first message)."""
        topic = self.stats.counts(role).topic
        trial = self._trial
        if trial is not None and (
            trial.end is None or stamp_ns is None or stamp_ns <= trial.end.stamp_ns
        ):
            trial.parts.lost[(topic, reason)] += n
        else:
            self._lost_between[(topic, reason)] += n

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
                _, number, item = heapq.heappop(held)
                if item.stamp_ns < self._routed_max_ns:
                    self._out_of_order[item.role] += 1
                self._routed_max_ns = max(self._routed_max_ns, item.stamp_ns)
                self._route(item, arrived_ns if now_ns is None else now_ns)
                if number == oldest:
                    break
                early.add(number)

    def tick(self, now_ns: int) -> None:
        """Route what is due; close a trial whose end has settled; abort a silent trial."""
        self._now_ns = now_ns
        self._release(now_ns)
        trial = self._trial
        if trial is None:
            return
        if trial.end is not None:
            if not self._end_due(trial, now_ns):
                return
            self._close_ended()  # the next trial may have begun from what it held back
            trial = self._trial
            if trial is None or trial.end is not None:
                return
        if self._last_protocol_ns and now_ns - self._last_protocol_ns > self._idle_ns:
            idle_s = (now_ns - self._last_protocol_ns) / _NS_PER_S
            self._close(
                trial,
                trial.last_stamp_ns,
                aborted=True,
                detail=(
                    f"no trial-protocol message (events, action, outcome, clouds) for "
                    f"{idle_s:.1f} s: a lab node stopped mid-trial"
                ),
            )

    def finish(self, reason: str) -> None:
        """End of recording: route everything, close an ended trial as the lab ended it (a
        missing part makes it incomplete), the trial in flight as aborted; count the rest."""
        self.count_refused()
        self._release(None)
        if self._trial is not None and self._trial.end is not None:
            self._close_ended()
        if self._trial is not None:
            self._close(self._trial, self._trial.last_stamp_ns, aborted=True, detail=reason)
        for item in self._for_trial:
            self._unplaced(item, "it arrived for a trial that never began")
        self._for_trial.clear()
        for item in self._for_episode:
            self._drop(item, DROP_OUTSIDE)
        if self._for_episode:
            roles = sorted({i.role for i in self._for_episode})
            self.stats.problem(
                f"{len(self._for_episode)} message(s) ({', '.join(roles)}) arrived outside any "
                "episode and were not recorded"
            )
        self._for_episode.clear()
        if self._between or self._unfiled:
            after: collections.Counter[str] = collections.Counter(self._unfiled)
            for item in self._between:
                after[item.role] += 1
                self._drop(item, DROP_OUTSIDE)
            for role, n in self._unfiled.items():
                self.stats.counts(role).drop(DROP_OUTSIDE, n)
            self._between.clear()
            self._unfiled.clear()
            listed = ", ".join(
                f"{self.stats.counts(r).topic}: {n}" for r, n in sorted(after.items())
            )
            self.stats.problem(
                f"{sum(after.values())} message(s) arrived after the last trial and are in no "
                f"trial file ({listed})"
            )
        for role, n in sorted(self._out_of_order.items()):
            self.stats.problem(
                f"{n} message(s) on {self.stats.counts(role).topic} arrived more than "
                f"trials.reorder_s = {self._rule.reorder_s:g} s behind later-stamped ones: "
                "routed on arrival, their stamps kept as sent"
            )
        if self._too_late:
            listed = ", ".join(f"{t}: {n}" for t, n in sorted(self._too_late.items()))
            self.stats.problem(
                f"{sum(self._too_late.values())} message(s) stamped inside a trial arrived after "
                f"that trial was closed and were not recorded ({listed})"
            )
        if self._late_by_id:
            self.stats.problem(
                f"{len(self._late_by_id)} message(s) arrived after their trial's trial_end and "
                f"were placed by trial id (up to {max(self._late_by_id):.3f} s late)"
            )
        self.count_refused()
        self._release(None)
        if self._lost_between:
            listed = ", ".join(
                f"{topic}: {n} {why}" for (topic, why), n in sorted(self._lost_between.items())
            )
            self.stats.problem(
                f"{sum(self._lost_between.values())} message(s) were lost while no trial was "
                f"open ({listed})"
            )
        self._rec.set_custom_data(CUSTOM_ROS2_COUNTS, self.counts_json())

    def abandoned(self, backlog: Iterable[tuple[str, bytes | memoryview]] = ()) -> list[str]:
        """What a stop that does not wait (a third Ctrl-C) leaves unrecorded, one line each:
        the open trial (its file is closed as aborted), every trial whose events are still
        held or in ``backlog`` (received, not yet routed: (role, CDR)), and the messages
        left per topic. Trial files already finished are on disk and not listed."""
        events: dict[Key, list[str]] = {}
        left: collections.Counter[str] = collections.Counter()
        held = [i for _, _, i in self._held if not i.lost]
        held += [*self._after_end, *self._for_trial, *self._for_episode, *self._between]
        for item in held:
            left[self.stats.counts(item.role).topic] += 1
            if item.role == "trial_event" and item.event in _BOUNDARY_EVENTS and item.key:
                events.setdefault(item.key, []).append(item.event)
        for role, data in backlog:
            left[self.stats.counts(role).topic] += 1
            if role != "trial_event":
                continue
            with contextlib.suppress(ValueError, AttributeError):
                msg = cv.decode(data, wk.TYPE_TRIAL_EVENT)
                event = canonical_event(str(msg.event))
                if event in _BOUNDARY_EVENTS:
                    key = (int(msg.episode), int(msg.trial))
                    events.setdefault(key, []).append(event)
        lines = []
        trial = self._trial
        if trial is not None:
            seen = events.pop(trial.key, []) if trial.key is not None else []
            ended = trial.end is not None or wk.EVENT_TRIAL_END in seen
            label = trial.key if trial.key is not None else f"of episode {trial.episode}"
            lines.append(
                f"trial {label}: {'the lab had ended it; ' if ended else ''}its file is closed "
                "as aborted, without what was still to be written"
            )
        for key, seen in sorted(events.items()):
            what = {
                wk.EVENT_TRIAL_BEGIN: "began",
                wk.EVENT_TRIAL_END: "was ended by the lab",
                wk.EVENT_TRIAL_ABORTED: "was aborted by the lab",
            }
            done = [what[e] for e in what if e in seen]
            if done:
                lines.append(f"trial {key}: {' and '.join(done)}; not recorded (in the backlog)")
        if left:
            listed = ", ".join(f"{topic}: {n}" for topic, n in sorted(left.items()))
            lines.append(f"{sum(left.values())} message(s) received and not written ({listed})")
        return lines

    def counts_json(self) -> str:
        """The per-topic counts and notes as metadata.yaml keeps them."""
        return json.dumps(self.stats.to_json(), sort_keys=True)

    # assignment ------------------------------------------------------------------------------

    def _by_id(self, item: _Item) -> Key | None:
        """The lab's id of a keyed message when ids decide its trial, else None (by stamp).

        ``assign: auto`` trusts a role's ids only once they have matched two different
        trials while open (ids that change with the trials); until then, and for good after
        they contradict the trials (:meth:`_ids_contradict`), stamps decide.
        """
        role = item.role
        if role not in KEYED_ROLES or not self._ids_unique or role in self._by_stamp:
            return None
        key = item.key
        if self._rule.assign == "id":
            return key
        trial = self._trial
        open_key = trial.key if trial is not None else None
        if open_key is not None and key == open_key and key not in self._placed_keys[role]:
            self._matched_open(role, open_key)
            return key
        why = self._ids_contradict(item, open_key)
        if why:
            self._by_stamp.add(role)
            self._trusted.discard(role)
            what = "milestone events" if role == "trial_event" else f"{role}s"
            self.stats.problem(
                f"{what}' trial ids repeat or stay at a default ({why}): {what} are placed by "
                "stamp from here on"
            )
            return None
        return key if role in self._trusted else None

    def _matched_open(self, role: str, key: Key) -> None:
        """A role's id matched the open trial's: trusted once this happened for two trials."""
        matched = self._matched[role]
        matched.add(key)
        if len(matched) >= 2:
            self._trusted.add(role)

    def _ids_contradict(self, item: _Item, open_key: Key | None) -> str:
        """Why ``item``'s id cannot be its trial's, or "" when it may be (a later trial's, or
        a late message of a closed one whose role has not used that id yet).

        An action or outcome whose id this role already used, or a message of an untrusted
        role naming a closed or earlier trial than the open one, says the ids repeat or stay
        at a default (a node that leaves them at 0 matches trial (0, 0) by chance)."""
        key = item.key
        if key is None or (open_key is None and not self._closed_keys):
            return ""
        if item.role in IN_TRIAL_ROLES and key in self._placed_keys[item.role]:
            return f"{item.role} of trial {key} again, a trial already given one"
        if item.role in self._trusted:
            return ""
        if open_key is not None and key < open_key:
            return f"{item.role} of trial {key} while trial {open_key} is open"
        if key in self._closed_keys:
            where = f"trial {open_key} is open" if open_key is not None else "no trial is open"
            return f"{item.role} of the closed trial {key} while {where}"
        return ""

    def _end_due(self, trial: _Trial, now_ns: int) -> bool:
        end = trial.end
        assert end is not None
        if now_ns < end.settle_until_ns or self._streams_behind(trial):
            return False
        return not self._missing_late(trial) or now_ns >= end.grace_until_ns

    def _streams_behind(self, trial: _Trial) -> bool:
        """An ended trial's stream (/tf, a camera at rate) has not yet delivered a message
        stamped after the end, and the wait for it (``_STREAM_WAIT_S``) is not over: under
        load the middleware hands topics over late and unevenly, so its trial waits."""
        end = trial.end
        if end is None or end.aborted or self._now_ns >= end.arrived_ns + self._stream_wait_ns:
            return False
        marks, seen = self._routed_mark, self._routed_at
        quiet_ns = max(int(_STREAM_QUIET_S * _NS_PER_S), self._settle_ns + self._reorder_ns)
        return any(
            n >= _STREAM_MIN_MESSAGES
            and marks.get(role, 0) <= end.stamp_ns
            and self._now_ns - seen.get(role, 0) < quiet_ns
            for role, n in self._routed_count.items()
            if role not in KEYED_ROLES and role in self._subscribed | set(self._extra)
        )

    def _missing(self, trial: _Trial) -> list[str]:
        """Parts the trial lacks (:class:`TrialParts`; none for a trial the lab aborted)."""
        if trial.end is not None and trial.end.aborted:
            return []
        return trial.parts.missing(self._subscribed, REQUIRED_PARTS)

    def _missing_late(self, trial: _Trial) -> bool:
        """The ended trial lacks its outcome, the part that comes after the end (a learning
        node publishes it once the executor is done) and is worth the grace window."""
        if self._grace_ns <= 0 or "outcome" not in self._subscribed or "outcome" in trial.roles:
            return False
        return trial.end is None or not trial.end.aborted

    def _belongs_to_ended(self, item: _Item, trial: _Trial) -> bool:
        """Whether a message routed after the lab's end of ``trial`` is still its own."""
        end = trial.end
        assert end is not None
        key = self._by_id(item)
        if key is not None:
            return key == trial.key
        if item.role in IN_TRIAL_ROLES:
            if item.role in trial.roles:
                return False  # a second one at or after the end: the next trial's
            if item.role == "outcome":
                return True  # its trial's last part; the next trial has no action yet
            return item.stamp_ns <= end.stamp_ns
        return item.stamp_ns <= end.stamp_ns

    # routing ---------------------------------------------------------------------------------

    def _route(self, item: _Item, now_ns: int) -> None:
        if item.lost:
            self._lost_in_trial(item.role, item.reason, item.lost, item.stamp_ns)
            return
        if item.stamp_ns > self._routed_mark.get(item.role, 0):
            self._routed_mark[item.role] = item.stamp_ns
        self._routed_at[item.role] = item.arrived_ns or now_ns
        self._routed_count[item.role] += 1
        if self._stamped_in_closed_trial(item):
            self._drop(item, DROP_UNPLACED)
            self._too_late[self.stats.counts(item.role).topic] += 1
            return
        trial = self._trial
        if trial is not None and trial.end is not None:
            if self._opens_next(item):
                self._check_ids_repeat(item, trial)
                if self._missing_late(trial) or self._streams_behind(trial):
                    self._after_end.append(item)  # the ended trial waits for its outcome
                    return
                self._close_ended()  # ended and complete: the next trial may begin
                self._route(item, now_ns)
                return
            if self._belongs_to_ended(item, trial):
                self._log_into_ended(item, trial, now_ns)
            else:
                self._after_end.append(item)
            return
        if item.role == "trial_event" and self._rule.boundaries == "events":
            self._on_event(item, now_ns)
            return
        if self._rule.boundaries == "rule" and self._rule_boundary(item, now_ns):
            return
        self._place(item)

    def _check_ids_repeat(self, item: _Item, ended: _Trial) -> None:
        """A trial_begin with the ended trial's id (or a closed one's): the lab's ids do not
        tell trials apart, so from here on stamps decide (noted once)."""
        if not self._ids_unique or item.event != wk.EVENT_TRIAL_BEGIN:
            return
        key = item.key
        if key is not None and (key == ended.key or key in self._closed_keys):
            self._ids_unique = False
            self.stats.problem(
                f"the lab's trial ids repeat (trial {key} began twice): actions and outcomes "
                "are placed by stamp from here on"
            )

    def _opens_next(self, item: _Item) -> bool:
        """A boundary after which the ended trial can take nothing more."""
        if item.role == "trial_event" and self._rule.boundaries == "events":
            return item.event in _BOUNDARY_EVENTS
        return self._rule.boundaries == "rule" and item.role == self._rule.begin_on

    def _log_into_ended(self, item: _Item, trial: _Trial, now_ns: int) -> None:
        end = trial.end
        assert end is not None
        if item.role in IN_TRIAL_ROLES and item.stamp_ns > end.stamp_ns:
            self._late_by_id.append((item.stamp_ns - end.stamp_ns) / _NS_PER_S)
        self._log(item)
        # a late message of the ending trial: wait as long again for the next one
        settle = max(end.settle_until_ns, now_ns + self._settle_ns)
        trial.end = _End(
            end.stamp_ns, end.aborted, end.detail, end.arrived_ns, settle, end.grace_until_ns
        )
        if (
            not self._missing_late(trial)
            and not self._streams_behind(trial)
            and any(self._opens_next(i) for i in self._after_end)
        ):
            self._close_ended()  # complete, and the next trial is waiting: no need to settle

    def _place(self, item: _Item) -> None:
        """Route a message that is no boundary: into the open trial, or hold it."""
        trial = self._trial
        role = item.role
        key = self._by_id(item)
        if key is not None and (trial is None or key != trial.key):
            if key in self._closed_keys:
                self._unplaced(item, f"its trial {key} was already closed")
                return
            if trial is not None and trial.key is not None and key < trial.key:
                self._unplaced(item, f"its trial {key} was never seen to begin")
                return
            self._for_trial.append(item)  # for a later trial
            return
        if trial is None:
            if role == "outcome":
                self._unplaced(
                    item,
                    "no trial was open (its trial began before the recorder "
                    "started, or it came after the trial closed)",
                )
                return
            if role in IN_TRIAL_ROLES:
                self._for_trial.append(item)
                return
            if role in EPISODE_LATCHED_ROLES and self._episode is None:
                self._for_episode.append(item)  # begin_episode would drop it from the set
                return
            if role in _LATCHED_ROLES:
                self._log(item)
                return
            self._hold_between(item)
            return
        self._log(item)
        if (
            self._rule.boundaries == "rule"
            and role == self._rule.end_on
            and self._trial is not None
            and self._trial.end is None
        ):
            self._set_end(self._trial, item.stamp_ns, aborted=False, detail="")

    def _stamped_in_closed_trial(self, item: _Item) -> bool:
        """A stream message (cloud, /tf, ...) stamped inside the last closed trial that
        arrived after it closed (later than ``reorder_s``): it is that trial's, not the
        next one's."""
        if not self._closed_spans or item.role in _LATCHED_ROLES or item.role in KEYED_ROLES:
            return False  # latched messages go on; actions, outcomes, events decide themselves
        if self._rule.boundaries == "rule" and item.role == self._rule.begin_on:
            return False
        trial = self._trial
        if trial is not None and item.stamp_ns >= trial.begin_ns:
            return False
        stamp = item.stamp_ns
        return any(begin <= stamp < end for begin, end in reversed(self._closed_spans))

    def _hold_between(self, item: _Item) -> None:
        """Keep a message that arrived between trials for the next trial's file; bounded to
        half the cache (the oldest go first, counted)."""
        self._between.append(item)
        self._between_bytes += item.nbytes
        limit = self.cache.limit_bytes
        while limit is not None and self._between_bytes > limit // 2 and len(self._between) > 1:
            old = self._between.popleft()
            self._between_bytes -= old.nbytes
            self._drop(old, DROP_OUTSIDE)

    def _rule_boundary(self, item: _Item, now_ns: int) -> bool:
        """Rule mode: a begin_on message opens a trial; a scene/candidates message between
        trials a new episode. True when the item was consumed."""
        if item.role == self._rule.begin_on:
            if self._trial is not None:
                self._close(
                    self._trial,
                    self._trial.last_stamp_ns,
                    aborted=True,
                    detail=f"{item.role} arrived again before {self._rule.end_on}",
                )
            if self._episode is None:
                self._begin_episode(self._next_episode, item.stamp_ns)
            self._begin_trial(None, self._rule.phase, item.stamp_ns)
            self._place(item)
            return True
        if (
            item.role in _EPISODE_ROLES
            and self._trial is None
            and self._episode is not None
            and self._episode_trials > 0
        ):
            self._rec.end_episode(stamp_ns=item.stamp_ns)
            self._episode = None
        return False

    def _on_event(self, item: _Item, now_ns: int) -> None:
        msg = item.msg
        event, detail = item.event, str(msg.detail)
        if event in _BOUNDARY_EVENTS:  # the recorder writes its own event: the bytes are done
            self.cache.release(item.nbytes)
        key = item.key
        trial = self._trial
        if event == wk.EVENT_EPISODE_BEGIN:
            if trial is not None:
                self._close(trial, item.stamp_ns, aborted=True, detail="episode_begin during trial")
            if self._episode is not None:
                self._rec.end_episode(stamp_ns=item.stamp_ns)
            self._begin_episode(int(msg.episode), item.stamp_ns, by_event=True)
            self._count_written(item.role)
        elif event == wk.EVENT_TRIAL_BEGIN:
            if trial is not None:
                if key == trial.key and (self._ids_unique or "action" not in trial.roles):
                    self.stats.problem(
                        f"trial_begin of trial {key} again while it is open: the repeat was ignored"
                    )
                    self.stats.counts(item.role).drop(DROP_DUPLICATE)
                    return
                self._close(
                    trial,
                    item.stamp_ns,
                    aborted=True,
                    detail=f"trial_begin of trial {key} before trial_end of trial {trial.key}",
                )
            if self._last_closed is not None:
                self._check_ids_repeat(item, self._last_closed)
            episode = int(msg.episode)
            if self._episode != episode:
                if self._episode is not None:
                    self._rec.end_episode(stamp_ns=item.stamp_ns)
                self._begin_episode(episode, item.stamp_ns)
            phase = str(msg.phase) if str(msg.phase) in _PHASES else wk.PHASE_TRAIN
            self._begin_trial(key, phase, item.stamp_ns)
            self._count_written(item.role)
        elif event in (wk.EVENT_TRIAL_END, wk.EVENT_TRIAL_ABORTED):
            if trial is None or (self._ids_unique and trial.key is not None and key != trial.key):
                self._stray_end(item, event)
                return
            self._set_end(
                trial, item.stamp_ns, aborted=event == wk.EVENT_TRIAL_ABORTED, detail=detail
            )
            self._count_written(item.role)
        elif event == wk.EVENT_EPISODE_END:
            if self._episode is not None:
                self._rec.end_episode(stamp_ns=item.stamp_ns)
                self._episode = None
            self._count_written(item.role)
        else:  # grasp_closed, lift_done and any milestone of the lab's own
            self._place(item)

    def _stray_end(self, item: _Item, event: str) -> None:
        """A trial_end for no open trial: the recorder started mid-trial (or the lab sent it
        twice). What was held for that trial cannot be placed either."""
        key = item.key
        where = "no trial is open" if self._trial is None else f"trial {self._trial.key} is open"
        self.stats.problem(
            f"{event} of trial {key} at {item.stamp_ns} ns while {where} (the recorder started "
            "mid-trial?): not recorded"
        )
        self.stats.counts(item.role).drop(DROP_UNPLACED)
        keep = []
        for held in self._for_trial:
            by_id = self._by_id(held)
            if (by_id is not None and by_id == key) or (
                by_id is None and held.stamp_ns <= item.stamp_ns
            ):
                self._unplaced(held, f"its trial {key} began before the recorder started")
            else:
                keep.append(held)
        self._for_trial = keep
        between: collections.deque[_Item] = collections.deque()
        gone: collections.Counter[str] = collections.Counter()
        for held in self._between:  # the unseen trial's clouds, /tf and milestones
            by_id = self._by_id(held)
            if held.stamp_ns <= item.stamp_ns and (by_id is None or by_id == key):
                self._between_bytes -= held.nbytes
                self._drop(held, DROP_UNPLACED)
                gone[self.stats.counts(held.role).topic] += 1
            else:
                between.append(held)
        self._between = between
        if gone:
            listed = ", ".join(f"{topic}: {n}" for topic, n in sorted(gone.items()))
            self.stats.problem(
                f"{sum(gone.values())} message(s) of trial {key}, which began before the "
                f"recorder started, were not recorded ({listed})"
            )
        if key is not None:
            self._remember_closed(key)

    def _set_end(self, trial: _Trial, stamp_ns: int, *, aborted: bool, detail: str) -> None:
        now = self._now_ns
        trial.end = _End(
            stamp_ns, aborted, detail, now, now + self._settle_ns, now + self._grace_ns
        )

    def _close_ended(self) -> None:
        trial = self._trial
        assert trial is not None and trial.end is not None
        end = trial.end
        missing = self._missing(trial)
        lost = "" if end.aborted else trial.parts.lost_text()
        if end.aborted or not (missing or lost):
            self._close(trial, end.stamp_ns, aborted=end.aborted, detail=end.detail)
        else:
            waited = (self._now_ns - end.arrived_ns) / _NS_PER_S
            reasons = []
            if missing:
                reasons.append(
                    f"no {' and no '.join(missing)} received (waited {waited:.1f} s after the end)"
                )
            if lost:
                reasons.append(lost)
            self._close(
                trial, end.stamp_ns, incomplete=True, detail="; ".join(reasons), lacks=missing
            )
        held, self._after_end = self._after_end, []
        for item in _one_by_one(held):
            self._route(item, self._now_ns)

    # recorder calls --------------------------------------------------------------------------

    def _begin_episode(self, episode: int, stamp_ns: int, *, by_event: bool = False) -> None:
        self._rec.begin_episode(episode, stamp_ns=stamp_ns)
        self._episode = episode
        self._episode_trials = 0
        self._episode_has_candidates = False
        self._episode_roles = set()
        self._episodes_begun += 1
        self._joined_episode = self._episodes_begun == 1 and not by_event
        self._next_episode = episode + 1
        held, self._for_episode = self._for_episode, []
        for item in _one_by_one(held):
            self._log(item)

    def _begin_trial(self, key: Key | None, phase: str, stamp_ns: int) -> None:
        assert self._episode is not None
        self._rec.begin_trial(episode=self._episode, phase=phase, stamp_ns=stamp_ns)
        self._trial = _Trial(key, self._episode, stamp_ns, stamp_ns)
        self._episode_trials += 1
        for role, n in self._unfiled.items():
            self.stats.counts(role).written += n
        self._unfiled.clear()
        between, self._between = self._between, collections.deque()
        self._between_bytes = 0
        for item in _one_by_one(between):
            self._log(item)
        held, self._for_trial = self._for_trial, []
        for item in _one_by_one(held):
            by_id = self._by_id(item)
            if by_id is None or by_id == key:
                self._log(item)
            elif key is not None and by_id > key:
                self._for_trial.append(item)
            else:
                self._unplaced(item, f"its trial {by_id} was never seen to begin")

    def _close(
        self,
        trial: _Trial,
        stamp_ns: int,
        *,
        aborted: bool = False,
        incomplete: bool = False,
        detail: str = "",
        lacks: Iterable[str] = (),
    ) -> None:
        extra: dict[str, Any] = {}
        lacking = list(lacks)
        if "candidates" in self._subscribed and not self._episode_has_candidates:
            note = (
                "no candidate set for this episode (published before the recorder started? "
                "set topics.candidates.durability: transient_local for a latched publisher)"
            )
            lacking.append("candidates")
            detail = f"{detail}; {note}" if detail else note
        if trial.parts.lost:
            extra["lost"] = sum(trial.parts.lost.values())
        if lacking:
            extra["lacks"] = ", ".join(lacking)
        self._rec.end_trial(
            stamp_ns=max(stamp_ns, trial.begin_ns),
            aborted=aborted,
            incomplete=incomplete,
            detail=detail,
            extra=extra or None,
        )
        if trial.end is not None and self._clock is not None:
            self._note_finish_lag(trial, (self._clock() - trial.end.arrived_ns) / _NS_PER_S)
        self._trial = None
        if self._joined_episode:
            self._note_missed_before_start(trial.episode)
        trial.closed_ns = max(stamp_ns, trial.begin_ns)
        self._closed_spans.append((trial.begin_ns, trial.closed_ns))
        self._last_closed = trial
        if trial.key is not None:
            self._remember_closed(trial.key)
        if aborted:
            self.stats.trials_aborted += 1
        elif incomplete:
            self.stats.trials_incomplete += 1
        else:
            self.stats.trials_complete += 1
        self._rec.set_custom_data(CUSTOM_ROS2_COUNTS, self.counts_json())

    def _note_finish_lag(self, trial: _Trial, lag_s: float) -> None:
        """Keep how long after the lab's trial_end its file was finished; say it when late."""
        self.stats.finish_lag_s.append(round(lag_s, 3))
        if lag_s > FINISH_LAG_S:
            label = trial.key if trial.key is not None else f"of episode {trial.episode}"
            line = (
                f"trial {label}: file finished {lag_s:.1f} s after the lab's trial_end (the "
                "recorder is behind its subscriptions: a busy machine?)"
            )
            self.stats.problem(line)
            if self._say is not None:
                self._say(line)

    def _note_missed_before_start(self, episode: int) -> None:
        """The recorder joined an episode already begun: name, per topic, what that
        episode published before its first trial and the recorder never received."""
        self._joined_episode = False
        missed = [
            self.stats.counts(role).topic
            for role in sorted(_EPISODE_LEVEL_ROLES & self._subscribed)
            if role not in self._episode_roles
        ]
        if not missed:
            return
        self.stats.missed_before_start.extend(missed)
        self.stats.problem(
            f"the recorder started after episode {episode} began: nothing received for it on "
            f"{', '.join(missed)} (published before the start? a volatile publisher's earlier "
            "messages cannot be received; a transient_local one delivers its last on "
            "subscription)"
        )

    def _remember_closed(self, key: Key) -> None:
        if key not in self._closed_keys:
            self._closed_keys.add(key)
            self._closed_order.append(key)
            if len(self._closed_order) > _CLOSED_KEYS_KEPT:
                self._closed_keys.discard(self._closed_order.popleft())

    def _count_written(self, role: str) -> None:
        self.stats.counts(role).written += 1

    def _drop(self, item: _Item, reason: str) -> None:
        self.cache.release(item.nbytes)
        self.stats.counts(item.role).drop(reason)

    def _unplaced(self, item: _Item, why: str) -> None:
        self._drop(item, DROP_UNPLACED)
        what = item.event or item.role
        key = f" of trial {item.key}" if item.key is not None else ""
        self.stats.problem(f"{what}{key} at {item.stamp_ns} ns was not recorded: {why}")

    def _log(self, item: _Item) -> None:
        """Hand one message to the recorder. Bytes logged as received stay in :attr:`cache`
        until the writer no longer needs them (the cache bounds what is queued for disk
        too); the rest leave it here (the recorder copies or encodes them)."""
        role, msg, stamp = item.role, item.msg, item.stamp_ns
        counts = self.stats.counts(role)
        rec = self._rec
        done = functools.partial(self.cache.release, item.nbytes)
        raw = False
        try:
            if role in self._extra:
                sub = self._extra[role]
                if _is_little_endian_cdr(item.data):
                    raw = True
                    rec.log_raw(sub.topic, sub.typename, item.data, stamp_ns=stamp, on_done=done)
                else:
                    rec.log_message(sub.topic, sub.typename, msg, stamp_ns=stamp)
            elif role in ("tf", "tf_static"):
                transforms = cv.transforms_of(msg)
                if not transforms:
                    done()
                    counts.drop(DROP_BAD)
                    self._lost_in_trial(role, DROP_BAD, 1)
                    self.stats.problem(f"{role}: empty TFMessage at {stamp} ns")
                    return
                rec.log_tf(transforms, static=role == "tf_static")
            elif role in CLOUD_ROLES:
                topic = ROLES[role].session_topic
                size = cv.session_layout_size(msg, item.data)
                if size is not None:  # already in the session's layout: keep the bytes
                    data = item.data if size == len(item.data) else memoryview(item.data)[:size]
                    raw = True
                    rec.log_raw(topic, wk.TYPE_POINTCLOUD2, data, stamp_ns=stamp, on_done=done)
                else:
                    views = cloud_views(msg)
                    rec.log_cloud(
                        topic,
                        views.points,
                        frame_id=views.frame_id,
                        stamp_ns=stamp,
                        rgb=views.rgb,
                        on_done=done,  # its copy stays counted until written
                    )
                    raw = True
            elif role == "object_pose":
                rec.log_pose(
                    ROLES[role].session_topic,
                    cv.pose_of(msg.pose),
                    frame_id=str(msg.header.frame_id),
                    stamp_ns=stamp,
                )
            elif role == "candidates":
                rec.log_candidates(
                    cv.candidates_of(msg),
                    object_id=str(msg.object_id),
                    strategy=str(msg.strategy),
                    stamp_ns=stamp,
                    frame_id=str(msg.header.frame_id) or wk.FRAME_BASE,
                )
                self._episode_has_candidates = True
            elif role == "action":
                rec.log_action(cv.action_of(msg), stamp_ns=stamp)
            elif role == "outcome":
                outcome = cv.outcome_of(msg)
                rec.log_outcome(outcome, stamp_ns=stamp)
                if self._trial is not None:
                    self._trial.parts.executed = bool(outcome.valid)
            elif role == "detection":
                rec.log_message(
                    ROLES[role].session_topic,
                    ROLES[role].typename,
                    msg,
                    stamp_ns=stamp,
                    latched=True,
                )
            elif role == "trial_event":  # a milestone, as the lab sent it (trial, phase, ...)
                rec.log_message(wk.TOPIC_TRIAL_EVENT, wk.TYPE_TRIAL_EVENT, msg, stamp_ns=stamp)
        except ValueError as err:
            if not raw:
                done()
            self.stats.bad += 1
            counts.drop(DROP_BAD)
            self._lost_in_trial(role, DROP_BAD, 1)
            self.stats.problem(f"{role} at {stamp} ns: {err}")
            return
        if not raw:
            done()
        if role in _EPISODE_LEVEL_ROLES:
            self._episode_roles.add(role)
        trial = self._trial
        if trial is None:
            self._unfiled[role] += 1  # latched: written once the next trial's file opens
            return
        trial.last_stamp_ns = max(trial.last_stamp_ns, stamp)
        trial.parts.saw(role, stamp, event=item.event)
        if role in IN_TRIAL_ROLES and item.key is not None:
            self._placed_keys[role].add(item.key)
        counts.written += 1


__all__ = [
    "CUSTOM_ROS2_COUNTS",
    "EPISODE_LATCHED_ROLES",
    "BridgeCore",
    "BridgeStats",
    "ReceiveCache",
    "TopicCounts",
]
