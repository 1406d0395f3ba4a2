"""Build a report from recordings and write report.md, a self-contained report.html,
tables/*.csv and figures/*.png.

Everything the report shows is computed by the analysis package (stats, ablation, com); this
module only arranges it. Determinism: sessions, keys and files are sorted, figures are
deterministic PNGs, no clock is read, no machine path is written, so the same inputs give
the same bytes.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from comgrasp import __version__
from comgrasp.analysis.ablation import LearningReplay, choice_values, replay_trialset
from comgrasp.analysis.com import AxisComEstimate, GridComEstimate, com_from_trials, truth_xy
from comgrasp.analysis.pipeline import load
from comgrasp.analysis.reward import field_names
from comgrasp.analysis.stats import Key, Summary, executed, mean_ci, summarize
from comgrasp.analysis.trial_tables import TABLE_SUFFIXES, TrialSet
from comgrasp.errors import ComgraspError, ReplayError
from comgrasp.reports import figures as figs
from comgrasp.reports import tables as tabs
from comgrasp.reports.mesh import footprint_outline, object_mesh
from comgrasp.reports.provenance import Provenance, collect_provenance, provenance_markdown

#: ``progress(step, done, total)``: called after each step of :func:`build_report`.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True, slots=True)
class ReportOptions:
    """Parameters of a report: bootstrap size and seed of the CoM intervals, and the
    ``NAME=VALUE`` stability / reward overrides the trials are read under."""

    seed: int = 0
    n_boot: int = 1000
    stability: tuple[str, ...] = ()
    reward: tuple[str, ...] = ()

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


# -- inputs ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _SessionExtras:
    attachments: Mapping[str, bytes]
    objects: Mapping[str, Any]


def _session_extras(paths: Sequence[Path]) -> dict[str, _SessionExtras]:
    """Attachments (meshes) of every session among ``paths`` (tables have none)."""
    from comgrasp.analysis.session import open_sessions

    dirs = [p for p in paths if not (p.is_file() and p.suffix in TABLE_SUFFIXES)]
    if not dirs:
        return {}
    out: dict[str, _SessionExtras] = {}
    for s in open_sessions(dirs):
        obj = dict(s.metadata.get("comgrasp.object", {}))
        out[s.name] = _SessionExtras(dict(s.attachments), obj)
    return out


def _check_trials(ts: TrialSet, names: str) -> pl.DataFrame:
    done = executed(ts.trials, None)
    if done.height == 0:
        msg = (
            f"{names}: no completed trials with an outcome ({ts.trials.height} trial(s) read, "
            "none with reward or stability metrics)"
        )
        raise ReplayError(msg)
    return done


def _strategy_rows(trials: pl.DataFrame, grid: bool) -> pl.DataFrame:
    is_grid = pl.col("strategy") == "grid"
    return trials.filter(is_grid if grid else ~is_grid)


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


def _choice_label(key: Key) -> str:
    return f"({key[0]},{key[1]})" if isinstance(key, tuple) else f"a{key}"


def q_curves(rep: LearningReplay) -> dict[str, NDArray[np.float64]]:
    """Q of each choice (action or cell) after every replayed trial (step function)."""
    seq, res = rep.sequence, rep.result
    n = seq.slots.shape[0]
    q_init = res.table.params.q_init
    out: dict[str, NDArray[np.float64]] = {}
    for key, s, a in zip(seq.choices, seq.choice_state, seq.choice_slot, strict=True):
        hit = (seq.state_index == s) & (seq.slots == a)
        curve = np.full(n, q_init)
        current = q_init
        for t in range(n):
            if hit[t]:
                current = float(res.q_after[t])
            curve[t] = current
        out[_choice_label(key)] = curve
    return out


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
        png = figs.learning_curves_figure(
            seq.session, seq.trials, phases, rep.result.rewards, q_curves(rep)
        )
        best = tabs.key_text(rep.best)
        logged_of = dict(zip(part["trial"].to_list(), part["q_after"].to_list(), strict=True))
        logged = np.array(
            [np.nan if logged_of.get(int(t)) is None else logged_of[int(t)] for t in seq.trials]
        )
        diff = np.abs(rep.result.q_after - logged)
        gap = (
            f"max |replayed - logged Q| = {float(np.nanmax(diff)):.3g}"
            if np.isfinite(diff).any()
            else "no logged Q to compare"
        )
        caption = (
            f"Learning curves of {seq.session}: reward of each trial and Q of each "
            f"action/cell after it (replay of the logged sequence with the logged settings; "
            f"greedy choice {best}; {gap})."
        )
        blocks.append(FigureBlock(f"learning_{_stem(seq.session)}", caption, png))
    return blocks, q_rows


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
    reward = ts.configs.get(session, {}).get("reward")
    reward = reward if isinstance(reward, Mapping) else {}
    return float(reward.get("theta_stab_deg", 5.0)), float(reward.get("z_stab_m", 0.005))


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
    train = trials.filter((pl.col("phase") == "train") & pl.col("is_valid"))
    keys = [r.key for r in summary.rows if r.valid and r.n > 0]
    xs: list[float] = []
    labels: list[str] = []
    theta = []
    z = []
    for key in keys:
        part = train.filter(pl.col("action") == key)
        offs = part["grasp_offset"].drop_nulls().to_numpy()
        if not part.height or not offs.size:
            continue
        xs.append(float(np.mean(offs)))
        labels.append(f"a{key}")
        theta.append(mean_ci(part["theta_deg"].fill_null(np.nan).to_numpy()))
        z.append(mean_ci(part["z_m"].fill_null(np.nan).to_numpy()))
    if not xs:
        return None
    png = figs.basin_figure(
        title,
        np.array(xs),
        labels,
        theta,
        z,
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


def _spacing(index: NDArray[np.float64], coord: NDArray[np.float64], n: int) -> tuple[float, float]:
    """(lower edge, cell size) along one axis from per-trial cell indices and grasp coordinates.

    Least squares of coord ≈ edge + (index + 0.5) * size over the trials (the samples jitter
    around the cell centres, seed 4.1.2).
    """
    if np.unique(index).size < 2:
        return float(np.mean(coord)) - 0.5, 1.0
    a = np.column_stack([np.ones_like(index), index + 0.5])
    (edge, size), *_ = np.linalg.lstsq(a, coord, rcond=None)
    return float(edge), float(size)


def _grid_geometry(
    nx: int,
    ny: int,
    tri: NDArray[np.float64] | None,
    obj: Mapping[str, Any],
    trials: pl.DataFrame,
) -> tuple[float, float, float, float, bool]:
    """(x_min, y_min, cell_x, cell_y, metric) of the nx x ny grid over the footprint.

    From the mesh (the grid generator's layout), else the object's bounds, else the logged
    grasp points in the object frame; else cell-index units (``metric`` False).
    """
    if tri is not None:
        from comgrasp.grasping.candidates import GridParams, grid_layout

        verts = tri.reshape(-1, 3)
        try:
            layout = grid_layout(verts, GridParams(n_target_x=nx, n_target_y=ny))
        except ValueError:
            layout = None
        if layout is not None and (layout.nx, layout.ny) == (nx, ny):
            return layout.x_min, layout.y_min, layout.cell_x_m, layout.cell_y_m, True
        lo, hi = verts[:, :2].min(axis=0), verts[:, :2].max(axis=0)
        cx, cy = float(hi[0] - lo[0]) / nx, float(hi[1] - lo[1]) / ny
        return float(lo[0]), float(lo[1]), cx, cy, True
    bounds = obj.get("bounds_m")
    if bounds is not None:
        lo_b, hi_b = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
        cx, cy = float(hi_b[0] - lo_b[0]) / nx, float(hi_b[1] - lo_b[1]) / ny
        return float(lo_b[0]), float(lo_b[1]), cx, cy, True
    cols = ("cell_i", "cell_j", "grasp_x_obj_m", "grasp_y_obj_m")
    if all(c in trials.columns for c in cols):
        pts = trials.select(cols).drop_nulls().filter(pl.col("grasp_x_obj_m").is_not_nan())
        if pts.height >= 2:
            arr = pts.cast(pl.Float64).to_numpy()
            x0, cx = _spacing(arr[:, 0], arr[:, 2], nx)
            y0, cy = _spacing(arr[:, 1], arr[:, 3], ny)
            if cx > 0 and cy > 0:
                return x0, y0, cx, cy, True
    return 0.0, 0.0, 1.0, 1.0, False


def _grid_blocks(
    trials: pl.DataFrame,
    train: Summary,
    replays: Sequence[LearningReplay],
    extras: Mapping[str, _SessionExtras],
    estimates: Mapping[str, AxisComEstimate | GridComEstimate],
    thresholds: tuple[float, float] = (5.0, 0.005),
) -> list[Block]:
    sessions = sorted(set(trials["session"].to_list()))
    name = sessions[0]
    part = trials.filter(pl.col("session") == name)
    nx = int(part["nx"].fill_null(0).max() or 0)  # type: ignore[arg-type,unused-ignore]
    ny = int(part["ny"].fill_null(0).max() or 0)  # type: ignore[arg-type,unused-ignore]
    keys: list[tuple[int, int]] = [r.key for r in train.rows if isinstance(r.key, tuple)]
    if nx <= 0 or ny <= 0:
        nx = max((k[0] for k in keys), default=0) + 1
        ny = max((k[1] for k in keys), default=0) + 1
    extra = extras.get(name)
    obj = dict(extra.objects) if extra else {}
    mesh = object_mesh(extra.attachments, obj) if extra else None
    tri = None if mesh is None else mesh[1]
    x0, y0, cx, cy, metric = _grid_geometry(nx, ny, tri, obj, part)
    q_of: dict[Key, float] = {}
    for rep in replays:
        if rep.sequence.session == name:
            values = choice_values(rep.sequence, rep.result)
            q_of = {k: float(v) for k, v in zip(rep.sequence.choices, values, strict=True)}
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
        f"Success rate and final Q per cell of {name} over {where}; hatched: invalid; bold: "
        "the selected cell; star: CoM ground truth; cross: CoM estimate where identifiable."
    )
    blocks: list[Block] = [FigureBlock("grid_heatmap", caption, png)]
    theta = []
    z = []
    xs: list[float] = []
    labels: list[str] = []
    train_trials = trials.filter((pl.col("phase") == "train") & pl.col("is_valid"))
    for i in sorted({k[0] for k in keys}):
        col = train_trials.filter(pl.col("cell_i") == i)
        if not col.height:
            continue
        xs.append(x0 + (i + 0.5) * cx)
        labels.append(f"i={i}")
        theta.append(mean_ci(col["theta_deg"].fill_null(np.nan).to_numpy()))
        z.append(mean_ci(col["z_m"].fill_null(np.nan).to_numpy()))
    if xs:
        marks = figs.ComMarks(
            None if est_xy is None else est_xy[0], None, None if truth is None else truth[0]
        )
        png = figs.basin_figure(
            name,
            np.array(xs),
            labels,
            theta,
            z,
            marks,
            xlabel="cell centre x, object frame (mm)" if metric else "grid column i",
            x_scale=1000.0 if metric else 1.0,
            theta_stab_deg=thresholds[0],
            z_stab_m=thresholds[1],
        )
        caption = (
            "Stability basin over the grid: mean Θ and Z per grid column i (pooled over j) "
            f"against the column's x, with 95% intervals; CoM x (truth dashed). {_BASIN_NOTE}"
        )
        blocks.append(FigureBlock("basin_grid", caption, png))
    return blocks


# -- ablation --------------------------------------------------------------------------------


def ablation_summary(df: pl.DataFrame) -> tuple[list[str], pl.DataFrame]:
    """The swept axes (at most two, in grid order) and the share of a* changes per value."""
    if "differs" not in df.columns:
        msg = "ablation table has no 'differs' column (write it with `comgrasp ablate`)"
        raise ReplayError(msg)
    candidates = [c for c in ("alpha", "gamma", *field_names()) if c in df.columns]
    varying = [c for c in candidates if df[c].n_unique() > 1]
    axes = (varying or candidates[:1] or ["config"])[:2]
    summary = (
        df.group_by(axes)
        .agg(
            pl.len().alias("configs"),
            pl.col("differs").cast(pl.Float64).mean().alias("differs_share"),
        )
        .sort(axes)
    )
    return axes, summary


def _ablation_blocks(path: Path) -> list[Block]:
    try:
        df = pl.read_parquet(path) if path.suffix == ".parquet" else pl.read_csv(path)
    except Exception as err:  # polars' read errors share no base
        raise ReplayError(f"{path}: cannot read the ablation table: {err}") from None
    if not df.height:
        raise ReplayError(f"{path}: the ablation table is empty")
    axes, summary = ablation_summary(df)
    table = tabs.ablation_table(summary, axes)
    x_name = axes[0]
    x_values = sorted(float(v) for v in summary[x_name].unique().to_list())
    if len(axes) > 1:
        y_name = axes[1]
        y_values = sorted(float(v) for v in summary[y_name].unique().to_list())
    else:
        y_name, y_values = "(all)", [0.0]
    share = np.full((len(y_values), len(x_values)), np.nan)
    for row in summary.iter_rows(named=True):
        c = x_values.index(float(row[x_name]))
        r = y_values.index(float(row[y_name])) if len(axes) > 1 else 0
        share[r, c] = float(row["differs_share"])
    png = figs.ablation_heatmap_figure(x_name, x_values, y_name, y_values, share)
    n_cfg = int(df.height)
    changed = float(np.mean(df["differs"].cast(pl.Float64).fill_null(0.0).to_numpy()))
    text = (
        f"{n_cfg} configuration rows; a* differs from the logged settings' a* in "
        f"{100 * changed:.1f}% of them."
    )
    caption = f"Share of configurations whose a* changes, over {x_name} and {y_name}."
    return [text, FigureBlock("ablation_heatmap", caption, png), table]


# -- assembling ------------------------------------------------------------------------------


def build_report(
    paths: Sequence[str | Path],
    *,
    ablation: str | Path | None = None,
    options: ReportOptions | None = None,
    progress: Progress | None = None,
) -> Report:
    """Compute every table and figure of the report of ``paths`` (sessions or tables)."""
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

    ts = load(path_list, stability=options.stability, reward=options.reward)
    names = ", ".join(sorted(set(ts.trials["session"].to_list())))
    trials = _check_trials(ts, names)
    extras = _session_extras(path_list)
    step("load")

    session_names = sorted(set(ts.trials["session"].to_list()))
    sections: list[Section] = [
        Section("Sessions", (_session_header(ts, session_names),)),
        Section("Constants", (_constants_table(ts, session_names),)),
    ]
    major = _strategy_rows(trials, grid=False)
    grid = _strategy_rows(trials, grid=True)
    summaries: dict[str, Summary] = {}
    if major.height:
        sess = sorted(set(major["session"].to_list()))
        cands = _candidates_of(ts, sess)
        summaries["major"] = summarize(major, by="action", phase="train", candidates=cands)
        val = summarize(major, by="action", phase="validate")
        table = tabs.per_action_table(summaries["major"], val)
        ties = _ties_text(summaries["major"], "Actions")
        sections.append(Section("Major axis: per-action summary", (table, ties)))
    if grid.height:
        sess = sorted(set(grid["session"].to_list()))
        cands = _candidates_of(ts, sess)
        summaries["grid"] = summarize(grid, by="cell", phase="train", candidates=cands)
        val = summarize(grid, by="cell", phase="validate")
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
            Section("Reward and learning ablation", tuple(_ablation_blocks(ablation_path)))
        )
    step("ablation")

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
    return Report(f"comgrasp report: {names}", tuple(sections), prov, all_tables, all_figs)


# -- writing ---------------------------------------------------------------------------------

_CSS = """
body { font-family: 'DejaVu Sans', Arial, sans-serif; margin: 2em auto; max-width: 1200px;
       color: #222; line-height: 1.4; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
caption { caption-side: top; text-align: left; padding-bottom: 0.4em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: right; }
td { white-space: nowrap; }
th { background: #f0f0f0; } th[colspan] { text-align: center; }
tr.invalid td { color: #999; font-style: italic; }
tr.selected td { background: #e8f5e9; font-weight: bold; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #444; }
pre { background: #f7f7f7; padding: 0.5em; overflow-x: auto; }
"""


def _is_md_table(text: str) -> bool:
    return text.startswith("| ")


def _md_table_html(text: str) -> str:
    """A small markdown table (the provenance block) as HTML."""
    out: list[str] = []
    for chunk in text.split("\n\n"):
        lines = [ln for ln in chunk.splitlines() if ln.strip()]
        if len(lines) < 2:
            continue
        head = [c.strip() for c in lines[0].strip("|").split("|")]
        out.append('<table class="provenance"><thead><tr>')
        out.append("".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead><tbody>")
        for ln in lines[2:]:
            cells = [c.strip().strip("`") for c in ln.strip("|").split("|")]
            out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
        out.append("</tbody></table>")
    return "\n".join(out)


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
                out.append(tabs.to_html(block))
            elif isinstance(block, FigureBlock):
                data = base64.b64encode(block.png).decode("ascii")
                out.append(
                    f'<figure id="fig-{block.name}"><img alt="{esc(block.name)}" '
                    f'src="data:image/png;base64,{data}">'
                    f"<figcaption>{esc(block.caption)}</figcaption></figure>"
                )
            elif _is_md_table(block):
                out.append(_md_table_html(block))
            else:
                out.append(f"<p>{esc(block)}</p>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write_report(report: Report, out_dir: str | Path) -> list[Path]:
    """Write report.md, report.html, provenance.json, tables/*.csv, figures/*.png and *.svg.

    Stale CSV/PNG files of an earlier report in ``out_dir`` are removed first, so the folder
    holds exactly this report.
    """
    out = Path(out_dir)
    try:
        (out / "tables").mkdir(parents=True, exist_ok=True)
        (out / "figures").mkdir(parents=True, exist_ok=True)
        for sub, pattern in (("tables", "*.csv"), ("figures", "*.png"), ("figures", "*.svg")):
            for old in (out / sub).glob(pattern):
                old.unlink()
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


__all__ = [
    "FigureBlock",
    "Progress",
    "Report",
    "ReportOptions",
    "Section",
    "ablation_summary",
    "build_report",
    "q_curves",
    "render_report",
    "report_html",
    "report_markdown",
    "write_report",
]
