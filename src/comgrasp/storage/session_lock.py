"""One writer per session: an exclusive ``flock`` on the session's ``.comgrasp.lock``.

Whatever writes into a session directory (``record``, ``record --resume``, the output of
``doctor --recover``) holds the lock for the whole write, so a second writer can neither set
the live ``.partial`` aside nor write a trial of the same index. The lock is advisory and
belongs to the open file, so the kernel releases it when the process ends, however it ends; a
lock file left by a crash is only a stale file that the next writer locks again. The holder
writes its pid (and host) into the file after locking, and a refused writer names it.

A clean release removes the lock file, while still holding it and only if the name still
leads to the file that was locked; a writer that opened the file just before it was removed
sees that the name now leads elsewhere and locks again. Readers never take the lock.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import time
from pathlib import Path
from typing import Final

from comgrasp.errors import RecorderError
from comgrasp.storage.layout import LOCK_FILE

#: Tries at locking while the lock file is removed and made anew under us.
_ATTEMPTS: Final = 5
#: How long a refused writer waits for the holder to have written its pid.
_PID_WAIT_S: Final = 0.5


def reason_of(err: OSError) -> str:
    """The short reason an OS error gives ("Permission denied", "Read-only file system")."""
    return err.strerror or type(err).__name__


class SessionLock:
    """The held lock of one session directory; :meth:`release` (or ``with``) gives it back."""

    def __init__(self, directory: Path, fd: int) -> None:
        self.directory = directory
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, directory: Path) -> SessionLock:
        """Lock ``directory`` for writing; RecorderError (one line) when another process holds
        it or the directory cannot be written."""
        path = directory / LOCK_FILE
        for _ in range(_ATTEMPTS):
            try:
                flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
                fd = os.open(path, flags, 0o644)
            except OSError as err:
                raise _cannot_write(directory, err) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder(fd)
                os.close(fd)
                raise RecorderError(busy_message(directory, holder)) from None
            except OSError as err:  # no lock service (some network file systems)
                os.close(fd)
                msg = f"{directory}: cannot lock the session ({reason_of(err)})"
                raise RecorderError(msg) from None
            if not _same_file(fd, path):  # removed by its last holder as we opened it
                os.close(fd)
                continue
            lock = cls(directory, fd)
            try:
                if not os.access(directory, os.W_OK | os.X_OK):
                    raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
                os.fsync(fd)  # seen by a writer on another host of a shared disk
            except OSError as err:
                lock.release()
                raise _cannot_write(directory, err) from None
            return lock
        msg = f"{directory}: cannot lock the session (its lock file keeps being replaced)"
        raise RecorderError(msg)

    @property
    def held(self) -> bool:
        """True until released."""
        return self._fd is not None

    def release(self, *, moved_to: Path | None = None) -> None:
        """Give the lock back and remove the lock file if it is still the one locked.

        ``moved_to``: where the directory now lies (a work directory renamed into place).
        """
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        if moved_to is not None:
            self.directory = moved_to
        path = self.directory / LOCK_FILE
        try:
            if _same_file(fd, path):
                path.unlink()  # while locked: a later writer never locks a removed file
        except OSError:
            pass  # a lock file left behind is stale and harmless
        finally:
            os.close(fd)

    def __enter__(self) -> SessionLock:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.release()


def holds_entries(directory: Path) -> bool:
    """True when a directory holds anything besides a lock file (a stale one counts as none)."""
    return any(p.name != LOCK_FILE for p in directory.iterdir())


def make_directory(directory: Path) -> None:
    """Create a missing session directory with an exclusive ``mkdir`` (parents as needed).

    One made meanwhile by a racing writer is left to the lock to decide; RecorderError (one
    line naming the path and the reason) when it cannot be made.
    """
    if directory.is_dir():
        return
    try:
        directory.parent.mkdir(parents=True, exist_ok=True)
        directory.mkdir()  # never exist_ok: creating is a claim, not a check
    except FileExistsError:
        if directory.is_dir():
            return
        raise RecorderError(_blocked(directory)) from None
    except NotADirectoryError:
        raise RecorderError(_blocked(directory)) from None
    except OSError as err:
        msg = f"{directory}: cannot create the session directory ({reason_of(err)})"
        raise RecorderError(msg) from None


def _blocked(directory: Path) -> str:
    """Why a directory cannot be made: a file lies where it or a parent should be."""
    for path in (directory, *directory.parents):
        if path.exists() and not path.is_dir():
            return f"{directory}: cannot create the session directory ({path} is a file)"
    return f"{directory}: cannot create the session directory (a file is in the way)"


def current_holder(directory: Path) -> str | None:
    """Who writes ``directory`` now ("pid 123 on host"), or None; never creates the lock file.

    Lets a refusal that does not need the lock still say that a writer is at work.
    """
    try:
        fd = os.open(directory / LOCK_FILE, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return _holder(fd)
        except OSError:
            return None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def busy_message(directory: Path, holder: str) -> str:
    """The one line a refused second writer prints."""
    return (
        f"{directory}: another process ({holder}) is writing this session; refusing to write it too"
    )


def _holder(fd: int) -> str:
    """'pid N on HOST' from a held lock file (its holder may not have written it yet)."""
    deadline = time.monotonic() + _PID_WAIT_S
    while True:
        with contextlib.suppress(OSError):
            words = os.pread(fd, 256, 0).decode("utf-8", "replace").split()
            if words and words[0].isdigit():
                host = f" on {words[1]}" if len(words) > 1 else ""
                return f"pid {words[0]}{host}"
        if time.monotonic() >= deadline:
            return "pid unknown"
        time.sleep(0.02)


def _same_file(fd: int, path: Path) -> bool:
    """True when ``path`` still names the open file ``fd``."""
    try:
        st = path.lstat()
    except OSError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


def _cannot_write(directory: Path, err: OSError) -> RecorderError:
    if isinstance(err, FileNotFoundError | NotADirectoryError) and not directory.is_dir():
        return RecorderError(f"{directory}: no such session directory")
    if err.errno == errno.ELOOP:  # O_NOFOLLOW met a link where the lock file should be
        return RecorderError(f"{directory / LOCK_FILE}: is a symbolic link; refusing to use it")
    return RecorderError(f"{directory}: cannot write into this directory ({reason_of(err)})")


__all__ = [
    "SessionLock",
    "busy_message",
    "current_holder",
    "holds_entries",
    "make_directory",
    "reason_of",
]
