"""The bridge's trial routing without ROS 2: lab scripts fed to BridgeCore as they arrive.

The same scripts run live in tests/test_ros2_live.py; here every case of issue 19 that is a
routing decision is checked deterministically (arrival time = publish time).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.dataset.trialset import load_trials
from comgrasp.errors import RecorderError
from comgrasp.msgs import typestore
from comgrasp.recorder import SessionRecorder
from comgrasp.recorder import ros_messages as rm
from comgrasp.recorder.ros2_config import (
    EXTRA_ROLE_PREFIX,
    TopicSub,
    lab_config_from_dict,
    load_lab_config,
)
from comgrasp.recorder.ros2_core import CUSTOM_ROS2_COUNTS, DROP_UNPLACED, BridgeCore, ReceiveCache
from comgrasp.records import Transform
from comgrasp.storage.layout import METADATA_FILE, PARTIAL_SUFFIX, trial_file_name
from comgrasp.storage.metadata_yaml import read_index
from comgrasp.storage.trial_file import TrialFile, scan_file
from factories import action_record

sys.path.insert(0, str(Path(__file__).parent))
from ros2_scenarios import (
    JOINT_STATES,
    NS,
    TYPE_JOINT_STATE,
    LabScript,
    default_ids_lab,
    late_start_lab,
    quirky_expected,
    quirky_lab,
    reward_of,
    stamp,
)

sys.path.pop(0)

T0 = 10 * NS


def _record(
    script: LabScript,
    out: Path,
    *,
    since: float = 0.0,
    keep: frozenset[str] = frozenset(),
    **trials: Any,
) -> BridgeCore:
    """Feed the script (from ``since`` s on, plus the ``keep`` topics' earlier messages at
    ``since``, as a latched publisher delivers them) and let 6 s pass after its end."""
    config = lab_config_from_dict(
        {
            "trials": {"settle_s": 0.3, "idle_timeout_s": 2.0, **trials},
            "topics_extra": [JOINT_STATES],
        }
    )
    extra = TopicSub(
        role=EXTRA_ROLE_PREFIX + JOINT_STATES,
        topic=JOINT_STATES,
        reliability="best_effort",
        durability="volatile",
        depth=100,
        typename=TYPE_JOINT_STATE,
    )
    roles = {s.topic: s.role for s in (*config.topics, extra)}
    with SessionRecorder(out, config={"object_id": "bar_a"}, compression="none") as rec:
        core = BridgeCore(rec, config, extra=[extra])
        now = T0
        for t, topic, _, data, _ in script.sorted():
            if t < since and topic not in keep:
                continue
            now = T0 + round(max(t, since) * NS)
            core.handle(roles[topic], data, now_ns=now)
            core.tick(now)
        for i in range(60):
            core.tick(now + i * NS // 10)
        core.finish("end of test")
    return core


def _milestones(path: Path) -> list[tuple[str, int, str]]:
    store = typestore()
    out = []
    for channel, raw in TrialFile(path).iter_raw():
        if channel.topic == wk.TOPIC_TRIAL_EVENT:
            msg = store.deserialize_cdr(raw.data, wk.TYPE_TRIAL_EVENT)
            if msg.event in (wk.EVENT_GRASP_CLOSED, wk.EVENT_LIFT_DONE):
                out.append((str(msg.event), int(msg.trial), str(msg.detail)))
    return out


@pytest.mark.parametrize("ids", [True, False], ids=["by-id", "by-stamp"])
def test_quirky_lab_every_message_in_its_own_trial(ids: bool, tmp_path: Path) -> None:
    """Late outcomes (after the next trial_begin and action), a trial without an action, a
    doubled trial_begin, an executor that dies while /tf goes on: each trial gets its own
    messages, the incomplete one says why, the silent one is aborted by the idle timeout."""
    out = tmp_path / "s"
    core = _record(quirky_lab(ids=ids), out)
    session = open_session(out)
    rows = session.trials.select("trial", "status", "action", "reward", "detail").to_dicts()
    for column, values in quirky_expected().items():
        assert [r[column] for r in rows] == values, rows
    assert rows[2]["detail"].startswith("no action received")
    assert "no trial-protocol message" in rows[4]["detail"]
    assert "stopped mid-trial" in rows[4]["detail"]
    for k in range(4):  # exactly one outcome per trial file, and the lab's milestones kept
        counts = session.trial_file(k).topic_counts()
        assert counts[wk.TOPIC_OUTCOME] == 1 and counts[wk.TOPIC_CLOUD_LIFT] == 1
        lab_trial = k if ids else 0
        assert _milestones(session.trial_file(k).path) == [
            (wk.EVENT_GRASP_CLOSED, lab_trial, f"closed {k}"),
            (wk.EVENT_LIFT_DONE, lab_trial, ""),
        ]
    assert any("trial_begin of trial (0, 3) again" in p for p in core.stats.problems) or not ids
    if not ids:
        assert any("trial ids repeat" in p for p in core.stats.problems), core.stats.problems
    outcome = core.stats.counts("outcome")
    assert (outcome.received, outcome.written, outcome.dropped_total) == (4, 4, 0)
    assert core.stats.counts("action").written == 4
    assert core.cache.used_bytes == 0  # every byte received left the cache, written or not
    # the candidate set keeps its frame
    cands = session.trial_file(0).path
    frames = {
        str(typestore().deserialize_cdr(raw.data, wk.TYPE_CANDIDATE_ARRAY).header.frame_id)
        for channel, raw in TrialFile(cands).iter_raw()
        if channel.topic == wk.TOPIC_CANDIDATES
    }
    assert frames == {"world"}
    # the counts are in the session's metadata
    stored = json.loads(read_index(out / METADATA_FILE).custom_data[CUSTOM_ROS2_COUNTS])
    assert stored["topics"][wk.TOPIC_OUTCOME]["written"] == 4
    assert stored["trials"] == {"complete": 3, "incomplete": 1, "aborted": 1}
    # a topic beyond the roles, recorded as sent into the trial it arrived in
    joints = stored["topics"][JOINT_STATES]
    assert joints["written"] > 0 and set(joints["dropped"]) <= {"outside any trial"}
    assert joints["received"] == joints["written"] + sum(joints["dropped"].values())
    assert sum(session.trial_file(k).topic_counts().get(JOINT_STATES, 0) for k in range(5)) > 0


def test_without_ids_or_grace_the_late_outcomes_go_astray(tmp_path: Path) -> None:
    """The failure the issue measured: by stamp alone and without a grace window, each
    outcome lands in the next trial. Kept as a contrast, so that the test above means it.
    Without streams (/tf, joint states): a stream still short of a trial's end would hold
    the trial open, and the late outcome would find it."""
    out = tmp_path / "s"
    lines = [
        line for line in quirky_lab(ids=True).sorted() if line[1] not in (wk.TOPIC_TF, JOINT_STATES)
    ]
    _record(LabScript(lines), out, assign="stamp", outcome_grace_s=0.0)
    rewards = open_session(out).trials["reward"].to_list()
    assert rewards != [reward_of(k) for k in range(4)] + [None]


def test_analysis_skips_the_incomplete_trial_with_a_note(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    out = tmp_path / "s"
    _record(quirky_lab(), out)
    with caplog.at_level("WARNING", logger="comgrasp.analysis"):
        loaded = load_trials([out])
    assert 2 not in loaded.trials["trial"].to_list()
    assert any("trial 2 skipped: incomplete (no action received" in n for n in loaded.notes)
    assert "trial 2 skipped" in caplog.text
    from comgrasp.analysis.statistics.audit import audit_trials
    from comgrasp.analysis.statistics.stats import summarize

    summary = summarize(loaded.trials, by="action", phase=wk.PHASE_TRAIN)
    assert sum(row.n for row in summary.rows) == 3  # trials 0, 1, 3; aborted 4 left out
    audit_trials(loaded.trials, configs=loaded.configs)


def test_recorder_started_mid_trial_attaches_nothing_stray(tmp_path: Path) -> None:
    """Started during trial 1: its lift cloud, milestone, outcome and end are not given to
    trial 2; the latched candidate set (delivered on subscription) is."""
    script, start_at = late_start_lab()
    out = tmp_path / "s"
    core = _record(script, out, since=start_at, keep=frozenset({wk.TOPIC_CANDIDATES}))
    session = open_session(out)
    rows = session.trials.select("status", "action", "reward", "detail").to_dicts()
    assert rows == [{"status": "complete", "action": 2, "reward": reward_of(2), "detail": ""}]
    counts = session.trial_file(0).topic_counts()
    assert counts[wk.TOPIC_CLOUD_LIFT] == 1 and counts[wk.TOPIC_OUTCOME] == 1
    assert _milestones(session.trial_file(0).path) == [(wk.EVENT_LIFT_DONE, 2, "")]
    notes = " | ".join(core.stats.problems)
    assert "trial_end of trial (0, 1)" in notes and "outcome of trial (0, 1)" in notes
    assert core.stats.counts("outcome").dropped == {"no trial to place it in": 1}
    assert core.cache.used_bytes == 0
    # what the episode published before the start is named per topic (the latched
    # candidate set arrived)
    missed = core.stats.missed_before_start
    assert sorted(missed) == sorted(
        [wk.TOPIC_CLOUD_SCENE, wk.TOPIC_OBJECT_POSE, wk.TOPIC_DETECTION]
    )
    assert f"nothing received for it on {', '.join(missed)}" in notes


def test_a_trial_without_candidates_is_marked_as_lacking_them(tmp_path: Path) -> None:
    script, start_at = late_start_lab()
    out = tmp_path / "s"
    _record(script, out, since=start_at)  # the candidate set was not latched: missed
    row = open_session(out).trials.row(0, named=True)
    assert row["status"] == "complete" and "no candidate set" in row["detail"]
    assert row["lacks"] == "candidates"


def test_a_message_later_than_the_reorder_window_keeps_its_stamp_and_is_noted(
    tmp_path: Path,
) -> None:
    script = quirky_lab()
    lines = script.sorted()
    # one /tf message of the open trial 4 delivered 1 s late (a stalled publisher): past
    # the 0.5 s window, still in its trial
    index = next(i for i, line in enumerate(lines) if line[1] == wk.TOPIC_TF and line[0] > 2.5)
    t, topic, typename, data, _ = lines.pop(index)
    lines.append((t + 1.0, topic, typename, data, ""))
    late = LabScript(lines)
    out = tmp_path / "s"
    core = _record(late, out)
    assert any("routed on arrival, their stamps kept as sent" in p for p in core.stats.problems)
    stamps = [
        raw.log_time_ns
        for k in range(5)
        for channel, raw in TrialFile(open_session(out).trial_file(k).path).iter_raw()
        if channel.topic == wk.TOPIC_TF
    ]
    assert stamp(t) in stamps


def test_the_cache_refuses_bulk_messages_past_its_limit_and_counts_them(tmp_path: Path) -> None:
    config = lab_config_from_dict({})
    tf = bytes(
        rm.serialize(
            rm.tf_message([Transform("a", "b", (0, 0, 0), (0, 0, 0, 1), 5)]), wk.TYPE_TFMESSAGE
        )
    )
    event = bytes(
        rm.serialize(
            rm.event_msg("trial_begin", episode=0, trial=0, phase="train", detail="", stamp_ns=5),
            wk.TYPE_TRIAL_EVENT,
        )
    )
    with SessionRecorder(tmp_path / "s", config={}, compression="none") as rec:
        core = BridgeCore(rec, config, cache=ReceiveCache(len(tf) * 3))
        for i in range(10):  # held for reorder_s: nothing is released meanwhile
            core.admit("tf", tf, now_ns=NS + i)
        core.admit("trial_event", event, now_ns=NS + 10)  # the protocol always gets in
        core.finish("end of test")
    counts = core.stats.counts("tf")
    assert counts.received == 10 and counts.dropped["cache full"] == 7
    assert core.stats.counts("trial_event").dropped_total == 0
    assert core.stats.cache_peak_bytes <= len(tf) * 3 + len(event)


def test_the_open_trial_file_is_flushed_at_the_interval(tmp_path: Path) -> None:
    """A kill mid-trial keeps what was logged: the .partial holds it within the interval,
    without waiting for a 4 MB chunk to fill."""
    out = tmp_path / "s"
    with SessionRecorder(out, config={}, compression="zstd", flush_interval_s=0.2) as rec:
        rec.begin_episode(0, stamp_ns=NS)
        rec.begin_trial(episode=0, stamp_ns=NS)
        rec.log_action(action_record(0, 0, 1), stamp_ns=2 * NS)
        partial = out / (trial_file_name(0) + PARTIAL_SUFFIX)
        deadline = time.monotonic() + 20
        counts: dict[str, int] = {}
        while time.monotonic() < deadline:
            if partial.exists():
                counts = scan_file(partial).message_counts()
            if counts.get(wk.TOPIC_ACTION):
                break
            time.sleep(0.05)
        assert counts.get(wk.TOPIC_ACTION) == 1 and counts.get(wk.TOPIC_TRIAL_EVENT) == 2
        rec.end_trial(stamp_ns=3 * NS)
    assert open_session(out).trials["action"].to_list() == [1]


def test_qos_overrides_from_a_file_and_extra_topics_in_the_lab_file(tmp_path: Path) -> None:
    (tmp_path / "qos.yaml").write_text(
        "/in_hand/grasp/points: {reliability: reliable, depth: 5}\n"
        "outcome: {durability: transient_local}\n",
        encoding="utf-8",
    )
    lab = tmp_path / "lab.yaml"
    lab.write_text(
        "qos_overrides: qos.yaml\n"
        "topics_extra: {names: [/joint_states], regex: '/wrist_cam/.*', depth: 20}\n",
        encoding="utf-8",
    )
    config = load_lab_config(lab)
    by_role = {s.role: s for s in config.topics}
    assert (by_role["cloud_grasp"].reliability, by_role["cloud_grasp"].depth) == ("reliable", 5)
    assert by_role["outcome"].durability == "transient_local"
    assert by_role["cloud_lift"].reliability == "best_effort"  # untouched
    extra = config.extra_topics
    assert extra.wants("/joint_states") and extra.wants("/wrist_cam/points")
    assert not extra.wants("/wrist_cam") and extra.depth == 20
    (tmp_path / "qos.yaml").write_text("/nope: {depth: 1}\n", encoding="utf-8")
    with pytest.raises(RecorderError, match="no recorded role or topic"):
        load_lab_config(lab)
    lab.write_text("topics_extra: {regex: '('}\n", encoding="utf-8")
    with pytest.raises(RecorderError, match=r"topics_extra\.regex"):
        load_lab_config(lab)


def test_a_second_stop_signal_hurries_and_a_third_interrupts() -> None:
    """Ctrl-C once: stop (drain); twice: stop receiving, still write what was received;
    three times: interrupt."""
    import os
    import signal
    import threading

    from comgrasp.recorder.ros2_bridge import _stop_on_signals

    stop, hurry, names = threading.Event(), threading.Event(), []
    with _stop_on_signals(stop, names, hurry) as poll:
        for expected in (stop, hurry):
            os.kill(os.getpid(), signal.SIGINT)
            deadline = time.monotonic() + 5.0
            while not expected.is_set() and time.monotonic() < deadline:
                poll()
                time.sleep(0.01)
            assert expected.is_set()
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                poll()
                time.sleep(0.01)
    assert names == ["SIGINT"] * 3


def test_the_bridges_file_stream_starts_write_back_every_interval(tmp_path: Path) -> None:
    """Dirty pages stay few (so the fsync that finishes a trial is short): the stream
    syncs or starts write-back once per ``sync_every_bytes`` written, whatever the writes."""
    from comgrasp.recorder._threaded_stream import ThreadedFileStream

    stream = ThreadedFileStream(tmp_path / "f", sync_every_bytes=1 << 20)
    for _ in range(5):
        stream.write_parts((b"\0" * (1 << 19), b"\1" * (1 << 19)))  # 1 MiB in two parts
    stream.flush()
    stream.close()
    assert stream._syncs == 5 and stream._unsynced == 0
    assert (tmp_path / "f").stat().st_size == 5 << 20


def test_sequence_gaps_count_what_the_middleware_lost_while_one_publisher_sends() -> None:
    from comgrasp.recorder.ros2_bridge import _SequenceGaps

    gaps = _SequenceGaps()
    gaps.publishers("tf", 1)
    for seq in (1, 2, 5, 6, 9):
        gaps.seen("tf", {"publication_sequence_number": seq})
    assert gaps.take() == {"tf": 4} and gaps.take() == {}
    gaps.publishers("tf", 2)  # two publishers interleave their numbers: no counting
    for seq in (10, 3, 11, 4):
        gaps.seen("tf", {"publication_sequence_number": seq})
    assert gaps.take() == {}
    gaps.seen("cloud_grasp", {"publication_sequence_number": 0})  # not numbered
    assert not gaps.numbered("cloud_grasp") and gaps.numbered("tf")


def test_a_cloud_that_arrives_after_its_trial_closed_is_not_given_to_the_next(
    tmp_path: Path,
) -> None:
    """Trial 1's lift cloud delivered 1 s late (past the reorder window, after trial 2
    began): it is counted and named, and trial 2 does not get a second lift cloud."""
    lines = quirky_lab().sorted()
    index = next(
        i for i, line in enumerate(lines) if line[1] == wk.TOPIC_CLOUD_LIFT and line[0] > 0.5
    )
    t, topic, typename, data, _ = lines.pop(index)
    lines.append((t + 1.0, topic, typename, data, ""))
    out = tmp_path / "s"
    core = _record(LabScript(lines), out)
    session = open_session(out)
    counts = [session.trial_file(k).topic_counts().get(wk.TOPIC_CLOUD_LIFT, 0) for k in range(4)]
    assert counts == [1, 0, 1, 1]
    assert any("arrived after that trial was closed" in p for p in core.stats.problems)
    assert core.stats.counts("cloud_lift").dropped == {"no trial to place it in": 1}
    rows = session.trials.select("status", "detail", "lacks").to_dicts()
    # trial 1 lost its lift cloud: not complete, and it says so (issue 26)
    assert [r["status"] for r in rows[:4]] == ["complete", "incomplete", "incomplete", "complete"]
    assert rows[1]["detail"].startswith("no lift cloud received") and rows[1]["lacks"] == (
        "lift cloud"
    )


def test_outcome_ids_left_at_zero_fall_back_to_stamps_with_one_note(tmp_path: Path) -> None:
    """A learning node leaves the outcome's ids at (0, 0), trials numbered from 0: trial 0's
    outcome matches by chance, which must not make the role trusted; the next mismatch puts
    outcomes on stamps (one note) and every trial keeps its own outcome."""
    out = tmp_path / "s"
    core = _record(default_ids_lab(), out)
    rows = open_session(out).trials.select("status", "action", "reward").to_dicts()
    assert rows == [
        {"status": "complete", "action": k, "reward": reward_of(k)} for k in range(5)
    ], core.stats.problems
    outcome = core.stats.counts("outcome")
    assert (outcome.received, outcome.written, outcome.dropped_total) == (5, 5, 0)
    notes = [p for p in core.stats.problems if "repeat or stay at a default" in p]
    assert len(notes) == 1 and notes[0].startswith("outcomes'"), core.stats.problems
    # the actions' ids changed with the trials: they stay placed by id, without a note
    assert not any(p.startswith("actions'") for p in core.stats.problems)
    # bytes logged as received left the receive cache once written, every one of them
    assert core.cache.used_bytes == 0 and core.cache.peak_bytes > 0


def test_ids_are_trusted_only_once_they_changed_with_the_trials(tmp_path: Path) -> None:
    """With ids that match two trials the role is placed by id; an id that matched one
    trial only (the default (0, 0)) leaves it on stamps."""
    out = tmp_path / "s"
    core = _record(default_ids_lab(trials=2), out)
    assert "action" in core._trusted and "outcome" not in core._trusted


def test_a_trial_without_tf_or_with_a_lost_cloud_is_not_complete(tmp_path: Path) -> None:
    """No /tf over grasp and lift, or a cloud the cache refused while the trial was open:
    status incomplete, the reason and the lacking parts named, and the analysis skips it."""
    out = tmp_path / "s"
    _record(default_ids_lab(trials=2, tf=False), out)
    rows = open_session(out).trials.select("status", "detail", "lacks").to_dicts()
    assert [r["status"] for r in rows] == ["incomplete", "incomplete"]
    assert rows[0]["lacks"] == "/tf over the grasp, /tf over the lift", rows[0]
    loaded = load_trials([out])
    from comgrasp.dataset.trialset import has_outcome

    assert loaded.trials.filter(has_outcome()).height == 0  # kept as rows, never used
    assert any("trial 0 skipped: incomplete (no /tf over the grasp" in n for n in loaded.notes)

    lossy = tmp_path / "lossy"
    config = lab_config_from_dict({"trials": {"settle_s": 0.3}})
    roles = {s.topic: s.role for s in config.topics}
    with SessionRecorder(lossy, config={}, compression="none") as rec:
        core = BridgeCore(rec, config, cache=ReceiveCache(1))
        now = T0
        for t, topic, _, data, _ in default_ids_lab(trials=2).sorted():
            now = T0 + round(t * NS)
            if topic == wk.TOPIC_CLOUD_GRASP and t > 0.5:  # trial 1's grasp cloud is refused
                core.cache.add(10)  # the cache holds something: the cloud is refused
                assert not core.cache.admit("cloud_grasp", len(data))
                core.cache.release(10)
                core.count_refused()
                continue
            core.handle(roles[topic], data, now_ns=now)
            core.tick(now)
        for i in range(60):
            core.tick(now + i * NS // 10)
        core.finish("end of test")
    rows = open_session(lossy).trials.select("status", "detail", "lost").to_dicts()
    assert [r["status"] for r in rows] == ["complete", "incomplete"], rows
    assert rows[1]["detail"] == (
        "no grasp cloud received (waited 0.5 s after the end); "
        f"lost 1 message(s) ({wk.TOPIC_CLOUD_GRASP}: 1 cache full)"
    )
    assert rows[1]["lost"] == 1


def test_a_stop_that_does_not_wait_names_every_trial_it_abandons(tmp_path: Path) -> None:
    """A third Ctrl-C at 1.0 s: trial 0 ended by the lab and open (its outcome still in the
    reorder window), trial 1 begun and ended, trial 2 begun (in the backlog, not yet
    routed): each is named, with the messages left per topic."""
    config = lab_config_from_dict({"trials": {"settle_s": 0.3}})
    roles = {s.topic: s.role for s in config.topics}
    lines = default_ids_lab(trials=3).sorted()
    with SessionRecorder(tmp_path / "s", config={}, compression="none") as rec:
        core = BridgeCore(rec, config)
        for t, topic, _, data, _ in lines:
            if t <= 1.0:
                core.handle(roles[topic], data, now_ns=T0 + round(t * NS))
                core.tick(T0 + round(t * NS))
        backlog = [(roles[topic], data) for t, topic, _, data, _ in lines if 1.0 < t <= 1.35]
        said = core.abandoned(backlog)
    assert said[:3] == [
        "trial (0, 0): the lab had ended it; its file is closed as aborted, without what was "
        "still to be written",
        "trial (0, 1): began and was ended by the lab; not recorded (in the backlog)",
        "trial (0, 2): began; not recorded (in the backlog)",
    ]
    assert said[3].endswith(")") and f"{wk.TOPIC_OUTCOME}: 2" in said[3], said
    # the bridge says the same lines and keeps them in the session's notes (its inbox of
    # received messages is the backlog)
    import queue

    from comgrasp.recorder.ros2_bridge import _name_abandoned

    with SessionRecorder(tmp_path / "t", config={}, compression="none") as rec:
        core = BridgeCore(rec, config)
        for t, topic, _, data, _ in lines:
            if t <= 1.0:
                core.handle(roles[topic], data, now_ns=T0 + round(t * NS))
        inbox: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()
        for role, data in backlog:
            inbox.put((role, data, 0))
        printed: list[str] = []
        _name_abandoned(core, inbox, rec, printed.append)
    assert printed[0].startswith("interrupted: trial files already finished are kept")
    assert "  trial (0, 2): began; not recorded (in the backlog)" in printed
    stored = json.loads(read_index(tmp_path / "t" / METADATA_FILE).custom_data[CUSTOM_ROS2_COUNTS])
    assert any("third stop signal" in n and "(0, 2)" in n for n in stored["notes"])


def test_the_recorder_removes_only_its_own_shared_memory_left_by_a_crash(tmp_path: Path) -> None:
    """A ledger of a recorder that died names its segments: the next start removes them,
    except one whose lock a live process holds; segments of other processes stay."""
    import fcntl
    import subprocess

    from comgrasp.recorder.dds_shm import SegmentLedger

    shm, ledgers = tmp_path / "shm", tmp_path / "ledgers"
    shm.mkdir()
    ledgers.mkdir()
    names = ["fastdds_00000000000000aa", "fastdds_00000000000000bb", "fastdds_00000000000000cc"]
    for name in names:
        (shm / name).write_bytes(b"x" * 1000)
        (shm / f"{name}_el").write_bytes(b"")
    (shm / "fastdds_port7000").write_bytes(b"p")
    gone = subprocess.Popen(["true"])  # a pid that has ended
    gone.wait()
    (ledgers / f"{gone.pid}.json").write_text(
        json.dumps({"pid": gone.pid, "segments": [*names[:2], f"{names[0]}_el", f"{names[1]}_el"]})
    )
    said: list[str] = []
    with (shm / f"{names[1]}_el").open("rb") as held:  # bb's owner still runs
        fcntl.flock(held, fcntl.LOCK_EX)
        ledger = SegmentLedger(shm_dir=shm, ledgers=ledgers)
        freed = ledger.sweep(said.append)
    left = sorted(p.name for p in shm.iterdir())
    assert left == [
        "fastdds_00000000000000bb",
        "fastdds_00000000000000bb_el",
        "fastdds_00000000000000cc",
        "fastdds_00000000000000cc_el",
        "fastdds_port7000",
    ]
    assert freed == 1000 and "pid" in said[0] and not list(ledgers.iterdir())
    # this process's own segments: claimed after the participant exists, removed at the end
    (shm / "fastdds_00000000000000dd").write_bytes(b"y")
    ledger.claim()
    assert json.loads(ledger.path.read_text())["segments"] == ["fastdds_00000000000000dd"]
    assert ledger.release() == 1 and not ledger.path.exists()
    assert (shm / "fastdds_00000000000000cc").exists()


def test_start_and_stop_events_bound_trials_live_as_in_a_bag_import(tmp_path: Path) -> None:
    """A lab naming its boundaries ``start``/``stop``: live, the core records the same
    trials as with trial_begin/trial_end, and the bag import's windows of the same events
    are those trials' spans (one vocabulary, recorder/trial_vocabulary.py)."""
    from comgrasp.importers.trial_windows import windows_from_events

    script = default_ids_lab(trials=3, begin="start", end="stop")
    out = tmp_path / "s"
    core = _record(script, out)
    trials = open_session(out).trials
    assert trials["status"].to_list() == ["complete"] * 3, core.stats.problems
    assert trials["reward"].to_list() == [reward_of(k) for k in range(3)]
    store = typestore()
    events = [
        (stamp(t), store.deserialize_cdr(data, wk.TYPE_TRIAL_EVENT))
        for t, topic, _, data, _ in script.sorted()
        if topic == wk.TOPIC_TRIAL_EVENT
    ]
    windows = windows_from_events(events, where="lab")
    assert [(w.start_ns, w.end_ns) for w in windows] == list(
        zip(trials["start_ns"].to_list(), trials["end_ns"].to_list(), strict=True)
    )


def test_tf_handed_over_late_under_load_stays_in_its_trial(tmp_path: Path) -> None:
    """A loaded machine: from 0.35 s on the middleware hands /tf over 1.2 s late (in
    order), after the trial's end and the next trial's begin. Each trial waits until /tf
    has passed its end, so every /tf stamped inside a trial is in that trial's file."""
    lines = [
        (t + 1.2 if topic == wk.TOPIC_TF and t >= 0.35 else t, topic, typename, data, mark)
        for t, topic, typename, data, mark in default_ids_lab(trials=3).sorted()
    ]
    out = tmp_path / "s"
    core = _record(LabScript(lines), out)
    session = open_session(out)
    assert session.trials["status"].to_list() == ["complete"] * 3, core.stats.problems
    tf = core.stats.counts("tf")
    assert DROP_UNPLACED not in tf.dropped, tf.dropped
    for k in range(3):
        start, end = 0.1 + 0.6 * k, 0.1 + 0.6 * k + 0.3
        want = sum(1 for t, topic, *_ in lines if topic == wk.TOPIC_TF and start + 1.2 <= t <= end)
        assert session.trial_file(k).topic_counts()[wk.TOPIC_TF] >= want


def test_a_trial_file_finished_late_says_its_lag(tmp_path: Path) -> None:
    """A recorder 3 s behind (its wall clock ahead of the arrivals it routes): the lag of
    each finished trial is kept, and said live when over 2 s."""
    config = lab_config_from_dict({"trials": {"settle_s": 0.3}})
    roles = {s.topic: s.role for s in config.topics}
    now = [T0]
    said: list[str] = []
    with SessionRecorder(tmp_path / "s", config={}, compression="none") as rec:
        core = BridgeCore(rec, config, clock=lambda: now[0] + 3 * NS, say=said.append)
        for t, topic, _, data, _ in default_ids_lab(trials=2).sorted():
            now[0] = T0 + round(t * NS)
            core.handle(roles[topic], data, now_ns=now[0])
            core.tick(now[0])
        for _ in range(40):
            now[0] += NS // 10
            core.tick(now[0])
        core.finish("end of test")
    assert len(core.stats.finish_lag_s) == 2 and min(core.stats.finish_lag_s) > 3.0
    assert len(said) == 2 and said[0].startswith("trial (0, 0): file finished 3.")
