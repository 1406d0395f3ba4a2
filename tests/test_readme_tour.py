"""The README's tour runs as written: every ``bash`` block of its "A tour" section, in order,
as one shell script, from a folder laid out like the root of a clone after ``make demo``
(``.venv`` and ``datasets/`` beside it). Text changes to the README flow in automatically."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def tour_blocks(text: str) -> list[str]:
    """The ``bash`` code blocks between the "## A tour" heading and the next "## " heading."""
    match = re.search(r"^## A tour\n(.*?)(?=^## )", text, flags=re.M | re.S)
    if match is None:
        raise AssertionError("README.md has no '## A tour' section")
    return re.findall(r"^```bash\n(.*?)^```", match.group(1), flags=re.M | re.S)


def test_tour_blocks_are_found() -> None:
    blocks = tour_blocks(README.read_text(encoding="utf-8"))
    assert len(blocks) >= 2
    script = "\n".join(blocks)
    assert script.lstrip().startswith("source .venv/bin/activate")
    for command in ("record", "summary", "report", "view"):
        assert re.search(rf"^comgrasp {command} ", script, flags=re.M), command


def test_tour_blocks_parse_headings() -> None:
    fence = "```"
    text = (
        f"# x\n## A tour\n{fence}bash\necho a\n{fence}\ntext\n{fence}bash\necho b\n{fence}\n"
        f"## Next\n{fence}bash\nno\n{fence}\n"
    )
    assert tour_blocks(text) == ["echo a\n", "echo b\n"]


@pytest.mark.slow
def test_readme_tour_runs_as_written(tmp_path: Path) -> None:
    venv = Path(sys.prefix)
    if not (venv / "bin" / "activate").is_file() or not (venv / "bin" / "comgrasp").exists():
        pytest.skip("pytest does not run from a virtual environment with comgrasp installed")
    (tmp_path / ".venv").symlink_to(venv)
    (tmp_path / "datasets").symlink_to(ROOT / "datasets")
    script = "set -euo pipefail\n" + "\n".join(tour_blocks(README.read_text(encoding="utf-8")))
    env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
    # this checkout's code, not the one the venv was installed from
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    env["PATH"] = os.pathsep.join(
        p for p in env.get("PATH", "").split(os.pathsep) if Path(p) != venv / "bin"
    )
    env["MPLBACKEND"] = "Agg"
    done = subprocess.run(
        ["bash", "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, f"stdout:\n{done.stdout[-4000:]}\nstderr:\n{done.stderr[-4000:]}"
    assert "Traceback" not in done.stderr
    assert re.search(r"^comgrasp \d+\.\d+", done.stdout, flags=re.M)
    for made in (
        "sessions/bar_a_right/metadata.yaml",
        "re.parquet",
        "ablation.parquet",
        "trials.parquet",
        "report-out/report.html",
        "trial5.rrd",
    ):
        assert (tmp_path / made).is_file(), made
    assert "session ok" in done.stdout
    # the report shows the ablation the tour computed, of the session the tour recorded
    report = (tmp_path / "report-out" / "report.md").read_text(encoding="utf-8")
    assert "## Reward and learning ablation" in report
    assert "Sessions swept: bar_a_right" in report
