"""Imports run one way (docs/architecture.md): a small AST check of which package imports which.

Layers, bottom up: the shared contracts (the top-level modules ``wellknown``, ``records``,
``errors``, ``transforms``, ``numerics``, ``progress_types``, ...: they import only each other,
never a package), then ``catalog``, ``msgs`` and ``robot``, then the storage layer (``storage``:
the session layout, the MCAP writer and reader), then ``grasping``, ``recorder``, ``analysis``
and ``importers``, then the episode protocol (``protocol``), then the sources and edges
(``sim``, ``lab``, ``reports``), then ``cli``. Nothing imports ``cli``; nothing below ``sim``
imports the simulator. Every form is seen: ``import comgrasp.x``, ``from comgrasp.x.y import
z``, ``from comgrasp import x`` and relative imports, in every module of every package and
subpackage, lazy imports included. ``KNOWN_BACK_EDGES`` lists the back-edges that still exist,
each to be removed (issue: one home per concept); the test fails on any new one, and on a
listed one that has gone (so the list only shrinks).
"""

from __future__ import annotations

import ast
import io
import tokenize
from functools import cache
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

#: The shared contracts: the top-level modules (``comgrasp`` itself, ``__version__``, included).
ROOT = "comgrasp"
SHARED = {p.stem for p in SRC.glob("*.py") if p.stem != "__init__"} | {ROOT}

#: Back-edges that still exist: (importing module, imported package or module).
KNOWN_BACK_EDGES: set[tuple[str, str]] = set()

#: Function-level imports of comgrasp modules outside ``cli/`` with no comment saying why,
#: as found when this check was added: (module, imported module). The list may only shrink:
#: move such an import to the top of its module, or say on the line above why it is lazy.
#: ``cli/`` is exempt: its lazy imports keep the start-up of every command fast.
UNEXPLAINED_LAZY_IMPORTS: set[tuple[str, str]] = {
    ("analysis/com/estimate.py", "comgrasp.dataset.trialset"),
    ("analysis/grasp_export.py", "comgrasp.catalog"),
    ("analysis/perception/replay.py", "comgrasp.dataset.session"),
    ("analysis/perception/replay.py", "comgrasp.catalog"),
    ("analysis/perception/replay.py", "comgrasp.catalog.spec"),
    ("analysis/pipeline.py", "comgrasp.analysis.learning.ablation"),
    ("analysis/pipeline.py", "comgrasp.analysis.com.estimate"),
    ("analysis/pipeline.py", "comgrasp.dataset.session"),
    ("analysis/pipeline.py", "comgrasp.analysis.stability.replay"),
    ("analysis/pipeline.py", "comgrasp.analysis.statistics.stats"),
    ("dataset/session.py", "comgrasp.dataset.trialset"),
    ("analysis/stability/replay.py", "comgrasp.dataset.session"),
    ("analysis/statistics/stats.py", "comgrasp.dataset.trialset"),
    ("analysis/learning/sweep.py", "comgrasp.dataset.session"),
    ("analysis/learning/sweep.py", "comgrasp.analysis.stability.replay"),
    ("dataset/trialset.py", "comgrasp.analysis.learning.qlearning"),
    ("dataset/trialset.py", "comgrasp.dataset.reward"),
    ("dataset/trialset.py", "comgrasp.dataset.session"),
    ("dataset/trialset.py", "comgrasp.analysis.stability.measure"),
    ("dataset/trialset.py", "comgrasp.dataset.schema"),
    ("dataset/trialset.py", "comgrasp.grasping.state_keys"),
    ("importers/export.py", "comgrasp.dataset.session"),
    ("importers/realsense.py", "comgrasp.dataset.session"),
    ("lab/lab_file.py", "comgrasp.safe_yaml"),
    ("recorder/ros2_config.py", "comgrasp.catalog"),
    ("recorder/ros2_config.py", "comgrasp.catalog.describe"),
    ("recorder/ros2_env.py", "comgrasp.msgs.ros_package"),
    ("reports/mesh.py", "comgrasp.catalog"),
    ("reports/view.py", "comgrasp.dataset.session"),
    ("reports/view.py", "comgrasp.msgs.convert"),
    ("sim/accuracy.py", "comgrasp.dataset.session"),
    ("sim/accuracy.py", "comgrasp.analysis.stability.replay"),
    ("sim/accuracy.py", "comgrasp.sim.cell"),
    ("sim/catalog_truth.py", "comgrasp.analysis.perception.replay"),
    ("sim/catalog_truth.py", "comgrasp.dataset.stability_params"),
    ("sim/catalog_truth.py", "comgrasp.dataset.trialset"),
    ("sim/catalog_truth.py", "comgrasp.sim.accuracy"),
    ("sim/catalog_truth.py", "comgrasp.sim.com_accuracy"),
    ("sim/cell.py", "comgrasp.dataset.session"),
    ("sim/com_accuracy.py", "comgrasp.analysis.com.estimate"),
    ("sim/com_accuracy.py", "comgrasp.dataset.session"),
    ("sim/com_accuracy.py", "comgrasp.analysis.statistics.stats"),
    ("sim/policy_study.py", "comgrasp.analysis.com.estimate"),
    ("sim/policy_study.py", "comgrasp.analysis.statistics.stats"),
    ("sim/policy_study.py", "comgrasp.dataset.trialset"),
    ("sim/policy_study.py", "comgrasp.sim.cell"),
    ("sim/turned_study.py", "comgrasp.dataset.session"),
    ("sim/turned_study.py", "comgrasp.analysis.stability.replay"),
}


def _unit(rel: Path) -> str:
    """The package a module belongs to (its top-level folder), else the shared module's name."""
    if len(rel.parts) > 1:
        return rel.parts[0]
    return ROOT if rel.stem == "__init__" else rel.stem


def _absolute(node: ast.ImportFrom, rel: Path) -> str:
    """The dotted module an ``ImportFrom`` names, relative imports resolved against ``rel``."""
    if node.level == 0:
        return node.module or ""
    package = ["comgrasp", *rel.parts[:-1]]
    base = package[: len(package) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _imported_modules(tree: ast.AST, rel: Path) -> list[tuple[ast.stmt, str]]:
    """Every (import statement, comgrasp module it names) under ``tree``; ``from comgrasp
    import x`` names ``comgrasp.x`` (or ``comgrasp`` for an attribute such as ``__version__``)."""
    found: list[tuple[ast.stmt, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node, a.name) for a in node.names if a.name.split(".")[0] == ROOT]
        elif isinstance(node, ast.ImportFrom):
            module = _absolute(node, rel)
            if module.split(".")[0] != ROOT:
                continue
            if module == ROOT:
                for alias in node.names:
                    name = alias.name
                    known = name in PACKAGES or name in SHARED
                    found.append((node, f"{ROOT}.{name}" if known else ROOT))
            else:
                found.append((node, module))
    return found


def _targets(source: str, rel: Path) -> set[str]:
    """The packages and shared modules a module imports (at any depth, lazy imports included)."""
    found: set[str] = set()
    for _, module in _imported_modules(ast.parse(source), rel):
        parts = module.split(".")
        found.add(parts[1] if len(parts) > 1 else ROOT)
    return found


@cache
def _modules() -> list[tuple[Path, str]]:
    """Every module of the package, as (path under ``comgrasp/``, source); read once."""
    return [
        (path.relative_to(SRC), path.read_text(encoding="utf-8"))
        for path in sorted(SRC.rglob("*.py"))
    ]


@cache
def _edges() -> frozenset[tuple[str, str]]:
    """(module, package or shared module it imports), its own package left out."""
    edges: set[tuple[str, str]] = set()
    for rel, source in _modules():
        own = _unit(rel)
        for target in _targets(source, rel) - {own}:
            edges.add((rel.as_posix(), target))
    return frozenset(edges)


@pytest.mark.parametrize(
    ("source", "rel", "expected"),
    [
        ("from comgrasp import analysis", "sim/x.py", {"analysis"}),
        ("from comgrasp import __version__, wellknown as wk", "sim/x.py", {ROOT, "wellknown"}),
        ("import comgrasp.dataset.session", "sim/x.py", {"analysis"}),
        ("def f():\n    from comgrasp.catalog.spec import stl_bytes", "lab/x.py", {"catalog"}),
        ("from ..analysis import session", "sim/x.py", {"analysis"}),
        ("from . import cell", "sim/x.py", {"sim"}),
        ("from .sub.deep import y", "sim/inner/x.py", {"sim"}),
        ("from .analysis import session", "records.py", {"analysis"}),
        ("import numpy\nfrom rich import progress", "sim/x.py", set()),
    ],
)
def test_every_import_form_is_seen(source: str, rel: str, expected: set[str]) -> None:
    assert _targets(source, Path(rel)) == expected


def test_every_package_and_subpackage_is_in_the_table() -> None:
    """A new package (or a folder of modules) cannot escape the rules by being unlisted."""
    folders = {rel.parts[0] for rel, _ in _modules() if len(rel.parts) > 1}
    assert folders == PACKAGES, f"list in ALLOWED (and docs/architecture.md): {folders ^ PACKAGES}"
    unknown = sorted((m, t) for m, t in _edges() if t not in PACKAGES | SHARED)
    assert not unknown, f"imports of what is neither a package nor a shared module: {unknown}"


def test_imports_run_one_way() -> None:
    bad = sorted(
        (module, target)
        for module, target in _edges()
        if "/" in module
        and target not in ALLOWED[module.split("/")[0]] | SHARED
        and (module, target) not in KNOWN_BACK_EDGES
    )
    assert not bad, "imports against the layering (docs/architecture.md):\n" + "\n".join(
        f"  {m} imports comgrasp.{t}" for m, t in bad
    )


def test_shared_modules_import_only_shared_modules() -> None:
    """The shared contracts sit below every package: importable by all, they import none."""
    bad = sorted(
        (module, target)
        for module, target in _edges()
        if "/" not in module and target not in SHARED and (module, target) not in KNOWN_BACK_EDGES
    )
    assert not bad, f"shared modules importing a package: {bad}"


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


def _comment_lines(source: str) -> set[int]:
    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    return {tok.start[0] for tok in tokens if tok.type == tokenize.COMMENT}


@cache
def _unexplained_lazy_imports() -> frozenset[tuple[str, str]]:
    """Function-level comgrasp imports outside ``cli/`` without a comment on their line or
    the line above."""
    found: set[tuple[str, str]] = set()
    for rel, source in _modules():
        if rel.parts[0] == "cli":
            continue
        tree = ast.parse(source)
        comments = _comment_lines(source)
        for func in ast.walk(tree):
            if not isinstance(func, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node, module in _imported_modules(func, rel):
                if not {node.lineno, node.lineno - 1} & comments:
                    found.add((rel.as_posix(), module))
    return frozenset(found)


def test_lazy_imports_outside_the_cli_say_why() -> None:
    """A function-level import hides a dependency (often a file circle); say why it is there."""
    new = sorted(_unexplained_lazy_imports() - UNEXPLAINED_LAZY_IMPORTS)
    assert not new, (
        "function-level imports with no comment on their line or the line above saying why "
        f"(move them to the top of the module, or explain them): {new}"
    )


def test_the_list_of_unexplained_lazy_imports_only_shrinks() -> None:
    gone = sorted(UNEXPLAINED_LAZY_IMPORTS - _unexplained_lazy_imports())
    assert not gone, f"remove these from UNEXPLAINED_LAZY_IMPORTS, they are gone: {gone}"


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
