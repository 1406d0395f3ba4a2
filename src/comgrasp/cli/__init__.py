"""The ``comgrasp`` command: one typer app, thin. Each command module parses, calls one
function of the package and prints; no logic lives here.

The app is built in :mod:`comgrasp.cli.root` on first use of ``app`` (or ``groups``), so that
``comgrasp --version`` answers without importing typer. Command modules import only light
things at module level and the heavy ones (numpy, open3d, mujoco, dask) inside the command,
after its arguments are checked: a refused invocation answers at once.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import typer

    app: typer.Typer
    groups: dict[str, typer.Typer]

#: Names served by :mod:`comgrasp.cli.root`, built on first access.
_LAZY = ("app", "groups")


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        msg = f"module 'comgrasp.cli' has no attribute {name!r}"
        raise AttributeError(msg)
    from comgrasp.cli import root

    value = getattr(root, name)
    globals()[name] = value
    return value


def main() -> None:
    """Console-script entry point; turns comgrasp's own errors into one clear line."""
    if sys.argv[1:] == ["--version"]:  # the one answer that needs neither typer nor the commands
        from comgrasp import __version__

        print(f"comgrasp {__version__}")
        return
    from comgrasp.cli.root import run

    run()


__all__ = ["app", "main"]
