"""Regenerate the parts of docs/architecture.md that list modules and their lines.

``python scripts/architecture.py`` rewrites the blocks between ``<!-- generated: NAME -->``
and ``<!-- end generated -->``; ``--check`` exits 1 naming what is stale instead (the test
suite runs it). Two blocks:

- ``modules``: every package and subpackage with its modules and their line counts;
- ``large``: every module over 600 lines with the line saying why it is one concept. The
  reasons are kept in the block itself (the third column); a module past 800 lines without
  one fails the check, so a large module is always explained.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "comgrasp"
DOC = ROOT / "docs" / "architecture.md"
LISTED_FROM = 600  # modules longer than this are listed with their reason
EXPLAINED_FROM = 800  # modules longer than this must have one
NO_REASON = "(no reason given yet)"
BLOCK = re.compile(r"(<!-- generated: (\w+) -->\n)(.*?)(<!-- end generated -->)", re.S)


def line_counts() -> dict[str, int]:
    """Lines of every module, by path under ``comgrasp/``."""
    return {
        p.relative_to(SRC).as_posix(): len(p.read_text(encoding="utf-8").splitlines())
        for p in sorted(SRC.rglob("*.py"))
    }


def modules_block(counts: dict[str, int]) -> str:
    """One row per package or subpackage: its modules with their lines."""
    groups: dict[str, list[str]] = {}
    for rel, n in counts.items():
        folder, _, name = rel.rpartition("/")
        if name == "__init__.py" and n < 40:
            continue
        groups.setdefault(folder or "(shared)", []).append(f"`{name[:-3]}` {n}")
    rows = ["| package | modules (lines) |", "|---|---|"]
    for folder in sorted(groups, key=lambda f: (f != "(shared)", f)):
        label = "shared top-level modules" if folder == "(shared)" else f"`{folder}/`"
        rows.append(f"| {label} | {', '.join(groups[folder])} |")
    total = sum(counts.values())
    rows.append(f"\n{len(counts)} modules, {total} lines.")
    return "\n".join(rows) + "\n"


def reasons_in(block: str) -> dict[str, str]:
    """The reason column of an existing ``large`` block, by module."""
    found = {}
    for line in block.splitlines():
        m = re.match(r"\| `([^`]+)` \| \d+ \| (.*) \|$", line)
        if m:
            found[m.group(1)] = m.group(2)
    return found


def large_block(counts: dict[str, int], reasons: dict[str, str]) -> str:
    """Every module over 600 lines, longest first, with its reason."""
    rows = ["| module | lines | the one concept |", "|---|---|---|"]
    for rel, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
        if n > LISTED_FROM:
            rows.append(f"| `{rel}` | {n} | {reasons.get(rel, NO_REASON)} |")
    return "\n".join(rows) + "\n"


def regenerate(text: str, counts: dict[str, int]) -> str:
    """``text`` with both blocks made anew from ``counts``."""

    def fill(m: re.Match[str]) -> str:
        name, body = m.group(2), m.group(3)
        new = modules_block(counts) if name == "modules" else large_block(counts, reasons_in(body))
        return m.group(1) + new + m.group(4)

    return BLOCK.sub(fill, text)


def unexplained(counts: dict[str, int], text: str) -> list[str]:
    """Modules past 800 lines whose row gives no reason."""
    reasons: dict[str, str] = {}
    for m in BLOCK.finditer(text):
        if m.group(2) == "large":
            reasons = reasons_in(m.group(3))
    return [
        rel
        for rel, n in counts.items()
        if n > EXPLAINED_FROM and reasons.get(rel, NO_REASON) == NO_REASON
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the doc is stale")
    args = parser.parse_args(argv)
    counts = line_counts()
    text = DOC.read_text(encoding="utf-8")
    new = regenerate(text, counts)
    missing = unexplained(counts, new)
    if args.check:
        problems = []
        if new != text:
            problems.append(f"{DOC.name} is stale: run python scripts/architecture.py")
        problems += [f"{rel}: over {EXPLAINED_FROM} lines with no reason" for rel in missing]
        for p in problems:
            print(p, file=sys.stderr)
        return 1 if problems else 0
    DOC.write_text(new, encoding="utf-8")
    for rel in missing:
        print(f"{rel}: over {EXPLAINED_FROM} lines: give the reason in {DOC.name}", file=sys.stderr)
    return 1 if missing else 0


if __name__ == "__main__":
    raise SystemExit(main())
