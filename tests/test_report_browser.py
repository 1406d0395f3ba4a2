"""The HTML report in a real browser: headless Chromium renders it at a 1,280 px wide window,
loads every image, shows the tables, fits them on the page (or lets them scroll in their own
box), aligns text left and numbers right; a screenshot is kept under test-artifacts/."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from comgrasp import wellknown as wk
from comgrasp.reports import ReportOptions, render_report
from conftest_reports import record_session

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
)
#: The window the layout is checked at: a common laptop page width.
VIEWPORT = (1280, 2400)
#: Runs after load and writes what the page shows into the DOM, for --dump-dom to return.
CHECK_SCRIPT = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var all = Array.prototype.slice.call(document.querySelectorAll("table"));
  function dataRows(body) {
    return Array.prototype.filter.call(body.rows, function (r) {
      return r.className !== "part-heading"; }).length;
  }
  function name(t) { return t.id || t.className; }
  function fits(t) {
    return t.getBoundingClientRect().width <= t.parentElement.clientWidth + 0.5;
  }
  function scrolls(t) {
    var box = t.parentElement, style = getComputedStyle(box).overflowX;
    return (style === "auto" || style === "scroll") &&
      box.getBoundingClientRect().right <= window.innerWidth + 0.5;
  }
  function align(id, col) {
    var cell = document.querySelector("#" + id + " tbody tr:not(.part-heading)").cells[col];
    return getComputedStyle(cell).textAlign;
  }
  var out = {
    title: document.title,
    images: imgs.length,
    loaded: imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length,
    tables: Array.prototype.map.call(document.querySelectorAll("table.report-table"),
      function (t) { return [t.id, Array.prototype.map.call(t.tBodies, dataRows)]; }),
    headings: document.querySelectorAll("h2").length,
    height: document.body.scrollHeight,
    viewport: window.innerWidth,
    pageWidth: document.documentElement.scrollWidth,
    unboxed: all.filter(function (t) { return !fits(t) && !scrolls(t); }).map(name),
    wider: all.filter(function (t) { return !fits(t); }).map(name),
    align: {
      status: align("table-per_action", 1), n: align("table-per_action", 2),
      success: align("table-per_action", 3), session: align("table-qtable", 0),
      q: align("table-qtable", 3)
    }
  };
  var pre = document.createElement("pre");
  pre.id = "comgrasp-checks";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def _chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        pytest.skip("headless Chromium is absent (Debian package `chromium`; `make test` adds it)")
    return found


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("browser")
    sessions = [
        record_session(root / "major"),
        record_session(root / "grid", strategy=wk.STRATEGY_GRID),
    ]
    out = root / "report"
    render_report(sessions, out, options=ReportOptions(n_boot=200))
    return out


def _run(args: list[str], profile: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*args[:1], *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args[1:]],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )


@pytest.fixture(scope="module")
def checks(report_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """What the check script saw of the report in a 1,280 px wide window."""
    chromium = _chromium()
    tmp = tmp_path_factory.mktemp("chromium")
    page = tmp / "check.html"
    text = (report_dir / "report.html").read_text()
    page.write_text(text.replace("</body>", CHECK_SCRIPT + "</body>"))
    window = f"--window-size={VIEWPORT[0]},{VIEWPORT[1]}"
    done = _run(
        [chromium, window, "--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
        tmp / "profile",
    )
    match = re.search(r'<pre id="comgrasp-checks">([^<]*)</pre>', done.stdout)
    assert match is not None, f"the check script did not run: {done.stderr[-2000:]}"
    found: dict[str, Any] = json.loads(match.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    return found


def test_report_renders_in_headless_chromium(report_dir: Path, checks: dict[str, Any]) -> None:
    assert checks["title"].startswith("comgrasp report")
    n_figures = len(list((report_dir / "figures").glob("*.png")))
    assert checks["images"] == n_figures > 0
    assert checks["loaded"] == checks["images"]
    tables = dict(checks["tables"])
    assert tables["table-per_action"] == [5, 1]  # training: every action; validation: a*
    assert tables["table-grid_train"] == [12]
    assert tables["table-grid_validate"] == [1]
    assert tables["table-qtable"][0] > 0
    assert checks["headings"] >= 5
    assert checks["height"] > 2000


def test_report_fits_a_1280_px_page(checks: dict[str, Any]) -> None:
    """No sideways scrolling of the page; every table fits its box or scrolls inside it;
    Table 5.1 fits outright; text columns read left-aligned, numbers right-aligned."""
    assert checks["viewport"] == VIEWPORT[0]
    assert checks["pageWidth"] <= checks["viewport"]
    assert checks["unboxed"] == []
    assert "table-per_action" not in checks["wider"]
    assert checks["align"] == {
        "status": "left",
        "n": "right",
        "success": "right",
        "session": "left",
        "q": "right",
    }


def test_report_screenshot_at_1280_px(report_dir: Path, tmp_path: Path) -> None:
    chromium = _chromium()
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "report.png"
    shot.unlink(missing_ok=True)
    done = _run(
        [
            chromium,
            f"--window-size={VIEWPORT[0]},{VIEWPORT[1]}",
            f"--screenshot={shot}",
            (report_dir / "report.html").as_uri(),
        ],
        tmp_path / "profile",
    )
    assert shot.is_file(), done.stderr[-2000:]
    assert shot.read_bytes().startswith(b"\x89PNG")
    assert shot.stat().st_size > 50_000  # a blank page compresses to a few kB
