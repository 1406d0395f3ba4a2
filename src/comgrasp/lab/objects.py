"""Which object the lab file names: a catalogue entry (the lab's folder over the built-ins).

The one place the lab resolves its object, so a lab session's object record is a twin
session's: the same ``comgrasp.object`` with its ``catalog_entry`` (name, STL SHA-256, mass,
CoM or filled slots).
"""

from __future__ import annotations

from typing import Any

from comgrasp.catalog import Catalog, ObjectSpec, object_record, open_catalog
from comgrasp.lab.lab_file import LabConfig


def lab_catalog(config: LabConfig) -> Catalog:
    """The lab file's ``catalog`` folder, else ``$COMGRASP_OBJECTS``, over the built-ins."""
    return open_catalog(config.catalog)


def lab_object(config: LabConfig) -> ObjectSpec:
    """The physical object the lab file names (UnknownObjectError names the known ones)."""
    return lab_catalog(config).spec(config.object_name, config.object_filled)


def lab_object_record(config: LabConfig, spec: ObjectSpec) -> dict[str, Any]:
    """The session's record of the catalogue entry it used."""
    return object_record(spec, lab_catalog(config))


__all__ = ["lab_catalog", "lab_object", "lab_object_record"]
