"""Progress of long commands, on stderr so it never mixes with what a command prints.

On a terminal a rich bar (gone when the work ends); otherwise (a pipe, a CI log, a notebook's
``!comgrasp``) one plain line when the work starts, then at most one every ``interval_s``
seconds, and one when it is complete, so a silent 20 s in a log reads as work, not a hang.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

#: ``update(done, total, step)``: ``total`` None while unknown, ``step`` a short phase name.
Update = Callable[[int, int | None, str | None], None]


class LineProgress:
    """Periodic ``description: step done/total`` lines for a stream that is not a terminal."""

    def __init__(
        self,
        description: str,
        stream: TextIO,
        *,
        interval_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.description = description
        self.stream = stream
        self.interval_s = interval_s
        self.clock = clock
        self._start = clock()
        self._last: float | None = None
        self._last_step: str | None = None
        self._finished = False

    def update(self, done: int, total: int | None, step: str | None = None) -> None:
        """Print a line if this is the first update, a new step, the last one, or if
        ``interval_s`` has passed since the previous line."""
        now = self.clock()
        complete = total is not None and done >= total
        due = (
            self._last is None
            or step != self._last_step
            or now - self._last >= self.interval_s
            or (complete and not self._finished)
        )
        if not due or (complete and self._finished):
            return
        what = f"{self.description}: {step}" if step else self.description
        count = f"{done}/{total}" if total is not None else f"{done}"
        self.stream.write(f"{what} {count} ({now - self._start:.0f} s)\n")
        self.stream.flush()
        self._last, self._last_step = now, step
        self._finished = complete


@contextmanager
def progress(description: str, *, stream: TextIO | None = None) -> Iterator[Update]:
    """Yield ``update(done, total, step)``: a rich bar on a terminal, periodic lines otherwise."""
    out = sys.stderr if stream is None else stream
    if not out.isatty():
        out.write(f"{description} ...\n")
        out.flush()
        lines = LineProgress(description, out)
        yield lines.update
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=Console(file=out), transient=True) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int | None, step: str | None = None) -> None:
            text = f"{description}: {step}" if step else description
            bar.update(task, description=text, completed=done, total=total)

        yield update


__all__ = ["LineProgress", "Update", "progress"]
