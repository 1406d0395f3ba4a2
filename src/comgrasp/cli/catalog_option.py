"""The ``--catalog DIR`` option (or ``$COMGRASP_OBJECTS``) of every command that needs objects,
checked before the catalogue (trimesh, numpy) is imported."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from comgrasp.errors import ComgraspError

#: The environment variable ``--catalog`` defaults to (comgrasp.catalog.CATALOG_ENV).
CATALOG_ENV = "COMGRASP_OBJECTS"

CatalogDir = Annotated[
    Path | None,
    typer.Option(
        "--catalog",
        envvar=CATALOG_ENV,
        show_envvar=True,
        help="Object catalogue folder (comgrasp objects add), layered over the built-ins.",
    ),
]


def require_catalog(folder: Path | None) -> None:
    """One line when a given catalogue folder does not exist (what the catalogue refuses)."""
    if folder is not None and not folder.is_dir():
        raise ComgraspError(f"{folder}: the object catalogue is not a folder")


__all__ = ["CATALOG_ENV", "CatalogDir", "require_catalog"]
