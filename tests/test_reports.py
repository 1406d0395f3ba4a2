"""Reports: tables in the seed's layouts, figures, self-contained HTML, provenance, determinism."""

from __future__ import annotations

import base64
import hashlib
import json
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from comgrasp import wellknown as wk
from comgrasp.analysis.learning.ablation import AblationGrid, ablate_trialset
from comgrasp.analysis.statistics.stats import summarize
from comgrasp.dataset.trialset import load_trials
from comgrasp.errors import ComgraspError, ImportDataError
from comgrasp.owner_mark import MARK_FILE
from comgrasp.recorder import SessionRecorder
from comgrasp.reports import ReportOptions, build_report, render_report
from comgrasp.reports.mesh import footprint_outline, parse_stl
from comgrasp.reports.tables import fmt
from comgrasp.sim.objects import get_object, write_stl
from conftest_reports import record_session
from cpu_kinds import other_cpu_environment
from same_bytes import digest, without_new_marks

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "datasets" / "fixtures"
REPORTS = REPO / "reports"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
OPTIONS = ReportOptions(seed=0, n_boot=200)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("report_sessions")
    return {
        "major": record_session(root / "major"),
        "grid": record_session(root / "grid", strategy=wk.STRATEGY_GRID),
    }


@pytest.fixture(scope="module")
def ablation_file(sessions: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    grid = AblationGrid(
        alpha=(0.01, 0.05, 0.1), gamma=(0.95,), reward={"r_stable_bonus": (50, -2000)}
    )
    frame = ablate_trialset(load_trials([sessions["major"]]), grid)
    out = tmp_path_factory.mktemp("ablation") / "ablation.parquet"
    frame.write_parquet(out)
    return out


@pytest.fixture(scope="module")
def major_report(
    sessions: dict[str, Path], ablation_file: Path, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    out = tmp_path_factory.mktemp("report_major")
    render_report([sessions["major"]], out, ablation=ablation_file, options=OPTIONS)
    return out


@pytest.fixture(scope="module")
def grid_report(sessions: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report_grid")
    render_report([sessions["grid"]], out, options=OPTIONS)
    return out


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_report_writes_markdown_html_tables_and_figures(major_report: Path) -> None:
    names = set(_files(major_report))
    assert {"report.md", "report.html", "provenance.json"} <= names
    assert {"tables/per_action.csv", "tables/qtable.csv", "tables/com.csv"} <= names
    assert {"figures/basin.png", "figures/learning_major.png", "figures/com_major.png"} <= names
    assert {"figures/ablation_heatmap.png", "tables/ablation.csv"} <= names
    for name in names:
        if name.endswith(".png"):
            assert (major_report / name).read_bytes().startswith(PNG_SIGNATURE)
    md = (major_report / "report.md").read_text()
    assert "max |replayed - logged Q| = 0)" in md  # the replay reproduces the logged Q
    for png in sorted(n for n in names if n.endswith(".png")):
        assert f"]({png})" in md


def test_per_action_table_follows_table_5_1(major_report: Path, sessions: dict[str, Path]) -> None:
    table = pl.read_csv(major_report / "tables" / "per_action.csv")
    ts = load_trials([sessions["major"]])
    expected = summarize(ts.trials, by="action", phase="train", candidates=ts.candidates)
    assert table["action"].to_list() == [0, 1, 2, 3, 4]
    assert table.filter(~pl.col("valid"))["action"].to_list() == [3, 4]
    assert table.filter(pl.col("selected"))["action"].to_list() == [expected.best]
    # validation columns only for a*, and they hold the validation trials
    val = table.filter(pl.col("validate_n").is_not_null())
    assert val["action"].to_list() == [expected.best]
    assert val["validate_n"].item() == 3
    rows = {r.key: r for r in expected.rows}
    best = rows[expected.best]  # type: ignore[index]
    got = table.filter(pl.col("selected")).row(0, named=True)
    assert got["train_n"] == best.n
    assert got["train_reward_mean"] == pytest.approx(best.reward.mean)
    assert got["train_reward_se"] == pytest.approx(best.reward.se)
    assert best.reward.ci95 is not None
    assert got["train_reward_ci_lo"] == pytest.approx(best.reward.ci95[0])
    md = (major_report / "report.md").read_text()
    assert "| 3 | invalid (collision) | 0 | not executed |" in md
    assert "Actions that cannot be told apart from a* = " in md and "Wilson 95%" in md
    assert "Validation (a* only) N" in md


def test_grid_tables_follow_tables_5_2_and_5_3(grid_report: Path) -> None:
    train = pl.read_csv(grid_report / "tables" / "grid_train.csv")
    assert train.height == 12
    invalid = train.filter(~pl.col("valid")).select("cell_i", "cell_j").rows()
    assert invalid == [(0, 0), (3, 2)]
    selected = train.filter(pl.col("selected")).select("cell_i", "cell_j").rows()
    assert len(selected) == 1
    val = pl.read_csv(grid_report / "tables" / "grid_validate.csv")
    assert val.select("cell_i", "cell_j").rows() == selected
    assert val["stats_n"].to_list() == [3]
    assert {"figures/grid_heatmap.png", "figures/basin_grid.png"} <= set(_files(grid_report))


def test_grid_table_lists_tested_cells_and_invalid_ones_as_not_executed(
    grid_report: Path,
) -> None:
    train = pl.read_csv(grid_report / "tables" / "grid_train.csv")
    md = (grid_report / "report.md").read_text()
    table_52 = md.split("(Table 5.2).**", 1)[1].split("CSV: `tables/grid_train.csv`", 1)[0]
    rows = [ln for ln in table_52.splitlines() if ln.startswith("| ") and "Cell i" not in ln]
    tested = train.filter(pl.col("valid") & (pl.col("stats_n").fill_null(0) > 0))
    invalid = train.filter(~pl.col("valid"))
    assert len(rows) == tested.height + invalid.height
    for i, j in invalid.select("cell_i", "cell_j").rows():
        assert any(
            r.startswith(f"| {i} | {j} | invalid") and "| 0 | not executed |" in r for r in rows
        )
    assert invalid["stats_n"].null_count() == invalid.height  # nothing executed, nothing counted
    untried = train.height - tested.height - invalid.height
    assert "—: not measured" in table_52
    assert ("left out (listed in the CSV)" in table_52) == (untried > 0)


def test_report_has_session_header_constants_and_readable_q_keys(
    major_report: Path, sessions: dict[str, Path]
) -> None:
    md = (major_report / "report.md").read_text()
    header = pl.read_csv(major_report / "tables" / "sessions.csv")
    assert header.columns[:4] == ["session", "object", "strategy", "placements"]
    row = header.row(0, named=True)
    assert row["train_trials"] > 0 and row["validate_trials"] == 3
    constants = pl.read_csv(major_report / "tables" / "constants.csv")
    named = set(zip(constants["group"], constants["name"], strict=True))
    (config,) = load_trials([sessions["major"]]).configs.values()
    logged = {
        (group, name)
        for group in ("qlearning", "policy", "reward", "stability")
        for name in config.get(group, {})
    }
    assert ("qlearning", "alpha") in logged and logged == named
    assert "| Session | Placement | Action / cell | Q | Visits |" in md
    assert "|yaw=" not in md.split("## Q-table snapshot", 1)[1].split("##", 1)[0]


def test_state_keys_read_as_placement_and_cell() -> None:
    from comgrasp.reports.tables import state_parts

    assert state_parts("bar_a|yaw=315|off=5") == ("bar_a, yaw 315°, offset 5 mm", "")
    assert state_parts("hammer_a|yaw=0|off=0|i=2|j=1|nx=6|ny=5") == (
        "hammer_a, yaw 0°, offset 0 mm",
        "(2, 1)",
    )
    assert state_parts("legacy-state-7") == ("legacy-state-7", "")


def test_figures_come_as_svg_beside_a_200_dpi_png(major_report: Path) -> None:
    import struct

    pngs = sorted((major_report / "figures").glob("*.png"))
    assert pngs
    for png in pngs:
        svg = png.with_suffix(".svg")
        assert svg.is_file(), svg.name
        text = svg.read_text()
        assert text.lstrip().startswith("<?xml") and "<dc:date>" not in text
        data = png.read_bytes()
        at = data.index(b"pHYs")
        per_m = struct.unpack(">I", data[at + 4 : at + 8])[0]
        assert round(per_m * 0.0254) == 200, png.name
    md = (major_report / "report.md").read_text()
    assert "`figures/basin.svg`" in md


def test_same_inputs_give_identical_bytes(
    sessions: dict[str, Path], ablation_file: Path, tmp_path: Path
) -> None:
    paths = [sessions["grid"], sessions["major"]]
    render_report(paths, tmp_path / "a", ablation=ablation_file, options=OPTIONS)
    render_report(list(reversed(paths)), tmp_path / "b", ablation=ablation_file, options=OPTIONS)
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert sorted(a) == sorted(b)
    different = [name for name in a if a[name] != b[name]]
    assert different == []


def test_html_is_self_contained(major_report: Path) -> None:
    text = (major_report / "report.html").read_text()
    images = re.findall(r'<img [^>]*src="([^"]+)"', text)
    figures = sorted((major_report / "figures").glob("*.png"))
    assert len(images) == len(figures)
    assert all(src.startswith("data:image/png;base64,") for src in images)
    embedded = {digest(base64.b64decode(src.split(",", 1)[1])) for src in images}
    assert embedded == {digest(p) for p in figures}
    assert "http://" not in text and "https://" not in text
    assert '<table class="report-table stacked" id="table-per_action">' in text


def _html_table(text: str, name: str) -> ET.Element:
    """One report table of report.html as an element tree (the writer escapes as XML)."""
    start = text.index(f'id="table-{name}"')
    start = text.rindex("<table", 0, start)
    return ET.fromstring(text[start : text.index("</table>", start) + len("</table>")])


def _css(text: str) -> str:
    return text.split("<style>", 1)[1].split("</style>", 1)[0]


def test_table_5_1_stacks_training_over_validation_in_html(major_report: Path) -> None:
    """As wide as one part: the Training and Validation parts are row groups, one above the
    other, under one header (side by side it was about 1,900 px wide)."""
    table = _html_table((major_report / "report.html").read_text(), "per_action")
    heads = [th.text for th in table.findall("./thead/tr/th")]
    assert heads[:3] == ["Action", "Status", "N"] and len(heads) == 7
    parts = table.findall("./tbody")
    labels = [
        "".join(th.itertext()) for p in parts for th in p.findall("./tr[@class='part-heading']/th")
    ]
    assert labels == ["Training", "Validation (a* only)"]
    rows = [[r for r in p.findall("./tr") if r.get("class") != "part-heading"] for p in parts]
    assert [len(r) for r in rows] == [5, 1]  # every action; validation of a* only
    assert all(len(r.findall("./td")) == 7 for part in rows for r in part)
    (validated,) = rows[1]
    assert validated.get("class") == "selected"
    assert "".join(validated.findall("./td")[2].itertext()) == "3"


def test_every_html_table_scrolls_inside_its_own_box(major_report: Path) -> None:
    text = (major_report / "report.html").read_text()
    assert re.search(r"\.table-scroll \{[^}]*overflow-x: auto", _css(text))
    tables = re.findall(r"(<div class=\"table-scroll\">\n)?<table", text)
    assert tables and all(tables), "a table outside a scrolling box"


def test_html_text_columns_are_left_aligned_numbers_right(major_report: Path) -> None:
    text = (major_report / "report.html").read_text()
    css = _css(text)
    assert ".text { text-align: left; }" in css and ".num { text-align: right; }" in css
    assert "text-align: right" not in css.split(".num {", 1)[0]  # no default right alignment
    table = _html_table(text, "per_action")
    heads = {th.text: th.get("class") for th in table.findall("./thead/tr/th")}
    assert heads["Status"] == "text" and heads["N"] == "num"
    for row in table.findall("./tbody/tr"):
        cells = row.findall("./td")
        if len(cells) == 7:
            assert cells[1].get("class") == "text"  # status
            assert cells[2].get("class") == "num"  # N
            assert all(c.get("class") == "num" for c in cells[3:])  # numbers and dashes
    q = _html_table(text, "qtable")
    for row in q.findall("./tbody/tr"):
        kinds = [c.get("class") for c in row.findall("./td")]
        assert kinds == ["text", "text", "text", "num", "num"]  # session, placement, choice


def test_results_come_before_the_constants_and_provenance(major_report: Path) -> None:
    md = (major_report / "report.md").read_text()
    html_text = (major_report / "report.html").read_text()
    for headings in (
        re.findall(r"^## (.+)$", md, flags=re.M),
        re.findall(r"<h2>([^<]+)</h2>", html_text),
    ):
        assert headings[0] == "Sessions"
        assert headings[-2:] == ["Constants", "Provenance"]
        results = headings[1:-2]
        assert "Major axis: per-action summary" in results
        assert "Reward and learning ablation" in results


def test_com_table_shows_millimetres(major_report: Path) -> None:
    md = (major_report / "report.md").read_text()
    com = md.split("**CoM estimate.**", 1)[1].split("CSV: `tables/com.csv`", 1)[0]
    header = next(ln for ln in com.splitlines() if ln.startswith("| Session"))
    assert "Truth (mm)" in header and "Estimate (mm)" in header
    assert "(m)" not in header
    row = pl.read_csv(major_report / "tables" / "com.csv").row(0, named=True)
    assert f"| {1000 * row['truth_x_m']:.1f} |" in com  # the CSV keeps metres


def test_figures_show_at_the_size_their_text_was_drawn_for(major_report: Path) -> None:
    """Each image at half its 200-dpi pixels (100 CSS px per inch), so a figure's 8-9 pt
    text reads at 11-12.5 px, as the page's own text."""
    text = (major_report / "report.html").read_text()
    shown = re.findall(r'<img alt="([^"]+)" width="(\d+)" height="(\d+)"', text)
    assert len(shown) == len(re.findall(r"<img ", text))
    assert sorted(name for name, _, _ in shown) == sorted(
        p.stem for p in (major_report / "figures").glob("*.png")
    )
    for name, width, height in shown:
        png = (major_report / "figures" / f"{name}.png").read_bytes()
        w, h = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
        assert (int(width), int(height)) == (round(w / 2), round(h / 2)), name


def test_learning_curves_mark_invalid_trials_apart(
    grid_report: Path, sessions: dict[str, Path]
) -> None:
    trials = load_trials([sessions["grid"]]).trials
    n_invalid = trials.filter(~pl.col("is_valid")).height
    assert n_invalid > 0
    md = (grid_report / "report.md").read_text()
    assert f"Grey triangles: {n_invalid} trial(s) of an invalid choice (R_invalid" in md


def test_ablation_section_names_the_swept_sessions(
    major_report: Path, sessions: dict[str, Path], ablation_file: Path
) -> None:
    md = (major_report / "report.md").read_text()
    assert "Sessions swept: major." in md
    # an ablation of another session (the README's tour) is shown, and said to be one
    other = build_report([sessions["grid"]], ablation=ablation_file, options=OPTIONS)
    (section,) = [s for s in other.sections if s.title == "Reward and learning ablation"]
    assert "Sessions swept: major (major: not among this report's sessions)." in str(
        section.blocks[0]
    )


def test_pngs_carry_no_clock_or_version(major_report: Path) -> None:
    for png in sorted((major_report / "figures").glob("*.png")):
        data = png.read_bytes()
        assert b"Software" not in data
        assert b"tIME" not in data


def test_provenance_hashes_inputs_and_names_no_machine_path(
    major_report: Path, sessions: dict[str, Path], ablation_file: Path
) -> None:
    prov = json.loads((major_report / "provenance.json").read_text())
    names = [d["name"] for d in prov["inputs"]]
    assert names == ["major", "ablation.parquet"]
    session_dir = sessions["major"]
    files = {f["name"]: f["sha256"] for f in prov["inputs"][0]["files"]}
    assert set(files) == {
        p.relative_to(session_dir).as_posix()
        for p in session_dir.rglob("*")
        if p.is_file() and p.name != MARK_FILE  # the data, not comgrasp's ownership mark
    }
    for name, want in files.items():
        assert hashlib.sha256((session_dir / name).read_bytes()).hexdigest() == want
    assert prov["parameters"]["n_boot"] == OPTIONS.n_boot
    assert prov["software"]["comgrasp"]
    for name in ("report.md", "report.html", "provenance.json"):
        text = (major_report / name).read_text()
        assert str(session_dir.parent) not in text
        assert str(ablation_file.parent) not in text


def test_com_table_compares_with_ground_truth(major_report: Path) -> None:
    com = pl.read_csv(major_report / "tables" / "com.csv")
    row = com.row(0, named=True)
    assert row["kind"] == "axis"
    assert row["truth_x_m"] == pytest.approx(float(get_object("bar_a_left").com_m[0]), abs=1e-9)
    if row["identifiable"]:
        assert row["ci_lo_m"] <= row["estimate_x_m"] <= row["ci_hi_m"]
        assert abs(row["estimate_x_m"] - row["truth_x_m"]) < 0.01


def test_ablation_share_matches_the_table(major_report: Path, ablation_file: Path) -> None:
    raw = pl.read_parquet(ablation_file)
    summary = pl.read_csv(major_report / "tables" / "ablation.csv")
    assert summary.columns[:2] == ["alpha", "r_stable_bonus"]
    assert int(summary["configs"].sum()) == raw.height
    for row in summary.iter_rows(named=True):
        part = raw.filter(
            (pl.col("alpha") == row["alpha"]) & (pl.col("r_stable_bonus") == row["r_stable_bonus"])
        )
        share = float(np.mean(part["differs"].cast(pl.Float64).to_numpy()))
        assert row["differs_share"] == pytest.approx(share)
    # a stable bonus of -2000 makes the stable action lose: a* changes there
    changed = summary.filter(pl.col("differs_share") > 0.0)
    assert changed["r_stable_bonus"].unique().to_list() == [-2000.0]


def test_session_without_completed_trials_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "empty"
    with SessionRecorder(
        path, config={"seed": 1, "object_id": "x", "strategy": "major-axis"}
    ) as rec:
        rec.begin_episode(0, stamp_ns=1)
        rec.begin_trial(episode=0, stamp_ns=2)
        rec.end_trial(stamp_ns=3, aborted=True, detail="operator stop")
    with pytest.raises(ComgraspError, match="no"):
        build_report([path], options=OPTIONS)


def test_table_without_outcome_columns_is_a_clear_error(tmp_path: Path) -> None:
    csv = tmp_path / "trials.csv"
    csv.write_text("trial,action,state_key,is_valid\n0,1,s,true\n")
    with pytest.raises(ImportDataError, match="theta_deg"):
        build_report([csv], options=OPTIONS)
    nulls = tmp_path / "nulls.csv"
    header = "trial,action,state_key,is_valid,theta_deg,z_m,delta_theta_deg,delta_z_m,reward"
    nulls.write_text(header + "\n0,1,s,true,,,,,\n")
    with pytest.raises(ComgraspError, match="no completed trials"):
        build_report([nulls], options=OPTIONS)


def test_cli_report_writes_and_fails_in_one_line(sessions: dict[str, Path], tmp_path: Path) -> None:
    run = [sys.executable, "-c", "from comgrasp.cli import main; main()", "report"]
    ok = subprocess.run(
        [*run, str(sessions["grid"]), "--out", str(tmp_path / "r"), "--n-boot", "100"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "r" / "report.html").is_file()
    bad = subprocess.run(
        [*run, str(tmp_path / "missing"), "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().startswith("error:")
    assert "Traceback" not in bad.stderr


def test_fmt_and_stl_helpers() -> None:
    assert fmt(-0.0000001, 3) == "0.000"
    assert fmt(float("nan"), 2) == "—"
    assert fmt(None, 2) == "—"
    tri = parse_stl(write_stl(get_object("tee_a")))
    assert tri.shape[1:] == (3, 3)
    rim = footprint_outline(tri)
    lo, hi = rim.reshape(-1, 2).min(axis=0), rim.reshape(-1, 2).max(axis=0)
    np.testing.assert_allclose(lo, tri[:, :, :2].reshape(-1, 2).min(axis=0), atol=1e-6)
    np.testing.assert_allclose(hi, tri[:, :, :2].reshape(-1, 2).max(axis=0), atol=1e-6)
    ascii_stl = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n"
    ascii_stl += b"vertex 0 1 0\nendloop\nendfacet\nendsolid t\n"
    assert parse_stl(ascii_stl).shape == (1, 3, 3)
    with pytest.raises(ValueError, match="not an STL"):
        parse_stl(b"\x00" * 10)


def test_report_from_a_trials_table(tmp_path: Path) -> None:
    """A trial table (no session, no mesh) still gives the grid tables, heatmap and CoM."""
    from comgrasp.dataset.trialset import synthetic_trials

    table = synthetic_trials(
        np.random.default_rng(1),
        n_trials=48,
        strategy="grid",
        session="syn",
        invalid_cells=((0, 0),),
        n_validate=3,
        dead_zone_m=0.015,  # the friction-limited pivot the CoM estimate models
    )
    csv = tmp_path / "syn.csv"
    table.write_csv(csv)
    render_report([csv], tmp_path / "out", options=OPTIONS)
    names = set(_files(tmp_path / "out"))
    assert {"tables/grid_train.csv", "figures/grid_heatmap.png", "tables/com.csv"} <= names
    com = pl.read_csv(tmp_path / "out" / "tables" / "com.csv").row(0, named=True)
    assert com["identifiable"]
    assert com["estimate_x_m"] == pytest.approx(0.01, abs=0.005)  # synthetic CoM (0.01, 0)
    assert com["estimate_y_m"] == pytest.approx(0.0, abs=0.005)


def _fixture_sessions() -> list[Path]:
    if not FIXTURES.is_dir():
        return []
    return sorted(p for p in FIXTURES.iterdir() if (p / "metadata.yaml").is_file())


@pytest.mark.slow
def test_committed_reports_match_a_regeneration(tmp_path: Path) -> None:
    fixtures = _fixture_sessions()
    if not fixtures:
        pytest.skip("datasets/fixtures/ holds no session yet (run `make fixtures`)")
    committed = sorted(p for p in REPORTS.iterdir() if p.is_dir()) if REPORTS.is_dir() else []
    if not committed:
        pytest.skip("reports/ holds no report yet (run `make reports`)")
    if shutil.which("bash") is None:
        pytest.skip("bash is needed to run scripts/reports.sh")
    out = tmp_path / "reports"
    # On an emulated other CPU kind: reports are promised byte-identical across CPU kinds
    # (docs/determinism.md), so this also checks that promise on the machine the tests run on.
    subprocess.run(
        ["bash", str(REPO / "scripts" / "reports.sh"), str(FIXTURES), str(out)],
        check=True,
        capture_output=True,
        env=other_cpu_environment(),
    )
    assert sorted(p.name for p in committed) == sorted(p.name for p in fixtures)
    for fixture in fixtures:
        kept = _files(REPORTS / fixture.name)
        fresh = without_new_marks(_files(out / fixture.name), kept)
        assert sorted(fresh) == sorted(kept), f"{fixture.name}: files differ; run `make reports`"
        stale = [n for n in fresh if fresh[n] != kept[n]]
        assert stale == [], f"{fixture.name}: {stale} differ from a regeneration; `make reports`"
