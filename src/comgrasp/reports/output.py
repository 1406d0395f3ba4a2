"""Write a built report: report.md, a self-contained report.html, provenance.json,
tables/*.csv and figures/*.png (and *.svg for print), and the report's mark.

:func:`render_report` is the entry point: check the folder (:func:`check_report_folder`),
build the report (:func:`comgrasp.reports.render.build_report`), then write it here
(``comgrasp report`` takes the same steps one by one). The text of both
documents is made from the built report alone, so the same report gives the same bytes.

The folder's ``.comgrasp-owner.json`` (:mod:`comgrasp.owner_mark`) lists every file the report
wrote with its sha256. A later report replaces, or removes when it no longer writes them,
only files listed there whose bytes are still the listed ones; any other file in the folder
is someone else's and is never replaced or removed (the report is refused when it would have
to replace one). Its id is derived from that list, so the same report gives the same mark.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Final

from comgrasp import __version__
from comgrasp.errors import ComgraspError
from comgrasp.owner_mark import KIND_REPORT, MARK_FILE, Mark, files_mark, read_mark, write_mark
from comgrasp.progress_types import LabelDoneTotalProgress
from comgrasp.reports import figures as figs
from comgrasp.reports import tables as tabs
from comgrasp.reports.render import FigureBlock, Report, ReportOptions, build_report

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


#: The files every report writes, whatever its sections.
REPORT_FILES: Final = ("report.md", "report.html", "provenance.json")
_FOLDERS: Final = ("tables", "figures")


def _earlier_mark(out: Path) -> Mark | None:
    """The mark of the report already in ``out`` (None without one); ComgraspError when a
    file of that name is there and is no report's mark (someone else's: never replaced)."""
    path = out / MARK_FILE
    if not (path.exists() or path.is_symlink()):
        return None
    mark, why = read_mark(path)
    if mark is not None and mark.kind == KIND_REPORT:
        return mark
    if mark is not None:
        why = f"it marks a comgrasp {mark.kind}"
    msg = f"{path}: not the mark of a comgrasp report ({why}); refusing to replace it"
    raise ComgraspError(msg)


def _refuse_foreign(out: Path, names: list[str], mark: Mark | None) -> None:
    """ComgraspError naming the first of ``names`` that exists in ``out`` and is not an
    unchanged file of the earlier report (its mark lists it with its present bytes)."""
    for folder in _FOLDERS:
        if (out / folder).is_symlink() or (out / folder).is_file():
            msg = f"{out / folder}: is not a folder of a report; refusing to write into it"
            raise ComgraspError(msg)
    foreign = [
        name
        for name in names
        if ((out / name).exists() or (out / name).is_symlink())
        and (mark is None or not mark.owns(out, name))
    ]
    if foreign:
        more = f"; {len(foreign) - 1} more such file(s)" if len(foreign) > 1 else ""
        why = "no report mark" if mark is None else f"changed or not listed in its {MARK_FILE}"
        msg = (
            f"{out / foreign[0]}: exists and was not written by a comgrasp report ({why}{more}); "
            "refusing to replace it (remove it yourself or pick another folder)"
        )
        raise ComgraspError(msg)


def check_report_folder(out_dir: str | Path) -> None:
    """Refuse, before a report is built, a folder whose files it would have to replace and
    that are not an earlier report's (the files every report writes; the rest is checked
    when the report is written)."""
    out = Path(out_dir)
    if out.is_dir():
        _refuse_foreign(out, list(REPORT_FILES), _earlier_mark(out))


def write_report(report: Report, out_dir: str | Path) -> list[Path]:
    """Write report.md, report.html, provenance.json, tables/*.csv, figures/*.png and *.svg,
    and the folder's mark listing them.

    Files the earlier report in ``out_dir`` wrote (its mark lists them, unchanged) and this
    one does not are removed, so the report's files are exactly this report's; any other file
    is someone else's and stays, and one this report would have to replace is refused.
    """
    out = Path(out_dir)
    files: dict[str, bytes] = {
        "report.md": report_markdown(report).encode("utf-8"),
        "report.html": report_html(report).encode("utf-8"),
        "provenance.json": (
            json.dumps(report.provenance.to_json(), indent=2, sort_keys=True) + "\n"
        ).encode("utf-8"),
    }
    for table in report.tables:
        files[f"tables/{table.name}.csv"] = tabs.to_csv_bytes(table)
    for fig in report.figures:
        files[f"figures/{fig.name}.png"] = bytes(fig.png)
        if fig.svg:
            files[f"figures/{fig.name}.svg"] = fig.svg
    digests = {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}
    try:
        earlier = _earlier_mark(out) if out.is_dir() else None
        _refuse_foreign(out, sorted(files), earlier)
        old = earlier.files if earlier is not None else ()
        stale = sorted(
            {p for p, _ in old if p not in files and earlier is not None and earlier.owns(out, p)}
        )
        for folder in _FOLDERS:
            (out / folder).mkdir(parents=True, exist_ok=True)
        # until every file is written the mark lists their old and new bytes: a run cut
        # short between two files leaves every file recognised as the report's

        write_mark(out / MARK_FILE, files_mark(KIND_REPORT, [*old, *digests.items()]))
        for name in sorted(files):
            (out / name).write_bytes(files[name])
        for name in stale:
            (out / name).unlink(missing_ok=True)
        write_mark(out / MARK_FILE, files_mark(KIND_REPORT, digests))
    except OSError as err:
        raise ComgraspError(f"{out}: cannot write the report: {err}") from None
    return sorted(out / name for name in files)


def render_report(
    paths: Sequence[str | Path],
    out_dir: str | Path,
    *,
    ablation: str | Path | None = None,
    options: ReportOptions | None = None,
    progress: LabelDoneTotalProgress | None = None,
) -> list[Path]:
    """Build the report of ``paths`` and write it to ``out_dir``; returns the files written.

    A folder holding files the report would replace that are not an earlier report's is
    refused before the report is built.
    """
    check_report_folder(out_dir)
    report = build_report(paths, ablation=ablation, options=options, progress=progress)
    return write_report(report, out_dir)


__all__ = [
    "REPORT_FILES",
    "check_report_folder",
    "render_report",
    "report_html",
    "report_markdown",
    "write_report",
]
