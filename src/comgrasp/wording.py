"""How counts read in what comgrasp prints: "1 episode", "3 episodes", never "1 episodes"."""

from __future__ import annotations


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and its noun in the right number: ``counted(1, "trial")`` is "1 trial",
    ``counted(0, "trial")`` "0 trials"; ``plural`` for nouns not made plural by an "s"
    (``counted(2, "entity", "entities")``)."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"


__all__ = ["counted"]
