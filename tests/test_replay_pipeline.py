"""One replay pipeline: a replayed table is a whole trials table every consumer reads like its
session; the session config (min_lift_points included) drives every replay; --stability and
--reward are the only override flags; the ablation sweeps stability parameters through an
on-disk cache, locally or on a Dask cluster, with the same bytes."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp.dataset import schema as trials_schema
from comgrasp.analysis.learning.ablation import AblationGrid, replay_trialset
from comgrasp.analysis.statistics.audit import audit_trials
from comgrasp.analysis.stability.measure_cache import MeasureCache
from comgrasp.analysis.pipeline import load, replay_stability
from comgrasp.dataset.session import open_session
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.stability_params import StabilityParams
from comgrasp.analysis.statistics.stats import summarize
from comgrasp.analysis.learning.sweep import StabilityGrid, ablate
from comgrasp.dataset.trialset import TrialSet, load_trials, synthetic_trials, write_trialset
from comgrasp.cli import app
from comgrasp.errors import ImportDataError, ReplayError
from test_stability_replay import TRIALS, _record

runner = CliRunner()


#: Every trial with both clouds on file (the replay can reproduce each one).
WHOLE = [t for t in TRIALS if t[3] != "missing"]


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _record(tmp_path_factory.mktemp("pipeline") / "twin_session", trials=WHOLE)


@pytest.fixture(scope="module")
def replay_file(session_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pipeline_out") / "re.parquet"
    result = runner.invoke(app, ["replay", "stability", str(session_dir), "--out", str(out)])
    assert result.exit_code == 0, (result.output, result.exception)
    return out


def _summary(paths: list[Path], **kw: Any) -> dict[str, Any]:
    ts = load(paths, **kw)
    return summarize(ts.trials, by="action", candidates=ts.candidates).to_json()


def test_replayed_table_has_the_trials_schema_and_online_columns(replay_file: Path) -> None:
    raw = pl.read_parquet(replay_file)
    for name, dtype in trials_schema.SCHEMA.items():
        assert raw.schema[name] == dtype(), name
    for col in trials_schema.REPLAY_COLUMNS:
        assert raw.schema[col.name] == col.dtype(), col.name
    assert raw["state_key"].null_count() == 0 and raw["reward"].null_count() == 0
    assert raw.height == len(WHOLE)


def test_replay_with_recorded_params_gives_the_sessions_summary(
    session_dir: Path, replay_file: Path
) -> None:
    assert _summary([replay_file]) == _summary([session_dir])
    # learning on the table: the logged Q of the session come back (rewards equal)
    (rep,) = replay_trialset(load_trials([replay_file]))
    (ref,) = replay_trialset(load_trials([session_dir]))
    assert rep.result.q_after.tolist() == ref.result.q_after.tolist()
    assert audit_trials(load_trials([replay_file]).trials).clean


def test_every_consumer_accepts_the_replayed_table(replay_file: Path, tmp_path: Path) -> None:
    for args in (
        ["summary", str(replay_file), "--json"],
        ["replay", "learning", str(replay_file), "--json"],
        ["audit", str(replay_file)],
        ["com", str(replay_file), "--n-boot", "50"],
        ["ablate", str(replay_file), "--alpha", "0.05,0.1", "--out", str(tmp_path / "a.csv")],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.output, result.exception)
    assert pl.read_csv(tmp_path / "a.csv").height == 2


def test_reward_override_rescores_and_travels_with_the_table(
    session_dir: Path, tmp_path: Path
) -> None:
    ts = replay_stability([session_dir], reward=["r_drop=-7"])
    drops = ts.trials.filter(pl.col("regime") == "drop")
    assert drops.height and (drops["reward"] == -7.0).all()
    assert (drops["online_reward"] == -1000.0).all() and (drops["diff_reward"] == 993.0).all()
    out = write_trialset(ts, tmp_path / "r.parquet")
    back = load_trials([out])
    assert back.configs["twin_session"]["reward"]["r_drop"] == -7.0
    assert audit_trials(back.trials, configs=back.configs).clean  # rescored under its own
    # the same numbers from the session with --reward (no clouds re-measured)
    assert _summary([session_dir], reward=["r_drop=-7"]) == _summary([out])


def test_min_lift_points_comes_from_the_session() -> None:
    import numpy as np

    trials = synthetic_trials(np.random.default_rng(0), n_trials=10).with_columns(
        pl.lit(500).alias("n_lift"), pl.lit(1.0).alias("theta_deg"), pl.lit(0.001).alias("z_m")
    )
    seed_rule = audit_trials(trials)
    own = audit_trials(trials, configs={"synthetic": {"stability": {"min_lift_points": 100}}})
    assert set(seed_rule.trials["recomputed_regime"]) == {"drop"}
    assert set(own.trials["recomputed_regime"]) == {"stable"}

    cfg = {"synthetic": {"stability": {"min_lift_points": 100}, "reward": {"r_drop": -1.0}}}
    (rep,) = replay_trialset(TrialSet(trials, None, cfg), sets={"r_base": 35.0})
    assert set(rep.result.rewards.tolist()) == {120.0}


def test_session_config_has_one_rule_for_unknown_keys() -> None:
    with pytest.raises(ReplayError, match=r"unknown reward parameter\(s\) \['bogus'\].*known"):
        SessionConfig.from_mapping({"reward": {"bogus": 1.0}}, source="s")
    with pytest.raises(ReplayError, match="unknown stability"):
        SessionConfig.from_mapping({"stability": {"sor_kk": 8}}, source="s")
    with pytest.raises(ReplayError, match="unknown qlearning"):
        SessionConfig.from_mapping({"qlearning": {"alpha": 0.1, "beta": 1}}, source="s")
    cfg = SessionConfig.from_mapping({"qlearning": {"n_actions": 7}, "stability": {"sor_k": 4}})
    assert cfg.qlearning.n_actions == 7 and cfg.min_lift_points == 1800
    assert cfg.with_overrides(stability=["min_lift_points=10"]).min_lift_points == 10


def test_schema_has_one_type_per_column(tmp_path: Path) -> None:
    csv = tmp_path / "t.csv"
    table = synthetic_trials(__import__("numpy").random.default_rng(1), n_trials=6)
    table.with_columns(pl.col("n_lift").cast(pl.Float64)).with_columns(
        pl.when(pl.col("trial") == 2).then(float("nan")).otherwise(pl.col("n_lift")).alias("n_lift")
    ).write_csv(csv)
    back = load_trials([csv]).trials
    assert back.schema["n_lift"] == pl.Int64()
    assert back.filter(pl.col("trial") == 2)["n_lift"].item() is None  # unmeasured, not 0
    assert trials_schema.describe().filter(pl.col("name") == "z_m")["unit"].item() == "m"
    not_trials = tmp_path / "junk.csv"
    pl.DataFrame({"a": [1]}).write_csv(not_trials)
    with pytest.raises(ImportDataError, match=r"junk\.csv.*not a trials table"):
        load_trials([not_trials])


def test_set_is_gone_and_unknown_names_list_the_known_ones(
    session_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "o.parquet"
    gone = runner.invoke(
        app, ["replay", "stability", str(session_dir), "--out", str(out), "--set", "sor_k=8"]
    )
    assert gone.exit_code != 0 and not out.exists()
    for args in (
        ["replay", "stability", str(session_dir), "--out", str(out), "--stability", "sor_q=1"],
        ["summary", str(session_dir), "--reward", "r_dorp=1"],
        ["ablate", str(session_dir), "--stability", "sor_q=1,2", "--out", str(out)],
        ["ablate", str(session_dir), "--stability", "sor_k=0,8", "--out", str(out)],
        ["ablate", str(session_dir), "--reward", "z_stab_m=-1", "--out", str(out)],
    ):
        result = runner.invoke(app, args)
        assert isinstance(result.exception, ReplayError), (args, result.output)
        assert (
            "sor_" in str(result.exception)
            or "r_dorp" in str(result.exception)
            or ("z_stab_m" in str(result.exception))
        )
        assert not out.exists(), args


def test_sweep_measures_once_per_stability_config_and_caches(
    session_dir: Path, tmp_path: Path
) -> None:
    cache = MeasureCache(tmp_path / "cache")
    grid = AblationGrid(alpha=(0.05, 0.1), reward={"r_drop": (-500.0, -1000.0)})
    stab = StabilityGrid.parse(["sor_k=8,16"])
    cold = ablate([session_dir], grid, stab, cache=cache)
    assert cache.stats() == {"hits": 0, "misses": 2 * len(WHOLE)}
    assert cold.height == 2 * 4 and sorted(set(cold["sor_k"])) == [8, 16]
    assert {"alpha", "r_drop", "sor_k", "best_action", "best_q", "differs", "kendall_tau"} <= set(
        cold.columns
    )
    recorded = cold.filter(
        (pl.col("sor_k") == 8) & (pl.col("alpha") == 0.05) & (pl.col("r_drop") == -1000.0)
    )
    assert not recorded["differs"].item()
    assert recorded["kendall_tau"].item() == 1.0 or math.isnan(recorded["kendall_tau"].item())
    other = AblationGrid(alpha=(0.05, 0.1), reward={"r_drop": (-2000.0, -1000.0)})
    warm = ablate([session_dir], other, stab, cache=cache)
    assert cache.stats() == {"hits": 2 * len(WHOLE), "misses": 2 * len(WHOLE)}
    again = ablate([session_dir], grid, stab, cache=MeasureCache(tmp_path / "fresh"))
    assert again.equals(cold) and warm.height == cold.height


def test_sessions_with_different_stability_params_are_refused(
    session_dir: Path, tmp_path: Path
) -> None:
    other = _record(tmp_path / "other", StabilityParams(sor_k=12, floor_frame="optical"))
    with pytest.raises(ReplayError, match=r"different stability parameters: sor_k \(\w+: 12"):
        ablate([session_dir, other], AblationGrid(), StabilityGrid.parse(["sor_std=2,3"]))


def test_session_recorded_with_its_own_threshold_replays_under_it(tmp_path: Path) -> None:
    own = _record(tmp_path / "own", StabilityParams(min_lift_points=50, floor_frame="optical"))
    session = open_session(own)
    assert SessionConfig.from_mapping(session.config).min_lift_points == 50
    ts = replay_stability([own])
    absent = ts.trials.filter(pl.col("trial") == 4)  # a small lift cloud: absent under 1800
    assert absent["regime"].item() == absent["online_regime"].item()
    assert audit_trials(load_trials([own]).trials, configs=load_trials([own]).configs).clean


@pytest.mark.slow
def test_dask_local_cluster_ablation_gives_the_same_bytes(
    session_dir: Path, tmp_path: Path
) -> None:
    distributed: Any = __import__("importlib").import_module("distributed")
    grid = AblationGrid(alpha=(0.05, 0.1))
    stab = StabilityGrid.parse(["sor_k=8,12"])
    local = ablate([session_dir], grid, stab, cache=None)
    with distributed.LocalCluster(
        n_workers=1, processes=False, threads_per_worker=1, dashboard_address=":0"
    ) as cluster:
        remote = ablate([session_dir], grid, stab, scheduler=cluster.scheduler_address)
    a, b = tmp_path / "local.parquet", tmp_path / "dask.parquet"
    local.write_parquet(a)
    remote.write_parquet(b)
    assert a.read_bytes() == b.read_bytes()


def test_table_metadata_is_json(replay_file: Path) -> None:
    meta = pl.read_parquet_metadata(replay_file)["comgrasp.trialset"]
    payload = json.loads(meta)
    assert (
        payload["configs"]["twin_session"]["stability"]
        == StabilityParams(floor_frame="optical").to_dict()
    )


def test_record_takes_the_same_flags(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    base = ["record", "--sim", "--object", "bar_a_right", "--trials", "1", "--out", str(out)]
    for flag, bad, name in (
        ("--stability", "sor_q=1", "sor_q"),
        ("--reward", "r_dorp=1", "r_dorp"),
    ):
        result = runner.invoke(app, [*base, flag, bad])
        said = f"{result.output}{result.exception}"
        assert result.exit_code != 0 and name in said and flag in said, said
        assert not out.exists()
    gone = runner.invoke(app, [*base, "--set", "sor_k=8"])
    assert gone.exit_code != 0 and not out.exists()


@pytest.mark.parametrize("name", ["grid_hammer_a", "major_axis_bar_a_right"])
def test_fixture_tables_rebuilt_from_their_metrics_summarize_alike(name: str) -> None:
    """The table side of the replay on the committed fixtures (grid and major axis): rows
    rebuilt from the logged metrics give the session's own summary, learning and audit."""
    from comgrasp.analysis.stability.measure import StabilityResult
    from comgrasp.analysis.stability.replay import replayed_trials
    from comgrasp.dataset.trialset import check_columns

    fixture = Path(__file__).resolve().parents[1] / "datasets" / "fixtures" / name
    if not (fixture / "metadata.yaml").is_file():
        pytest.skip("datasets/fixtures/ is empty: run make fixtures")
    session = open_session(fixture)
    results = [
        StabilityResult(
            *(
                math.nan if r[c] is None else float(r[c])
                for c in ("delta_theta_deg", "delta_z_m", "theta_deg", "z_m")
            ),
            0 if r["n_lift"] is None else int(r["n_lift"]),
            "missing_cloud" if r["flag"] == "not_executed" else r["flag"] or "",  # as a replay
        )
        for r in session.trials.iter_rows(named=True)
    ]
    cfg = SessionConfig.from_mapping(session.config)
    rebuilt = check_columns(replayed_trials(session.trials, results, cfg), source=fixture)
    ref = load_trials([fixture])
    ts = TrialSet(rebuilt, ref.candidates, ref.configs, ref.objects)
    by = "cell" if name.startswith("grid") else "action"
    assert (
        summarize(ts.trials, by=by, candidates=ts.candidates).to_json()
        == summarize(ref.trials, by=by, candidates=ref.candidates).to_json()
    )
    assert (rebuilt["diff_reward"].drop_nulls().drop_nans() == 0.0).all()
    (a,), (b,) = replay_trialset(ts), replay_trialset(ref)
    assert a.best == b.best and a.result.q_after.tolist() == b.result.q_after.tolist()
    assert audit_trials(ts.trials, configs=ts.configs).clean
    invalid = rebuilt.filter(~pl.col("is_valid"))
    assert invalid["flag"].to_list() == invalid["online_flag"].to_list()  # never measured


def test_equal_stability_configurations_are_measured_once(
    session_dir: Path, tmp_path: Path
) -> None:
    cache = MeasureCache(tmp_path / "c")
    stab = StabilityGrid.parse(["ransac_threshold_m=0.003,3e-3,0.003"])
    assert stab.size == 2  # the repeated spelling is dropped; the other one is a new spelling
    frame = ablate([session_dir], AblationGrid(), stab, cache=cache)
    assert cache.stats() == {"hits": 0, "misses": len(WHOLE)}
    assert frame.height == 2 and frame["best_q"][0] == frame["best_q"][1]


@pytest.mark.fixture_bits
@pytest.mark.slow
@pytest.mark.parametrize("name", ["grid_hammer_a", "major_axis_bar_a_right"])
def test_fixture_replayed_under_its_recorded_parameters_summarizes_like_the_session(
    name: str, fixtures_platform_differences: list[str]
) -> None:
    """The promise of the pipeline on real twin sessions: re-measured from the clouds with the
    recorded parameters, every metric, reward and the summary come out as recorded."""
    fixture = Path(__file__).resolve().parents[1] / "datasets" / "fixtures" / name
    if not (fixture / "metadata.yaml").is_file():
        pytest.skip("datasets/fixtures/ is empty: run make fixtures")
    if fixtures_platform_differences:
        pytest.skip("fixtures made elsewhere: " + "; ".join(fixtures_platform_differences))
    by = "cell" if name.startswith("grid") else "action"
    replayed = replay_stability([fixture])
    session = load_trials([fixture])
    got = summarize(replayed.trials, by=by, candidates=replayed.candidates).to_json()
    want = summarize(session.trials, by=by, candidates=session.candidates).to_json()
    assert json.dumps(got, sort_keys=True) == json.dumps(want, sort_keys=True)
    measured = replayed.trials.filter(pl.col("diff_reward").is_not_null())
    assert measured.height > 0 and (measured["diff_reward"].abs().max() or 0.0) == 0.0
