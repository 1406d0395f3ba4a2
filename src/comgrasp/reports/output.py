"""Write a built report: report.md, a self-contained report.html, provenance.json,
tables/*.csv and figures/*.png (and *.svg for print).

:func:`render_report` is the entry point (what ``comgrasp report`` calls): build the report
(:func:`comgrasp.reports.render.build_report`), then write it here. The text of both
documents is made from the built report alone, so the same report gives the same bytes.
"""

from __future__ import annotations

import base64
import html
import json
import re
from collections.abc import Sequence
from pathlib import Path

from comgrasp import __version__
from comgrasp.errors import ComgraspError
from comgrasp.reports import figures as figs
from comgrasp.reports import tables as tabs
from comgrasp.reports.render import FigureBlock, Progress, Report, ReportOptions, build_report

_CSS = """
body { font-family: 'DejaVu Sans', Arial, sans-serif; margin: 2em auto; max-width: 1200px;
       color: #222; line-height: 1.4; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; border-bottom: 1px solid #ccc; }
.table-scroll { max-width: 100%; overflow-x: auto; margin: 1em 0; }
table { border-collapse: collapse; font-size: 0.85em; }
caption { caption-side: top; text-align: left; padding-bottom: 0.4em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; vertical-align: top; }
.text { text-align: left; } .num { text-align: right; }
td.text, td.num span { white-space: nowrap; } td.wrap { white-space: normal; min-width: 14em; }
th { background: #f0f0f0; } th[colspan] { text-align: center; }
tr.part-heading th { text-align: left; background: #e4e4e4; }
tr.invalid td { color: #999; font-style: italic; }
tr.selected td { background: #e8f5e9; font-weight: bold; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #444; }
pre { background: #f7f7f7; padding: 0.5em; overflow-x: auto; }
"""


def _is_md_table(text: str) -> bool:
    return text.startswith("| ")


def _scrolling(table_html: str) -> str:
    """A table in its own box that scrolls sideways when the table is wider than the page,
    so the page itself never does."""
    return f'<div class="table-scroll">\n{table_html}\n</div>'


def _md_table_html(text: str) -> str:
    """A small markdown table (the provenance block) as HTML."""
    out: list[str] = []
    for chunk in text.split("\n\n"):
        lines = [ln for ln in chunk.splitlines() if ln.strip()]
        if len(lines) < 2:
            continue
        head = tuple(c.strip() for c in lines[0].strip("|").split("|"))
        rows = [tuple(c.strip().strip("`") for c in ln.strip("|").split("|")) for ln in lines[2:]]
        kinds = tabs.column_kinds(head, rows)
        table = ['<table class="provenance"><thead><tr>']
        table.append("".join(tabs.cell_html(h, k, "th") for h, k in zip(head, kinds, strict=True)))
        table.append("</tr></thead><tbody>")
        for row in rows:
            cells = "".join(
                tabs.cell_html(c, tabs.cell_kind(c, k)) for c, k in zip(row, kinds, strict=True)
            )
            table.append(f"<tr>{cells}</tr>")
        table.append("</tbody></table>")
        out.append(_scrolling("".join(table)))
    return "\n".join(out)


def _png_size(png: bytes) -> tuple[int, int]:
    """(width, height) in pixels from a PNG's IHDR chunk."""
    if png[:8] != b"\x89PNG\r\n\x1a\n" or png[12:16] != b"IHDR":
        msg = "not a PNG"
        raise ValueError(msg)
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


def _figure_html(block: FigureBlock) -> str:
    """A figure at ``DISPLAY_SCALE`` of its pixels (100 CSS px per inch of the figure), so
    its text shows at the size it was drawn for; narrower pages scale it down."""
    esc = html.escape
    width, height = _png_size(block.png)
    shown_w, shown_h = round(width * figs.DISPLAY_SCALE), round(height * figs.DISPLAY_SCALE)
    data = base64.b64encode(block.png).decode("ascii")
    return (
        f'<figure id="fig-{block.name}"><img alt="{esc(block.name)}" width="{shown_w}" '
        f'height="{shown_h}" src="data:image/png;base64,{data}">'
        f"<figcaption>{esc(block.caption)}</figcaption></figure>"
    )


def report_markdown(report: Report) -> str:
    """report.md: figures referenced under figures/, tables inline, CSVs under tables/."""
    lines = [f"# {report.title}", ""]
    lines.append(
        f"Made by comgrasp {__version__}. Numbers: `tables/*.csv`; figures: `figures/*.png` "
        "(for print: `figures/*.svg`)."
    )
    for section in report.sections:
        lines += ["", f"## {section.title}", ""]
        for block in section.blocks:
            if isinstance(block, tabs.ReportTable):
                lines += [tabs.to_markdown(block), "", f"CSV: `tables/{block.name}.csv`", ""]
            elif isinstance(block, FigureBlock):
                lines += [f"![{block.name}](figures/{block.name}.png)", "", block.caption]
                if block.svg:
                    lines[-1] += f" (For print: `figures/{block.name}.svg`.)"
                lines.append("")
            else:
                lines += [block, ""]
    return "\n".join(lines).rstrip() + "\n"


def report_html(report: Report) -> str:
    """report.html: one file, images embedded as base64 data URIs, no external resources."""
    esc = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{esc(report.title)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{esc(report.title)}</h1>",
        f"<p>Made by comgrasp {esc(__version__)}.</p>",
    ]
    for section in report.sections:
        out.append(f"<h2>{esc(section.title)}</h2>")
        for block in section.blocks:
            if isinstance(block, tabs.ReportTable):
                out.append(_scrolling(tabs.to_html(block)))
            elif isinstance(block, FigureBlock):
                out.append(_figure_html(block))
            elif _is_md_table(block):
                out.append(_md_table_html(block))
            else:
                out.append(f"<p>{esc(block)}</p>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


_REPORT_FILE = re.compile(r"\b(tables/[\w.-]+\.csv|figures/[\w.-]+\.(?:png|svg))\b")


def _earlier_report_files(out: Path) -> set[Path]:
    """The tables and figures the report already in ``out`` names (none without one)."""
    try:
        text = (out / "report.md").read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return set()
    return {out / name for name in _REPORT_FILE.findall(text) if (out / name).is_file()}


def write_report(report: Report, out_dir: str | Path) -> list[Path]:
    """Write report.md, report.html, provenance.json, tables/*.csv, figures/*.png and *.svg.

    Tables and figures an earlier report in ``out_dir`` wrote (its ``report.md`` names them)
    and this one does not are removed, so the report's files are exactly this report's; any
    other file in those folders is someone else's and stays.
    """
    out = Path(out_dir)
    try:
        earlier = _earlier_report_files(out)
        (out / "tables").mkdir(parents=True, exist_ok=True)
        (out / "figures").mkdir(parents=True, exist_ok=True)
        files: dict[Path, bytes] = {
            out / "report.md": report_markdown(report).encode("utf-8"),
            out / "report.html": report_html(report).encode("utf-8"),
            out / "provenance.json": (
                json.dumps(report.provenance.to_json(), indent=2, sort_keys=True) + "\n"
            ).encode("utf-8"),
        }
        for table in report.tables:
            files[out / "tables" / f"{table.name}.csv"] = tabs.to_csv_bytes(table)
        for fig in report.figures:
            files[out / "figures" / f"{fig.name}.png"] = bytes(fig.png)
            if fig.svg:
                files[out / "figures" / f"{fig.name}.svg"] = fig.svg
        for stale in sorted(earlier - set(files)):
            stale.unlink(missing_ok=True)
        for path in sorted(files):
            path.write_bytes(files[path])
    except OSError as err:
        raise ComgraspError(f"{out}: cannot write the report: {err}") from None
    return sorted(files)


def render_report(
    paths: Sequence[str | Path],
    out_dir: str | Path,
    *,
    ablation: str | Path | None = None,
    options: ReportOptions | None = None,
    progress: Progress | None = None,
) -> list[Path]:
    """Build the report of ``paths`` and write it to ``out_dir``; returns the files written."""
    report = build_report(paths, ablation=ablation, options=options, progress=progress)
    return write_report(report, out_dir)


__all__ = ["render_report", "report_html", "report_markdown", "write_report"]
