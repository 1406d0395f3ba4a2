"""Progress of long commands, on stderr so it never mixes with what a command prints.

On a terminal a rich bar (gone when the work ends); otherwise (a pipe, a CI log, a notebook's
``!comgrasp``) one plain line when the work starts, then at most one every ``interval_s``
seconds, and one when it is complete, so a silent 20 s in a log reads as work, not a hang.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, TextIO

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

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
        self._state: tuple[int, int | None, str | None] | None = None
        self._finished = False
        self._lock = threading.Lock()

    def update(self, done: int, total: int | None, step: str | None = None) -> None:
        """Print a line if this is the first update, a new step, the last one, or if
        ``interval_s`` has passed since the previous line."""
        with self._lock:
            now = self.clock()
            complete = total is not None and done >= total
            new_step = self._state is None or step != self._state[2]
            self._state = (done, total, step)
            due = (
                new_step
                or self._last is None
                or now - self._last >= self.interval_s
                or (complete and not self._finished)
            )
            if due and not (complete and self._finished):
                self._write(now)
                self._finished = complete

    def heartbeat(self) -> None:
        """A line with the last known state if none was printed for ``interval_s``: work
        that reports no progress for a while still shows it is alive."""
        with self._lock:
            now = self.clock()
            last = self._start if self._last is None else self._last
            if not self._finished and now - last >= self.interval_s:
                self._write(now)

    def _write(self, now: float) -> None:
        elapsed = f"({now - self._start:.0f} s)"
        if self._state is None:
            line = f"{self.description} ... {elapsed}"
        else:
            done, total, step = self._state
            what = f"{self.description}: {step}" if step else self.description
            count = f"{done}/{total}" if total is not None else f"{done}"
            line = f"{what} {count} {elapsed}"
        self.stream.write(line + "\n")
        self.stream.flush()
        self._last = now


@contextmanager
def progress(
    description: str, *, stream: TextIO | None = None, interval_s: float = 5.0
) -> Iterator[Update]:
    """Yield ``update(done, total, step)``: a rich bar on a terminal, else lines (the first
    after ``interval_s`` at the latest, so a quick failure prints only its error)."""
    out = sys.stderr if stream is None else stream
    if not out.isatty():
        lines = LineProgress(description, out, interval_s=interval_s)
        stop = threading.Event()

        def beat() -> None:
            while not stop.wait(interval_s / 5):
                lines.heartbeat()

        ticker = threading.Thread(target=beat, name="comgrasp-progress", daemon=True)
        ticker.start()
        try:
            yield lines.update
        finally:
            stop.set()
            ticker.join()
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


def transient_bar(*columns: Any, console: Console | None = None) -> Progress:
    """A transient rich ``Progress`` (default columns unless given) that draws only on a
    terminal: elsewhere rich would end it with a blank line, which would then open the
    command's output (or precede its error). ``console`` defaults to stdout."""
    from rich.console import Console
    from rich.progress import Progress

    out = Console() if console is None else console
    return Progress(*columns, console=out, transient=True, disable=not out.is_terminal)


__all__ = ["LineProgress", "Update", "progress", "transient_bar"]
