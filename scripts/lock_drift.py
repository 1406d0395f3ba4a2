"""Print how an environment differs from lock/project.txt: ``name: locked -> installed``.

``make test-latest`` prints it before its suite, so a failure there can be read against the
versions that moved. Usage: ``python scripts/lock_drift.py [LOCK]`` with the environment's python.
"""

from __future__ import annotations

import importlib.metadata
import re
import sys
from pathlib import Path

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)(?:\s*;\s*([^\\]+?))?\s*\\?$")


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def locked(lock: Path) -> dict[str, str]:
    """The lock's pins that apply to this interpreter (markers evaluated)."""
    from packaging.markers import Marker

    pins: dict[str, str] = {}
    for line in lock.read_text(encoding="utf-8").splitlines():
        m = _PIN.match(line)
        if m and (m[3] is None or Marker(m[3]).evaluate()):
            pins[_norm(m[1])] = m[2]
    return pins


def main() -> int:
    lock = Path(sys.argv[1] if len(sys.argv) > 1 else "lock/project.txt")
    pins = locked(lock)
    have = {_norm(d.metadata["Name"]): d.version for d in importlib.metadata.distributions()}
    moved = [
        f"{name}: {pins.get(name, 'not locked')} -> {have.get(name, 'absent')}"
        for name in sorted(set(pins) | set(have))
        if pins.get(name) != have.get(name) and name not in ("comgrasp", "pip")
    ]
    print(f"{len(moved)} packages differ from {lock}" + (":" if moved else ""))
    for line in moved:
        print("  " + line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
