"""The dataset layer's one door per concept: what a notebook or a script that only reads
sessions relies on (``from comgrasp.dataset import open_session, load, TrialSet,
SessionConfig, columns``)."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest
from typer.testing import CliRunner

import comgrasp.dataset as ds
from comgrasp.cli import app
from comgrasp.dataset.loader import load
from comgrasp.dataset.trialset import PARQUET_TRIALSET_KEY
from comgrasp.errors import ImportDataError
from conftest import FIXTURES

SESSION = FIXTURES / "major_axis_bar_a_right"
LEGACY = Path(__file__).parent / "data" / "legacy" / "major_axis_episodes.csv"


def test_the_face_names_one_definition_each() -> None:
    assert ds.load is load
    assert ds.open_session(SESSION).name == SESSION.name
    names = set(ds.columns().get_column("name").to_list())
    assert {"theta_deg", "z_m", "reward", "flag", "status"} <= names
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = ds.nope  # type: ignore[attr-defined]


def test_load_reads_a_session_and_a_legacy_log_alike_with_their_configs() -> None:
    ts = ds.load([SESSION, LEGACY])
    assert isinstance(ts, ds.TrialSet)
    sessions = set(ts.trials.get_column("session").to_list())
    assert SESSION.name in sessions and len(sessions) == 2
    for name in sessions:  # every session's config reads back through the one reader
        config = ds.SessionConfig.from_mapping(ts.configs[str(name)], source=str(name))
        assert config.qlearning.alpha == pytest.approx(0.05)
        assert config.reward.r_drop == pytest.approx(-1000.0)
    legacy = ts.configs[next(n for n in sessions if n != SESSION.name)]
    assert legacy["source"] == "legacy-csv" and "software_version" in legacy


def test_as_recorded_keeps_what_the_checked_load_leaves_out() -> None:
    checked, recorded = load(SESSION), load(SESSION, checked=False)
    assert recorded.trials.height >= checked.trials.height
    assert set(checked.trials.get_column("trial")) <= set(recorded.trials.get_column("trial"))


def test_a_written_table_reads_back_with_its_configs(tmp_path: Path) -> None:
    ts = ds.load(SESSION)
    back = ds.read(ds.write(ts, tmp_path / "t.parquet"))
    assert back.configs == ts.configs and back.trials.height == ts.trials.height
    with pytest.raises(ImportDataError, match=r"t\.json: output must end in \.parquet or \.csv"):
        ds.write(ts, tmp_path / "t.json")


def test_the_tidy_export_carries_the_configs_too(tmp_path: Path) -> None:
    out = tmp_path / "tidy.parquet"
    result = CliRunner().invoke(app, ["trials", str(SESSION), "--units", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert PARQUET_TRIALSET_KEY in pl.read_parquet_metadata(out)
    assert "grasp_offset_m" in pl.read_parquet(out).columns
    back = ds.read(out)  # a tidy table reads back as a trials table, configs included
    assert back.configs[SESSION.name]["seed"] == ds.load(SESSION).configs[SESSION.name]["seed"]
