"""Build a report from recordings and write report.md, a self-contained report.html,
tables/*.csv and figures/*.png.

Everything the report shows is computed by the analysis package (stats, ablation, com); this
module only arranges it. Determinism: sessions, keys and files are sorted, figures are
deterministic PNGs, no clock is read, no machine path is written, so the same inputs give
the same bytes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from comgrasp.analysis.com.estimate import (
    AxisComEstimate,
    GridComEstimate,
    com_from_trials,
    truth_xy,
)
from comgrasp.analysis.com.options import COM_DEFAULTS
from comgrasp.analysis.learning.ablation import LearningReplay, replay_trialset
from comgrasp.analysis.learning.ablation_share import (
    best_change_share,
    changed_fraction,
    share_grid,
)
from comgrasp.analysis.learning.basin import (
    axis_basin,
    final_q,
    grid_column_basin,
    grid_geometry,
    grid_shape,
    strategy_rows,
)
from comgrasp.analysis.learning.q_history import max_logged_q_difference, q_curves
from comgrasp.analysis.pipeline import load_trials
from comgrasp.analysis.statistics.stats import (
    Summary,
    executed,
    summarize_table,
)
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.trialset import TrialSet, missing_note
from comgrasp.errors import ReplayError
from comgrasp.progress_types import LabelDoneTotalProgress
from comgrasp.reports import figures as figs
from comgrasp.reports import tables as tabs
from comgrasp.reports.inputs import SessionExtras, read_ablation_table, session_extras
from comgrasp.reports.mesh import footprint_outline, object_mesh
from comgrasp.reports.provenance import Provenance, collect_provenance, provenance_markdown


@dataclass(frozen=True, slots=True)
class ReportOptions:
    """Parameters of a report: bootstrap size and seed of the CoM intervals, and the
    ``NAME=VALUE`` stability / reward overrides the trials are read under."""

    seed: int = COM_DEFAULTS.seed
    n_boot: int = COM_DEFAULTS.n_boot
    stability: tuple[str, ...] = ()
    reward: tuple[str, ...] = ()
    #: Leave out the trials whose file is missing or damaged (the report says which)
    #: instead of refusing to report on the sessions.
    allow_damaged: bool = False

    def __post_init__(self) -> None:
        if self.n_boot < 10:
            msg = f"n_boot must be >= 10, got {self.n_boot}"
            raise ValueError(msg)
        if self.seed < 0:
            msg = f"seed must be >= 0, got {self.seed}"
            raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class FigureBlock:
    """A figure of the report: file stem, caption, PNG bytes (200 dpi) and SVG bytes (for
    print; the figure functions return both, :class:`figs.FigureBytes`)."""

    name: str
    caption: str
    png: bytes
    svg: bytes = b""

    def __post_init__(self) -> None:
        if not self.svg and isinstance(self.png, figs.FigureBytes):
            object.__setattr__(self, "svg", self.png.svg)


Block = str | tabs.ReportTable | FigureBlock


@dataclass(frozen=True)
class Section:
    """A heading and its blocks (paragraphs, tables, figures) in order."""

    title: str
    blocks: tuple[Block, ...]


@dataclass(frozen=True)
class Report:
    """A built report, ready to write."""

    title: str
    sections: tuple[Section, ...]
    provenance: Provenance
    tables: tuple[tabs.ReportTable, ...] = field(default=())
    figures: tuple[FigureBlock, ...] = field(default=())
    #: The note on trials left out (damaged files), "" when none was.
    missing_note: str = ""


# -- inputs ----------------------------------------------------------------------------------


def _check_trials(ts: TrialSet, names: str) -> pl.DataFrame:
    done = executed(ts.trials, None)
    if done.height == 0:
        msg = (
            f"{names}: no completed trials with an outcome ({ts.trials.height} trial(s) read, "
            "none with reward or stability metrics)"
        )
        raise ReplayError(msg)
    return done


def _candidates_of(ts: TrialSet, sessions: Sequence[str]) -> pl.DataFrame | None:
    if ts.candidates is None or not ts.candidates.height:
        return None
    out = ts.candidates.filter(pl.col("session").is_in(list(sessions)))
    return out if out.height else None


# -- what the numbers came from -------------------------------------------------------------

#: The config groups whose constants shape the report's numbers, in the order shown.
CONSTANT_GROUPS = (
    ("qlearning", "Q-learning"),
    ("policy", "epsilon-greedy schedule (epsilon after each choice: max(min, epsilon * decay))"),
    ("reward", "reward constants"),
    ("stability", "stability measurement"),
)


def _session_header(ts: TrialSet, names: Sequence[str]) -> tabs.ReportTable:
    """Per session: object, strategy, placements, trials per phase, seed and source."""
    data: list[dict[str, Any]] = []
    disp: list[tuple[str, ...]] = []
    for name in names:
        part = ts.trials.filter(pl.col("session") == name)
        cfg = ts.configs.get(name, {})
        objects = sorted({str(o) for o in part["object_id"].drop_nulls().to_list()})
        strategies = sorted({str(o) for o in part["strategy"].drop_nulls().to_list()})
        row = {
            "session": name,
            "object": ", ".join(objects) or str(cfg.get("object_id", "")),
            "strategy": ", ".join(strategies) or str(cfg.get("strategy", "")),
            "placements": int(part["episode"].n_unique()) if "episode" in part.columns else None,
            "placement_mode": cfg.get("placement"),
            "train_trials": executed(part, "train").filter(pl.col("is_valid")).height,
            "validate_trials": executed(part, "validate").filter(pl.col("is_valid")).height,
            "seed": cfg.get("seed"),
            "source": cfg.get("source"),
        }
        data.append(row)
        placements = "—" if row["placements"] is None else str(row["placements"])
        if row["placement_mode"]:
            placements += f" ({row['placement_mode']})"
        disp.append(
            (
                name,
                str(row["object"] or "—"),
                str(row["strategy"] or "—"),
                placements,
                str(row["train_trials"]),
                str(row["validate_trials"]),
                "—" if row["seed"] is None else str(row["seed"]),
                "—" if not row["source"] else str(row["source"]),
            )
        )
    return tabs.ReportTable(
        "sessions",
        "Sessions",
        "What was recorded: executed trials per phase (training, then validation of a* only; "
        "invalid candidates are not executed and not counted); source: twin (the digital "
        "twin), ros2 (a live lab session) or an import; "
        "—: not recorded (a trial table carries no session config).",
        pl.DataFrame(data, infer_schema_length=None),
        (
            "Session",
            "Object",
            "Strategy",
            "Placements",
            "Training trials",
            "Validation trials",
            "Seed",
            "Source",
        ),
        tuple(disp),
    )


def _constants_table(ts: TrialSet, names: Sequence[str]) -> tabs.ReportTable:
    """Every constant that shaped the numbers, one column per session."""
    rows: list[tuple[str, str]] = []
    for group, _ in CONSTANT_GROUPS:
        fields: set[str] = set()
        for name in names:
            section = ts.configs.get(name, {}).get(group)
            if isinstance(section, Mapping):
                fields.update(str(k) for k in section)
        rows.extend((group, f) for f in sorted(fields))
    data: list[dict[str, Any]] = []
    disp: list[tuple[str, ...]] = []
    for group, field_name in rows:
        values = []
        for name in names:
            section = ts.configs.get(name, {}).get(group)
            value = section.get(field_name) if isinstance(section, Mapping) else None
            values.append("—" if value is None else _constant_text(value))
        data.append({"group": group, "name": field_name, **dict(zip(names, values, strict=True))})
        disp.append((group, field_name, *values))
    described = "; ".join(f"{g}: {text}" for g, text in CONSTANT_GROUPS)
    return tabs.ReportTable(
        "constants",
        "Constants",
        "The logged constants of each session (its config record), in SI units as named "
        f"(_m: metres, _deg: degrees). {described}. Replays, tables and figures use them "
        "unless a caption says otherwise; —: not recorded.",
        pl.DataFrame(data, infer_schema_length=None) if data else pl.DataFrame(),
        ("Group", "Constant", *names),
        tuple(disp),
    )


def _constant_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _ties_text(summary: Summary, what: str) -> str:
    """The keys that cannot be told apart from a*, with the rule."""
    ties = ", ".join(tabs.key_text(k) for k in summary.indistinguishable) or "none"
    return (
        f"{what} that cannot be told apart from a* = {tabs.key_text(summary.best)}: {ties}. "
        "Rule: a valid, executed key whose Wilson 95% interval of the success rate overlaps "
        "a*'s; the training data cannot rank it below a*, which the seed's rule (success "
        "rate, then mean R, -|mean Δz|, -mean |ΔPitch|) still picks."
    )


# -- learning --------------------------------------------------------------------------------


def _learning_section(
    replays: Sequence[LearningReplay], trials: pl.DataFrame
) -> tuple[list[Block], list[dict[str, Any]]]:
    blocks: list[Block] = []
    q_rows: list[dict[str, Any]] = []
    for rep in sorted(replays, key=lambda r: r.sequence.session):
        seq = rep.sequence
        for row in rep.result.table.rows():
            q_rows.append({"session": seq.session, **row})
        part = trials.filter(pl.col("session") == seq.session)
        phase_of = dict(zip(part["trial"].to_list(), part["phase"].to_list(), strict=True))
        phases = [str(phase_of.get(int(t), "train")) for t in seq.trials]
        invalid = [not bool(v) for v in seq.is_valid]
        png = figs.learning_curves_figure(
            seq.session, seq.trials, phases, rep.result.rewards, q_curves(rep), invalid=invalid
        )
        best = tabs.key_text(rep.best)
        diff = max_logged_q_difference(rep, part)
        gap = (
            "no logged Q to compare" if diff is None else f"max |replayed - logged Q| = {diff:.3g}"
        )
        caption = (
            f"Learning curves of {seq.session}: reward of each trial and Q of each "
            f"action/cell after it (replay of the logged sequence with the logged settings; "
            f"greedy choice {best}; {gap}).{_invalid_note(invalid)}"
        )
        blocks.append(FigureBlock(f"learning_{_stem(seq.session)}", caption, png))
    return blocks, q_rows


def _invalid_note(invalid: Sequence[bool]) -> str:
    """What the reward panel does with invalid trials, when there are any."""
    n = sum(invalid)
    if not n:
        return ""
    return (
        f" Grey triangles: {n} trial(s) of an invalid choice (R_invalid, no grasp); where "
        "their reward lies outside the executed trials' range they are drawn at the edge of "
        "the reward axis, off scale, so that they do not set it."
    )


def _stem(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name) or "session"


# -- basin and CoM ---------------------------------------------------------------------------


def _axis_marks(est: AxisComEstimate | None) -> figs.ComMarks:
    if est is None:
        return figs.ComMarks()
    return figs.ComMarks(
        est.com_offset_m if est.identifiable else None,
        est.ci_m if est.identifiable else None,
        est.truth_m,
    )


def _thresholds(ts: TrialSet, session: str) -> tuple[float, float]:
    """(theta_stab_deg, z_stab_m) of a session's logged reward constants (else the seed's)."""
    reward = SessionConfig.from_mapping(ts.configs.get(session), source=session).reward
    return reward.theta_stab_deg, reward.z_stab_m


_BASIN_NOTE = (
    "Intervals of these absolute values stop at 0; dotted: the stability thresholds of the "
    "reward (theta_stab_deg, z_stab_m)."
)


def _basin_major(
    trials: pl.DataFrame,
    summary: Summary,
    est: AxisComEstimate | None,
    title: str,
    thresholds: tuple[float, float] = (5.0, 0.005),
) -> FigureBlock | None:
    points = axis_basin(trials, summary)
    if points is None:
        return None
    png = figs.basin_figure(
        title,
        points.x,
        list(points.labels),
        list(points.theta),
        list(points.z),
        _axis_marks(est),
        theta_stab_deg=thresholds[0],
        z_stab_m=thresholds[1],
    )
    caption = (
        "Stability basin along the major axis: mean Θ and Z per action against its grasp "
        "offset, with 95% intervals (±SE when N < 3); the CoM estimate (green, with its "
        f"interval) and the ground truth (dashed) where known. {_BASIN_NOTE}"
    )
    return FigureBlock("basin", caption, png)


def _com_axis_figure(trials: pl.DataFrame, name: str, est: AxisComEstimate) -> FigureBlock:
    part = trials.filter((pl.col("session") == name) & pl.col("is_valid"))
    offs = part["grasp_offset"].cast(pl.Float64).fill_null(np.nan).to_numpy()
    pitch = part["delta_theta_deg"].cast(pl.Float64).fill_null(np.nan).to_numpy()
    png = figs.com_axis_figure(
        name,
        offs,
        pitch,
        slope_deg_per_m=est.slope_deg_per_m,
        intercept_deg=est.intercept_deg,
        marks=_axis_marks(est),
    )
    note = "" if est.identifiable else f" Not identifiable: {est.reason}."
    caption = (
        f"CoM of {name} from the signed pitch: Δθ against the grasp offset, the friction-pivot "
        f"model's estimate and interval; the Theil-Sen line for comparison.{note}"
    )
    return FigureBlock(f"com_{_stem(name)}", caption, png)


# -- grid ------------------------------------------------------------------------------------


def _grid_blocks(
    trials: pl.DataFrame,
    train: Summary,
    replays: Sequence[LearningReplay],
    extras: Mapping[str, SessionExtras],
    estimates: Mapping[str, AxisComEstimate | GridComEstimate],
    thresholds: tuple[float, float] = (5.0, 0.005),
) -> list[Block]:
    sessions = sorted(set(trials["session"].to_list()))
    name = sessions[0]
    part = trials.filter(pl.col("session") == name)
    keys: list[tuple[int, int]] = [r.key for r in train.rows if isinstance(r.key, tuple)]
    nx, ny = grid_shape(part, keys)
    extra = extras.get(name)
    obj = dict(extra.objects) if extra else {}
    mesh = object_mesh(extra.attachments, obj) if extra else None
    tri = None if mesh is None else mesh[1]
    geometry = grid_geometry(nx, ny, tri, obj, part)
    x0, y0, cx, cy, metric = (
        geometry.x_min,
        geometry.y_min,
        geometry.cell_x,
        geometry.cell_y,
        geometry.metric,
    )
    q_of = final_q(replays, name)
    cells = []
    for r in train.rows:
        if not isinstance(r.key, tuple):
            continue
        i, j = r.key
        cells.append(
            figs.GridCell(
                i,
                j,
                x0 + i * cx,
                y0 + j * cy,
                cx,
                cy,
                r.valid,
                r.success_rate,
                q_of.get(r.key),
                r.key == train.best,
            )
        )
    est = estimates.get(name)
    est_xy = est.com_xy_m if isinstance(est, GridComEstimate) and est.identifiable else None
    truth = truth_xy(obj)
    if not metric:  # cell-index units: no CoM marks
        est_xy, truth = None, None
    outline = None if tri is None else tri[:, :, :2]
    rim = None if tri is None else footprint_outline(tri)
    png = figs.grid_heatmap_figure(
        name,
        cells,
        outline,
        rim_xy=rim,
        com_truth_xy=truth,
        com_estimate_xy=est_xy,
        units="m" if metric else "cells",
    )
    where = "the object's footprint (grey: projected mesh)" if tri is not None else "the grid"
    caption = (
        f"Success rate (upper) and final Q (lower) per cell of {name} over {where}; hatched: "
        "invalid; light grey with a dash: not tried; bold: the selected cell; star: CoM ground "
        "truth; cross: CoM estimate where identifiable. A label that does not fit its cell "
        "shows the value only, or nothing (Table 5.2 has every number)."
    )
    blocks: list[Block] = [FigureBlock("grid_heatmap", caption, png)]
    points = grid_column_basin(trials, keys, geometry)
    if points is not None:
        marks = figs.ComMarks(
            None if est_xy is None else est_xy[0], None, None if truth is None else truth[0]
        )
        png = figs.basin_figure(
            name,
            points.x,
            list(points.labels),
            list(points.theta),
            list(points.z),
            marks,
            xlabel="cell centre x, object frame (mm)" if metric else "grid column i",
            x_scale=1000.0 if metric else 1.0,
            x_span_m=(x0, x0 + nx * cx),
            theta_stab_deg=thresholds[0],
            z_stab_m=thresholds[1],
        )
        caption = (
            "Stability basin over the grid: mean Θ and Z per grid column i (pooled over j) "
            "against the column's x, with 95% intervals, over the grid's whole width; CoM x "
            f"(truth dashed). {_BASIN_NOTE}"
        )
        blocks.append(FigureBlock("basin_grid", caption, png))
    return blocks


# -- ablation --------------------------------------------------------------------------------


def _ablation_sessions(df: pl.DataFrame, report_sessions: Sequence[str]) -> str:
    """Which sessions the ablation swept, and whether the report shows them."""
    if "session" not in df.columns:
        return ""
    swept = sorted({str(v) for v in df["session"].drop_nulls().to_list()})
    if not swept:
        return ""
    others = [s for s in swept if s not in set(report_sessions)]
    text = f" Sessions swept: {', '.join(swept)}"
    if others:
        text += f" ({', '.join(others)}: not among this report's sessions)"
    return text + "."


def _ablation_blocks(df: pl.DataFrame, report_sessions: Sequence[str] = ()) -> list[Block]:
    axes, summary = best_change_share(df)
    table = tabs.ablation_table(summary, axes)
    grid = share_grid(summary, axes)
    x_name, y_name = grid.x_name, grid.y_name
    png = figs.ablation_heatmap_figure(
        x_name, list(grid.x_values), y_name, list(grid.y_values), grid.share
    )
    n_cfg = int(df.height)
    changed = changed_fraction(df)
    text = (
        f"{n_cfg} configuration rows; a* differs from the logged settings' a* in "
        f"{100 * changed:.1f}% of them.{_ablation_sessions(df, report_sessions)}"
    )
    caption = f"Share of configurations whose a* changes, over {x_name} and {y_name}."
    return [text, FigureBlock("ablation_heatmap", caption, png), table]


# -- assembling ------------------------------------------------------------------------------


def build_report(
    paths: Sequence[str | Path],
    *,
    ablation: str | Path | None = None,
    options: ReportOptions | None = None,
    progress: LabelDoneTotalProgress | None = None,
    catalog: str | Path | None = None,
) -> Report:
    """Compute every table and figure of the report of ``paths`` (sessions or tables);
    ``catalog``: where a session attaching no mesh finds its object's (by hash);
    ``progress(step, done, total)`` is called after each step."""
    options = options if options is not None else ReportOptions()
    path_list = sorted({Path(p) for p in paths}, key=lambda p: p.as_posix())
    if not path_list:
        raise ReplayError("no input given")
    steps = ["load", "tables", "learning", "com", "grid", "ablation", "provenance"]
    done = 0

    def step(name: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(name, done, len(steps))

    ts = load_trials(
        path_list,
        stability=options.stability,
        reward=options.reward,
        allow_damaged=options.allow_damaged,
    )
    names = ", ".join(sorted(set(ts.trials["session"].to_list())))
    trials = _check_trials(ts, names)
    extras = session_extras(path_list, catalog)
    step("load")

    session_names = sorted(set(ts.trials["session"].to_list()))
    missing = missing_note(ts.missing)
    sections: list[Section] = [
        Section(
            "Sessions",
            (
                _session_header(ts, session_names),
                *([f"{missing[0].upper()}{missing[1:]}."] if missing else []),
            ),
        )
    ]
    major = strategy_rows(trials, grid=False)
    grid = strategy_rows(trials, grid=True)
    summaries: dict[str, Summary] = {}
    if major.height:
        sess = sorted(set(major["session"].to_list()))
        cands = _candidates_of(ts, sess)
        summaries["major"] = summarize_table(
            major, by="action", phase="train", candidates=cands, configs=ts.configs
        )
        val = summarize_table(major, by="action", phase="validate", configs=ts.configs)
        table = tabs.per_action_table(summaries["major"], val)
        ties = _ties_text(summaries["major"], "Actions")
        sections.append(Section("Major axis: per-action summary", (table, ties)))
    if grid.height:
        sess = sorted(set(grid["session"].to_list()))
        cands = _candidates_of(ts, sess)
        summaries["grid"] = summarize_table(
            grid, by="cell", phase="train", candidates=cands, configs=ts.configs
        )
        val = summarize_table(grid, by="cell", phase="validate", configs=ts.configs)
        t52 = tabs.grid_table(summaries["grid"])
        t53 = tabs.grid_table(val, validation_of=summaries["grid"])
        ties = _ties_text(summaries["grid"], "Cells")
        sections.append(Section("Grid: per-cell summaries", (t52, ties, t53)))
    step("tables")

    replays = replay_trialset(ts)
    curve_blocks, q_rows = _learning_section(replays, trials)
    sections.append(Section("Q-table snapshot", (tabs.qtable_table(q_rows),)))
    sections.append(Section("Learning curves", tuple(curve_blocks)))
    step("learning")

    rng = np.random.default_rng(options.seed)
    estimates = dict(
        com_from_trials(
            ts.trials, objects=ts.objects, configs=ts.configs, rng=rng, n_boot=options.n_boot
        )
    )
    est_items = sorted(estimates.items())
    basin: list[Block] = []
    if major.height:
        first = sorted(set(major["session"].to_list()))[0]
        est = estimates.get(first)
        axis_est = est if isinstance(est, AxisComEstimate) else None
        fig = _basin_major(major, summaries["major"], axis_est, first, _thresholds(ts, first))
        if fig is not None:
            basin.append(fig)
        for name, e in est_items:
            if isinstance(e, AxisComEstimate) and name in set(major["session"].to_list()):
                basin.append(_com_axis_figure(major, name, e))
    basin.append(tabs.com_table([(n, e.to_json()) for n, e in est_items]))
    step("com")
    if grid.height:
        first_grid = sorted(set(grid["session"].to_list()))[0]
        basin[:0] = _grid_blocks(
            grid, summaries["grid"], replays, extras, estimates, _thresholds(ts, first_grid)
        )
    sections.append(Section("Stability basin and CoM", tuple(basin)))
    step("grid")

    ablation_path = Path(ablation) if ablation is not None else None
    if ablation_path is not None:
        if not ablation_path.is_file():
            raise ReplayError(f"{ablation_path}: no such ablation table")
        sections.append(
            Section(
                "Reward and learning ablation",
                tuple(_ablation_blocks(read_ablation_table(ablation_path), session_names)),
            )
        )
    step("ablation")

    # what the numbers came from closes the report, after the results it qualifies
    sections.append(Section("Constants", (_constants_table(ts, session_names),)))

    inputs: list[Path] = [*path_list, *([ablation_path] if ablation_path else [])]
    params: dict[str, Any] = {
        "seed": options.seed,
        "n_boot": options.n_boot,
        "ablation": ablation_path.name if ablation_path else None,
        "inputs": [p.name for p in path_list],
    }
    prov = collect_provenance(inputs, parameters=params)
    sections.append(Section("Provenance", (provenance_markdown(prov),)))
    step("provenance")

    all_tables = tuple(b for s in sections for b in s.blocks if isinstance(b, tabs.ReportTable))
    all_figs = tuple(b for s in sections for b in s.blocks if isinstance(b, FigureBlock))
    title = f"comgrasp report: {names}"
    return Report(title, tuple(sections), prov, all_tables, all_figs, missing)


__all__ = [
    "Block",
    "FigureBlock",
    "Report",
    "ReportOptions",
    "Section",
    "build_report",
]
