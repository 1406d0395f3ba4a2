"""CLI of the real cell: ``record --cell xarm`` (called by ``record``) and ``import realsense``.

Thin: check the arguments, load the lab file, call :mod:`comgrasp.lab` /
:mod:`comgrasp.importers.realsense`, print. The SDK, librealsense and the analysis are imported
inside the functions, after the arguments are checked.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from comgrasp.cli.param_options import ReplaceSession, SessionOut
from comgrasp.errors import ImportDataError, RecorderError
from comgrasp.wording import counted

CELLS = ("twin", "xarm")
#: ``record`` options that mean something to the real cell (the rest are the twin's: the
#: session's constants come from the lab file's ``session`` section).
CELL_OPTIONS = frozenset({"out", "cell", "lab_config", "arm", "dry_run", "yes", "overwrite"})


def _refuse_twin_options(ctx: Any) -> None:
    """A twin-only option typed with ``--cell xarm`` is refused, never silently ignored."""
    if ctx is None:
        return
    for param in ctx.command.params:
        name = param.name or ""
        source = ctx.get_parameter_source(name)
        if name in CELL_OPTIONS or getattr(source, "name", "") != "COMMANDLINE":
            continue
        flag = param.opts[0] if getattr(param, "opts", None) else name
        msg = f"record --cell xarm: {flag} is the twin's; the lab file's session section sets it"
        raise RecorderError(msg)


def _say(line: str) -> None:
    typer.echo(line)


def _confirm(what: str) -> bool:
    """The operator's yes to the session's first motion (no terminal: refused, never assumed)."""
    if not sys.stdin.isatty():
        raise RecorderError("record --cell xarm: the first motion needs confirmation; pass --yes")
    return bool(typer.confirm(f"first motion of the session: {what}. Move the arm?"))


def _operator(what: str) -> None:
    """Wait for the operator (place or put back the object) before the arm moves again."""
    from comgrasp.lab.xarm_driver import SessionDeclined

    try:
        input(f"{what}, then press Enter (Ctrl-C stops) ")
    except EOFError:
        raise SessionDeclined(f"{what}: no operator answered (stdin closed)") from None


def record_cell(
    cell: str,
    out: Path,
    lab_config: Path | None,
    *,
    arm: str | None,
    dry_run: bool,
    yes: bool,
    overwrite: bool,
    arm_factory: Any = None,
    context: Any = None,
) -> None:
    """``record --cell xarm --config LAB.yaml``: record on the arm, or ``--dry-run`` plan only.

    ``context``: the click context of ``record``, to refuse the twin's options typed with it.
    """
    if cell not in CELLS:
        raise RecorderError(f"record: --cell {cell!r}: must be one of {', '.join(CELLS)}")
    _refuse_twin_options(context)
    if lab_config is None:
        raise RecorderError("record --cell xarm needs --config LAB.yaml (examples/xarm-lab.yaml)")
    from comgrasp.lab.lab_file import load_lab_file

    config = load_lab_file(lab_config)
    if arm is not None:
        config = config.with_address(arm)
    from comgrasp.lab.xarm_driver import connect_arm

    # the arm first: an address where nothing answers is named before the heavy imports
    api = connect_arm(config.address, arm_factory, timeout_s=config.connect_timeout_s)
    if dry_run:
        _dry_run(config, api)
        return
    from comgrasp.lab.lab_session import run_lab_session

    s = config.session
    total = s.episodes * (s.trials + s.validate)

    def progress(done: int, total: int, what: str) -> None:
        _say(f"[{done}/{total}] {what}")

    result = run_lab_session(
        config,
        out,
        api=api,
        confirm=None if yes else _confirm,
        operator=_operator if config.operator_replaces else None,
        overwrite=overwrite,
        progress=progress,
    )
    for warning in result.warnings:
        _say(f"note: {warning}")
    for trial, reason in result.aborted:
        _say(f"aborted: trial {trial}: {reason}")
    done = len(result.trials)
    _say(
        f"{counted(done, 'trial')} of {total} finished, {len(result.aborted)} aborted -> "
        f"{result.path}; validated: {result.best}; stopped: {result.stopped_by}"
    )
    if result.stopped_by != "done":
        raise typer.Exit(1)


def _dry_run(config: Any, api: Any) -> None:
    from comgrasp.lab.lab_session import plan_lab_session

    header, plans = plan_lab_session(config, api=api)
    _say(f"dry run (nothing moves): {header}")
    for plan in plans:
        verdict = "would run" if plan.valid else f"would not run: {plan.reason}"
        _say(f"candidate {plan.index}: {verdict}")
        for motion in plan.motions:
            _say(f"  {motion}")
    runnable = sum(p.valid for p in plans)
    _say(f"{runnable} of {counted(len(plans), 'candidate')} pass every check")


def import_realsense_cmd(
    path: Annotated[Path, typer.Argument(help="RealSense recording (.db3, or an older .bag).")],
    out: SessionOut,
    role: Annotated[
        str, typer.Option("--role", help="scene | grasp | lift: the topic the clouds go to.")
    ] = "scene",
    into: Annotated[
        bool, typer.Option("--into", help="Add the clouds to the existing session at --out.")
    ] = False,
    overwrite: ReplaceSession = False,
) -> None:
    """Import a RealSense recording: each depth frame becomes a cloud (its own intrinsics)."""
    if not path.is_file():
        raise ImportDataError("no such recording", path=path)
    if path.suffix not in (".db3", ".bag"):
        raise ImportDataError("a RealSense recording is a .db3 (or an older .bag) file", path=path)
    if into and overwrite:
        raise ImportDataError("--into and --overwrite exclude each other")
    from comgrasp.importers.realsense import import_realsense

    result = import_realsense(path, out, role=role, into=into, overwrite=overwrite)
    i = result.intrinsics
    gaps = f", {result.frame_gaps} frames missing in the recording" if result.frame_gaps else ""
    typer.echo(
        f"{counted(result.clouds, 'cloud')} ({i.width}x{i.height}, fx {i.fx:.2f}, depth unit "
        f"{1000 * result.depth_unit_m:.3f} mm, camera {result.serial}"
        f"{', coloured' if result.coloured else ''}) from {path} -> trial {result.trial} of "
        f"{result.path}{gaps}"
    )


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``import realsense`` (``record --cell`` is an option of ``record``)."""
    groups["import"].command("realsense")(import_realsense_cmd)
