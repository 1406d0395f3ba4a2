"""CLI: ``summary``, ``ablate``, ``com`` and ``replay learning`` over sessions and trial tables.

Thin: parse, call :mod:`comgrasp.analysis` (trial_tables, stats, ablation, com), print.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from comgrasp.errors import ReplayError

_PATHS_HELP = "Session directories, folders of sessions, .mcap files or trial tables."


def _clean(x: Any) -> Any:
    """JSON-safe: NaN/inf -> null, numpy scalars -> Python, tuples -> lists."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str | bytes):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _echo_json(obj: Any) -> None:
    typer.echo(json.dumps(_clean(obj), sort_keys=True, allow_nan=False))


def _parse_sets(sets: list[str] | None) -> dict[str, list[float]]:
    """``NAME=V1,V2`` options to {name: [values]}; ReplayError on malformed ones."""
    out: dict[str, list[float]] = {}
    for item in sets or []:
        name, sep, values = item.partition("=")
        if not sep or not name.strip() or not values.strip():
            raise ReplayError(f"--set expects NAME=VALUE[,VALUE...], got {item!r}")
        out[name.strip()] = _floats(values, f"--set {name.strip()}")
    return out


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ReplayError(f"{what}: not a comma-separated list of numbers: {text!r}") from None


def _fmt(x: float | None, spec: str = ".4g") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def summary(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    by: Annotated[
        str, typer.Option("--by", help="Group by 'action' (major-axis) or 'cell'.")
    ] = "action",
    phase: Annotated[str, typer.Option("--phase", help="'train' or 'validate'.")] = "train",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Per-action / per-cell statistics with CIs, the best action and its ties."""
    from comgrasp.analysis.stats import summarize
    from comgrasp.analysis.trial_tables import load_trials

    if by not in ("action", "cell"):
        raise ReplayError(f"--by must be 'action' or 'cell', got {by!r}")
    if phase not in ("train", "validate"):
        raise ReplayError(f"--phase must be 'train' or 'validate', got {phase!r}")
    ts = load_trials(paths)
    result = summarize(ts.trials, by=by, phase=phase, candidates=ts.candidates)  # type: ignore[arg-type]
    flagged = _audit_flagged(ts, phase)
    if as_json:
        _echo_json({**result.to_json(), "audit_flagged": flagged})
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{phase} per {by}")
    for col in ("key", "N", "success", "wilson95", "reward", "reward ci95", "dz (m)", "dpitch"):
        table.add_column(col)
    for row in result.rows:
        key = str(row.key)
        if not row.valid:
            table.add_row(key, str(row.n), f"invalid ({row.invalid_reason})", "", "", "", "", "")
            continue
        w = row.success_wilson95
        ci = row.reward.ci95
        table.add_row(
            key + (" *" if row.key == result.best else ""),
            str(row.n),
            _fmt(None if row.success_rate is None else 100 * row.success_rate, ".1f") + "%",
            "-" if w is None else f"[{w[0]:.2f}, {w[1]:.2f}]",
            _fmt(row.reward.mean, ".2f"),
            "-" if ci is None else f"[{ci[0]:.1f}, {ci[1]:.1f}]",
            _fmt(row.dz.mean, ".6f"),
            _fmt(row.dpitch.mean, ".3f"),
        )
    console = Console()
    console.print(table)
    ties = ", ".join(str(k) for k in result.indistinguishable) or "none"
    console.print(f"best: {result.best}   cannot be told apart from it: {ties}")
    if flagged:
        console.print(
            f"audit: {flagged} {phase} trial(s) flagged: logged reward or success disagrees "
            "with the metrics (see comgrasp audit)"
        )
    else:
        console.print(f"audit: no {phase} trial flagged")


def _audit_flagged(ts: Any, phase: str) -> int:
    """How many trials of ``phase`` the audit flags (logged reward/success vs recomputed)."""
    import polars as pl

    from comgrasp.analysis.audit import audit_trials

    flagged = audit_trials(ts.trials, configs=ts.configs).flagged
    return int(flagged.filter(pl.col("phase") == phase).height)


def learning(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    alpha: Annotated[
        float | None, typer.Option("--alpha", help="Learning rate (default: logged).")
    ] = None,
    gamma: Annotated[
        float | None, typer.Option("--gamma", help="Discount (default: logged).")
    ] = None,
    sets: Annotated[
        list[str] | None, typer.Option("--set", help="Reward constant NAME=VALUE.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the Q history (.parquet/.csv).")
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing --out file.")
    ] = False,
) -> None:
    """Replay Q-learning over the logged trial sequence (off-policy re-evaluation)."""
    import polars as pl

    from comgrasp.cli.outputs import check_output

    if out is not None:
        check_output(out, overwrite=overwrite, inputs=paths)

    from comgrasp.analysis.ablation import replay_trialset
    from comgrasp.analysis.trial_tables import load_trials

    parsed = _parse_sets(sets)
    single: dict[str, float] = {}
    for name, values in parsed.items():
        if len(values) != 1:
            raise ReplayError(f"--set {name}: replay takes one value, got {values}")
        single[name] = values[0]
    ts = load_trials(paths)
    replays = replay_trialset(ts, alpha=alpha, gamma=gamma, sets=single)
    history: list[dict[str, Any]] = []
    q_rows: list[dict[str, Any]] = []
    sessions: list[dict[str, Any]] = []
    logged = ts.trials
    for rep in replays:
        seq, res = rep.sequence, rep.result
        part = logged.filter(pl.col("session") == seq.session).sort("trial")
        logged_after = dict(zip(part["trial"].to_list(), part["q_after"].to_list(), strict=True))
        diffs: list[float] = []
        for k, trial in enumerate(seq.trials.tolist()):
            lq = logged_after.get(trial)
            history.append(
                {
                    "session": seq.session,
                    "trial": trial,
                    "state": seq.states[int(seq.state_index[k])],
                    "action": int(seq.slots[k]),
                    "reward": float(res.rewards[k]),
                    "q_before": float(res.q_before[k]),
                    "q_after": float(res.q_after[k]),
                    "logged_q_after": lq,
                }
            )
            if lq is not None and not math.isnan(float(lq)):  # NaN: no logged Q (legacy CSV)
                diffs.append(abs(float(lq) - float(res.q_after[k])))
        rows = [{"session": seq.session, **r} for r in res.table.rows()]
        q_rows.extend(rows)
        best: Any = list(rep.best) if isinstance(rep.best, tuple) else rep.best
        sessions.append(
            {
                "session": seq.session,
                "strategy": seq.strategy,
                "best": best,
                "best_q": rep.best_q,
                "alpha": res.table.params.alpha,
                "gamma": res.table.params.gamma,
                "bootstrap": res.table.params.bootstrap,
                "trials": len(seq.trials),
                "max_abs_diff_logged_q": max(diffs) if diffs else None,
            }
        )
    if out is not None:
        frame = pl.DataFrame(history, infer_schema_length=None)
        if out.suffix == ".csv":
            frame.write_csv(out)
        else:
            frame.write_parquet(out)
    if as_json:
        top_best: Any = (
            sessions[0]["best"]
            if len(sessions) == 1
            else {s["session"]: s["best"] for s in sessions}
        )
        _echo_json({"best": top_best, "q_table": q_rows, "sessions": sessions})
        return
    for s in sessions:
        typer.echo(
            f"{s['session']}: {s['trials']} trials, alpha={s['alpha']}, gamma={s['gamma']}, "
            f"best={s['best']} (Q={_fmt(s['best_q'], '.4f')}), "
            f"max |replay - logged Q| = {_fmt(s['max_abs_diff_logged_q'], '.3g')}"
        )
    for r in q_rows:
        typer.echo(f"  {r['state']}  a={r['action']}  Q={r['q']:.4f}  visits={r['visits']}")


def ablate(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    out: Annotated[Path, typer.Option("--out", help="Result table (.parquet or .csv).")],
    alpha: Annotated[str, typer.Option("--alpha", help="Comma-separated learning rates.")] = "0.05",
    gamma: Annotated[str, typer.Option("--gamma", help="Comma-separated discounts.")] = "0.95",
    sets: Annotated[
        list[str] | None, typer.Option("--set", help="NAME=V1,V2,... reward constant.")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler tcp://...")
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing --out file.")
    ] = False,
) -> None:
    """Sweep alpha, gamma and reward constants over every session; vectorized per session."""
    from rich.progress import Progress

    from comgrasp.analysis.ablation import AblationGrid, ablate_trialset
    from comgrasp.analysis.trial_tables import load_trials
    from comgrasp.cli.outputs import check_output

    check_output(out, overwrite=overwrite, inputs=paths)
    try:
        grid = AblationGrid(
            alpha=tuple(_floats(alpha, "--alpha")),
            gamma=tuple(_floats(gamma, "--gamma")),
            reward={k: tuple(v) for k, v in _parse_sets(sets).items()},
        )
    except ValueError as err:
        raise ReplayError(str(err)) from None
    ts = load_trials(paths)
    with Progress(transient=True) as bar:
        task = bar.add_task(f"ablating {grid.size} configurations", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        try:
            frame = ablate_trialset(ts, grid, scheduler=scheduler, progress=progress)
        except ValueError as err:
            raise ReplayError(str(err)) from None
    if out.suffix == ".csv":
        frame.write_csv(out)
    else:
        frame.write_parquet(out)
    changed = int(frame["differs"].sum()) if frame.height else 0
    typer.echo(
        f"{frame.height} rows ({grid.size} configurations) -> {out}; a* changed in {changed}"
    )


def com(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the bootstrap generator.")] = 0,
    n_boot: Annotated[int, typer.Option("--n-boot", help="Bootstrap resamples.")] = 1000,
) -> None:
    """Centre-of-mass estimate per session with a bootstrap interval (and error vs truth)."""
    import numpy as np

    from comgrasp.analysis.com import com_from_trials
    from comgrasp.analysis.trial_tables import load_trials

    ts = load_trials(paths)
    try:
        results = com_from_trials(
            ts.trials, objects=ts.objects, rng=np.random.default_rng(seed), n_boot=n_boot
        )
    except ValueError as err:
        raise ReplayError(str(err)) from None
    if as_json:
        _echo_json({"sessions": [{"session": n, **e.to_json()} for n, e in results]})
        return
    for name, est in results:
        d = est.to_json()
        if not est.identifiable:
            typer.echo(f"{name}: not identifiable ({est.reason})")
        elif d["kind"] == "axis":
            lo, hi = d["ci_m"]
            err_txt = "" if d["error_m"] is None else f", error vs truth {d['error_m']:+.4f} m"
            typer.echo(
                f"{name}: CoM offset {d['com_offset_m']:+.4f} m [{lo:+.4f}, {hi:+.4f}]{err_txt}"
            )
        else:
            x, y = d["com_xy_m"]
            err_txt = "" if d["error_xy_m"] is None else f", error {d['error_xy_m']}"
            typer.echo(
                f"{name}: CoM ({x:+.4f}, {y:+.4f}) m, x {d['ci_x_m']} y {d['ci_y_m']}{err_txt}"
            )


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add this module's commands to the app."""
    app.command("summary")(summary)
    app.command("ablate")(ablate)
    app.command("com")(com)
    groups["replay"].command("learning")(learning)
