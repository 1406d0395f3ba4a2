"""Parameters of the stability pipeline as one frozen dataclass whose field names are the CLI's.

Defaults are the seed's (seed file 000_9de0d789c8269500.txt, section 4.3); the few fields the
seed leaves implicit (``ransac_probability``, ``min_plane_points``, ``split``, ``sor_scope``)
are documented in docs/stability.md.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any, Final

from comgrasp.assignments import split_assignments

if TYPE_CHECKING:
    import numpy as np

#: Stream constant of the stability pipeline's generator (see docs/architecture.md).
STREAM_STABILITY: Final = 43

#: Readings of the seed's "split of the ROI into lift and grasp clouds" (docs/stability.md).
SPLIT_PER_PHASE: Final = "per-phase"
SPLIT_LITERAL: Final = "literal"
SPLITS: Final = (SPLIT_PER_PHASE, SPLIT_LITERAL)

#: Where statistical outlier removal computes its statistics: over the ROI crop (fast) or over
#: the whole finite cloud before the ROI (the seed's literal order).
SOR_SCOPE_ROI: Final = "roi"
SOR_SCOPE_CLOUD: Final = "cloud"
SOR_SCOPES: Final = (SOR_SCOPE_ROI, SOR_SCOPE_CLOUD)

#: Frame of the floor test ``z >= floor_z_m``: ``link_base`` (height above the table the arm
#: stands on: it removes the table around a grasped object; the default) or the camera's
#: optical frame (the seed's text read literally, where it is redundant with ``roi_z_min_m``
#: and leaves the table inside the ROI at grasp time). See docs/stability.md.
FLOOR_FRAME_BASE: Final = "link_base"
FLOOR_FRAME_OPTICAL: Final = "optical"
FLOOR_FRAMES: Final = (FLOOR_FRAME_BASE, FLOOR_FRAME_OPTICAL)

#: Plane estimators: the seed's (one RANSAC plane per phase, PCL's adaptive stop) or
#: ``consistent`` (every RANSAC iteration, up to three planes per phase, and the lift face
#: chosen where a rigid turn about the grasp line can put the grasp face). See
#: docs/stability.md, "Wrong faces".
ESTIMATOR_SEED: Final = "seed"
ESTIMATOR_CONSISTENT: Final = "consistent"
ESTIMATORS: Final = (ESTIMATOR_SEED, ESTIMATOR_CONSISTENT)

_INT_FIELDS: Final = ("sor_k", "ransac_iterations", "min_lift_points", "min_plane_points")
_STR_FIELDS: Final = ("split", "sor_scope", "floor_frame", "estimator")


#: Fewer lift-cloud points than this means "object not in the gripper" (seed 4.3): the
#: default of every session's ``stability.min_lift_points``, the regime rule's drop threshold.
MIN_LIFT_POINTS: Final = 1800


@dataclass(frozen=True)
class StabilityParams:
    """Every knob of the in-hand stability measurement; validated when built."""

    sor_k: int = 8
    sor_std: float = 3.0
    roi_xy_m: float = 0.15
    roi_z_min_m: float = 0.157
    roi_z_max_m: float = 0.27
    floor_z_m: float = 0.02
    ransac_iterations: int = 1000
    ransac_threshold_m: float = 0.003
    #: PCL's adaptive-stop confidence (its default 0.99); 1.0 runs every iteration.
    ransac_probability: float = 0.99
    axis_half_length_m: float = 0.05
    min_lift_points: int = MIN_LIFT_POINTS
    #: Fewest points a phase cloud needs to be measured on its own; else the other is reused.
    min_plane_points: int = 100
    split: str = SPLIT_PER_PHASE
    sor_scope: str = SOR_SCOPE_ROI
    floor_frame: str = FLOOR_FRAME_BASE
    estimator: str = ESTIMATOR_SEED
    #: Most change of the face's distance to the grasp line (link_tcp y) from grasp to lift
    #: (docs/stability.md, "Wrong faces": calibrated on the twin, below the gripper's pads).
    face_tolerance_m: float = 0.015
    #: Most change of the face normal's link_tcp y component (a turn about y keeps it).
    face_normal_tolerance: float = 0.2
    #: A second plane with at least this share of the first's support makes a fit ambiguous...
    ambiguity_ratio: float = 0.5
    #: ...when the two normals are at least this far apart.
    ambiguity_angle_deg: float = 20.0
    #: Not in the seed: > 0 refits each phase's plane on the points within this distance
    #: of the first RANSAC plane (a tighter slab after the first pass; docs/stability.md,
    #: "Strongly turned trials"); 0, the default, is the seed's single pass. Stored in a
    #: config only where set, so the seed's configs keep their bytes.
    refit_slab_m: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _STR_FIELDS:
                if not isinstance(value, str):
                    msg = f"{f.name} must be a string, got {value!r}"
                    raise ValueError(msg)
            elif f.name in _INT_FIELDS:
                if not _is_integer(value):
                    msg = f"{f.name} must be an integer, got {value!r}"
                    raise ValueError(msg)
                object.__setattr__(self, f.name, int(value))
            else:
                if not _is_number(value):
                    msg = f"{f.name} must be a number, got {value!r}"
                    raise ValueError(msg)
                if not math.isfinite(float(value)):
                    msg = f"{f.name} must be finite, got {value!r}"
                    raise ValueError(msg)
                object.__setattr__(self, f.name, float(value))
        self._check_ranges()

    def _check_ranges(self) -> None:
        checks: list[tuple[bool, str]] = [
            (self.sor_k >= 1, f"sor_k must be >= 1, got {self.sor_k}"),
            (self.sor_std >= 0.0, f"sor_std must be >= 0, got {self.sor_std}"),
            (self.roi_xy_m > 0.0, f"roi_xy_m must be positive, got {self.roi_xy_m}"),
            (self.roi_z_min_m >= 0.0, f"roi_z_min_m must be >= 0, got {self.roi_z_min_m}"),
            (
                self.roi_z_max_m > self.roi_z_min_m,
                f"roi_z_max_m ({self.roi_z_max_m}) must exceed roi_z_min_m ({self.roi_z_min_m})",
            ),
            (self.floor_z_m >= 0.0, f"floor_z_m must be >= 0, got {self.floor_z_m}"),
            (
                self.ransac_iterations >= 1,
                f"ransac_iterations must be >= 1, got {self.ransac_iterations}",
            ),
            (
                self.ransac_threshold_m > 0.0,
                f"ransac_threshold_m must be positive, got {self.ransac_threshold_m}",
            ),
            (
                0.0 < self.ransac_probability <= 1.0,
                f"ransac_probability must be in (0, 1], got {self.ransac_probability}",
            ),
            (
                self.axis_half_length_m > 0.0,
                f"axis_half_length_m must be positive, got {self.axis_half_length_m}",
            ),
            (
                self.min_lift_points >= 0,
                f"min_lift_points must be >= 0, got {self.min_lift_points}",
            ),
            (
                self.min_plane_points >= 3,
                f"min_plane_points must be >= 3, got {self.min_plane_points}",
            ),
            (self.split in SPLITS, f"split must be one of {list(SPLITS)}, got {self.split!r}"),
            (
                self.floor_frame in FLOOR_FRAMES,
                f"floor_frame must be one of {list(FLOOR_FRAMES)}, got {self.floor_frame!r}",
            ),
            (
                self.estimator in ESTIMATORS,
                f"estimator must be one of {list(ESTIMATORS)}, got {self.estimator!r}",
            ),
            (
                self.face_tolerance_m > 0.0,
                f"face_tolerance_m must be positive, got {self.face_tolerance_m}",
            ),
            (
                0.0 < self.face_normal_tolerance <= 2.0,
                f"face_normal_tolerance must be in (0, 2], got {self.face_normal_tolerance}",
            ),
            (
                0.0 < self.ambiguity_ratio <= 1.0,
                f"ambiguity_ratio must be in (0, 1], got {self.ambiguity_ratio}",
            ),
            (
                0.0 < self.ambiguity_angle_deg <= 90.0,
                f"ambiguity_angle_deg must be in (0, 90], got {self.ambiguity_angle_deg}",
            ),
            (
                self.refit_slab_m >= 0.0,
                f"refit_slab_m must be >= 0 (0: off), got {self.refit_slab_m}",
            ),
            (
                self.sor_scope in SOR_SCOPES,
                f"sor_scope must be one of {list(SOR_SCOPES)}, got {self.sor_scope!r}",
            ),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every field (what the session config stores under ``stability``);
        the settings beyond the seed (``refit_slab_m``) only where they are set."""
        out = asdict(self)
        if out["refit_slab_m"] == 0.0:
            del out["refit_slab_m"]
        return out

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> StabilityParams:
        """Build from a mapping; missing keys take defaults, unknown keys raise ValueError."""
        data = dict(values or {})
        unknown = sorted(set(data) - set(field_names()))
        if unknown:
            msg = f"unknown stability parameter(s) {unknown}; known: {list(field_names())}"
            raise ValueError(msg)
        return cls(**data)

    def replace_from_strings(self, assignments: Sequence[str]) -> StabilityParams:
        """A copy with ``NAME=VALUE`` assignments applied (the CLI's ``--stability``).

        Values are parsed by the field's type; errors name the field and the bad value.
        """
        raw = split_assignments(assignments, known=field_names(), what="stability")
        changes = {name: _parse_value(name, text) for name, text in raw.items()}
        try:
            return replace(self, **changes)
        except ValueError as err:
            msg = f"invalid stability parameter: {err}"
            raise ValueError(msg) from None


def _parse_value(name: str, raw: str) -> Any:
    if name in _STR_FIELDS:
        return raw
    if name in _INT_FIELDS:
        try:
            return int(raw)
        except ValueError:
            msg = f"{name} must be an integer, got {raw!r}"
            raise ValueError(msg) from None
    try:
        value = float(raw)
    except ValueError:
        msg = f"{name} must be a number, got {raw!r}"
        raise ValueError(msg) from None
    return value


def field_names() -> tuple[str, ...]:
    """Names of the parameters, in declaration order."""
    return tuple(f.name for f in fields(StabilityParams))


def _is_numpy(value: object, kind: str) -> bool:
    """Whether ``value`` is a numpy scalar of ``kind`` ("integer", "floating"), without importing
    numpy: such a value exists only once numpy is imported. The CLI names these parameters in
    its help, which must not pay for numpy."""
    np = sys.modules.get("numpy")
    return np is not None and isinstance(value, getattr(np, kind))


def _is_integer(value: object) -> bool:
    """An int or numpy integer (not a bool)."""
    return not isinstance(value, bool) and (isinstance(value, int) or _is_numpy(value, "integer"))


def _is_number(value: object) -> bool:
    """An int, float or numpy floating point number (not a bool)."""
    return not isinstance(value, bool) and (
        isinstance(value, int | float) or _is_numpy(value, "floating")
    )


def stability_rng(seed: int, episode: int, trial: int) -> np.random.Generator:
    """The generator of one trial's stability measurement, rebuilt identically by the replay."""
    import numpy as np  # here only: the parameters above serve the CLI's help without numpy

    for label, value in (("seed", seed), ("episode", episode), ("trial", trial)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
            msg = f"{label} must be a non-negative integer, got {value!r}"
            raise ValueError(msg)
    return np.random.default_rng([int(seed), STREAM_STABILITY, int(episode), int(trial)])


__all__ = [
    "ESTIMATORS",
    "ESTIMATOR_CONSISTENT",
    "ESTIMATOR_SEED",
    "FLOOR_FRAMES",
    "FLOOR_FRAME_BASE",
    "FLOOR_FRAME_OPTICAL",
    "SOR_SCOPES",
    "SOR_SCOPE_CLOUD",
    "SOR_SCOPE_ROI",
    "SPLITS",
    "SPLIT_LITERAL",
    "SPLIT_PER_PHASE",
    "STREAM_STABILITY",
    "StabilityParams",
    "field_names",
    "stability_rng",
]
