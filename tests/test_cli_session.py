"""CLI: ``info``, ``trials`` and ``doctor`` parse, call the package and print what users need."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp.cli import app
from comgrasp.storage import mcap_scan
from test_session_reader import record_session

runner = CliRunner()


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("cli") / "sess", n_trials=3, chunk_size=1024)


def test_info_json_reports_trials_topics_and_format(session_dir: Path) -> None:
    result = runner.invoke(app, ["info", str(session_dir), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["format_version"] == "1.0"
    assert info["trials"] == 3
    assert info["episodes"] == 2
    assert info["topics"]["/in_hand/grasp/points"] == {
        "type": "sensor_msgs/msg/PointCloud2",
        "count": 3,
    }
    assert info["size_bytes"] == sum(p.stat().st_size for p in session_dir.glob("*.mcap"))
    assert info["problems"] == []


def test_info_text_lists_topics(session_dir: Path) -> None:
    result = runner.invoke(app, ["info", str(session_dir)])
    assert result.exit_code == 0, result.output
    assert "/tf_static" in result.output
    assert "3 trials in 2 episodes" in result.output


def test_trials_writes_parquet_and_csv(session_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "t.parquet"
    result = runner.invoke(app, ["trials", str(session_dir), str(session_dir), "--out", str(out)])
    assert result.exit_code == 0, result.output
    table = pl.read_parquet(out)
    assert table.height == 6
    assert table["trial"].to_list() == [0, 1, 2, 0, 1, 2]
    csv = tmp_path / "t.csv"
    assert runner.invoke(app, ["trials", str(session_dir), "--out", str(csv)]).exit_code == 0
    assert pl.read_csv(csv)["reward"].to_list() == table["reward"].to_list()[:3]


def test_doctor_ok_and_damaged(session_dir: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["doctor", str(session_dir)])
    assert result.exit_code == 0, result.output
    assert "session ok" in result.output
    copy = shutil.copytree(session_dir, tmp_path / "s")
    victim = copy / "trial_000001.mcap"
    data = bytearray(victim.read_bytes())
    chunk = mcap_scan.scan_bytes(bytes(data)).chunks[0]
    data[chunk.offset + chunk.record_length - 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    result = runner.invoke(app, ["doctor", str(copy), "--recover", str(tmp_path / "fixed")])
    assert result.exit_code == 1
    assert f"trial_000001.mcap: offset {chunk.offset}" in result.output
    assert "recovered" in result.output
    again = runner.invoke(app, ["doctor", str(tmp_path / "fixed")])
    assert again.exit_code == 0, again.output


def test_bad_path_is_one_clear_line(tmp_path: Path) -> None:
    result = runner.invoke(app, ["info", str(tmp_path / "missing")])
    assert result.exit_code != 0
    assert "no such session directory" in str(result.exception)


def test_info_names_a_truncated_file(session_dir: Path, tmp_path: Path) -> None:
    copy = shutil.copytree(session_dir, tmp_path / "s")
    victim = copy / "trial_000002.mcap"
    victim.write_bytes(victim.read_bytes()[:-100])
    result = runner.invoke(app, ["info", str(copy), "--json"])
    assert result.exit_code == 1, result.output  # a problem listed is a failure
    info = json.loads(result.output)
    assert info["status"] == {"complete": 2, "salvaged": 1}
    assert any("trial_000002.mcap" in p and "truncated" in p for p in info["problems"])
    assert [(d["trial"], Path(d["file"]).name) for d in info["damaged_trials"]] == [
        (2, "trial_000002.mcap")
    ]
