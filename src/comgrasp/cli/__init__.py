"""The ``comgrasp`` command: one typer app, thin. Each command module parses, calls one
function of the package and prints; no logic lives here.

Command modules register themselves through ``register(app, groups)``, where ``groups``
holds the shared sub-apps (``replay``, ``sim``, ``import``).
"""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="comgrasp",
    help="Record grasp-stability experiments into MCAP and analyse them offline.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
groups: dict[str, typer.Typer] = {
    "replay": typer.Typer(help="Recompute metrics and learning offline.", no_args_is_help=True),
    "sim": typer.Typer(help="The digital twin of the xArm6 cell.", no_args_is_help=True),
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
    "comgrasp.cli.perception_cmds",
)


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the version and exit."),
) -> None:
    """comgrasp: grasp-stability recording and offline analysis."""
    if version:
        from comgrasp import __version__

        typer.echo(__version__)
        raise typer.Exit


def _register_all() -> None:
    for module_name in _COMMAND_MODULES:
        module = importlib.import_module(module_name)
        module.register(app, groups)


_register_all()


def main() -> None:
    """Console-script entry point; turns comgrasp's own errors into one clear line."""
    from comgrasp.errors import ComgraspError

    try:
        app()
    except ComgraspError as err:
        typer.echo(f"error: {err}", err=True)
        raise SystemExit(2) from None


__all__ = ["app", "main"]
