"""Output paths of commands: never an input, never an existing file without ``--overwrite``.

A command's output replaces nothing silently: an existing output is refused unless the user
passes ``--overwrite`` and the file is one comgrasp wrote (:mod:`comgrasp.cli.output_marks`),
and an output that is (or holds, or lies inside) one of the command's inputs is refused
always, since writing it would destroy what is being read.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from comgrasp.errors import ComgraspError


class OutputError(ComgraspError):
    """An output path that would replace or destroy data."""


def _overlaps(a: Path, b: Path) -> bool:
    return a == b or a in b.parents or b in a.parents


def check_output(
    out: Path,
    *,
    overwrite: bool,
    inputs: Iterable[Path] = (),
    flag: str = "--out",
    folder: bool = False,
) -> None:
    """OutputError unless ``out`` may be written (see the module docstring).

    ``folder`` outputs (a report) are refused when they exist and are not empty.
    """
    target = out.resolve()
    for source in inputs:
        resolved = source.resolve()
        # a folder output may hold an input file (a report beside its ablation table)
        clash = _overlaps(target, resolved) and not (folder and target in resolved.parents)
        if clash:
            msg = f"{flag} {out}: is, holds or lies inside the input {source}; refusing to write it"
            raise OutputError(msg)
    if not (out.exists() or out.is_symlink()):
        return
    if folder:
        if not out.is_dir():
            raise OutputError(f"{flag} {out}: exists and is not a folder")
        if overwrite or not any(out.iterdir()):
            return
    elif out.is_dir():
        raise OutputError(f"{flag} {out}: is a folder, not a file")
    elif overwrite:
        from comgrasp.cli.output_marks import not_ours

        why = not_ours(out)
        if why is None:
            return
        msg = (
            f"{flag} {out}: exists and was not written by comgrasp ({why}); refusing to "
            "replace it (remove it yourself or pick another path)"
        )
        raise OutputError(msg)
    raise OutputError(f"{flag} {out}: exists; pass --overwrite to replace it")


__all__ = ["OutputError", "check_output"]
