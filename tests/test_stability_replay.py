"""Offline stability replay: bit equality with the online values on a recorded twin session,
deterministic output bytes across runs, worker counts and a Dask cluster, flags, the CLI."""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp import wellknown as wk
from comgrasp.dataset.reward import RewardConstants, compute_reward
from comgrasp.dataset.session import open_session
from comgrasp.dataset.flags import (
    FLAG_MISSING_CLOUD,
    FLAG_MISSING_TF,
    FLAG_NOT_EXECUTED,
    FLAG_OBJECT_ABSENT,
)
from comgrasp.analysis.stability.measure import measure_stability
from comgrasp.dataset.stability_params import StabilityParams, stability_rng
from comgrasp.analysis.stability.replay import (
    OUTPUT_SCHEMA,
    TrialTask,
    measure_trial,
    remeasure_table,
    replay_sessions,
    write_table,
)
from comgrasp.cli import app
from comgrasp.errors import DamagedSessionError, ReplayError
from comgrasp.recorder import SessionRecorder
from comgrasp.records import Transform
from comgrasp.transforms import matrix_from_tq, tq_from_matrix
from conftest import FIXTURES
from factories import action_record, outcome_record
from same_bytes import assert_same_bytes
from test_stability import in_hand_cloud, tcp_from_camera

SEED = 11
#: (episode, pitch at lift in deg, slip at lift in m, lift cloud kind)
TRIALS = [
    (0, 0.0, 0.0, "ok"),
    (0, 8.0, 0.004, "ok"),
    (0, -3.0, 0.001, "ok"),
    (1, 20.0, 0.012, "ok"),
    (1, 0.0, 0.0, "absent"),
    (1, 0.0, 0.0, "missing"),
]


def _record(
    path: Path,
    params: StabilityParams | None = None,
    trials: list[tuple[int, float, float, str]] = TRIALS,
) -> Path:
    params = params if params is not None else StabilityParams(floor_frame="optical")
    config = {
        "seed": SEED,
        "object_id": "bar_a",
        "strategy": wk.STRATEGY_MAJOR_AXIS,
        "stability": params.to_dict(),
        "reward": RewardConstants().to_dict(),
    }
    translation, quat = tq_from_matrix(tcp_from_camera())
    mount = Transform(wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL, translation, quat, 1)
    tcp_cam = matrix_from_tq(translation, quat)  # what the TF buffer composes for one hop
    rng = np.random.default_rng(0)
    stamp = 1_000_000_000
    with SessionRecorder(path, config=config, compression="lz4") as rec:
        episode_open = -1
        for trial, (episode, pitch_deg, slip_m, kind) in enumerate(trials):
            if episode != episode_open:
                if episode_open >= 0:
                    rec.end_episode(stamp_ns=stamp)
                rec.begin_episode(episode, stamp_ns=stamp)
                episode_open = episode
            stamp += 1000
            rec.begin_trial(episode=episode, stamp_ns=stamp)
            rec.log_tf([mount], static=True)
            grasp = in_hand_cloud(rng=rng)
            if kind == "absent":
                lift = in_hand_cloud(rng=rng, half_x_m=0.01, half_y_m=0.005)
            else:
                lift = in_hand_cloud(rng=rng, pitch_rad=math.radians(pitch_deg), slip_m=slip_m)
            rec.log_cloud(
                wk.TOPIC_CLOUD_GRASP, grasp, frame_id=wk.FRAME_IN_HAND_OPTICAL, stamp_ns=stamp + 1
            )
            if kind != "missing":
                rec.log_cloud(
                    wk.TOPIC_CLOUD_LIFT, lift, frame_id=wk.FRAME_IN_HAND_OPTICAL, stamp_ns=stamp + 2
                )
            rec.log_action(
                action_record(episode, trial, trial % 5, state_key="bar_a|yaw=0|off=0"),
                stamp_ns=stamp + 3,
            )
            result = measure_stability(
                grasp,
                lift,
                tcp_from_camera_grasp=tcp_cam,
                tcp_from_camera_lift=tcp_cam,
                params=params,
                rng=stability_rng(SEED, episode, trial),
            )
            reward, regime = compute_reward(
                result.theta_deg,
                result.z_m,
                n_lift=result.n_lift,
                min_lift_points=params.min_lift_points,
            )
            rec.log_outcome(
                outcome_record(
                    episode,
                    trial,
                    trial % 5,
                    delta_theta_deg=result.delta_theta_deg,
                    delta_z_m=result.delta_z_m,
                    theta_deg=result.theta_deg,
                    z_m=result.z_m,
                    n_lift=result.n_lift,
                    regime=regime,
                    reward=reward,
                    q_before=0.0,
                    q_after=0.0,
                    flag=result.flag,
                ),
                stamp_ns=stamp + 4,
            )
            stamp += 1000
            rec.end_trial(stamp_ns=stamp)
        rec.end_episode(stamp_ns=stamp)
    return path


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _record(tmp_path_factory.mktemp("replay") / "twin_session")


@pytest.fixture(scope="module")
def replayed(session_dir: Path) -> pl.DataFrame:
    return remeasure_table([session_dir])


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def test_replay_equals_online_bit_for_bit(replayed: pl.DataFrame) -> None:
    assert replayed.height == len(TRIALS)
    assert list(replayed.columns) == list(OUTPUT_SCHEMA)
    for row in replayed.iter_rows(named=True):
        if row["flag"] == FLAG_MISSING_CLOUD:
            continue  # the online loop had the cloud; the file lost it
        for name in ("theta_deg", "z_m", "delta_theta_deg", "delta_z_m", "n_lift", "flag"):
            assert _same(row[name], row[f"online_{name}"]), (row["trial"], name)
        for name in ("drop", "stable"):
            assert row[name] == row[f"online_{name}"], (row["trial"], name)
    measured = replayed.filter(pl.col("flag") == "")
    assert measured.height == 4
    assert (measured["diff_theta_deg"] == 0.0).all() and (measured["diff_z_m"] == 0.0).all()


def test_replay_rows_carry_metrics_and_flags(replayed: pl.DataFrame) -> None:
    rows = {r["trial"]: r for r in replayed.iter_rows(named=True)}
    assert rows[1]["theta_deg"] == pytest.approx(8.0, abs=0.2)
    assert rows[1]["stable"] is False and rows[0]["stable"] is True
    assert rows[3]["drop"] is False and rows[3]["z_m"] > 0.01
    assert rows[4]["flag"] == FLAG_OBJECT_ABSENT and rows[4]["drop"] is True
    assert rows[5]["flag"] == FLAG_MISSING_CLOUD and math.isnan(rows[5]["theta_deg"])
    assert replayed["session"].unique().to_list() == ["twin_session"]
    assert replayed["trial"].to_list() == sorted(replayed["trial"].to_list())


def test_overrides_change_the_replay_not_the_online_columns(session_dir: Path) -> None:
    changed = remeasure_table([session_dir], stability=["axis_half_length_m=0.02"])
    base = remeasure_table([session_dir])
    np.testing.assert_array_equal(changed["online_z_m"].to_numpy(), base["online_z_m"].to_numpy())
    assert changed.filter(pl.col("trial") == 3)["diff_z_m"].item() != 0.0
    with pytest.raises(ReplayError, match="ransac_threshold_m"):
        remeasure_table([session_dir], stability=["ransac_threshold_m=-0.003"])


def test_output_bytes_identical_across_runs_and_formats(session_dir: Path, tmp_path: Path) -> None:
    for suffix in (".parquet", ".csv"):
        a = write_table(remeasure_table([session_dir]), tmp_path / f"a{suffix}")
        b = write_table(remeasure_table([session_dir]), tmp_path / f"b{suffix}")
        assert_same_bytes(a, b)
    with pytest.raises(ReplayError, match="parquet"):
        write_table(remeasure_table([session_dir]), tmp_path / "x.json")


@pytest.mark.slow
def test_workers_two_gives_the_same_bytes(session_dir: Path, tmp_path: Path) -> None:
    one = write_table(remeasure_table([session_dir], workers=1), tmp_path / "w1.parquet")
    two = write_table(remeasure_table([session_dir], workers=2), tmp_path / "w2.parquet")
    assert_same_bytes(one, two)


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_bytes(session_dir: Path, tmp_path: Path) -> None:
    import importlib

    distributed: Any = importlib.import_module("distributed")  # untyped package
    local = write_table(remeasure_table([session_dir]), tmp_path / "local.parquet")
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0"
    ) as cluster:
        seen: list[tuple[int, int]] = []
        table = remeasure_table(
            [session_dir],
            scheduler=cluster.scheduler_address,
            progress=lambda done, total: seen.append((done, total)),
        )
    dask_out = write_table(table, tmp_path / "dask.parquet")
    assert_same_bytes(dask_out, local)
    assert seen[-1] == (len(TRIALS), len(TRIALS))


BAD_SET = ("--stability", "sor_k=-1")


def test_cli_replay_stability(session_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "replay.csv"
    result = CliRunner().invoke(
        app,
        ["replay", "stability", str(session_dir), "--out", str(out), "--stability", "sor_k=8"],
    )
    assert result.exit_code == 0, result.output
    assert "6 trials" in result.output
    table = pl.read_csv(out)
    assert table.height == len(TRIALS)
    other = tmp_path / "bad.csv"
    bad = CliRunner().invoke(
        app,
        ["replay", "stability", str(session_dir), "--out", str(other), "--stability", "sor_k=-1"],
    )
    assert bad.exit_code != 0 and not other.exists()
    assert isinstance(bad.exception, ReplayError) and "sor_k" in str(bad.exception)


def _damage_a_chunk(trial_file: Path) -> int:
    """Flip one byte inside the compressed data of the file's largest chunk; its offset."""
    from comgrasp.storage.trial_file import TrialFile

    index = max(TrialFile(trial_file).chunk_indexes, key=lambda c: c.chunk_length)
    data = bytearray(trial_file.read_bytes())
    data[index.chunk_start_offset + index.chunk_length - index.compressed_size // 2] ^= 0xFF
    trial_file.write_bytes(bytes(data))
    return int(index.chunk_start_offset)


def test_damaged_trial_file_is_named_once_and_the_others_kept(
    session_dir: Path, replayed: pl.DataFrame, tmp_path: Path
) -> None:
    copy = shutil.copytree(session_dir, tmp_path / "s")
    victim = replayed.filter(pl.col("flag") == "").row(0, named=True)
    offset = _damage_a_chunk(copy / str(victim["file"]))
    damaged = copy / str(victim["file"])
    out = tmp_path / "replay.parquet"
    # refused: a corrupt chunk is damage, not a measurement to flag and count
    refused = CliRunner().invoke(app, ["replay", "stability", str(copy), "--out", str(out)])
    assert refused.exit_code != 0 and not out.exists()
    assert isinstance(refused.exception, DamagedSessionError)
    (hit,) = refused.exception.damaged
    assert hit.file == damaged and hit.trial == victim["trial"]
    assert f"trial {victim['trial']}: grasp cloud: corrupt chunk" in hit.line()
    assert f"offset {offset}" in hit.line()
    args = ["replay", "stability", str(copy), "--out", str(out), "--allow-damaged"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("warning:")]
    assert len(lines) == 1  # only the lift cloud the recording never had: not damage
    assert "no lift cloud" in lines[0] and str(damaged) not in lines[0]
    assert f"trial {victim['trial']} ({damaged.name})" in result.output  # said missing
    table = pl.read_parquet(out)
    row = table.filter(pl.col("trial") == victim["trial"]).row(0, named=True)
    assert row["status"] == "damaged" and "corrupt chunk" in row["detail"]
    assert row["flag"] == "unreadable" and math.isnan(row["theta_deg"])
    assert row["reward"] is None  # not scored as a drop
    others = table.filter(pl.col("trial") != victim["trial"])
    before = replayed.filter(pl.col("trial") != victim["trial"])
    for name in ("theta_deg", "z_m", "delta_theta_deg", "delta_z_m", "n_lift", "flag", "reward"):
        for a, b in zip(others[name].to_list(), before[name].to_list(), strict=True):
            assert _same(a, b), name
    # an intact session warns about nothing but the trial that has no lift cloud
    quiet: list[str] = []
    replay_sessions([open_session(session_dir)], warn=quiet.append)
    assert len(quiet) == 1 and "no lift cloud" in quiet[0]


# The driver against an in-memory fake of the Session API -------------------------------------


@dataclass
class _Cloud:
    points: np.ndarray
    frame_id: str
    stamp_ns: int


class _FakeTrial:
    """One trial file: clouds by phase and a TF that may be missing."""

    def __init__(self, clouds: dict[str, np.ndarray], *, tf_ok: bool = True) -> None:
        self.clouds = clouds
        self.tf_ok = tf_ok

    def cloud_message(self, trial: int, phase: str) -> _Cloud:
        from comgrasp.errors import SessionError

        if phase not in self.clouds:
            raise SessionError(f"no {phase} cloud", trial=trial)
        return _Cloud(self.clouds[phase], wk.FRAME_IN_HAND_OPTICAL, 5)

    def tf(self, target: str, source: str, stamp_ns: int, *, trial: int | None = None) -> Any:
        from comgrasp.errors import SessionError

        if not self.tf_ok:
            raise SessionError("no transform", trial=trial)
        return tcp_from_camera()


class _FakeSession:
    def __init__(self, name: str, trials: dict[str, _FakeTrial]) -> None:
        self.name = name
        self.path = Path("/nowhere") / name
        self.config: dict[str, Any] = {
            "seed": 3,
            "stability": {"sor_k": 8, "floor_frame": "optical"},
        }
        self.files = trials
        self.trial_files = [self.path / f for f in trials]
        self.trials = pl.DataFrame(
            {
                "episode": [0] * len(trials),
                "trial": list(range(len(trials))),
                "action": [0] * len(trials),
                "file": list(trials),
                "theta_deg": [None] * len(trials),
            },
            schema={
                "episode": pl.Int64,
                "trial": pl.Int64,
                "action": pl.Int64,
                "file": pl.String,
                "theta_deg": pl.Float64,
            },
        )


def test_driver_with_a_fake_session_flags_and_sorts() -> None:
    rng = np.random.default_rng(1)
    good = {"grasp": in_hand_cloud(rng=rng), "lift": in_hand_cloud(rng=rng, pitch_rad=0.1)}
    fakes = {
        "trial_000000.mcap": _FakeTrial(good),
        "trial_000001.mcap": _FakeTrial(good, tf_ok=False),
        "trial_000002.mcap": _FakeTrial({"grasp": good["grasp"]}),
    }
    by_path = {str(Path("/nowhere/b") / k): v for k, v in fakes.items()}
    sessions = [
        _FakeSession("b", fakes),
        _FakeSession("a", {"trial_000000.mcap": fakes["trial_000000.mcap"]}),
    ]
    by_path.update({str(Path("/nowhere/a/trial_000000.mcap")): fakes["trial_000000.mcap"]})
    table = replay_sessions(sessions, opener=by_path.__getitem__)
    assert table["session"].to_list() == ["a", "b", "b", "b"]
    assert table["flag"].to_list() == ["", "", FLAG_MISSING_TF, FLAG_MISSING_CLOUD]
    assert table["theta_deg"][0] == table["theta_deg"][1]  # same clouds, same seed and trial
    assert table["online_theta_deg"].is_null().all() and table["diff_theta_deg"].is_null().all()


def test_measure_trial_without_episode_is_flagged_unreadable() -> None:
    task = TrialTask(file="x", trial=0, episode=None, seed=1, params=StabilityParams())
    assert measure_trial(_FakeTrial({}), task).flag == "unreadable"


def test_unopenable_trial_file_is_a_flagged_row(session_dir: Path) -> None:
    session = open_session(session_dir)

    def broken(path: str) -> Any:
        raise OSError(f"cannot read {path}")

    table = replay_sessions([session], opener=broken)
    assert set(table["flag"].to_list()) == {"unreadable"}


def test_trials_are_streamed_one_source_at_a_time() -> None:
    """Memory stays bounded: each task opens its own trial and drops it before the next."""
    import gc
    import weakref

    rng = np.random.default_rng(2)
    clouds = {"grasp": in_hand_cloud(rng=rng)[::2, ::2], "lift": in_hand_cloud(rng=rng)[::2, ::2]}
    names = [f"trial_{i:06d}.mcap" for i in range(20)]
    session = _FakeSession("s", {n: _FakeTrial(clouds) for n in names})
    alive: weakref.WeakSet[_FakeTrial] = weakref.WeakSet()
    most = 0

    def opener(path: str) -> _FakeTrial:
        nonlocal most
        gc.collect()
        most = max(most, len(alive))
        source = _FakeTrial(dict(clouds))  # a fresh object per task, as a real file open
        alive.add(source)
        return source

    table = replay_sessions([session], opener=opener)
    assert table.height == 20 and most == 0


def test_an_invalid_candidates_trial_is_not_read_for_clouds() -> None:
    """A grid session's not-executed trial has no clouds by design: the replay keeps its row,
    reads nothing for it and says nothing about it (a warning there would cry wolf)."""
    session = open_session(FIXTURES / "grid_hammer_a")
    assert not session.trials.get_column("is_valid").all()
    lines: list[str] = []
    table = replay_sessions([session], warn=lines.append)
    assert lines == []
    skipped = table.filter(~pl.col("is_valid"))
    assert skipped.height >= 1 and set(skipped.get_column("flag")) == {FLAG_NOT_EXECUTED}
