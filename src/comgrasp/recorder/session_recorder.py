"""SessionRecorder: the one public API that writes comgrasp sessions (docs/session-format.md).

A session is a rosbag2-style directory with one finished MCAP file per trial. The recorder
keeps the caller's side cheap (validate, copy arrays once, enqueue) and leaves everything
else to :class:`~comgrasp.recorder.writer.BackgroundWriter`. A trial's file is durable when
``end_trial`` returns; a crash loses at most the ``.partial`` file of the trial in flight.
From construction to ``close`` it holds the session's lock: one writer per session.
"""

from __future__ import annotations

import contextlib
import functools
import signal
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, Concatenate, Final, Literal, ParamSpec, TypeVar

from comgrasp import __version__
from comgrasp import wellknown as wk
from comgrasp.errors import RecorderError
from comgrasp.msgs import typestore
from comgrasp.recorder import ros_messages as rm
from comgrasp.recorder.buffer_pool import BufferPool
from comgrasp.recorder.point_packing import warm_up_packing
from comgrasp.recorder.writer import (
    AttachCmd,
    AttachmentItem,
    BackgroundWriter,
    BeginEpisodeCmd,
    CustomDataCmd,
    MessageCmd,
    OpenTrialCmd,
)
from comgrasp.records import (
    ActionRecord,
    GraspCandidate,
    OutcomeRecord,
    Pose,
    Transform,
)
from comgrasp.storage import layout
from comgrasp.storage.fingerprint import (
    canonical_json,
    fingerprint_parts,
    metadata_map,
)
from comgrasp.storage.metadata_yaml import custom_data
from comgrasp.storage.session_dir import open_for_recording
from comgrasp.trial_row import trial_row

P = ParamSpec("P")
R = TypeVar("R")

_HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: GIL switch interval while recording. When the caller's thread waits for the GIL (after a
#: copy, after sleep) behind the writer thread, it waits up to this long; CPython's 5 ms
#: default would put 5 ms stalls into a 30 Hz loop. Restored at close.
RECORDING_SWITCH_INTERVAL_S = 0.0005


def _guarded(
    method: Callable[Concatenate[SessionRecorder, P], R],
) -> Callable[Concatenate[SessionRecorder, P], R]:
    """Serialize calls of several threads; defer SIGINT/SIGTERM to the end of a main-thread call."""

    def wrapper(self: SessionRecorder, /, *args: P.args, **kwargs: P.kwargs) -> R:
        main = threading.current_thread() is threading.main_thread()
        with self._lock:
            if main:
                self._busy += 1
            try:
                result = method(self, *args, **kwargs)
            finally:
                if main:
                    self._busy -= 1
        if main and self._busy == 0 and self._deferred_signal is not None:
            signum, self._deferred_signal = self._deferred_signal, None
            self._finish_on_signal(signum)
        return result

    functools.update_wrapper(wrapper, method)
    return wrapper


def _identity(data: bytes) -> bytes:
    return data


def _encode_cloud(
    cloud: rm.CloudArrays, *, frame_id: str, stamp_ns: int, pool: BufferPool
) -> memoryview:
    """PointCloud2 CDR of a logged cloud (writer thread); the copy's buffers go back."""
    data = rm.cloud_cdr(cloud, frame_id=frame_id, stamp_ns=stamp_ns, pool=pool)
    for buffer in cloud.buffers:
        pool.give(buffer)
    return data


def _call_done(on_done: Callable[[], None], _payload: object) -> None:
    on_done()


def _recycle_then(
    recycle: Callable[[object], None], on_done: Callable[[], None], payload: object
) -> None:
    recycle(payload)
    on_done()


def _check_stamp(stamp_ns: int) -> int:
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, int) or stamp_ns < 0:
        msg = f"stamp_ns must be a non-negative int (ns), got {stamp_ns!r}"
        raise RecorderError(msg)
    return stamp_ns


#: The open trial file's write-back starts every this many bytes (every other time it is
#: waited for): the disk writes while the next clouds are encoded, dirty pages stay few, and
#: ``end_trial``'s fsync waits for a tail of the file, not all of it (bench/record.py).
DEFAULT_SYNC_EVERY_BYTES: Final = 16 * 1024 * 1024


class SessionRecorder:
    """Context manager that records one session: episodes, trials and their messages.

    Calls may come from several threads (they are serialized); signals are handled when the
    recorder was created in the main thread. Writes go through a bounded queue to a background
    thread; writer errors are raised (as RecorderError) by the next call or by ``close``.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        config: Mapping[str, Any],
        object_info: Mapping[str, Any] | None = None,
        calibration: Mapping[str, Any] | None = None,
        session_info: Mapping[str, Any] | None = None,
        compression: Literal["none", "lz4", "zstd"] = "lz4",
        overwrite: bool = False,
        resume: bool = False,
        queue_size: int = 64,
        chunk_size: int = 4 * 1024 * 1024,
        flush_interval_s: float | None = None,
        sync_every_bytes: int | None = DEFAULT_SYNC_EVERY_BYTES,
        warm_up: bool = True,
    ) -> None:
        """``sync_every_bytes``: start the write-back of the open trial file this often (None:
        only when it is finished), so the disk works while clouds are encoded and the fsync
        that ends a trial waits for little. ``warm_up``: load the compiled cloud packing now
        (False: at the first cloud :meth:`log_cloud` encodes; a bridge whose clouds arrive
        ready for :meth:`log_raw` never pays its memory)."""
        if compression not in wk.COMPRESSIONS:
            msg = f"compression must be none, lz4 or zstd, got {compression!r}"
            raise RecorderError(msg)
        if overwrite and resume:
            msg = "overwrite=True and resume=True exclude each other"
            raise RecorderError(msg)
        if queue_size < 1 or chunk_size < 1:
            msg = f"queue_size and chunk_size must be >= 1, got {queue_size}, {chunk_size}"
            raise RecorderError(msg)
        if flush_interval_s is not None and not flush_interval_s > 0:
            msg = f"flush_interval_s must be > 0 or None, got {flush_interval_s}"
            raise RecorderError(msg)
        if sync_every_bytes is not None and sync_every_bytes < 1:
            msg = f"sync_every_bytes must be >= 1 or None, got {sync_every_bytes}"
            raise RecorderError(msg)
        self._path = Path(path)
        self._warm_up = warm_up
        self._config = dict(config)
        self._object_info = dict(object_info or {})
        self._calibration = dict(calibration or {})
        info = dict(session_info or {})
        try:
            self._digests = fingerprint_parts(
                object_info=self._object_info, calibration=self._calibration, config=self._config
            )
            canonical_json(info)
            canonical_json(self._config)
        except (TypeError, ValueError) as err:
            msg = f"{self._path}: session metadata is not JSON-serializable: {err}"
            raise RecorderError(msg) from None
        self._name = str(info.pop("name", None) or self._path.name)
        self._created_ns = info.get("created_ns")
        if self._created_ns is not None:
            _check_stamp(self._created_ns)

        self._lock = threading.RLock()
        self._busy = 0
        self._deferred_signal: int | None = None
        self._closed = False
        self._episode: int | None = None
        self._trial: int | None = None
        self._trial_episode = 0
        self._trial_phase = wk.PHASE_TRAIN
        self._trial_start_ns = 0
        self._action: ActionRecord | None = None
        self._outcome: OutcomeRecord | None = None
        self._candidates: tuple[str, str, tuple[GraspCandidate, ...]] | None = None
        self._last_stamp_ns = 0

        self._recording = open_for_recording(
            self._path,
            overwrite=overwrite,
            resume=resume,
            custom_data=custom_data(
                format_version=wk.FORMAT_VERSION,
                software_version=__version__,
                session=self._name,
                fingerprint=self._digests["session"],
                digests=self._digests,
            ),
            digests=self._digests,
        )
        try:
            self._start(
                info, compression, chunk_size, queue_size, flush_interval_s, sync_every_bytes
            )
        except BaseException:
            self._recording.release()
            raise

    def _start(
        self,
        info: dict[str, Any],
        compression: Literal["none", "lz4", "zstd"],
        chunk_size: int,
        queue_size: int,
        flush_interval_s: float | None,
        sync_every_bytes: int | None,
    ) -> None:
        """Start the writer thread and the signal handlers (the session is locked by now)."""
        self._next_trial = self._recording.next_trial
        session_record = {
            "format_version": wk.FORMAT_VERSION,
            "software_version": __version__,
            "session": self._name,
            "created_ns": self._created_ns,
            "fingerprint": self._digests["session"],
            **{k: v for k, v in info.items() if k != "created_ns"},
        }
        records = [
            (wk.METADATA_SESSION, metadata_map(session_record)),
            (wk.METADATA_CONFIG, metadata_map(self._config)),
            (wk.METADATA_CALIBRATION, metadata_map(self._calibration)),
            (wk.METADATA_OBJECT, metadata_map(self._object_info)),
        ]
        self._pool = BufferPool()  # cloud copies and encodings reuse their memory
        # load the compiled packing now: its first call costs ~0.4 s, which would otherwise
        # stall the writer thread (and, once the queue fills, the caller) at the first cloud
        if self._warm_up:
            warm_up_packing()
        self._writer = BackgroundWriter(
            work_dir=self._recording.work_dir,
            final_dir=self._path,
            compression=compression,
            chunk_size=chunk_size,
            queue_size=queue_size,
            library=f"comgrasp {__version__}",
            session_records=records,
            index=self._recording.index,
            flush_interval_s=flush_interval_s,
            sync_every_bytes=sync_every_bytes,
        )
        self._previous_handlers: dict[int, Any] = {}
        self._install_signal_handlers()
        self._previous_switch_interval_s = sys.getswitchinterval()
        if self._previous_switch_interval_s > RECORDING_SWITCH_INTERVAL_S:
            sys.setswitchinterval(RECORDING_SWITCH_INTERVAL_S)

    # signals ---------------------------------------------------------------------------------

    def _install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for signum in _HANDLED_SIGNALS:
            self._previous_handlers[signum] = signal.signal(signum, self._on_signal)

    def _restore_signal_handlers(self) -> None:
        for signum, handler in self._previous_handlers.items():
            signal.signal(signum, handler)
        self._previous_handlers.clear()

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self._busy:
            self._deferred_signal = signum
            return
        self._finish_on_signal(signum)

    def _finish_on_signal(self, signum: int) -> None:
        """Close the trial in flight as aborted, close the session, then re-raise the signal."""
        previous = self._previous_handlers.get(signum)
        name = signal.Signals(signum).name
        try:
            if self._trial is not None:
                self.end_trial(
                    stamp_ns=self._last_stamp_ns, aborted=True, detail=f"{name} received"
                )
        finally:
            self.close()
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        if callable(previous):
            previous(signum, None)
        raise SystemExit(128 + signum)

    # context manager -------------------------------------------------------------------------

    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.close()
            return
        try:
            if self._trial is not None and not self._closed:
                detail = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                self.end_trial(stamp_ns=self._last_stamp_ns, aborted=True, detail=detail)
        except Exception:  # the original exception is the one the caller must see
            pass
        finally:
            with contextlib.suppress(Exception):
                self.close()

    @_guarded
    def close(self) -> None:
        """Finish the session: abort the trial in flight, drain the writer, restore handlers
        (a signal meanwhile only marks the close as interrupted; idempotent)."""
        if self._closed:
            return
        try:
            if self._trial is not None:
                self.end_trial(
                    stamp_ns=self._last_stamp_ns,
                    aborted=True,
                    detail="recorder closed with the trial open",
                )
        finally:
            self._closed = True
            self._restore_signal_handlers()
            if sys.getswitchinterval() == RECORDING_SWITCH_INTERVAL_S:
                sys.setswitchinterval(self._previous_switch_interval_s)
            try:
                self._writer.stop()  # overwrite=True but nothing recorded: the old one is kept
            finally:  # only once nothing more is written
                self._recording.release(work_dir=self._writer.work_dir)

    # properties ------------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The session directory."""
        return self._path

    @property
    def trials_written(self) -> int:
        """Trial files finished by this recorder (not counting those of a resumed session)."""
        return self._writer.trials_written

    @property
    def fingerprint(self) -> str:
        """sha256 of object info, calibration and config without its seed (checked on resume)."""
        return self._digests["session"]

    @property
    def next_trial(self) -> int:
        """Index the next ``begin_trial`` will get."""
        return self._next_trial

    # helpers ---------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            msg = f"{self._path}: the recorder is closed"
            raise RecorderError(msg)
        self._writer.check()

    def _stamp(self, stamp_ns: int) -> int:
        _check_stamp(stamp_ns)
        self._last_stamp_ns = max(self._last_stamp_ns, stamp_ns)
        return stamp_ns

    def _event(self, event: str, stamp_ns: int, detail: str) -> None:
        trial = self._trial if self._trial is not None else self._next_trial
        episode = self._trial_episode if self._trial is not None else (self._episode or 0)
        phase = self._trial_phase if self._trial is not None else ""
        msg = rm.event_msg(
            event, episode=episode, trial=trial, phase=phase, detail=detail, stamp_ns=stamp_ns
        )
        self._submit_msg(wk.TOPIC_TRIAL_EVENT, wk.TYPE_TRIAL_EVENT, msg, stamp_ns)

    def _submit_msg(
        self, topic: str, typename: str, msg: Any, stamp_ns: int, *, latched: bool = False
    ) -> None:
        self._writer.submit(
            MessageCmd(
                topic=topic,
                typename=typename,
                encode=functools.partial(rm.serialize, msg, typename),
                stamp_ns=stamp_ns,
                latched=latched,
            )
        )

    def _submit_cdr(
        self,
        topic: str,
        typename: str,
        data: bytes,
        stamp_ns: int,
        *,
        latched: bool,
        recycle: Callable[[object], None] | None = None,
    ) -> None:
        """Log a message serialized already (its CDR bytes written as they are)."""
        encode = functools.partial(_identity, data)
        cmd = MessageCmd(topic, typename, encode, stamp_ns, latched=latched, recycle=recycle)
        self._writer.submit(cmd)

    def _require_trial(self, what: str) -> int:
        if self._trial is None:
            msg = f"{self._path}: {what} needs an open trial (call begin_trial first)"
            raise RecorderError(msg)
        return self._trial

    def _in_trial(self, what: str, stamp_ns: int) -> int:
        """The checked stamp of a call that belongs to the open trial."""
        self._check_open()
        self._require_trial(what)
        return self._stamp(stamp_ns)

    # API -------------------------------------------------------------------------------------

    @_guarded
    def attach(
        self, name: str, data: bytes, *, media_type: str = "application/octet-stream"
    ) -> None:
        """Add a session-level attachment (e.g. ``mesh/<object_id>.stl``) to every trial file."""
        self._check_open()
        if not name:
            msg = "attachment name must not be empty"
            raise RecorderError(msg)
        item = AttachmentItem(name, media_type, bytes(data), int(self._created_ns or 0))
        self._writer.submit(AttachCmd(item))

    def attach_mesh(self, object_id: str, stl: bytes) -> None:
        """Attach an object's STL mesh as ``mesh/<object_id>.stl`` (media type model/stl)."""
        self.attach(f"{wk.ATTACHMENT_MESH_PREFIX}{object_id}.stl", stl, media_type="model/stl")

    @_guarded
    def begin_episode(self, episode: int, *, stamp_ns: int) -> None:
        """Start an episode (one placement, one scene cloud, one candidate set)."""
        self._check_open()
        if self._trial is not None:
            msg = f"{self._path}: begin_episode while trial {self._trial} is open"
            raise RecorderError(msg)
        if episode < 0:
            msg = f"episode must be >= 0, got {episode}"
            raise RecorderError(msg)
        stamp_ns = self._stamp(stamp_ns)
        self._episode = int(episode)
        self._candidates = None
        self._writer.submit(BeginEpisodeCmd())
        self._event(wk.EVENT_EPISODE_BEGIN, stamp_ns, "")

    @_guarded
    def end_episode(self, *, stamp_ns: int) -> None:
        """End the episode; its event goes into the open trial's file, else into the next one."""
        self._check_open()
        if self._episode is None:
            msg = f"{self._path}: end_episode without begin_episode"
            raise RecorderError(msg)
        stamp_ns = self._stamp(stamp_ns)
        self._event(wk.EVENT_EPISODE_END, stamp_ns, "")
        self._episode = None

    @_guarded
    def begin_trial(
        self, *, episode: int, trial: int | None = None, phase: str = "train", stamp_ns: int
    ) -> int:
        """Open the next trial file; returns the session-wide trial index."""
        self._check_open()
        if self._trial is not None:
            msg = f"{self._path}: trial {self._trial} is still open (call end_trial first)"
            raise RecorderError(msg)
        if self._episode is None or episode != self._episode:
            msg = (
                f"{self._path}: begin_trial(episode={episode}) "
                f"but the open episode is {self._episode}"
            )
            raise RecorderError(msg)
        if trial is not None and trial != self._next_trial:
            msg = (
                f"{self._path}: trial {trial} requested "
                f"but the next trial index is {self._next_trial}"
            )
            raise RecorderError(msg)
        stamp_ns = self._stamp(stamp_ns)
        index = self._next_trial
        self._writer.submit(OpenTrialCmd(index))
        self._trial = index
        self._trial_episode = int(episode)
        self._trial_phase = phase
        self._trial_start_ns = stamp_ns
        self._action = None
        self._outcome = None
        self._event(wk.EVENT_TRIAL_BEGIN, stamp_ns, "")
        return index

    @_guarded
    def end_trial(
        self,
        *,
        stamp_ns: int,
        aborted: bool = False,
        incomplete: bool = False,
        detail: str = "",
        extra: Mapping[str, Any] | None = None,
    ) -> Path:
        """Finish the trial's file: summary, fsync, rename, then rewrite metadata.yaml atomically.

        ``aborted``: the trial was cut short (status ``aborted``, event ``trial_aborted``).
        ``incomplete``: it ended, but parts are missing (status ``incomplete``; ``detail``
        says which); the analysis leaves such trials out.

        ``extra``: source-specific scalars of the trial (e.g. the twin's ground truth), kept in
        the trial record under ``extra`` and shown by the reader as extra columns.
        Returns the finished file; it is durable when this returns.
        """
        self._check_open()
        trial = self._require_trial("end_trial")
        extras = dict(extra or {})
        for key, value in extras.items():
            if not isinstance(key, str) or not (
                value is None or isinstance(value, bool | int | float | str)
            ):
                msg = f"{self._path}: extra {key!r} must be a scalar keyed by a string"
                raise RecorderError(msg)
        stamp_ns = self._stamp(stamp_ns)
        event = wk.EVENT_TRIAL_ABORTED if aborted else wk.EVENT_TRIAL_END
        self._event(event, stamp_ns, detail)
        status = "aborted" if aborted else "incomplete" if incomplete else "complete"
        row = self._trial_row(trial, stamp_ns, status, detail)
        if extras:
            row["extra"] = {key: extras[key] for key in sorted(extras)}
        self._trial = None
        self._next_trial = trial + 1
        return self._writer.close_trial(metadata_map(row))

    def _trial_row(self, trial: int, end_ns: int, status: str, detail: str) -> dict[str, Any]:
        """The ``comgrasp.trial`` record: the trials-table row of this file."""
        object_id = self._object_info.get("object_id", self._config.get("object_id"))
        strategy = self._config.get("strategy")
        candidates: Sequence[GraspCandidate] = ()
        if self._candidates is not None:
            object_id, strategy, candidates = self._candidates
        ids = {
            "session": self._name,
            "episode": self._trial_episode,
            "trial": trial,
            "phase": self._trial_phase,
            "start_ns": self._trial_start_ns,
            "end_ns": end_ns,
            "status": status,
            "detail": detail,
            "file": layout.trial_file_name(trial),
            "object_id": object_id,
            "strategy": strategy,
        }
        return trial_row(ids, action=self._action, outcome=self._outcome, candidates=candidates)

    @_guarded
    def log_cloud(
        self,
        topic: str,
        points: Any,
        *,
        frame_id: str,
        stamp_ns: int,
        rgb: Any | None = None,
        on_done: Callable[[], None] | None = None,
    ) -> None:
        """Log a cloud (float32 (H, W, 3) organized or (N, 3), NaN holes; rgb uint8 alike).

        The arrays are copied before this returns, so the caller may reuse them. ``on_done``
        runs once the copy and its encoding are written (a bridge's receive cache counts
        the cloud's bytes until then).
        """
        self._check_open()
        stamp_ns = self._stamp(stamp_ns)
        try:
            cloud = rm.copy_cloud(points, rgb, self._pool)
        except ValueError as err:
            msg = f"{self._path}: log_cloud({topic}): {err}"
            raise RecorderError(msg) from None
        self._writer.submit(
            MessageCmd(
                topic=topic,
                typename=wk.TYPE_POINTCLOUD2,
                encode=functools.partial(
                    _encode_cloud, cloud, frame_id=frame_id, stamp_ns=stamp_ns, pool=self._pool
                ),
                stamp_ns=stamp_ns,
                recycle=self._pool.give_view
                if on_done is None
                else functools.partial(_recycle_then, self._pool.give_view, on_done),
            )
        )

    @_guarded
    def log_tf(self, transforms: Sequence[Transform], *, static: bool = False) -> None:
        """Log transforms on /tf, or on /tf_static (repeated in every later trial file)."""
        self._check_open()
        if not transforms:
            msg = "log_tf needs at least one transform"
            raise RecorderError(msg)
        stamp_ns = max(self._stamp(tf.stamp_ns) for tf in transforms)
        try:
            msg_obj = rm.tf_message(transforms)
        except ValueError as err:
            raise RecorderError(f"{self._path}: log_tf: {err}") from None
        topic = wk.TOPIC_TF_STATIC if static else wk.TOPIC_TF
        self._writer.submit(
            MessageCmd(
                topic=topic,
                typename=wk.TYPE_TFMESSAGE,
                encode=functools.partial(rm.serialize, msg_obj, wk.TYPE_TFMESSAGE),
                stamp_ns=stamp_ns,
                latched=static,
                static_tf=static,
            )
        )

    @_guarded
    def log_pose(
        self, topic: str, pose: Pose, *, frame_id: str, stamp_ns: int, latched: bool = True
    ) -> None:
        """Log a PoseStamped (e.g. the object pose); latched ones repeat in the episode's trials."""
        self._check_open()
        stamp_ns = self._stamp(stamp_ns)
        msg_obj = rm.pose_stamped(pose, frame_id=frame_id, stamp_ns=stamp_ns)
        self._submit_msg(topic, wk.TYPE_POSE_STAMPED, msg_obj, stamp_ns, latched=latched)

    @_guarded
    def log_candidates(
        self,
        candidates: Sequence[GraspCandidate],
        *,
        object_id: str,
        strategy: str,
        stamp_ns: int,
        latched: bool = True,
        frame_id: str = wk.FRAME_BASE,
    ) -> None:
        """Log the candidate set; the trial record takes the chosen candidate from it.

        ``frame_id``: the frame of the poses (``link_base`` unless a source says otherwise).
        """
        self._check_open()
        stamp_ns = self._stamp(stamp_ns)
        cands = tuple(candidates)
        msg_obj = rm.candidate_array(
            cands, object_id=object_id, strategy=strategy, stamp_ns=stamp_ns, frame_id=frame_id
        )
        self._candidates = (object_id, strategy, cands)
        self._submit_msg(
            wk.TOPIC_CANDIDATES, wk.TYPE_CANDIDATE_ARRAY, msg_obj, stamp_ns, latched=latched
        )

    @_guarded
    def set_custom_data(self, key: str, value: str) -> None:
        """Set a ``custom_data`` entry of metadata.yaml (e.g. a bridge's per-topic counts);
        written atomically at once and kept through later trials."""
        self._check_open()
        if not key or not isinstance(value, str):
            msg = f"custom_data needs a non-empty key and a str value, got {key!r}"
            raise RecorderError(msg)
        self._writer.submit(CustomDataCmd(key, value))

    @_guarded
    def log_action(self, action: ActionRecord, *, stamp_ns: int) -> None:
        """Log the trial's epsilon-greedy choice."""
        stamp_ns = self._in_trial("log_action", stamp_ns)
        self._action = action
        self._submit_msg(
            wk.TOPIC_ACTION, wk.TYPE_ACTION, rm.action_msg(action, stamp_ns=stamp_ns), stamp_ns
        )

    @_guarded
    def log_outcome(self, outcome: OutcomeRecord, *, stamp_ns: int) -> None:
        """Log what the trial measured, earned and learned."""
        stamp_ns = self._in_trial("log_outcome", stamp_ns)
        self._outcome = outcome
        msg_obj = rm.outcome_msg(outcome, stamp_ns=stamp_ns)
        self._submit_msg(wk.TOPIC_OUTCOME, wk.TYPE_OUTCOME, msg_obj, stamp_ns)

    @_guarded
    def log_event(self, event: str, *, stamp_ns: int, detail: str = "") -> None:
        """Log a trial milestone (e.g. ``grasp_closed``, ``lift_done``)."""
        self._check_open()
        self._event(event, self._stamp(stamp_ns), detail)

    @_guarded
    def log_message(
        self, topic: str, typename: str, msg: object, *, stamp_ns: int, latched: bool = False
    ) -> None:
        """Log any typestore message (for bridges); serialized now, so ``msg`` may change after."""
        self._check_open()
        stamp_ns = self._stamp(stamp_ns)
        try:
            data = bytes(typestore().serialize_cdr(msg, typename))
        except Exception as err:  # rosbags raises several types for a bad message
            text = f"{self._path}: log_message({topic}): cannot serialize as {typename}: {err}"
            raise RecorderError(text) from None
        self._submit_cdr(topic, typename, data, stamp_ns, latched=latched)

    @_guarded
    def log_raw(
        self,
        topic: str,
        typename: str,
        data: bytes | memoryview,
        *,
        stamp_ns: int,
        latched: bool = False,
        on_done: Callable[[], None] | None = None,
    ) -> None:
        """Log CDR bytes as received (bridges): no decode, no re-encode, one copy at most.

        The caller vouches that ``data`` is a little-endian CDR ``typename`` laid out as the
        session format requires (e.g. a PointCloud2 with fields x, y, z[, rgb] at 0, 4, 8[, 12]).
        ``on_done`` runs once no file needs the bytes any more (written, or copied into a
        chunk): a bridge's receive cache counts them until then.
        """
        self._check_open()
        stamp_ns = self._stamp(stamp_ns)
        if typename not in typestore().types:
            msg = f"{self._path}: log_raw({topic}): unknown type {typename}"
            raise RecorderError(msg)
        payload = bytes(data)  # no copy for bytes, which is what rclpy hands over
        recycle = None if on_done is None else functools.partial(_call_done, on_done)
        self._submit_cdr(topic, typename, payload, stamp_ns, latched=latched, recycle=recycle)
