"""Where the notebooks' sessions are: the ``SESSIONS`` list of their first cell, else
``$COMGRASP_SESSIONS``, else the fixture sessions.

Jupyter starts each kernel in the notebook's folder (``notebooks/``), not where the user
started Jupyter, so a relative path such as ``sessions/bar_a_right`` (as the README's tour
writes it, from the clone's root) must not be read from ``notebooks/``. A relative path is
read from where Jupyter was started (``$PWD``, which the kernel inherits from the shell that
set ``$COMGRASP_SESSIONS``), else from the clone's root; the first of them that holds it wins.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

#: Environment variable naming the notebooks' sessions (paths separated by ``os.pathsep``).
SESSIONS_VAR = "COMGRASP_SESSIONS"
#: Environment variable naming the folder of fixture sessions (default: datasets/fixtures/).
FIXTURES_VAR = "COMGRASP_FIXTURES"


def clone_root(start: Path | None = None) -> Path | None:
    """The clone's root: the first of ``start`` (default: the working directory) and its
    parents holding ``datasets/fixtures``, else the checkout this package runs from."""
    here = (start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / "datasets" / "fixtures").is_dir():
            return folder
    source = Path(__file__).resolve().parents[3]  # src/comgrasp/dataset/ -> the clone
    if (source / "pyproject.toml").is_file() and (source / "datasets").is_dir():
        return source
    return None


def search_bases(environ: Mapping[str, str] | None = None) -> list[Path]:
    """Folders a relative path is read from, in order: where Jupyter was started (``$PWD``),
    then the clone's root; the working directory only when neither is known."""
    env = os.environ if environ is None else environ
    bases: list[Path] = []
    started = env.get("PWD")
    if started and Path(started).is_dir():
        bases.append(Path(started).resolve())
    root = clone_root()
    if root is not None and root not in bases:
        bases.append(root)
    return bases or [Path.cwd().resolve()]


def resolve_user_path(path: str | Path, environ: Mapping[str, str] | None = None) -> Path:
    """An absolute path for a path a user typed: ``~`` expanded, a relative one read from
    :func:`search_bases` (the first base holding it); FileNotFoundError names the bases."""
    p = Path(path).expanduser()
    if p.is_absolute():
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such session, folder or table")
        return p
    bases = search_bases(environ)
    for base in bases:
        if (base / p).exists():
            return base / p
    tried = ", ".join(str(b) for b in bases)
    raise FileNotFoundError(f"{p}: no such session, folder or table (looked in {tried})")


def fixture_sessions(environ: Mapping[str, str] | None = None) -> list[Path]:
    """Session directories under ``$COMGRASP_FIXTURES`` (else datasets/fixtures/), sorted."""
    env = os.environ if environ is None else environ
    given = env.get(FIXTURES_VAR)
    if given:
        roots = [resolve_user_path(given, env)]
    else:
        root = clone_root()
        roots = [] if root is None else [root / "datasets" / "fixtures"]
    for folder in roots:
        if folder.is_dir():
            found = sorted(p for p in folder.iterdir() if (p / "metadata.yaml").is_file())
            if found:
                return found
    raise FileNotFoundError("no session under datasets/fixtures/: run `make fixtures` first")


def notebook_sessions(
    sessions: Sequence[str | Path] = (), environ: Mapping[str, str] | None = None
) -> list[Path]:
    """The sessions a notebook reads: ``sessions`` (its first cell's ``SESSIONS``), else
    ``$COMGRASP_SESSIONS`` (separated by ``os.pathsep``), else the fixture sessions; each
    relative path read from where Jupyter was started, else the clone's root."""
    env = os.environ if environ is None else environ
    chosen: list[str | Path] = list(sessions)
    if not chosen:
        chosen = [p for p in env.get(SESSIONS_VAR, "").split(os.pathsep) if p.strip()]
    if not chosen:
        return fixture_sessions(env)
    return [resolve_user_path(p, env) for p in chosen]


__all__ = [
    "FIXTURES_VAR",
    "SESSIONS_VAR",
    "clone_root",
    "fixture_sessions",
    "notebook_sessions",
    "resolve_user_path",
    "search_bases",
]
