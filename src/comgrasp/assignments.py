"""``NAME=VALUE`` assignments of ``--stability``, ``--reward`` and ``--perception``, checked."""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def split_assignments(
    assignments: Iterable[str], *, known: Sequence[str], what: str
) -> dict[str, str]:
    """{name: raw value} of ``NAME=VALUE`` items; ValueError naming a malformed or unknown one.

    ``what`` names the parameter family in messages, e.g. ``"stability"``.
    """
    out: dict[str, str] = {}
    for item in assignments:
        name, sep, raw = item.partition("=")
        name = name.strip()
        if not sep or not name:
            msg = f"expected NAME=VALUE, got {item!r}"
            raise ValueError(msg)
        if name not in known:
            msg = f"unknown {what} parameter {name!r}; known: {list(known)}"
            raise ValueError(msg)
        out[name] = raw.strip()
    return out
