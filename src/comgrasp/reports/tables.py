"""The report's tables in the layouts of the seed's Tables 5.1, 5.2 and 5.3, plus SE and CIs.

Seed file 000_9de0d789c8269500.txt, section 5.2: Table 5.1 is per action (training columns,
validation columns for a* only, invalid actions marked); Tables 5.2 / 5.3 are per grid cell
(training, and validation of the selected cell only). Each table is kept twice: as numbers
(a polars frame, written as CSV) and as display strings (markdown and HTML), so the CSV stays
machine-readable while the page stays readable.
"""

from __future__ import annotations

import html
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import polars as pl

from comgrasp.analysis.statistics.stats import GroupStats, Key, MetricSummary, Summary

DASH = "—"


@dataclass(frozen=True)
class ReportTable:
    """One table: numbers for CSV, display strings for markdown/HTML.

    ``groups``: optional header groups over the display columns, as (label, span) pairs
    whose spans add up to the number of columns (Table 5.1's Training / Validation). The
    markdown puts them side by side; the HTML stacks parts with the same headers after an
    unlabelled group of key columns (:func:`stacked_parts`), so the page stays narrow.
    """

    name: str
    title: str
    caption: str
    data: pl.DataFrame
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    groups: tuple[tuple[str, int], ...] = field(default=())

    def __post_init__(self) -> None:
        if not self.name.replace("_", "").isalnum():
            msg = f"table name must be a plain file stem, got {self.name!r}"
            raise ValueError(msg)
        width = len(self.header)
        bad = [i for i, r in enumerate(self.rows) if len(r) != width]
        if bad:
            msg = f"{self.name}: rows {bad} do not have {width} cells"
            raise ValueError(msg)
        if self.groups and sum(span for _, span in self.groups) != width:
            msg = f"{self.name}: header groups span {self.groups}, not {width} columns"
            raise ValueError(msg)


# -- formatting ------------------------------------------------------------------------------


def fmt(x: float | None, digits: int) -> str:
    """A number with fixed digits; a dash for missing or NaN (no '-0.000')."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return DASH
    text = f"{x:.{digits}f}"
    if text.lstrip("-").strip("0.") == "":
        text = text.lstrip("-")
    return text


def fmt_metric(m: MetricSummary, digits: int, scale: float = 1.0, *, absolute: bool = False) -> str:
    """``mean ± SE [lo, hi]`` (parts omitted where N is too small), values times ``scale``
    (1000: metres shown in mm); ``absolute``: the interval of a value >= 0 stops at 0."""
    if m.mean is None:
        return DASH
    text = fmt(scale * m.mean, digits)
    if m.se is not None:
        text += f" ± {fmt(scale * m.se, digits)}"
    if m.ci95 is not None:
        lo = max(0.0, m.ci95[0]) if absolute else m.ci95[0]
        text += f" [{fmt(scale * lo, digits)}, {fmt(scale * m.ci95[1], digits)}]"
    return text


def fmt_success(g: GroupStats) -> str:
    """``rate% [Wilson lo, hi]``."""
    if g.success_rate is None:
        return DASH
    text = fmt(100.0 * g.success_rate, 1)
    if g.success_wilson95 is not None:
        lo, hi = g.success_wilson95
        text += f" [{fmt(100.0 * lo, 1)}, {fmt(100.0 * hi, 1)}]"
    return text


def key_text(key: Key | None) -> str:
    """An action number or ``(i, j)``."""
    if key is None:
        return DASH
    return f"({key[0]}, {key[1]})" if isinstance(key, tuple) else str(key)


# -- numbers ---------------------------------------------------------------------------------

_METRICS = (("reward", 2), ("dz", 6), ("dpitch", 3))
#: How the markdown/HTML tables show each metric: (name, digits, scale); Δz in mm.
_SHOWN = (("reward", 2, 1.0, False), ("dz", 3, 1000.0, False), ("dpitch", 3, 1.0, True))
#: The metric headers of Tables 5.1-5.3 (Δz signed, in mm; ΔPitch is the absolute Θ).
METRIC_HEADERS = (
    "Success (%) [95% CI]",
    "Avg. Reward ± SE [95% CI]",
    "Avg. Δz (mm) ± SE [95% CI]",
    "Avg. |ΔPitch| (deg) ± SE [95% CI]",
)
#: What the dashes and intervals of Tables 5.1-5.3 mean.
TABLE_NOTES = (
    "Success: Wilson 95% interval; other metrics: mean ± SE (from N ≥ 2), Student-t 95% "
    "interval (from N ≥ 3; for |ΔPitch|, a value ≥ 0, it stops at 0). Δz is signed (mm); "
    "|ΔPitch| is the absolute pitch change Θ. "
    "—: not measured, or too few trials for the part."
)


def _stats_columns(g: GroupStats | None, prefix: str) -> dict[str, Any]:
    """Flat numeric columns of one GroupStats (None: every value null)."""
    out: dict[str, Any] = {
        f"{prefix}_n": None if g is None else g.n,
        f"{prefix}_successes": None if g is None else g.successes,
        f"{prefix}_success_rate": None if g is None else g.success_rate,
        f"{prefix}_success_lo": None,
        f"{prefix}_success_hi": None,
    }
    if g is not None and g.success_wilson95 is not None:
        out[f"{prefix}_success_lo"], out[f"{prefix}_success_hi"] = g.success_wilson95
    for name, _ in _METRICS:
        m: MetricSummary | None = None if g is None else getattr(g, name)
        out[f"{prefix}_{name}_mean"] = None if m is None else m.mean
        out[f"{prefix}_{name}_se"] = None if m is None else m.se
        ci = None if m is None else m.ci95
        out[f"{prefix}_{name}_ci_lo"] = None if ci is None else ci[0]
        out[f"{prefix}_{name}_ci_hi"] = None if ci is None else ci[1]
    return out


def _frame(rows: list[dict[str, Any]]) -> pl.DataFrame:
    return pl.DataFrame(rows, infer_schema_length=None) if rows else pl.DataFrame()


def _display(g: GroupStats | None) -> list[str]:
    if g is None or g.n == 0:
        return [DASH] * 4
    return [
        fmt_success(g),
        *(fmt_metric(getattr(g, n), d, k, absolute=a) for n, d, k, a in _SHOWN),
    ]


# -- Table 5.1 -------------------------------------------------------------------------------


def per_action_table(train: Summary, validate: Summary) -> ReportTable:
    """Table 5.1: per action, training columns and validation columns for a* only."""
    if train.by != "action" or validate.by != "action":
        msg = "per_action_table needs summaries by action"
        raise ValueError(msg)
    best = train.best
    val_rows = {r.key: r for r in validate.rows}
    data: list[dict[str, Any]] = []
    disp: list[tuple[str, ...]] = []
    for g in train.rows:
        selected = g.key == best
        val = val_rows.get(g.key) if selected else None
        data.append(
            {
                "action": g.key,
                "valid": g.valid,
                "invalid_reason": g.invalid_reason,
                "selected": selected,
                "indistinguishable": g.key in train.indistinguishable,
                **_stats_columns(g, "train"),
                **_stats_columns(val, "validate"),
            }
        )
        if not g.valid:
            status = f"invalid ({g.invalid_reason or 'invalid'})"
            cells = ["0", "not executed", DASH, DASH, DASH, DASH, DASH, DASH, DASH, DASH]
            disp.append((str(g.key), status, *cells))
            continue
        status = "a* (selected)" if selected else "valid"
        if g.key in train.indistinguishable:
            status += ", ≈ a*"
        val_cells = [str(val.n) if val else DASH, *_display(val)]
        disp.append((str(g.key), status, str(g.n), *_display(g), *val_cells))
    header = (
        "Action",
        "Status",
        "N",
        *METRIC_HEADERS,
        "N",
        *METRIC_HEADERS,
    )
    caption = (
        f"Layout of the seed's Table 5.1. a* = {key_text(best)} by the "
        "rule (success rate, mean R, -|mean Δz|, -mean |ΔPitch|); validation columns only for "
        "a*; ≈ a*: cannot be told apart from a*. Invalid actions are not executed (N = 0). "
        + TABLE_NOTES
    )
    return ReportTable(
        "per_action",
        "Per-action summary (Table 5.1)",
        caption,
        _frame(data),
        header,
        tuple(disp),
        (("", 2), ("Training", 5), ("Validation (a* only)", 5)),
    )


# -- Tables 5.2 and 5.3 ----------------------------------------------------------------------


def grid_table(summary: Summary, *, validation_of: Summary | None = None) -> ReportTable:
    """Table 5.2 (training, every cell) or, with ``validation_of``, Table 5.3.

    Table 5.3 has the one row of the cell selected in ``validation_of`` (the training
    summary), filled from ``summary`` (the validation summary); dashes when not executed.
    """
    if summary.by != "cell":
        msg = "grid_table needs a summary by cell"
        raise ValueError(msg)
    rows_by_key = {r.key: r for r in summary.rows}
    if validation_of is None:
        best = summary.best
        keys: Sequence[Key] = [r.key for r in summary.rows]
        name, title = "grid_train", "Grid training summary (Table 5.2)"
    else:
        best = validation_of.best
        keys = [] if best is None else [best]
        name, title = "grid_validate", "Grid validation summary (Table 5.3)"
    ties = set(summary.indistinguishable) if validation_of is None else set()
    data: list[dict[str, Any]] = []
    disp: list[tuple[str, ...]] = []
    untried = 0
    for key in keys:
        g = rows_by_key.get(key)
        i, j = key if isinstance(key, tuple) else (key, 0)
        selected = key == best
        valid = True if g is None else g.valid
        reason = "" if g is None else g.invalid_reason
        executed = g if valid else None  # an invalid cell logs R_invalid without a grasp
        data.append(
            {
                "cell_i": i,
                "cell_j": j,
                "valid": valid,
                "invalid_reason": reason,
                "selected": selected,
                "indistinguishable": key in ties,
                **_stats_columns(executed, "stats"),
            }
        )
        if not valid:
            status = f"invalid ({reason})" if reason else "invalid"
            disp.append((str(i), str(j), status, "0", "not executed", DASH, DASH, DASH))
            continue
        if validation_of is None and (g is None or g.n == 0):
            untried += 1  # the seed's Table 5.2 lists the tested cells; the CSV has them all
            continue
        status = "selected" if selected else "valid" + (", ≈ a*" if key in ties else "")
        n_text = "0" if g is None else str(g.n)
        disp.append((str(i), str(j), status, n_text, *_display(g)))
    header = ("Cell i", "Cell j", "Status", "Trials", *METRIC_HEADERS)
    if validation_of is None:
        left_out = (
            f" {untried} valid cell(s) not tried in training are left out (listed in the CSV)."
            if untried
            else ""
        )
        caption = (
            f"Layout of the seed's Table 5.2, the tested cells; selected cell "
            f"(i*, j*) = {key_text(best)}; ≈ a*: cannot be told apart from it. Invalid cells "
            "are not executed (0 trials): the learner records R_invalid for them without a "
            f"grasp.{left_out} " + TABLE_NOTES
        )
    else:
        caption = (
            f"Layout of the seed's Table 5.3: only the selected cell "
            f"(i*, j*) = {key_text(best)} is executed. " + TABLE_NOTES
        )
    return ReportTable(name, title, caption, _frame(data), header, tuple(disp))


# -- Q-table, CoM, ablation ------------------------------------------------------------------


def qtable_table(rows: Sequence[dict[str, Any]]) -> ReportTable:
    """Q-table snapshot: one row per (session, state, slot) that was updated."""
    ordered = sorted(rows, key=lambda r: (str(r["session"]), str(r["state"]), int(r["action"])))
    disp = []
    for r in ordered:
        placement, cell = state_parts(str(r["state"]))
        choice = f"cell {cell}" if cell else f"action {r['action']}"
        disp.append((str(r["session"]), placement, choice, fmt(float(r["q"]), 3), str(r["visits"])))
    return ReportTable(
        "qtable",
        "Q-table snapshot",
        "Final Q of every updated (state, action): replay of each session's logged trial "
        "sequence with its logged settings (the learning-curve captions give the largest "
        "difference to the logged Q). Placement: the object, its yaw bin and the offset bin "
        "of the state; grid states are one cell each (the CSV keeps the raw state keys).",
        _frame([dict(r) for r in ordered]),
        ("Session", "Placement", "Action / cell", "Q", "Visits"),
        tuple(disp),
    )


def state_parts(state: str) -> tuple[str, str]:
    """A Q-table state key as (placement, cell): ``"bar_a, yaw 315°, offset 0 mm"`` and
    ``"(0, 2)"`` (empty for major-axis states); an unknown layout is returned as is."""
    head, *fields = state.split("|")
    values = dict(f.split("=", 1) for f in fields if "=" in f)
    if "yaw" not in values:
        return state, ""
    placement = f"{head}, yaw {values['yaw']}°, offset {values.get('off', '0')} mm"
    cell = f"({values['i']}, {values['j']})" if "i" in values and "j" in values else ""
    return placement, cell


def _mm(x: float | None) -> str:
    """A length in metres shown in mm (0.1 mm: the estimates' resolution)."""
    return fmt(None if x is None else 1000.0 * x, 1)


def _mm_pair(xy: Sequence[float] | None) -> str:
    return DASH if xy is None else f"({_mm(xy[0])}, {_mm(xy[1])})"


def _mm_interval(ci: Sequence[float] | None) -> str:
    return DASH if ci is None else f"[{_mm(ci[0])}, {_mm(ci[1])}]"


def com_table(estimates: Sequence[tuple[str, dict[str, Any]]]) -> ReportTable:
    """CoM estimates (``to_json`` of each) against the ground truth when known; shown in mm
    as every length of the report (the CSV keeps metres)."""
    data: list[dict[str, Any]] = []
    disp: list[tuple[str, ...]] = []
    for session, est in estimates:
        if est["kind"] == "axis":
            value, ci = _mm(est["com_offset_m"]), est["ci_m"]
            truth, err = _mm(est["truth_m"]), _mm(est["error_m"])
            row: dict[str, Any] = {
                "session": session,
                "kind": "axis",
                "identifiable": est["identifiable"],
                "reason": est["reason"],
                "estimate_x_m": est["com_offset_m"],
                "estimate_y_m": None,
                "ci_lo_m": None if ci is None else ci[0],
                "ci_hi_m": None if ci is None else ci[1],
                "truth_x_m": est["truth_m"],
                "truth_y_m": None,
                "n": est["n"],
            }
            ci_text = _mm_interval(ci)
        else:
            xy, tr, er = est["com_xy_m"], est["truth_xy_m"], est["error_xy_m"]
            value, truth, err = _mm_pair(xy), _mm_pair(tr), _mm_pair(er)
            cx, cy = est["ci_x_m"], est["ci_y_m"]
            ci_text = (
                DASH if cx is None or cy is None else f"x {_mm_interval(cx)}, y {_mm_interval(cy)}"
            )
            row = {
                "session": session,
                "kind": "grid",
                "identifiable": est["identifiable"],
                "reason": est["reason"],
                "estimate_x_m": None if xy is None else xy[0],
                "estimate_y_m": None if xy is None else xy[1],
                "ci_lo_m": None,
                "ci_hi_m": None,
                "truth_x_m": None if tr is None else tr[0],
                "truth_y_m": None if tr is None else tr[1],
                "n": est["n"],
            }
        data.append(row)
        status = "identifiable" if est["identifiable"] else f"not identifiable: {est['reason']}"
        disp.append((session, est["kind"], str(est["n"]), value, ci_text, truth, err, status))
    return ReportTable(
        "com",
        "CoM estimate",
        "CoM from the signed in-hand pitch (mm; major axis: offset along the axis; grid: "
        "object frame x, y) by the friction-pivot model, its interval (grid: the box on the "
        "object), against the ground truth when known. The CSV keeps metres.",
        _frame(data),
        (
            "Session",
            "Kind",
            "N",
            "Estimate (mm)",
            "Interval (mm)",
            "Truth (mm)",
            "Error (mm)",
            "Note",
        ),
        tuple(disp),
    )


def ablation_table(summary: pl.DataFrame, axes: Sequence[str]) -> ReportTable:
    """Share of configurations whose a* differs from the baseline, per value of ``axes``."""
    disp = tuple(
        (
            *(fmt(float(row[a]), 4) for a in axes),
            str(row["configs"]),
            fmt(100.0 * float(row["differs_share"]), 1),
        )
        for row in summary.iter_rows(named=True)
    )
    return ReportTable(
        "ablation",
        "Ablation: configurations that change a*",
        "Share (%) of configurations (over the other swept values and sessions) whose a* "
        "differs from the session's logged settings.",
        summary,
        (*axes, "Configurations", "a* changes (%)"),
        disp,
    )


# -- writers ---------------------------------------------------------------------------------


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(table: ReportTable) -> str:
    """A GitHub-flavoured markdown table (header groups as a first line of text)."""
    lines = [f"**{table.title}.** {table.caption}", ""]
    header = list(table.header)
    if table.groups:
        labels: list[str] = []
        for label, span in table.groups:
            labels += [label] + [""] * (span - 1)
        header = [f"{g} {h}".strip() if g else h for g, h in zip(labels, header, strict=True)]
    lines.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
    lines.append("|" + "---|" * len(header))
    for row in table.rows:
        lines.append("| " + " | ".join(_md_cell(c) for c in row) + " |")
    if not table.rows:
        lines.append("| " + " | ".join([DASH] * len(header)) + " |")
    return "\n".join(lines)


#: Cells that stand for a missing number: aligned as their column, never decide it.
FILLERS = frozenset({DASH, "not executed"})
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?%?")
#: What a numeric cell may hold besides numbers: signs, intervals, pairs, axis names.
_NUMERIC_REST = frozenset(" ±[](),;xy")


def is_numeric(text: str) -> bool:
    """A number, ``mean ± SE [lo, hi]``, a pair or an interval: what reads right-aligned."""
    if not any(ch.isdigit() for ch in text):
        return False
    return set(_NUMBER.sub("", text)) <= _NUMERIC_REST


def column_kinds(header: Sequence[str], rows: Sequence[Sequence[str]]) -> tuple[str, ...]:
    """``"num"`` or ``"text"`` per column: the kind most of its cells (fillers aside) are;
    a column of fillers only is numeric (it stands for numbers not there)."""
    kinds = []
    for col in range(len(header)):
        cells = [r[col] for r in rows if r[col] not in FILLERS]
        numeric = sum(is_numeric(c) for c in cells)
        kinds.append("num" if numeric * 2 > len(cells) or not cells else "text")
    return tuple(kinds)


def cell_kind(text: str, column: str) -> str:
    """A cell's alignment: a filler follows its column; other cells follow what they hold
    (a word in a column of numbers, such as a constant's value, is text)."""
    if text in FILLERS:
        return column
    return "num" if is_numeric(text) else "text"


#: Text cells longer than this wrap (a note); shorter ones stay on one line (a status).
WRAP_TEXT_OVER = 32


def _chunks(text: str) -> list[str]:
    """A numeric cell's pieces that must not break inside: each interval with what it
    qualifies (``mean ± SE`` | ``[lo, hi]``; ``x [..],`` | ``y [..]``)."""
    out: list[str] = []
    for part in re.split(r"(?<=\]), ", text):
        if out:
            out[-1] += ","
        for chunk in re.split(r" (?=\[)", part):
            if out and not any(ch.isdigit() for ch in out[-1]):
                out[-1] += " " + chunk
            else:
                out.append(chunk)
    return out


def cell_html(text: str, kind: str, tag: str = "td") -> str:
    """One cell, ``class="num"`` or ``"text"``. A data cell that is numeric is kept in
    pieces that never break inside (:func:`_chunks`), so a narrow page wraps it only
    between them; a long text cell (a note) wraps, a short one (a status) does not."""
    esc = html.escape
    if tag != "td":
        return f'<{tag} class="{kind}">{esc(text)}</{tag}>'
    if kind != "num":
        cls = "text wrap" if len(text) > WRAP_TEXT_OVER else "text"
        return f'<td class="{cls}">{esc(text)}</td>'
    inner = " ".join(f"<span>{esc(c)}</span>" for c in _chunks(text))
    return f'<td class="num">{inner}</td>'


def _row_class(row: Sequence[str]) -> str:
    if any(c.startswith("invalid") for c in row):
        return ' class="invalid"'
    if any(c.startswith(("a* (selected)", "selected")) for c in row):
        return ' class="selected"'
    return ""


def stacked_parts(table: ReportTable) -> tuple[int, list[tuple[str, list[int]]]] | None:
    """(key columns, [(label, columns)]) when the table's header groups can be stacked: a
    first unlabelled group of key columns, then two or more parts with the same headers
    (Table 5.1's Training and Validation); None otherwise."""
    if len(table.groups) < 3 or table.groups[0][0]:
        return None
    n_keys = table.groups[0][1]
    parts: list[tuple[str, list[int]]] = []
    start = n_keys
    for label, span in table.groups[1:]:
        parts.append((label, list(range(start, start + span))))
        start += span
    first = [table.header[c] for c in parts[0][1]]
    if any([table.header[c] for c in cols] != first for _, cols in parts[1:]):
        return None
    return n_keys, parts


def _stacked_html(table: ReportTable, n_keys: int, parts: list[tuple[str, list[int]]]) -> str:
    """The parts one under the other, each a row group under its heading: as wide as one
    part. The first part lists every row; a later one only rows with a value in it."""
    kinds = column_kinds(table.header, table.rows)
    keys = list(range(n_keys))
    shared = keys + parts[0][1]
    width = len(shared)
    out = ["<thead><tr>"]
    out.append("".join(cell_html(table.header[c], kinds[c], "th") for c in shared))
    out.append("</tr></thead>")
    for index, (label, cols) in enumerate(parts):
        rows = [r for r in table.rows if index == 0 or any(r[c] not in FILLERS for c in cols)]
        out.append('<tbody class="part">')
        out.append(
            f'<tr class="part-heading"><th colspan="{width}" scope="rowgroup">'
            f"{html.escape(label)}</th></tr>"
        )
        for row in rows:
            cells = "".join(cell_html(row[c], cell_kind(row[c], kinds[c])) for c in keys + cols)
            out.append(f"<tr{_row_class(row)}>{cells}</tr>")
        if not rows:
            out.append(f'<tr><td class="text" colspan="{width}">{DASH}: no row</td></tr>')
        out.append("</tbody>")
    return "\n".join(out)


def _side_by_side_html(table: ReportTable) -> str:
    kinds = column_kinds(table.header, table.rows)
    out = ["<thead>"]
    if table.groups:
        cells = "".join(
            f'<th colspan="{span}">{html.escape(label)}</th>' for label, span in table.groups
        )
        out.append(f"<tr>{cells}</tr>")
    header = "".join(cell_html(h, k, "th") for h, k in zip(table.header, kinds, strict=True))
    out.append(f"<tr>{header}</tr>")
    out.append("</thead><tbody>")
    for row in table.rows:
        cells = "".join(cell_html(c, cell_kind(c, k)) for c, k in zip(row, kinds, strict=True))
        out.append(f"<tr{_row_class(row)}>{cells}</tr>")
    out.append("</tbody>")
    return "\n".join(out)


def to_html(table: ReportTable) -> str:
    """An HTML table with a caption: text cells ``class="text"`` (left-aligned by the
    report's CSS), numeric ones ``class="num"`` (right-aligned); header groups of parts with
    the same headers (Table 5.1) stacked as row groups, so the table is as wide as one part;
    other header groups as a row of headers above the columns."""
    esc = html.escape
    stacked = stacked_parts(table)
    cls = "report-table stacked" if stacked else "report-table"
    out = [f'<table class="{cls}" id="table-{table.name}">']
    out.append(f"<caption><b>{esc(table.title)}.</b> {esc(table.caption)}</caption>")
    out.append(_stacked_html(table, *stacked) if stacked else _side_by_side_html(table))
    out.append("</table>")
    return "\n".join(out)


def to_csv_bytes(table: ReportTable) -> bytes:
    """The table's numbers as CSV (polars' writer: the same frame gives the same bytes)."""
    buf = io.BytesIO()
    table.data.write_csv(buf)
    return buf.getvalue()


__all__ = [
    "DASH",
    "FILLERS",
    "ReportTable",
    "ablation_table",
    "cell_html",
    "cell_kind",
    "column_kinds",
    "com_table",
    "fmt",
    "fmt_metric",
    "fmt_success",
    "grid_table",
    "is_numeric",
    "key_text",
    "per_action_table",
    "qtable_table",
    "stacked_parts",
    "state_parts",
    "to_csv_bytes",
    "to_html",
    "to_markdown",
]
