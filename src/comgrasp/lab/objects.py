"""Which object the lab file names: the one place the lab resolves an object by name.

Until the lab's own catalogue of STL objects is in, the name is looked up among the built-in
objects (:func:`comgrasp.sim.objects.get_object`); swapping this function is all it takes.
"""

from __future__ import annotations

from comgrasp.sim.objects import ObjectSpec, get_object


def lab_object(name: str) -> ObjectSpec:
    """The catalogue entry of ``name`` (UnknownObjectError, naming the known ones, if none)."""
    return get_object(name)


__all__ = ["lab_object"]
