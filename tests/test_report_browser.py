"""The HTML report in a real browser: headless Chromium renders it, loads every image, shows
the tables; a screenshot is kept under test-artifacts/."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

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
#: Runs after load and writes what the page shows into the DOM, for --dump-dom to return.
CHECK_SCRIPT = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var out = {
    title: document.title,
    images: imgs.length,
    loaded: imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length,
    tables: Array.prototype.map.call(document.querySelectorAll("table.report-table"),
      function (t) { return [t.id, t.tBodies[0].rows.length]; }),
    headings: document.querySelectorAll("h2").length,
    height: document.body.scrollHeight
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


def test_report_renders_in_headless_chromium(report_dir: Path, tmp_path: Path) -> None:
    chromium = _chromium()
    page = tmp_path / "check.html"
    text = (report_dir / "report.html").read_text()
    page.write_text(text.replace("</body>", CHECK_SCRIPT + "</body>"))
    done = _run(
        [chromium, "--virtual-time-budget=10000", "--dump-dom", page.as_uri()], tmp_path / "p1"
    )
    match = re.search(r'<pre id="comgrasp-checks">([^<]*)</pre>', done.stdout)
    assert match is not None, f"the check script did not run: {done.stderr[-2000:]}"
    checks = json.loads(match.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert checks["title"].startswith("comgrasp report")
    n_figures = len(list((report_dir / "figures").glob("*.png")))
    assert checks["images"] == n_figures > 0
    assert checks["loaded"] == checks["images"]
    tables = dict(checks["tables"])
    assert tables["table-per_action"] == 5
    assert tables["table-grid_train"] == 12
    assert tables["table-grid_validate"] == 1
    assert tables["table-qtable"] > 0
    assert checks["headings"] >= 5
    assert checks["height"] > 2000

    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "report.png"
    shot.unlink(missing_ok=True)
    done = _run(
        [
            chromium,
            "--window-size=1280,2400",
            f"--screenshot={shot}",
            (report_dir / "report.html").as_uri(),
        ],
        tmp_path / "p2",
    )
    assert shot.is_file(), done.stderr[-2000:]
    assert shot.read_bytes().startswith(b"\x89PNG")
    assert shot.stat().st_size > 50_000  # a blank page compresses to a few kB
