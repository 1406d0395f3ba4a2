"""The root of the ``comgrasp`` command: the typer app, its tidy help and its error line.

Command modules register themselves through ``register(app, groups)``, where ``groups``
holds the shared sub-apps (``replay``, ``sim``, ``import``), made here once.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Sequence
from typing import Annotated, Any

# Plain help and usage errors unless the user asks for typer's rich ones (TYPER_USE_RICH=1):
# rich's help renderer imports markdown and syntax highlighting, which would double the time
# `comgrasp --help` takes to answer. Read by typer when it is first imported, so set here.
os.environ.setdefault("TYPER_USE_RICH", "0")

import typer
from typer.core import TyperArgument, TyperGroup, TyperOption

#: The commands ``--help`` lists first, in the order of the work: record a session, look at
#: it, analyse it, report and view it. The others follow in the order they are registered.
WORKFLOW_ORDER: tuple[str, ...] = (
    "record",
    "info",
    "summary",
    "replay",
    "ablate",
    "com",
    "report",
    "view",
)


class _Group(TyperGroup):
    """The root group: tidies the help of every command before click runs (see _tidy_help)
    and lists the commands in workflow order (WORKFLOW_ORDER)."""

    def main(self, *args: Any, **kwargs: Any) -> Any:
        _tidy_help(self)
        return super().main(*args, **kwargs)

    def list_commands(self, ctx: Any) -> list[str]:
        names = super().list_commands(ctx)
        rank = {name: i for i, name in enumerate(WORKFLOW_ORDER)}
        return sorted(names, key=lambda name: rank.get(name, len(rank)))


app = typer.Typer(
    name="comgrasp",
    cls=_Group,
    help="Record grasp-stability experiments into MCAP and analyse them offline.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # wide enough that each command's one-line help is not cut to a few words
    context_settings={"max_content_width": 110},
)
groups: dict[str, typer.Typer] = {
    "replay": typer.Typer(help="Recompute metrics and learning offline.", no_args_is_help=True),
    "sim": typer.Typer(help="The digital twin of the xArm6 cell.", no_args_is_help=True),
    "import": typer.Typer(
        help="Bring existing data in (legacy CSV logs, bags).", no_args_is_help=True
    ),
}
for _name, _group in groups.items():
    app.add_typer(_group, name=_name)

#: Command modules, each with ``register(app, groups)``.
_COMMAND_MODULES = (
    "comgrasp.cli.session_cmds",
    "comgrasp.cli.learning_cmds",
    "comgrasp.cli.stability_cmds",
    "comgrasp.cli.sim_cmds",
    "comgrasp.cli.record_cmds",
    "comgrasp.cli.report_cmds",
    "comgrasp.cli.view_cmds",
    "comgrasp.cli.import_cmds",
    "comgrasp.cli.lab_cmds",
    "comgrasp.cli.perception_cmds",
    "comgrasp.cli.object_cmds",
)


def _print_version(value: bool) -> None:
    if value:
        from comgrasp import __version__

        typer.echo(f"comgrasp {__version__}")
        raise typer.Exit


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            is_eager=True,
            expose_value=False,
            callback=_print_version,
            help="Print the version and exit.",
        ),
    ] = False,
) -> None:
    """comgrasp: grasp-stability recording and offline analysis."""


#: What the help shows for a value of each Python type (typer's default is ``<list[Path]>``).
_METAVARS: dict[str, str] = {
    "str": "TEXT",
    "int": "INTEGER",
    "float": "NUMBER",
    "Path": "PATH",
    "bool": "BOOLEAN",
}


def _metavar(param: TyperOption) -> str:
    """An upper-case metavar in click's usual style: PATH, NUMBER, TEXT (repeatable options
    say so in their help)."""
    label = param.bare_type()
    if label.startswith("list[") and label.endswith("]"):
        label = label[len("list[") : -1]
    word = _METAVARS.get(label, label.upper() if label.isidentifier() else "VALUE")
    return f"{word}..." if param.nargs > 1 else word


def _tidy_param(param: Any) -> None:
    if isinstance(param, TyperOption):
        if param.is_flag:
            param.metavar = ""
        elif param.metavar is None:
            param.metavar = _metavar(param)
    elif isinstance(param, TyperArgument) and param.metavar is None and param.name:
        param.metavar = param.name.upper()
        # the argument's name already says what it is; no type column beside it
        param.display_type_rich = lambda ctx: None  # type: ignore[method-assign]


def _tidy_help(command: Any) -> None:
    """Replace typer's ``<bool>``/``<list[Path]>`` type column: flags show nothing, values an
    upper-case metavar (PATH, NUMBER), arguments their name in upper case. Idempotent."""
    if getattr(command, "_comgrasp_tidy", False):
        return
    help_option = command.get_help_option(command.context_class(command))
    for param in [*command.params, *([help_option] if help_option is not None else [])]:
        _tidy_param(param)
    command._comgrasp_tidy = True
    for sub in getattr(command, "commands", {}).values():
        _tidy_help(sub)


def _register_all() -> None:
    for module_name in _COMMAND_MODULES:
        module = importlib.import_module(module_name)
        module.register(app, groups)


_register_all()


def _takes_allow_damaged(args: Sequence[str], command: Any = None) -> bool:
    """Whether the command named by ``args`` has ``--allow-damaged`` (the hint names it only
    where it exists)."""
    if command is None:
        command = typer.main.get_command(app)
    for word in args:
        sub = getattr(command, "commands", {}).get(word)
        if sub is None:
            break
        command = sub
    return any("--allow-damaged" in getattr(p, "opts", ()) for p in command.params)


def run(args: Sequence[str] | None = None, *, command: Any = None) -> None:
    """Run the app on ``args`` (default: ``sys.argv``); comgrasp's own errors become one clear
    line (exit 2), a damaged session one ``problem:`` line per trial, then the error.

    ``command``: the click command built from ``app`` (``typer.main.get_command``), for a
    caller that runs many command lines in one process and builds it once.
    """
    import sys

    from comgrasp.errors import ComgraspError, DamagedSessionError

    words = list(sys.argv[1:] if args is None else args)
    try:
        if command is None:
            app(args=args)
        else:
            command.main(args=words, prog_name="comgrasp")
    except DamagedSessionError as err:
        for item in err.damaged:
            typer.echo(f"problem: {item.line()}", err=True)
        hint = (
            "; --allow-damaged computes without them"
            if _takes_allow_damaged(words, command)
            else ""
        )
        typer.echo(f"error: {err.reason}{hint}", err=True)
        raise SystemExit(2) from None
    except ComgraspError as err:
        typer.echo(f"error: {err}", err=True)
        raise SystemExit(2) from None


__all__ = ["WORKFLOW_ORDER", "app", "groups", "run"]
