"""Input paths of commands, checked before a command imports its heavy modules.

A mistyped path is refused at once, in the words of the reader that would have refused it
seconds later (after numpy, polars and the rest were loaded); every other check stays with
that reader.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from comgrasp.errors import NO_BAG, NO_SESSION, NO_SUCH_PATH, ImportDataError, SessionError


def require_sessions(paths: Iterable[Path]) -> None:
    """SessionError for the first path that is neither a trial file nor a directory (what
    :func:`comgrasp.dataset.session.open_session` refuses)."""
    for path in paths:
        if not (path.is_file() or path.is_dir()):
            raise SessionError(NO_SESSION, path=path)


def require_inputs(paths: Iterable[Path]) -> None:
    """ImportDataError for the first path that does not exist (what the loaders of sessions,
    trial tables and legacy logs refuse)."""
    for path in paths:
        if not path.exists():
            raise ImportDataError(NO_SUCH_PATH, path=path)


def require_readable(paths: Iterable[Path]) -> None:
    """ImportDataError for the first path that cannot be opened for reading, with the reason
    the legacy-log reader gives (``cannot read: No such file or directory``)."""
    for path in paths:
        try:
            path.open("rb").close()
        except OSError as err:
            raise ImportDataError(f"cannot read: {err.strerror}", path=path) from None


def require_bag(path: Path) -> None:
    """ImportDataError when the bag to import does not exist (what the bag reader refuses)."""
    if not path.exists():
        raise ImportDataError(NO_BAG, path=path)


__all__ = ["require_bag", "require_inputs", "require_readable", "require_sessions"]
