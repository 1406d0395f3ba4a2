"""Session commands: ``info`` (what a session holds), ``trials`` (the table), ``doctor``.

The readers are imported inside each command, after a missing path has been refused.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from comgrasp.cli.inputs import require_inputs, require_sessions
from comgrasp.cli.param_options import AllowDamaged
from comgrasp.wording import counted


def _human_bytes(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{n} B"


def _problem_lines(info: dict[str, Any]) -> list[str]:
    """One line per damaged trial (``FILE, trial N: reason``), then every other problem: a
    file's own problem lines are already in its trial's reason."""
    lines: list[str] = []
    covered: list[tuple[str, str]] = []
    for hit in info["damaged_trials"]:
        trial = "?" if hit["trial"] is None else hit["trial"]
        lines.append(f"{hit['file']}, trial {trial}: {hit['reason']}")
        covered.append((str(hit["file"]), str(hit["reason"])))
    for line in info["problems"]:
        said = any(
            line.startswith((f"{file}: ", f"{file}, ")) and line[len(file) + 2 :] in reason
            for file, reason in covered
        )
        if not said:
            lines.append(line)
    return lines


def _print_info(info: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console()
    # names, paths, topics and reasons come from files: never read as rich markup
    console.print(f"[bold]{escape(info['name'])}[/bold]  {escape(info['path'])}")
    console.print(
        f"format {info['format_version']}  software {info['software_version']}  "
        f"{counted(info['trials'], 'trial')} in {counted(info['episodes'], 'episode')}  "
        f"{counted(info['files'], 'file')}, {_human_bytes(info['size_bytes'])}  "
        f"duration {info['duration_s']:.3f} s",
        markup=False,
    )
    statuses = ", ".join(f"{k}: {v}" for k, v in info["status"].items())
    if statuses:
        console.print(f"trials by status: {statuses}", markup=False)
    table = Table("topic", "type", "messages")
    for topic, entry in info["topics"].items():
        table.add_row(escape(str(topic)), escape(str(entry["type"])), str(entry["count"]))
    console.print(table)
    for line in _problem_lines(info):
        console.print(  # one line each, however long: grep finds file, trial and reason
            f"[yellow]problem:[/yellow] {escape(line)}", highlight=False, soft_wrap=True
        )


def info(
    path: Annotated[Path, typer.Argument(help="Session directory or trial .mcap file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Format version, trials, episodes, topics with counts and types, size, duration, problems.

    Exit code 0 when nothing is wrong, 1 when a problem is listed (one line per damaged
    trial: file, trial and reason).
    """
    require_sessions([path])
    from comgrasp.dataset.session import open_session

    summary = open_session(path).info()
    if as_json:
        typer.echo(json.dumps(summary, sort_keys=True))
    else:
        _print_info(summary)
    if summary["problems"] or summary["damaged_trials"]:
        raise typer.Exit(1)


def trials(
    paths: Annotated[
        list[Path], typer.Argument(help="Sessions, folders of sessions or .mcap files.")
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output table: FILE.parquet or FILE.csv.")
    ],
    units: Annotated[
        bool,
        typer.Option(
            "--units", help="Tidy export: every metric column names its unit (docs/importing.md)."
        ),
    ] = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing output file comgrasp wrote.")
    ] = False,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Write the trials of one or more sessions as one table (parquet or csv by suffix).

    Trial tables and legacy CSV logs are accepted too (read as ``summary`` reads them). A
    trial left out with --allow-damaged is one row with status ``damaged`` and the reason.
    """
    from comgrasp.cli.outputs import check_output, mark_output

    check_output(out, overwrite=overwrite, inputs=paths)
    if not units and all(not (p.is_file() and p.suffix.lower() == ".csv") for p in paths):
        require_sessions(paths)
        from comgrasp.dataset.loader import recorded_trialset
        from comgrasp.dataset.session import open_sessions
        from comgrasp.dataset.trialset import STATUS_DAMAGED, missing_note, write_trialset

        sessions = open_sessions(paths)
        written = recorded_trialset(sessions, allow_damaged=allow_damaged)
        mark_output(write_trialset(written, out))
        n = written.trials.height
        typer.echo(f"{counted(n, 'trial')} from {counted(len(sessions), 'session')} -> {out}")
        if written.missing:
            typer.echo(f"{missing_note(written.missing)} (rows with status {STATUS_DAMAGED!r})")
        return
    require_inputs(paths)
    from comgrasp.dataset.trialset import STATUS_DAMAGED, missing_note
    from comgrasp.importers.export import write_tidy_trials, written_trials

    done = written_trials(write_tidy_trials(paths, out, units=units, allow_damaged=allow_damaged))
    mark_output(out)
    typer.echo(f"{counted(done.trials, 'trial')} from {counted(done.sessions, 'session')} -> {out}")
    if done.missing:
        typer.echo(f"{missing_note(done.missing)} (rows with status {STATUS_DAMAGED!r})")


def doctor(
    path: Annotated[Path, typer.Argument(help="Session directory or trial .mcap file.")],
    recover: Annotated[
        Path | None,
        typer.Option("--recover", help="Write a repaired, indexed copy of what can be saved here."),
    ] = None,
) -> None:
    """Check every file of a session, CRCs included; optionally recover what can be saved."""
    require_sessions([path])
    from comgrasp.cli.progress import transient_bar
    from comgrasp.storage.doctor import check_session, recover_session
    from comgrasp.storage.layout import list_trial_files

    n_files = len(list_trial_files(path)) if path.is_dir() else 1
    with transient_bar() as bar:
        task = bar.add_task("checking", total=n_files)

        def step(file: Path) -> None:
            bar.update(task, advance=1, description=f"checking {file.name}")

        if recover is None:
            report = check_session(path, progress=step)
        else:
            report = recover_session(path, recover, progress=step)
    for check in report.files:
        verdict = "ok" if check.ok else "DAMAGED"
        counts = f"{counted(check.messages, 'message')}, {counted(check.chunks, 'chunk')}"
        typer.echo(f"{check.path.name}: {verdict} ({counts})")
    for line in report.all_problems():
        typer.echo(f"problem: {line}")
    if report.recovered is not None:
        saved = sum(f.recovered_messages for f in report.files)
        unsaved = [f.path.name for f in report.files if f.recovered_to is None]
        typer.echo(f"recovered {counted(saved, 'message')} into {report.recovered}")
        if unsaved:
            typer.echo(f"not recovered: {', '.join(unsaved)}")
    if report.ok:
        typer.echo("session ok")
    else:
        raise typer.Exit(1)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add this module's commands to the app."""
    app.command("info")(info)
    app.command("trials")(trials)
    app.command("doctor")(doctor)
