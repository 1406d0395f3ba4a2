"""The object catalogue: a lab's printed objects (STL, mass, CoM or weight slots) and the
built-in ones, in one format, for the twin, perception, grasps and the truth columns.

``open_catalog(folder_or_None).entry(name)`` is what a file says; ``.spec(name, filled)`` the
physical object. Imports only the shared contracts, so every package may use it.
"""

from __future__ import annotations

from comgrasp.catalog.entry import CatalogEntry, CatalogError
from comgrasp.catalog.spec import ObjectSpec, WeightSlot
from comgrasp.catalog.store import (
    CATALOG_ENV,
    Catalog,
    UnknownObjectError,
    check_record,
    object_record,
    open_catalog,
    record_mesh_stl,
)

__all__ = [
    "CATALOG_ENV",
    "Catalog",
    "CatalogEntry",
    "CatalogError",
    "ObjectSpec",
    "UnknownObjectError",
    "WeightSlot",
    "check_record",
    "object_record",
    "open_catalog",
    "record_mesh_stl",
]
