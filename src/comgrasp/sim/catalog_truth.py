"""Catalogue objects no one tuned the twin for, checked against its truth.

Three test objects built with trimesh primitives and manifold3d booleans, not by hand to suit
the code: an asymmetric wedge (in mm, CoM given), a long cylinder (CoM given) and an
irregular concave part (a notched bar with an offset boss, one weight slot; it collides as
V-HACD pieces). For each, twin sessions on their own seeds give the stability error on stable
trials, the unflagged wrong faces, whether the CoM interval covers the truth, and perception's
identification among the built-ins with its pose error (docs/twin.md's table).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import polars as pl
import trimesh

from comgrasp import wellknown as wk
from comgrasp.catalog import Catalog
from comgrasp.catalog.add import add_object
from comgrasp.catalog.entry import entry_from_mapping


@dataclass(frozen=True)
class TruthObject:
    """One test object: how it is made and what ``objects add`` is told about it."""

    name: str
    strategy: str
    units: str
    mass_kg: float
    com_m: tuple[float, float, float] | None
    slots: tuple[dict[str, Any], ...] = ()
    family: str = "single-axis"


def wedge_mesh() -> trimesh.Trimesh:
    """A 200 mm bar on its flat base whose height falls from 36 to 16 mm (mm)."""
    v = [
        [-100, -14, 0], [100, -14, 0], [100, 14, 0], [-100, 14, 0],
        [-100, -14, 36], [100, -14, 16], [100, 14, 16], [-100, 14, 36],
    ]  # fmt: skip
    f = [
        [0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
        [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7],
    ]  # fmt: skip
    mesh = trimesh.Trimesh(vertices=np.asarray(v, dtype=np.float64), faces=f, process=True)
    mesh.fix_normals()
    return mesh


def cylinder_mesh() -> trimesh.Trimesh:
    """A 240 mm long, 28 mm thick cylinder along x lying on the table (m)."""
    mesh = trimesh.creation.cylinder(radius=0.014, height=0.240, sections=48)
    turn = np.eye(4)
    turn[:3, :3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]  # pi/2 about y
    mesh.apply_transform(turn)
    mesh.apply_translation((0.0, 0.0, 0.014))
    return mesh  # type: ignore[no-any-return]


def notched_mesh() -> trimesh.Trimesh:
    """A 210 mm bar with a notch cut from its top and a boss to one side (m; booleans)."""
    bar = trimesh.creation.box((0.21, 0.03, 0.03))
    bar.apply_translation((0.0, 0.0, 0.015))
    boss = trimesh.creation.box((0.04, 0.07, 0.03))
    boss.apply_translation((0.085, 0.01, 0.015))
    notch = trimesh.creation.box((0.05, 0.05, 0.02))
    notch.apply_translation((-0.04, 0.0, 0.03))
    part: trimesh.Trimesh = trimesh.boolean.difference([trimesh.boolean.union([bar, boss]), notch])
    return part


_MESHES: Final = {"wedge": wedge_mesh, "cylinder": cylinder_mesh, "notched": notched_mesh}

TRUTH_OBJECTS: Final = (
    TruthObject("wedge", wk.STRATEGY_MAJOR_AXIS, "mm", 0.120, (-0.012, 0.0, 0.012)),
    TruthObject("cylinder", wk.STRATEGY_MAJOR_AXIS, "m", 0.200, (0.030, 0.0, 0.014)),
    TruthObject(
        "notched",
        wk.STRATEGY_GRID,
        "m",
        0.150,
        None,
        slots=(
            {
                "name": "tip",
                "centre_m": [0.09, 0.0, 0.015],
                "radius_m": 0.010,
                "length_m": 0.022,
                "axis": "z",
                "slug_mass_kg": 0.080,
            },
        ),
        family="multi-axis",
    ),
)
#: Seeds of the truth sessions (no other test or fixture uses them).
TRUTH_SEEDS: Final = (101, 102)


def make_catalog(folder: Path, stl_dir: Path) -> Catalog:
    """Write the test objects' STLs into ``stl_dir`` and add them to the catalogue ``folder``."""
    stl_dir.mkdir(parents=True, exist_ok=True)
    for obj in TRUTH_OBJECTS:
        if (folder / f"{obj.name}.yaml").exists():
            continue
        stl = stl_dir / f"{obj.name}.stl"
        _MESHES[obj.name]().export(stl)
        slots = entry_from_mapping(
            {"name": obj.name, "stl": stl.name, "units": obj.units, "body": {"mass_kg": 1.0},
             "slots": list(obj.slots), "filled": [s["name"] for s in obj.slots]},
        )  # fmt: skip
        add_object(
            folder,
            obj.name,
            stl=stl,
            units=obj.units,
            mass_kg=obj.mass_kg,
            com_m=obj.com_m,
            slots=slots.slots,
            filled=slots.filled,
            family=obj.family,
            description=f"truth test object: {obj.name}",
        )
    return Catalog(folder)


def truth_table(paths: Sequence[Path]) -> pl.DataFrame:
    """Per object: stability errors vs truth, CoM coverage, perception's identification."""
    from comgrasp.analysis.perception.replay import replay_perception
    from comgrasp.dataset.stability_params import StabilityParams
    from comgrasp.dataset.trialset import load_trials
    from comgrasp.sim.accuracy import measure_accuracy
    from comgrasp.sim.com_accuracy import com_rows

    accuracy = measure_accuracy(paths, estimator=StabilityParams().estimator).table
    com = com_rows(load_trials(list(paths)))
    seen = replay_perception(paths).detections.filter(pl.col("selected"))
    rows = []
    for obj in TRUTH_OBJECTS:
        acc = accuracy.filter(pl.col("object_id") == obj.name)
        c = com.filter(pl.col("object_id") == obj.name)
        p = seen.filter(pl.col("true_object_id") == obj.name)
        rows.append(
            {
                "object_id": obj.name,
                "strategy": obj.strategy,
                "sessions": c.height,
                "stable_trials": int(acc["stable"].sum()) if acc.height else 0,
                "median_dtheta_err_stable_deg": _first(acc, "median_dtheta_err_stable_deg"),
                "measured_trials": int(acc["measured"].sum()) if acc.height else 0,
                "median_dtheta_err_deg": _first(acc, "median_dtheta_err_deg"),
                "wrong_face_unflagged": int(acc["wrong_face"].sum()) if acc.height else 0,
                "com_covered": int(c["covered"].fill_null(False).sum()),
                "com_with_interval": int(c["covered"].is_not_null().sum()),
                "com_error_mm": _max(c, "error_mm"),
                "identified": int((p["object_id"] == obj.name).sum()),
                "episodes": p.height,
                "max_pose_error_mm": 1000.0 * _max(p, "translation_error_m"),
                "max_pose_error_deg": _max(p, "rotation_error_deg"),
            }
        )
    return pl.DataFrame(rows, orient="row")


def _first(df: pl.DataFrame, col: str) -> float:
    return float(df[col][0]) if df.height and df[col][0] is not None else math.nan


def _max(df: pl.DataFrame, col: str) -> float:
    values = df[col].drop_nulls().drop_nans() if df.height else pl.Series([], dtype=pl.Float64)
    return float(values.max()) if values.len() else math.nan  # type: ignore[arg-type]


def markdown(table: pl.DataFrame) -> str:
    """The table as docs/twin.md shows it."""
    head = (
        "| object | strategy | sessions | stable trials | median dtheta err, stable (deg) | "
        "measured trials | median dtheta err, all (deg) | unflagged wrong faces | "
        "CoM interval covers | CoM error (mm) | identified | max pose error (mm / deg) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in table.iter_rows(named=True):
        lines.append(
            f"| {r['object_id']} | {r['strategy']} | {r['sessions']} | {r['stable_trials']} | "
            f"{r['median_dtheta_err_stable_deg']:.3f} | {r['measured_trials']} | "
            f"{r['median_dtheta_err_deg']:.3f} | {r['wrong_face_unflagged']} | "
            f"{r['com_covered']}/{r['com_with_interval']} | {r['com_error_mm']:.1f} | "
            f"{r['identified']}/{r['episodes']} | "
            f"{r['max_pose_error_mm']:.2f} / {r['max_pose_error_deg']:.2f} |"
        )
    return "\n".join(lines)


__all__ = ["TRUTH_OBJECTS", "TRUTH_SEEDS", "TruthObject", "make_catalog", "markdown", "truth_table"]
