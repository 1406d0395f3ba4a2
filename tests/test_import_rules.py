"""Imports run one way (docs/architecture.md): a small AST check of which package imports which.

Layers, bottom up: the shared contracts (``wellknown``, ``records``, ``errors``, ``transforms``,
``numerics``, ...), then ``msgs`` and ``robot``, then the storage layer (``storage``: the session
layout, the MCAP writer and reader), then ``grasping``, ``recorder``, ``analysis`` and
``importers``, then the episode protocol (``protocol``), then the sources and edges (``sim``,
``reports``), then ``cli``. Nothing imports
``cli``; nothing below ``sim`` imports the simulator. ``KNOWN_BACK_EDGES`` lists the
back-edges that still exist, each to be removed (issue: one home per concept); the test fails
on any new one, and on a listed one that has gone (so the list only shrinks).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "comgrasp"

#: What each package may import besides the shared contracts (top-level modules).
ALLOWED: dict[str, set[str]] = {
    "catalog": set(),
    "msgs": set(),
    "robot": set(),
    "storage": {"catalog", "msgs"},
    "grasping": {"catalog", "robot"},
    "recorder": {"catalog", "msgs", "storage"},
    "analysis": {"catalog", "msgs", "storage", "grasping", "robot"},
    "importers": {"catalog", "msgs", "storage", "analysis", "grasping", "recorder", "lab"},
    "reports": {"catalog", "analysis", "grasping", "msgs", "robot", "storage"},
    "protocol": {"catalog", "msgs", "storage", "robot", "grasping", "recorder", "analysis"},
    "sim": {"catalog", "msgs", "storage", "robot", "grasping", "recorder", "analysis", "protocol"},
    # the real cell; sim only for the object's mesh and physical record (sim.objects)
    "lab": {
        "catalog",
        "msgs",
        "storage",
        "robot",
        "grasping",
        "recorder",
        "analysis",
        "protocol",
        "sim",
    },
    "cli": {
        "catalog",
        "msgs",
        "robot",
        "storage",
        "grasping",
        "recorder",
        "analysis",
        "importers",
        "lab",
        "protocol",
        "reports",
        "sim",
    },
}
PACKAGES = set(ALLOWED)

#: Back-edges that still exist: (importing module, imported package).
KNOWN_BACK_EDGES: set[tuple[str, str]] = set()


def _imports(path: Path) -> set[str]:
    """Top-level comgrasp packages a module imports (at any depth, lazy imports included)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names: list[str] = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "comgrasp" and len(parts) > 1:
                found.add(parts[1])
    return found


def _edges() -> set[tuple[str, str]]:
    edges: set[tuple[str, str]] = set()
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC)
        if len(rel.parts) < 2 or rel.parts[0] not in PACKAGES:
            continue
        own = rel.parts[0]
        for target in _imports(path) & PACKAGES - {own}:
            edges.add((rel.as_posix(), target))
    return edges


def test_imports_run_one_way() -> None:
    bad = sorted(
        (module, target)
        for module, target in _edges()
        if target not in ALLOWED[module.split("/")[0]] and (module, target) not in KNOWN_BACK_EDGES
    )
    assert not bad, "imports against the layering (docs/architecture.md):\n" + "\n".join(
        f"  {m} imports comgrasp.{t}" for m, t in bad
    )


def test_the_list_of_known_back_edges_only_shrinks() -> None:
    gone = sorted(KNOWN_BACK_EDGES - _edges())
    assert not gone, f"remove these from KNOWN_BACK_EDGES, they are gone: {gone}"


@pytest.mark.parametrize(
    "package", ["analysis", "grasping", "robot", "storage", "recorder", "protocol", "reports"]
)
def test_nothing_below_the_sources_imports_the_simulator_or_the_cli(package: str) -> None:
    for module, target in _edges():
        if module.startswith(f"{package}/"):
            assert target not in {"sim", "cli"}, f"{module} imports comgrasp.{target}"


def test_every_mcap_byte_goes_through_one_writer() -> None:
    """Only the storage layer's MCAP writer builds mcap's ``Writer`` (issue: one writer)."""
    users = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            if any(n == "mcap.writer" or n.startswith("mcap.writer.") for n in names):
                users.append(path.relative_to(SRC).as_posix())
    assert sorted(set(users)) == ["storage/mcap_writer.py"]
