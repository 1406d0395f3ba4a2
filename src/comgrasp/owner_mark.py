"""Ownership marks: how ``--overwrite`` tells what comgrasp wrote from anyone else's files.

Names and headers prove nothing: a user's folder may hold a ``metadata.yaml`` and a
``trial_000000.mcap``, a user's table the very columns our writers emit, a user's notes may
be our own table with a column added. So every output carries a mark that comgrasp writes,
and a command replaces or deletes only what a mark covers:

- a directory output (a session, a report folder, doctor's recovered session) holds
  :data:`MARK_FILE`. A report's mark lists every file it wrote with its sha256; a later report
  replaces or removes only files listed there whose bytes are still the listed ones. A
  session's names its fingerprint (the one in its ``metadata.yaml``); what a session holds is
  fixed by its layout (``storage/layout.py``), so its files are not listed one by one.
- a single-file output (``.parquet``, ``.csv``, ``.json``) has a sidecar
  ``.<name>.comgrasp-owner.json`` beside it holding the file's sha256 (:func:`mark_file`);
  a file whose bytes changed since (a user's annotations) is no longer ours.
- a rerun recording (``.rrd``) is recognised by the application id its store info carries
  (``cli/output_marks.py``).

A mark's id is derived, not drawn at random: sha256 over what it covers (a report's file
list, a file's bytes, a session's fingerprint), so the same inputs give the same bytes, marks
included, and a regeneration compares equal with what was committed. The id also makes a
mark self-checking: one edited by hand, or copied beside other bytes, no longer verifies.
Tables carry their mark beside them rather than in a parquet key: a key would change the
table's bytes and, through the provenance a report keeps of its ablation table, the report's.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final

#: The mark format; a mark of another format is not ours.
MARK_FORMAT: Final = "comgrasp.owner/1"
#: The mark of a directory output, inside it.
MARK_FILE: Final = ".comgrasp-owner.json"
#: Suffix of a single file's sidecar mark: ``.<name>`` + this, beside the file.
SIDECAR_SUFFIX: Final = ".comgrasp-owner.json"
#: Kinds of marks.
KIND_SESSION: Final = "session"
KIND_REPORT: Final = "report"
KIND_FILE: Final = "file"

#: A mark is a few kilobytes (a report's is a few dozen lines); anything larger is not one.
_MAX_MARK_BYTES: Final = 1 << 20
_ID: Final = re.compile(r"^[0-9a-f]{32}$")
_SHA256: Final = re.compile(r"^[0-9a-f]{64}$")
_CHUNK_BYTES: Final = 1 << 20


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file's bytes, read in chunks (OSError passes through)."""
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        while chunk := stream.read(_CHUNK_BYTES):
            digest.update(chunk)
    return digest.hexdigest()


def derive_id(kind: str, *parts: str) -> str:
    """The id of a mark of ``kind`` covering ``parts``: 128 bits of their sha256."""
    text = "\0".join((MARK_FORMAT, kind, *parts))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:32]


@dataclass(frozen=True)
class Mark:
    """What one mark says: its kind, what it covers, and the id derived from that.

    ``files`` are (path relative to the mark, sha256) pairs; while a report is rewritten a
    path may be listed with its old and its new digest, so that a run cut short leaves every
    file still recognised.
    """

    kind: str
    basis: str = ""
    files: tuple[tuple[str, str], ...] = ()

    @property
    def id(self) -> str:
        """Derived from the kind, the basis and the files (see the module docstring)."""
        return derive_id(self.kind, self.basis, *(f"{p}\0{h}" for p, h in self.files))

    def digests(self, name: str) -> set[str]:
        """The sha256 values listed for ``name`` (empty when not listed)."""
        return {h for p, h in self.files if p == name}

    def owns(self, root: Path, name: str) -> bool:
        """Whether ``root / name`` is a regular file whose bytes are listed for it."""
        path = root / name
        if path.is_symlink() or not path.is_file() or not self.digests(name):
            return False
        try:
            return sha256_of(path) in self.digests(name)
        except OSError:
            return False

    def to_text(self) -> str:
        """The mark as written: sorted JSON, one trailing newline (same mark, same bytes)."""
        doc = {
            "format": MARK_FORMAT,
            "kind": self.kind,
            "id": self.id,
            "basis": self.basis,
            "files": [{"path": p, "sha256": h} for p, h in sorted(set(self.files))],
        }
        return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def files_mark(kind: str, files: Mapping[str, str] | Iterable[tuple[str, str]]) -> Mark:
    """A mark of ``kind`` listing ``files`` (relative path -> sha256)."""
    pairs = files.items() if isinstance(files, Mapping) else files
    return Mark(kind, files=tuple(sorted(set(pairs))))


def parse_mark(text: str) -> Mark:
    """The mark a text holds; ValueError (saying why) when it is not a valid one of ours."""
    doc = json.loads(text)
    if not isinstance(doc, dict) or doc.get("format") != MARK_FORMAT:
        msg = f"no format {MARK_FORMAT!r}"
        raise ValueError(msg)
    kind, basis, listed = doc.get("kind"), doc.get("basis", ""), doc.get("files", [])
    if not isinstance(kind, str) or not isinstance(basis, str) or not isinstance(listed, list):
        msg = "kind, basis or files of the wrong type"
        raise ValueError(msg)
    files = []
    for entry in listed:
        path = entry.get("path") if isinstance(entry, dict) else None
        digest = entry.get("sha256") if isinstance(entry, dict) else None
        if not isinstance(path, str) or not isinstance(digest, str) or not _SHA256.match(digest):
            msg = "a files entry without path and sha256"
            raise ValueError(msg)
        if path.startswith("/") or ".." in Path(path).parts:
            msg = f"a files entry outside its folder ({path!r})"
            raise ValueError(msg)
        files.append((path, digest))
    mark = Mark(kind, basis, tuple(sorted(set(files))))
    have = doc.get("id")
    if not isinstance(have, str) or not _ID.match(have) or have != mark.id:
        msg = "its id is not the one derived from what it lists"
        raise ValueError(msg)
    return mark


def read_mark(path: Path) -> tuple[Mark | None, str]:
    """The mark at ``path`` and ``""``, or None and why there is no valid mark there."""
    if path.is_symlink() or not path.is_file():
        return None, f"no {path.name}" if not path.exists() else f"{path.name} is no plain file"
    try:
        if path.stat().st_size > _MAX_MARK_BYTES:
            return None, f"{path.name} is too large to be a comgrasp mark"
        return parse_mark(path.read_text(encoding="utf-8")), ""
    except OSError as err:
        return None, f"{path.name} cannot be read ({err.strerror or err})"
    except ValueError as err:  # JSON and UTF-8 errors are ValueErrors too
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        return None, f"{path.name} is not a comgrasp mark ({reason})"


def write_mark(path: Path, mark: Mark) -> None:
    """Write ``mark`` to ``path`` atomically (a temporary file renamed over it)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8", newline="\n") as stream:
        stream.write(mark.to_text())
        stream.flush()
        os.fsync(stream.fileno())
    tmp.replace(path)


def session_mark(fingerprint: str) -> Mark:
    """The mark of a session directory: its fingerprint (from its ``metadata.yaml``)."""
    return Mark(KIND_SESSION, basis=fingerprint)


def sidecar_of(path: Path) -> Path:
    """Where a single file's mark lies: ``.<name>.comgrasp-owner.json`` beside it."""
    return path.with_name(f".{path.name}{SIDECAR_SUFFIX}")


def mark_file(path: Path) -> Path:
    """Write the sidecar mark of a file comgrasp just wrote; returns the sidecar's path."""
    sidecar = sidecar_of(path)
    write_mark(sidecar, files_mark(KIND_FILE, {path.name: sha256_of(path)}))
    return sidecar


def file_mark_problem(path: Path) -> str | None:
    """Why ``path`` is not a file its sidecar marks as comgrasp's unchanged output (None: it is)."""
    sidecar = sidecar_of(path)
    if not (sidecar.exists() or sidecar.is_symlink()):
        return f"it carries no comgrasp mark (no {sidecar.name} beside it)"
    mark, why = read_mark(sidecar)
    if mark is None:
        return why
    if mark.kind != KIND_FILE or not mark.digests(path.name):
        return f"{sidecar.name} marks another file"
    if not mark.owns(path.parent, path.name):
        return "its bytes changed since comgrasp wrote it: its sha256 is not its mark's"
    return None


def sidecar_problem(path: Path) -> str | None:
    """Why the sidecar place of ``path`` may not be written (a file there that is no mark)."""
    sidecar = sidecar_of(path)
    if not (sidecar.exists() or sidecar.is_symlink()):
        return None
    mark, why = read_mark(sidecar)
    if mark is None:
        return why
    return None if mark.kind == KIND_FILE else f"{sidecar.name} marks a comgrasp {mark.kind}"


__all__ = [
    "KIND_FILE",
    "KIND_REPORT",
    "KIND_SESSION",
    "MARK_FILE",
    "MARK_FORMAT",
    "SIDECAR_SUFFIX",
    "Mark",
    "derive_id",
    "file_mark_problem",
    "files_mark",
    "mark_file",
    "parse_mark",
    "read_mark",
    "session_mark",
    "sha256_of",
    "sidecar_of",
    "sidecar_problem",
    "write_mark",
]
