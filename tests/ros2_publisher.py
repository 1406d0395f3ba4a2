"""Stand-in for the lab's ROS 2 nodes: replays a recorded session on loopback, or publishes load.

Run with the environment of ``comgrasp.recorder.ros2_env.Ros2Env.environ``::

    python tests/ros2_publisher.py replay SESSION [--speed 1] [--die-in-trial K | --hang-in-trial K]
    python tests/ros2_publisher.py script FILE.jsonl
    python tests/ros2_publisher.py load --seconds 10 [--cloud-hz 30 --tf-hz 100] [--cameras 2]

Messages go out as their recorded CDR bytes (``Publisher.publish(bytes)``), at their recorded
rate, each topic with the QoS a lab node would offer (transient local for ``/tf_static`` and
the ``--latched`` topics). A script is one JSON object a line: ``{"t": seconds, "topic",
"type", "cdr": base64}`` (optionally ``"checkpoint": NAME``). A JSON report of what was
published is written to ``--report``.

Start and checkpoints are gated on causes, never on sleeps: ``--go-file F`` waits for F to
exist before the first message (the test creates it once the recorder says every topic is
matched); ``--checkpoint NAME=WHAT@K`` (WHAT a topic or event name, K the trial counted from
0 by trial_begin) waits, after publishing WHAT in trial K, until every reliable message is
acknowledged by the recorder, writes ``REPORT.NAME`` and waits for ``REPORT.NAME.go``.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import json
import os
import struct
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from comgrasp import wellknown as wk
from comgrasp.msgs import typestore
from factories import action_record, outcome_record

_NS = 1_000_000_000


_LATCHED: set[str] = {wk.TOPIC_TF_STATIC}
_BEST_EFFORT: set[str] = set()


def _qos(topic: str) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    latched = topic in _LATCHED
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.BEST_EFFORT
        if topic in _BEST_EFFORT
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _msg_class(typename: str) -> Any:
    import importlib

    package, _, name = typename.partition("/msg/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def session_messages(session: Path) -> list[tuple[str, str, int, bytes]]:
    """(topic, type, log time, CDR) of a session in log-time order, latched repeats once."""
    from comgrasp.dataset.session import open_session
    from comgrasp.storage.trial_file import TrialFile

    seen: set[tuple[str, int, str]] = set()
    out: list[tuple[str, str, int, bytes]] = []
    for path in open_session(session).trial_files:
        tf = TrialFile(path)
        for channel, raw in tf.iter_raw():
            key = (channel.topic, raw.log_time_ns, hashlib.sha1(raw.data).hexdigest())
            if key in seen:
                continue
            seen.add(key)
            out.append((channel.topic, tf.typename(channel), raw.log_time_ns, bytes(raw.data)))
    # at equal stamps the boundary events first: the recorder logged them before the rest
    out.sort(key=lambda m: (m[2], m[0] != wk.TOPIC_TRIAL_EVENT))
    return out


def _wait_for_file(path: Path, timeout_s: float | None) -> None:
    end = None if timeout_s is None else time.monotonic() + timeout_s
    while not path.exists():
        if end is not None and time.monotonic() > end:
            print(f"publisher: {path} did not appear within {timeout_s} s", file=sys.stderr)
            sys.exit(4)
        time.sleep(0.02)


def _wait_for_subscribers(pubs: dict[str, Any], args: argparse.Namespace) -> None:
    """Wait for a subscriber on every topic (unless --no-wait), then for the go file."""
    end = time.monotonic() + args.wait_s
    while not args.no_wait and time.monotonic() < end:
        if all(p.get_subscription_count() > 0 for p in pubs.values()):
            break
        time.sleep(0.05)
    else:
        if not args.no_wait:
            missing = [t for t, p in pubs.items() if p.get_subscription_count() == 0]
            print(f"publisher: no subscriber on {missing} after {args.wait_s} s", file=sys.stderr)
            sys.exit(3)
    if args.go_file:
        # the recorder's side of each match: the test saw it say "matched" for every topic
        _wait_for_file(Path(args.go_file), args.wait_s)
    elif not args.no_wait:
        time.sleep(1.0)  # the readers' side of the match settles later (seconds, loaded)


class _Checkpoints:
    """``--checkpoint NAME=WHAT@K``: pause after WHAT (topic or event) of trial K."""

    def __init__(self, args: argparse.Namespace, pubs: dict[str, Any]) -> None:
        self._args = args
        self._pubs = pubs
        self._points: dict[tuple[str, int], str] = {}
        for spec in args.checkpoint or []:
            name, _, where = spec.partition("=")
            what, _, trial = where.partition("@")
            self._points[(what, int(trial))] = name

    def reached(self, name: str, counts: Counter[str]) -> None:
        """Every reliable message acknowledged, then REPORT.NAME, then wait for its .go."""
        from rclpy.duration import Duration

        for pub in self._pubs.values():
            pub.wait_for_all_acked(Duration(seconds=10))
        report = self._args.report
        _report(self._args, {"published": dict(counts), "checkpoint": name})
        Path(f"{report}.{name}").write_text(name, encoding="utf-8")
        _wait_for_file(Path(f"{report}.{name}.go"), None)

    def after(self, what: str, trial: int, counts: Counter[str]) -> None:
        """Call after publishing ``what`` in trial ``trial``."""
        name = self._points.pop((what, trial), None)
        if name is not None:
            self.reached(name, counts)


def replay(args: argparse.Namespace, node: Any) -> dict[str, Any]:
    """Publish a session's messages at their recorded rate (divided by ``--speed``)."""
    from comgrasp.recorder.ros2_config import ROLES

    recorded = {spec.session_topic for spec in ROLES.values()}
    # topics no lab publishes (the twin's ground truth) are left out
    messages = [m for m in session_messages(Path(args.session)) if m[0] in recorded]
    pubs: dict[str, Any] = {}
    for topic, typename, _, _ in messages:
        if topic not in pubs:
            pubs[topic] = node.create_publisher(_msg_class(typename), topic, _qos(topic))
    _wait_for_subscribers(pubs, args)
    checkpoints = _Checkpoints(args, pubs)
    counts: Counter[str] = Counter()
    trial_begins = 0
    stop_trial = args.die_in_trial if args.die_in_trial is not None else args.hang_in_trial
    in_stop_trial = False
    first = messages[0][2] if messages else 0
    t0 = time.monotonic()
    for topic, typename, log_ns, data in messages:
        delay = t0 + (log_ns - first) / _NS / args.speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        pubs[topic].publish(data)
        counts[topic] += 1
        event = ""
        if topic == wk.TOPIC_TRIAL_EVENT:
            event = typestore().deserialize_cdr(data, typename).event
            if event == wk.EVENT_TRIAL_BEGIN:
                in_stop_trial = trial_begins == stop_trial
                trial_begins += 1
        checkpoints.after(event or topic, trial_begins - 1, counts)
        if in_stop_trial and topic == wk.TOPIC_CLOUD_GRASP:
            _report(args, {"published": dict(counts), "stopped_in_trial": stop_trial})
            time.sleep(0.3)  # the grasp cloud reaches the recorder
            if args.die_in_trial is not None:
                os._exit(9)  # a crash: no goodbye, no trial_end
            Path(args.report + ".paused").write_text("paused", encoding="utf-8")
            while True:
                time.sleep(1.0)
    return {"published": dict(counts)}


def script(args: argparse.Namespace, node: Any) -> dict[str, Any]:
    """Publish the lines of a script file at their times (seconds from the first)."""
    lines = [json.loads(line) for line in Path(args.file).read_text().splitlines() if line]
    pubs: dict[str, Any] = {}
    for line in lines:
        if line["topic"] not in pubs:
            typename = line["type"]
            pubs[line["topic"]] = node.create_publisher(
                _msg_class(typename), line["topic"], _qos(line["topic"])
            )
    _wait_for_subscribers(pubs, args)
    checkpoints = _Checkpoints(args, pubs)
    counts: Counter[str] = Counter()
    t0 = time.monotonic()
    for line in lines:
        delay = t0 + float(line["t"]) - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        pubs[line["topic"]].publish(base64.b64decode(line["cdr"]))
        counts[line["topic"]] += 1
        if line.get("checkpoint"):
            checkpoints.reached(str(line["checkpoint"]), counts)
            t0 = time.monotonic() - float(line["t"])  # the script's times go on from here
    return {"published": dict(counts)}


#: The third camera of ``load --third-camera`` (a 640x480 stream the lab records too).
THIRD_CAMERA = "/camera3/points"


def load(args: argparse.Namespace, node: Any) -> dict[str, Any]:
    """A trial of D415 clouds (H x W, float32 xyz + rgb) at ``--cloud-hz`` and TF at ``--tf-hz``.

    ``--trial-s S``: trials of S seconds (ids (0, k) from 0, 0.2 s apart) instead of one, the
    D415 on the grasp topic for the first half of each and on the lift topic for the second;
    ``--third-camera``: a 640x480 cloud on :data:`THIRD_CAMERA` at the same rate.
    """
    from comgrasp.recorder import ros_messages as rm
    from comgrasp.records import Transform

    rng = np.random.default_rng(0)
    points = rng.uniform(-0.1, 0.3, (args.height, args.width, 3)).astype(np.float32)
    rgb = rng.integers(0, 255, (args.height, args.width, 3), dtype=np.uint8)
    base_ns = 1_700_000_000 * _NS
    cloud = bytearray(
        rm.cloud_cdr(rm.copy_cloud(points, rgb), frame_id=wk.FRAME_IN_HAND_OPTICAL, stamp_ns=1)
    )
    cameras = [wk.TOPIC_CLOUD_GRASP, wk.TOPIC_CLOUD_LIFT][: args.cameras]
    trial_s = float(args.trial_s)
    if trial_s > 0:
        cameras = [wk.TOPIC_CLOUD_GRASP, wk.TOPIC_CLOUD_LIFT]  # one D415, two moments
    third = None
    if args.third_camera:
        pts3 = rng.uniform(-0.1, 0.3, (480, 640, 3)).astype(np.float32)
        rgb3 = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
        third = bytearray(rm.cloud_cdr(rm.copy_cloud(pts3, rgb3), frame_id="camera3", stamp_ns=1))
    topics = {
        wk.TOPIC_TRIAL_EVENT: wk.TYPE_TRIAL_EVENT,
        wk.TOPIC_ACTION: wk.TYPE_ACTION,
        wk.TOPIC_OUTCOME: wk.TYPE_OUTCOME,
        wk.TOPIC_TF: wk.TYPE_TFMESSAGE,
        **dict.fromkeys(cameras, wk.TYPE_POINTCLOUD2),
        **({THIRD_CAMERA: wk.TYPE_POINTCLOUD2} if third is not None else {}),
    }
    pubs = {t: node.create_publisher(_msg_class(ty), t, _qos(t)) for t, ty in topics.items()}
    _wait_for_subscribers(pubs, args)

    def event(name: str, stamp_ns: int, trial: int = 0) -> bytes:
        msg = rm.event_msg(
            name, episode=0, trial=trial, phase="train", detail="", stamp_ns=stamp_ns
        )
        return bytes(rm.serialize(msg, wk.TYPE_TRIAL_EVENT))

    def begin(trial: int, stamp_ns: int) -> None:
        pubs[wk.TOPIC_TRIAL_EVENT].publish(event(wk.EVENT_TRIAL_BEGIN, stamp_ns, trial))
        action = action_record(0, trial, trial % 5, state_key="load|0|0", epsilon=0.0)
        pubs[wk.TOPIC_ACTION].publish(
            bytes(rm.serialize(rm.action_msg(action, stamp_ns=stamp_ns + 1), wk.TYPE_ACTION))
        )
        counts[wk.TOPIC_ACTION] += 1
        counts[wk.TOPIC_TRIAL_EVENT] += 1

    def end(trial: int, stamp_ns: int) -> None:
        outcome = outcome_record(
            0, trial, trial % 5, delta_theta_deg=1.0, delta_z_m=0.001, n_lift=1
        )
        pubs[wk.TOPIC_OUTCOME].publish(
            bytes(rm.serialize(rm.outcome_msg(outcome, stamp_ns=stamp_ns - 1), wk.TYPE_OUTCOME))
        )
        counts[wk.TOPIC_OUTCOME] += 1
        pubs[wk.TOPIC_TRIAL_EVENT].publish(event(wk.EVENT_TRIAL_END, stamp_ns, trial))
        counts[wk.TOPIC_TRIAL_EVENT] += 1

    counts: Counter[str] = Counter()
    if args.report:
        Path(args.report + ".started").write_text("started", encoding="utf-8")
    begin(0, base_ns)
    trial, in_trial = 0, True
    t0 = time.monotonic()
    next_cloud = next_tf = 0.0
    cloud_dt, tf_dt = 1.0 / args.cloud_hz, 1.0 / args.tf_hz
    late_s = 0.0
    failed = 0
    while True:
        now = time.monotonic() - t0
        if now >= args.seconds:
            break
        stamp_ns = base_ns + int(now * _NS) + 1
        if trial_s > 0:  # trials of trial_s seconds, 0.2 s apart
            start_s = trial * (trial_s + 0.2)
            if in_trial and now >= start_s + trial_s:
                end(trial, stamp_ns)
                in_trial = False
            elif not in_trial and now >= start_s + trial_s + 0.2:
                trial += 1
                begin(trial, stamp_ns)
                in_trial = True
        if now >= next_cloud:
            late_s = max(late_s, now - next_cloud)
            sec, nsec = divmod(stamp_ns, _NS)
            cloud[4:12] = struct.pack("<iI", sec, nsec)  # header stamp behind the CDR header
            live = cameras
            if trial_s > 0:
                second_half = now - trial * (trial_s + 0.2) >= trial_s / 2
                live = [cameras[1] if second_half else cameras[0]] if in_trial else []
            for camera in live:
                pubs[camera].publish(bytes(cloud))
                counts[camera] += 1
            if third is not None:
                third[4:12] = struct.pack("<iI", sec, nsec)
                pubs[THIRD_CAMERA].publish(bytes(third))
                counts[THIRD_CAMERA] += 1
            next_cloud += cloud_dt
        if now >= next_tf:
            tf = Transform(wk.FRAME_BASE, wk.FRAME_TCP, (0.3, 0.0, 0.2), (0, 0, 0, 1), stamp_ns)
            try:
                pubs[wk.TOPIC_TF].publish(
                    bytes(rm.serialize(rm.tf_message([tf]), wk.TYPE_TFMESSAGE))
                )
            except Exception:  # a reliable writer whose history stays full: a tf2 node logs it
                failed += 1
            else:
                counts[wk.TOPIC_TF] += 1
            next_tf += tf_dt
        time.sleep(max(0.0, min(next_cloud, next_tf) - (time.monotonic() - t0)))
    if in_trial:
        end(trial, base_ns + int(args.seconds * _NS) + 2)
    if args.report:
        Path(args.report + ".ended").write_text(str(time.time()), encoding="utf-8")
    return {"published": dict(counts), "max_late_s": late_s, "publish_failed": failed}


def _report(args: argparse.Namespace, report: dict[str, Any]) -> None:
    if args.report:
        tmp = Path(args.report + ".tmp")
        tmp.write_text(json.dumps(report, sort_keys=True), encoding="utf-8")
        tmp.replace(args.report)


def main() -> int:
    """Parse, publish, report, linger so reliable deliveries complete."""
    parser = argparse.ArgumentParser(description=__doc__)
    sub = parser.add_subparsers(dest="mode", required=True)
    rep = sub.add_parser("replay")
    rep.add_argument("session")
    rep.add_argument("--speed", type=float, default=1.0)
    rep.add_argument("--die-in-trial", type=int, default=None)
    rep.add_argument("--hang-in-trial", type=int, default=None)
    sc = sub.add_parser("script")
    sc.add_argument("file")
    ld = sub.add_parser("load")
    ld.add_argument("--seconds", type=float, default=10.0)
    ld.add_argument("--cloud-hz", type=float, default=30.0)
    ld.add_argument("--tf-hz", type=float, default=100.0)
    ld.add_argument("--width", type=int, default=848)
    ld.add_argument("--height", type=int, default=480)
    ld.add_argument("--cameras", type=int, default=1, choices=(1, 2))
    ld.add_argument("--trial-s", type=float, default=0.0, help="trials of this length")
    ld.add_argument("--third-camera", action="store_true", help="a 640x480 stream beside")
    for p in (rep, sc, ld):
        p.add_argument("--report", default="")
        p.add_argument("--wait-s", type=float, default=30.0)
        p.add_argument("--linger-s", type=float, default=1.0)
        p.add_argument("--go-file", default="")
        p.add_argument("--no-wait", action="store_true", help="publish without subscribers")
        p.add_argument("--latched", action="append", default=[], help="offer transient local")
        p.add_argument("--best-effort", action="append", default=[], help="offer best effort")
        p.add_argument("--checkpoint", action="append", default=[], help="NAME=WHAT@TRIAL")
    args = parser.parse_args()
    _LATCHED.update(args.latched)
    _BEST_EFFORT.update(args.best_effort)

    import rclpy

    rclpy.init()
    node = rclpy.create_node("comgrasp_test_publisher")
    try:
        modes = {"replay": replay, "script": script, "load": load}
        report = modes[args.mode](args, node)
        _report(args, report)
        time.sleep(args.linger_s)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
