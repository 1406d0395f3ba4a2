"""CLI: ``summary``, ``ablate``, ``com`` and ``replay learning`` over sessions and trial tables.

Thin: parse, call :mod:`comgrasp.analysis` (trial_tables, stats, ablation, com), print. The
analysis (numpy, polars, dask) is imported inside each command, once its arguments are
checked: a refused invocation answers at once.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from comgrasp.analysis.com.options import COM_DEFAULTS, ComOptions
from comgrasp.analysis.learning.sweep_grammar import parse_sweep, parse_values
from comgrasp.cli.inputs import require_inputs, require_sessions
from comgrasp.cli.json_output import echo_json
from comgrasp.cli.param_options import (
    AllowDamaged,
    Cache,
    NBoot,
    NoCache,
    OverwriteOut,
    Reward,
    RewardSweep,
    Stability,
    StabilitySweep,
)
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.errors import OptionError, ReplayError
from comgrasp.wellknown import TABLE_SUFFIXES
from comgrasp.wording import counted

_PATHS_HELP = "Session directories, folders of sessions, .mcap files or trial tables."
#: The seed's learning constants: what ``ablate`` sweeps when told nothing else.
_LEARNER = QLearningParams()
_BootSeed = Annotated[int, typer.Option("--seed", help="Seed of the bootstrap generator.")]


def _require(paths: list[Path], stability: list[str] | None) -> None:
    """Refuse a missing input before the analysis loads, as :func:`_load` would refuse it: a
    re-measurement (``--stability``) reads sessions, a plain load any input."""
    if stability:
        require_sessions(paths)
    else:
        require_inputs(paths)


def _load(
    paths: list[Path],
    stability: list[str] | None,
    reward: list[str] | None,
    allow_damaged: bool = False,
) -> Any:
    """The trials of ``paths`` under the overrides; a progress bar while clouds are measured."""
    from comgrasp.analysis.pipeline import load_trials

    if not stability:
        return load_trials(paths, reward=reward or [], allow_damaged=allow_damaged)
    from comgrasp.cli.progress import progress

    with progress("re-measuring trials") as update:
        return load_trials(
            paths,
            stability=stability,
            reward=reward or [],
            progress=lambda done, total: update(done, total, None),
            allow_damaged=allow_damaged,
        )


def _echo_missing(missing: Any) -> None:
    """The line saying which trials were left out (nothing when none was)."""
    from comgrasp.dataset.trialset import missing_note

    note = missing_note(missing)
    if note:
        typer.echo(note)


def _fmt(x: float | None, spec: str = ".4g") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def summary(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    by: Annotated[
        str | None,
        typer.Option(
            "--by",
            help="Group by 'action' (major-axis) or 'cell' (grid). Default: by the strategy.",
        ),
    ] = None,
    phase: Annotated[
        str | None,
        typer.Option(
            "--phase",
            help="'train' or 'validate' (default: training, then the validation of a*; "
            "--json: train).",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    stability_set: Stability = None,
    reward_set: Reward = None,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Per-action / per-cell statistics with SE and CIs (as the seed's Table 5.1), a* and the
    actions that cannot be told apart from it."""
    if by not in (None, "action", "cell"):
        raise ReplayError(f"--by must be 'action' or 'cell', got {by!r}")
    if phase not in (None, "train", "validate"):
        raise ReplayError(f"--phase must be 'train' or 'validate', got {phase!r}")
    _require(paths, stability_set)
    from comgrasp.analysis.pipeline import summarize
    from comgrasp.analysis.statistics.audit import audit_trials

    ts = _load(paths, stability_set, reward_set, allow_damaged)
    if ts.trials.height == 0:
        raise ReplayError(f"{', '.join(map(str, paths))}: no trials to summarize")
    first = phase or "train"
    result = summarize(ts, by=by, phase=first)
    group = result.by
    # logged reward / success against the recomputed ones
    flagged = audit_trials(ts.trials, configs=ts.configs).n_flagged_in(first)
    if as_json:
        missing = [m.to_json() for m in ts.missing]
        echo_json({**result.to_json(), "audit_flagged": flagged, "missing_trials": missing})
        return
    parts = [(first, result)]
    if phase is None:
        parts.append(("validate", summarize(ts.trials, by=group, phase="validate")))
    _print_summary(parts, group, best=result.best)
    ties = ", ".join(_key_text(k) for k in result.indistinguishable) or "none"
    best = "none (no valid executed key)" if result.best is None else _key_text(result.best)
    typer.echo(
        f"a* = {best}; cannot be told apart from a* (their 95% Wilson intervals of the "
        f"success rate overlap a*'s): {ties}"
    )
    if flagged:
        typer.echo(
            f"audit: {counted(flagged, f'{first} trial')} flagged: logged reward or success "
            "disagrees with the metrics (see comgrasp audit)"
        )
    else:
        typer.echo(f"audit: no {first} trial flagged")
    _echo_missing(ts.missing)


def _key_text(key: Any) -> str:
    return f"({key[0]}, {key[1]})" if isinstance(key, tuple) else str(key)


def _mean_se(m: Any, scale: float = 1.0, spec: str = ".2f") -> str:
    """``mean ± SE`` (SE only from 2 values on), or "-" when nothing was measured."""
    if m.mean is None:
        return "-"
    text = format(scale * m.mean, spec)
    return text if m.se is None else f"{text} ± {format(scale * m.se, spec)}"


def _print_summary(parts: list[tuple[str, Any]], by: str, *, best: Any) -> None:
    """Training, then validation of a* (as the seed's Table 5.1): success with its Wilson
    interval, means ± SE; Δz in mm, the absolute pitch change |Δpitch| in degrees."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = Console()
    titles = {"train": "training", "validate": "validation (only a* is executed)"}
    reasons: dict[str, list[str]] = {}
    for name, result in parts:
        table = Table(title=f"{titles[name]}, per {by}", box=box.SIMPLE_HEAD, padding=(0, 1))
        for col in (by, "N", "success %\n[Wilson 95%]", "reward", "Δz\n(mm)", "|Δpitch|\n(deg)"):
            table.add_column(
                col,
                no_wrap=True,
                justify="left" if col == by else "right",
                min_width={by: len(by) + 2, "N": 3}.get(col, 8),
            )
        rows = [r for r in result.rows if r.n > 0 or name == "train"]
        for row in rows:
            key = _key_text(row.key) + (" *" if row.key == best else "")
            if not row.valid:
                table.add_row(key, str(row.n), "invalid", "not executed")
                reasons.setdefault(row.invalid_reason or "no reason logged", []).append(key)
                continue
            w = row.success_wilson95
            rate = _fmt(None if row.success_rate is None else 100 * row.success_rate, ".0f")
            table.add_row(
                key,
                str(row.n),
                rate + ("" if w is None else f" [{100 * w[0]:.0f}, {100 * w[1]:.0f}]"),
                _mean_se(row.reward, 1.0, ".1f"),
                _mean_se(row.dz, 1000.0, ".2f"),
                _mean_se(row.dpitch, 1.0, ".2f"),
            )
        if rows:
            console.print(table)
        else:
            console.print(f"{titles[name]}: no trials")
    for why, keys in reasons.items():  # the reason comes from a file: not rich markup
        line = f"invalid ({why}), not executed: {', '.join(keys)}"
        console.print(line, markup=False, highlight=False)
    console.print(
        "* = a*; means ± SE (SE from 2 trials on); -: not measured; "
        "reward 95% t-intervals: --json or the report",
        highlight=False,
    )


def learning(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    alpha: Annotated[
        float | None, typer.Option("--alpha", help="Learning rate (default: logged).")
    ] = None,
    gamma: Annotated[
        float | None, typer.Option("--gamma", help="Discount (default: logged).")
    ] = None,
    stability_set: Stability = None,
    reward_set: Reward = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the Q history (.parquet/.csv).")
    ] = None,
    overwrite: OverwriteOut = False,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Replay Q-learning over the logged trial sequence (off-policy re-evaluation)."""

    from comgrasp.cli.outputs import check_output, mark_output

    if out is not None:
        check_output(out, overwrite=overwrite, inputs=paths)
    _require(paths, stability_set)
    from comgrasp.analysis.learning.q_history import learning_history
    from comgrasp.analysis.pipeline import replay_learning
    from comgrasp.protocol.policy_identify import replay_policy_choices

    ts = _load(paths, stability_set, reward_set, allow_damaged)
    replays = replay_learning(ts, alpha=alpha, gamma=gamma)
    done = learning_history(replays, ts.trials)
    q_rows, sessions = list(done.q_table), list(done.sessions)
    remade = replay_policy_choices(paths, ts.configs)
    for s in sessions:
        if s["session"] in remade:
            s["policy_choices"] = dict(zip(("remade", "of"), remade[s["session"]], strict=True))
    if out is not None:
        frame = done.frame()
        if out.suffix == ".csv":
            frame.write_csv(out)
        else:
            frame.write_parquet(out)
        mark_output(out)
    if as_json:
        top_best: Any = (
            sessions[0]["best"]
            if len(sessions) == 1
            else {s["session"]: s["best"] for s in sessions}
        )
        missing = [m.to_json() for m in ts.missing]
        echo_json(
            {"best": top_best, "q_table": q_rows, "sessions": sessions, "missing_trials": missing}
        )
        return
    changed = [f"alpha={alpha}"] * (alpha is not None) + [f"gamma={gamma}"] * (gamma is not None)
    changed += [*(stability_set or []), *(reward_set or [])]
    for s in sessions:
        typer.echo(
            f"{s['session']}: {counted(s['trials'], 'trial')}, "
            f"alpha={s['alpha']}, gamma={s['gamma']}, "
            f"best={s['best']} (Q={_fmt(s['best_q'], '.4f')}), "
            + _q_difference(s["max_abs_diff_logged_q"], changed)
        )
        if s["session"] in remade:
            same, total = remade[s["session"]]
            typer.echo(
                f"  policy identify re-run on the logged outcomes: {same} of "
                f"{counted(total, 'training choice')} re-made"
                + ("" if same == total else " (the policy or its inputs changed)")
            )
    for r in q_rows:
        typer.echo(f"  {r['state']}  a={r['action']}  Q={r['q']:.4f}  visits={r['visits']}")
    _echo_missing(ts.missing)


def _q_difference(diff: float | None, changed: list[str]) -> str:
    """The largest |replayed - logged Q| and what it means."""
    if diff is None:
        return "no logged Q to compare with"
    text = f"max |replay - logged Q| = {_fmt(diff, '.3g')}"
    if changed:
        return f"{text} (expected: replayed with other constants, {', '.join(changed)})"
    if diff == 0:
        return f"{text}: the replay reproduces the logged Q exactly"
    return f"{text}: the logged constants gave another Q than online (see comgrasp audit)"


def ablate(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    out: Annotated[Path, typer.Option("--out", help="Result table (.parquet or .csv).")],
    alpha: Annotated[str, typer.Option("--alpha", help="Comma-separated learning rates.")] = str(
        _LEARNER.alpha
    ),
    gamma: Annotated[str, typer.Option("--gamma", help="Comma-separated discounts.")] = str(
        _LEARNER.gamma
    ),
    reward_sweep: RewardSweep = None,
    stability_sweep: StabilitySweep = None,
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Local processes measuring clouds.")
    ] = 1,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler tcp://...")
    ] = None,
    cache: Cache = None,
    no_cache: NoCache = False,
    overwrite: OverwriteOut = False,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Sweep stability parameters, reward constants, alpha and gamma over every session.

    Clouds are measured once per stability configuration (cached on disk, keyed by trial
    file content, parameters and software version); the reward / learning sweep runs
    vectorized per session. One row per configuration and session.
    """
    from comgrasp.cli.outputs import check_output, mark_output

    if out.suffix.lower() not in TABLE_SUFFIXES:
        raise ReplayError(f"{out}: output must end in .parquet or .csv")
    check_output(out, overwrite=overwrite, inputs=paths)
    try:  # the grammar before the analysis is imported: a malformed value is refused at once
        parse_values(alpha, "--alpha"), parse_values(gamma, "--gamma")
        parse_sweep(reward_sweep, "--reward")
    except ValueError as err:
        raise ReplayError(str(err)) from None
    require_inputs(paths)
    from comgrasp.analysis.learning.ablation import AblationGrid
    from comgrasp.analysis.learning.sweep import StabilityGrid, ablation_summary
    from comgrasp.analysis.learning.sweep import ablate as run_sweep
    from comgrasp.analysis.stability.measure_cache import MeasureCache, default_cache_dir
    from comgrasp.cli.progress import progress

    try:
        grid = AblationGrid.parse(alpha=alpha, gamma=gamma, reward=reward_sweep)
        stab = StabilityGrid.parse(stability_sweep or [])
    except ValueError as err:
        raise ReplayError(str(err)) from None
    store = None if no_cache else MeasureCache(cache or default_cache_dir())
    with progress(f"ablating {stab.size} x {grid.size} configurations") as update:
        try:
            frame = run_sweep(
                paths,
                grid,
                stab,
                workers=workers,
                scheduler=scheduler,
                cache=store,
                progress=lambda step, done, total: update(done, total, step),
                allow_damaged=allow_damaged,
            )
        except ValueError as err:
            raise ReplayError(str(err)) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".csv":
        frame.write_csv(out)
    else:
        frame.write_parquet(out)
    mark_output(out)
    done = ablation_summary(frame)
    typer.echo(
        f"{counted(frame.height, 'row')} ({stab.size} stability x {grid.size} configurations) "
        f"-> {out}; the selected action a* differs from the recorded a* in {done['changed']} "
        f"of {counted(frame.height, 'row')}"
    )
    if done["missing"] is not None:
        from comgrasp.dataset.trialset import missing_note

        typer.echo(f"{missing_note(done['missing'])} (column missing_trials)")


def com(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    seed: _BootSeed = COM_DEFAULTS.seed,
    n_boot: NBoot = COM_DEFAULTS.n_boot,
    held_rule: Annotated[
        str,
        typer.Option(
            "--held-rule",
            help="fixed (held at |pitch| <= 2 deg) | evidence (from this session's creep).",
        ),
    ] = COM_DEFAULTS.held_rule,
    height_rule: Annotated[
        str,
        typer.Option(
            "--height-rule",
            help="none (the CoM on the grasp line's height) | fit (the grasp line's height "
            "above the CoM fitted from this session's turns, within the object's height).",
        ),
    ] = COM_DEFAULTS.height_rule,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Centre-of-mass estimate per session in mm, the frame its numbers are in, and the
    truth where the twin knows it (--json: metres, as stored)."""
    try:  # the options' one check, before numpy is loaded
        asked = ComOptions(seed=seed, n_boot=n_boot, held_rule=held_rule, height_rule=height_rule)
    except OptionError as err:
        raise ReplayError(f"--{err.name.replace('_', '-')} {err.value!r}: {err.reason}") from None
    require_inputs(paths)
    from comgrasp.analysis.com.estimate import describe_estimate
    from comgrasp.analysis.pipeline import estimate_com, load_trials

    ts = load_trials(paths, allow_damaged=allow_damaged)
    results = estimate_com(
        ts,
        seed=asked.seed,
        n_boot=asked.n_boot,
        held_rule=asked.held_rule,
        height_rule=asked.height_rule,
    )
    texts = [
        describe_estimate(name, est, obj=ts.objects.get(name), config=ts.configs.get(name))
        for name, est in results
    ]
    if as_json:  # metres, as stored; "text": what the plain output says, in mm
        missing = [m.to_json() for m in ts.missing]
        sessions = [
            {"session": n, **e.to_json(), "text": t}
            for (n, e), t in zip(results, texts, strict=True)
        ]
        echo_json({"sessions": sessions, "missing_trials": missing})
        return
    for text in texts:
        typer.echo(text)
    _echo_missing(ts.missing)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add this module's commands to the app."""
    app.command("summary")(summary)
    app.command("ablate")(ablate)
    app.command("com")(com)
    groups["replay"].command("learning")(learning)
