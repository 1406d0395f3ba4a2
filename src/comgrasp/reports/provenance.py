"""Provenance of a report: which inputs (by content hash), which parameters, which software.

A report is only worth keeping if a reader can tell what it was made from. Inputs are named
by their base name and the paths inside them (never the machine path they were read from),
so the same inputs give the same provenance block on any machine.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from comgrasp.errors import ComgraspError
from comgrasp.owner_mark import MARK_FILE, SIDECAR_SUFFIX
from comgrasp.storage.layout import LOCK_FILE

#: Packages whose versions change the bytes of a report (figures, tables).
SOFTWARE_PACKAGES = ("comgrasp", "numpy", "polars", "matplotlib", "scipy")
_CHUNK_BYTES = 1 << 20


@dataclass(frozen=True, slots=True)
class InputFile:
    """One file of an input: its path relative to the input, size and sha256."""

    name: str
    size_bytes: int
    sha256: str

    def __post_init__(self) -> None:
        if self.size_bytes < 0:
            msg = f"size_bytes must be >= 0, got {self.size_bytes}"
            raise ValueError(msg)
        if len(self.sha256) != 64:
            msg = f"sha256 must be 64 hex digits, got {self.sha256!r}"
            raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class InputDigest:
    """One PATH argument: its files and one digest over all of them (sorted by name)."""

    name: str
    files: tuple[InputFile, ...]
    sha256: str


@dataclass(frozen=True)
class Provenance:
    """Inputs, parameters and software versions of one report."""

    inputs: tuple[InputDigest, ...]
    parameters: Mapping[str, Any] = field(default_factory=dict)
    software: Mapping[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Plain, sorted dict (written as provenance.json beside the report)."""
        return {
            "inputs": [
                {
                    "name": d.name,
                    "sha256": d.sha256,
                    "files": [
                        {"name": f.name, "size_bytes": f.size_bytes, "sha256": f.sha256}
                        for f in d.files
                    ],
                }
                for d in self.inputs
            ],
            "parameters": {k: self.parameters[k] for k in sorted(self.parameters)},
            "software": {k: self.software[k] for k in sorted(self.software)},
        }


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes, read in chunks."""
    digest = hashlib.sha256()
    try:
        with path.open("rb") as stream:
            while chunk := stream.read(_CHUNK_BYTES):
                digest.update(chunk)
    except OSError as err:
        raise ComgraspError(f"{path}: cannot read for hashing: {err}") from None
    return digest.hexdigest()


def _is_bookkeeping(path: Path) -> bool:
    """comgrasp's ownership marks and the writers' lock file: they say who wrote the data and
    who writes it now, not what it holds, so a copy without them has the same provenance."""
    name = path.name
    return name in (MARK_FILE, LOCK_FILE) or name.endswith(SIDECAR_SUFFIX)


def digest_input(path: str | Path) -> InputDigest:
    """Hash one input (a file, or every data file below a directory, in sorted order)."""
    root = Path(path)
    if root.is_dir():
        found = sorted(p for p in root.rglob("*") if p.is_file() and not _is_bookkeeping(p))
        named = [(p.relative_to(root).as_posix(), p) for p in found]
    elif root.is_file():
        named = [(root.name, root)]
    else:
        raise ComgraspError(f"{root}: no such file or directory")
    files = tuple(InputFile(n, p.stat().st_size, sha256_file(p)) for n, p in named)
    total = hashlib.sha256()
    for f in files:
        total.update(f"{f.name}\0{f.sha256}\n".encode())
    return InputDigest(root.name, files, total.hexdigest())


def software_versions(packages: Iterable[str] = SOFTWARE_PACKAGES) -> dict[str, str]:
    """Installed versions of the packages that shape a report's bytes."""
    out: dict[str, str] = {}
    for name in packages:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def collect_provenance(
    inputs: Iterable[str | Path], *, parameters: Mapping[str, Any] | None = None
) -> Provenance:
    """Provenance of a report made from ``inputs`` with ``parameters``."""
    digests = tuple(digest_input(p) for p in inputs)
    return Provenance(digests, dict(parameters or {}), software_versions())


def provenance_markdown(prov: Provenance) -> str:
    """The provenance block of report.md (inputs, parameters, software)."""
    lines = ["| input | files | sha256 |", "|---|---|---|"]
    for d in prov.inputs:
        lines.append(f"| `{d.name}` | {len(d.files)} | `{d.sha256}` |")
    lines += ["", "| parameter | value |", "|---|---|"]
    for key in sorted(prov.parameters):
        lines.append(f"| {key} | `{prov.parameters[key]}` |")
    lines += ["", "| software | version |", "|---|---|"]
    for key in sorted(prov.software):
        lines.append(f"| {key} | {prov.software[key]} |")
    return "\n".join(lines)


__all__ = [
    "SOFTWARE_PACKAGES",
    "InputDigest",
    "InputFile",
    "Provenance",
    "collect_provenance",
    "digest_input",
    "provenance_markdown",
    "sha256_file",
    "software_versions",
]
