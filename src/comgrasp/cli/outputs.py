"""Output paths of commands: never an input, never an existing file without ``--overwrite``.

A command's output replaces nothing silently: an existing output is refused unless the user
passes ``--overwrite`` and the file is one comgrasp wrote, unchanged since
(:mod:`comgrasp.cli.output_marks`), and an output that is (or holds, or lies inside) one of
the command's inputs is refused always, since writing it would destroy what is being read.
A table or grasps file gets its mark beside it once written (:func:`mark_output`); the place
of that mark must be free or hold one of ours.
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

    ``folder`` outputs (a report) are refused when they exist and are not empty, unless
    ``overwrite``: then the report itself replaces only files its own mark lists
    (:func:`comgrasp.reports.output.write_report`).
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
        if not folder:
            _check_mark_place(out, flag)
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


def _check_mark_place(out: Path, flag: str) -> None:
    """OutputError when the place of ``out``'s sidecar mark holds a file that is no mark."""
    from comgrasp.cli.output_marks import SIDECAR_SUFFIXES
    from comgrasp.owner_mark import sidecar_of, sidecar_problem

    if out.suffix.lower() not in SIDECAR_SUFFIXES:
        return
    why = sidecar_problem(out)
    if why is not None:
        msg = (
            f"{flag} {out}: its mark would replace {sidecar_of(out)}, which comgrasp did not "
            f"write ({why}); refusing to write it"
        )
        raise OutputError(msg)


def mark_output(out: Path) -> None:
    """Mark a table or grasps file a command just wrote as comgrasp's (its sidecar)."""
    from comgrasp.cli.output_marks import SIDECAR_SUFFIXES
    from comgrasp.owner_mark import mark_file

    if out.suffix.lower() in SIDECAR_SUFFIXES and out.is_file():
        mark_file(out)


__all__ = ["OutputError", "check_output", "mark_output"]
