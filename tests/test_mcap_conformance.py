"""The MCAP specification's conformance suite: every valid variant passes doctor and info.

Each ``.mcap`` comes with the ``.json`` record stream a reader must see; the messages it lists
per topic are what ``info`` must count, and what reading the file must yield.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

from comgrasp.dataset.session import open_session
from comgrasp.cli import app
from comgrasp.errors import ComgraspError
from comgrasp.storage.doctor import check_session
from conftest import SHARED_DATA

SUITE = SHARED_DATA / "mcap_conformance"
VARIANTS = sorted(SUITE.glob("*/*.mcap")) if SUITE.is_dir() else []


def expected_counts(variant: Path) -> Counter[str]:
    """Messages per topic in the variant's expected record stream."""
    doc = json.loads(variant.with_suffix(".json").read_text(encoding="utf-8"))
    topics: dict[str, str] = {}
    counts: Counter[str] = Counter()
    for record in doc["records"]:
        fields = dict(record["fields"])
        if record["type"] == "Channel":
            topics[fields["id"]] = fields["topic"]
        elif record["type"] == "Message":
            counts[topics[fields["channel_id"]]] += 1
    return counts


def test_the_suite_holds_forty_variants() -> None:
    if not SUITE.is_dir():
        pytest.skip(f"MCAP conformance suite not present at {SUITE}")
    assert len(VARIANTS) == 40
    assert sum(1 for v in VARIANTS if "pad" in v.stem) == 12


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.stem for v in VARIANTS])
def test_variant_passes_doctor_and_info_counts_its_messages(variant: Path) -> None:
    report = check_session(variant)
    assert report.ok, report.all_problems()
    expected = expected_counts(variant)
    assert report.files[0].messages == sum(expected.values())

    result = CliRunner().invoke(app, ["info", "--json", str(variant)])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert {t: e["count"] for t, e in info["topics"].items()} == dict(expected)
    assert info["problems"] == []

    trial_file = open_session(variant).trial_file(0)
    read = Counter(channel.topic for channel, _ in trial_file.iter_raw())
    assert read == expected


def test_info_on_something_that_is_not_a_session_exits_non_zero(tmp_path: Path) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("not a recording\n", encoding="utf-8")
    (tmp_path / "empty").mkdir()
    for target in (notes, tmp_path / "empty", tmp_path / "absent"):
        result = CliRunner().invoke(app, ["info", "--json", str(target)])
        assert result.exit_code != 0, target
        # main() prints a ComgraspError as one "error: ..." line and exits 2
        assert isinstance(result.exception, ComgraspError), result.output
        assert len(str(result.exception).splitlines()) == 1
