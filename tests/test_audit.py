"""``comgrasp audit``: logged rewards and success flags checked against their metrics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp.analysis.statistics.audit import audit_trials
from comgrasp.dataset.trialset import load_trials, synthetic_trials
from comgrasp.cli import app

DATA = Path(__file__).parent / "data" / "legacy"
runner = CliRunner()


@pytest.fixture(scope="module")
def clean_table(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trials table whose rewards come from this package's reward code (nothing to flag)."""
    out = tmp_path_factory.mktemp("audit") / "clean.parquet"
    synthetic_trials(np.random.default_rng(3), n_trials=30).write_parquet(out)
    return out


def test_clean_table_is_clean(clean_table: Path) -> None:
    ts = load_trials([clean_table])
    result = audit_trials(ts.trials, configs=ts.configs)
    assert result.trials.height == 30 and result.clean
    result_cli = runner.invoke(app, ["audit", str(clean_table)])
    assert result_cli.exit_code == 0, result_cli.output
    assert "0 of 30 trials flagged" in result_cli.output


def test_drifted_rewards_are_flagged_with_file_and_line() -> None:
    ts = load_trials([DATA / "grid_episodes.csv"])
    result = audit_trials(ts.trials, configs=ts.configs)
    flagged = result.flagged
    assert flagged["trial"].to_list() == [0, 5]
    assert flagged["file"].to_list() == ["grid_episodes.csv:2", "grid_episodes.csv:7"]
    assert flagged["recomputed_reward"].to_list() == pytest.approx([-2511.48, -1215.6])
    assert flagged["reasons"].to_list() == ["reward", "reward"]
    # the invalid row with an empty reward is audited but not compared
    assert result.trials.filter(~pl.col("is_valid")).height == 2


def test_success_flag_disagreement_and_tolerance(clean_table: Path) -> None:
    table = pl.read_parquet(clean_table)
    stable_trial = table.filter(pl.col("regime") == "stable")["trial"][0]
    bent = table.with_columns(
        pl.when(pl.col("trial") == stable_trial)
        .then(pl.lit(False))
        .otherwise(pl.col("stable"))
        .alias("stable"),
        (pl.col("reward") + 1e-3).alias("reward"),
    )
    result = audit_trials(bent)
    assert result.n_flagged == 30  # every reward off by 1e-3 > 1e-6
    assert result.flagged.filter(pl.col("trial") == stable_trial)["reasons"].item() == (
        "reward,success"
    )
    loose = audit_trials(bent, reward_atol=1e-2)
    assert loose.flagged["trial"].to_list() == [stable_trial]
    assert loose.flagged["reasons"].to_list() == ["success"]


def test_logged_constants_are_used(clean_table: Path) -> None:
    ts = load_trials([clean_table])
    name = ts.trials["session"][0]
    changed = {name: {"reward": {"r_stable_bonus": 60.0}}}  # only stable rewards change
    result = audit_trials(ts.trials, configs=changed)
    stable = ts.trials.filter(pl.col("regime") == "stable")
    assert stable.height > 0
    assert result.flagged["trial"].to_list() == stable["trial"].to_list()
    assert result.constants[name].r_stable_bonus == 60.0


def test_cli_json_and_exit_code() -> None:
    result = runner.invoke(app, ["audit", str(DATA / "major_axis_episodes.csv"), "--json"])
    assert result.exit_code == 1
    data = json.loads(result.output)
    assert data["audited"] == 10 and data["flagged"] == 1
    (row,) = data["trials"]
    assert (row["trial"], row["logged_reward"], row["recomputed_reward"]) == (9, 35.0, 120.0)
    table = runner.invoke(app, ["audit", str(DATA / "major_axis_episodes.csv")])
    assert table.exit_code == 1 and "1 of 10 trials flagged" in table.output


def test_summary_shows_flag_count() -> None:
    result = runner.invoke(app, ["summary", str(DATA / "grid_episodes.csv"), "--by", "cell"])
    assert result.exit_code == 0, result.output
    assert "audit: 2 train trials flagged" in result.output
