"""The ``flag`` column's vocabulary: why a trial (or one phase of it) was not measured.

One list for the measurement that sets a flag (:mod:`comgrasp.analysis.stability.measure`),
the readers that set ``unreadable`` or ``not_executed`` themselves, and the tables' schema.
"""

from __future__ import annotations

from typing import Final

FLAG_EMPTY_CLOUD: Final = "empty_cloud"  # the cloud has no points at all
FLAG_ALL_NAN: Final = "all_nan"  # every point is a hole
FLAG_TOO_FEW_POINTS: Final = "too_few_points"  # < min_plane_points after SOR and ROI
FLAG_NO_PLANE: Final = "no_plane"  # RANSAC found no plane with >= min_plane_points inliers
FLAG_DEGENERATE_AXIS: Final = "degenerate_axis"  # gripper x-axis parallel to the plane normal
FLAG_MISSING_TF: Final = "missing_tf"  # replay: no tcp_from_camera at the cloud's stamp
FLAG_MISSING_CLOUD: Final = "missing_cloud"  # replay: the trial file lacks a phase's cloud
FLAG_UNREADABLE: Final = "unreadable"  # replay: the trial file could not be read
FLAG_OBJECT_ABSENT: Final = "object_absent"  # n_lift < min_lift_points
FLAG_NOT_EXECUTED: Final = "not_executed"  # an invalid candidate: nothing was grasped
# A held object's plane fit that cannot be trusted (docs/stability.md, "Wrong faces"):
FLAG_AMBIGUOUS_PLANE: Final = "ambiguous_plane"  # a second face of comparable support
FLAG_INCONSISTENT_FACE: Final = "inconsistent_face"  # no turn about the grasp line explains it
# Measured, but one phase's cloud stood in for the other ("the other is reused", seed 4.3).
FLAG_GRASP_REUSED: Final = "grasp_reused"  # grasp axis computed from the lift cloud
FLAG_LIFT_REUSED: Final = "lift_reused"  # lift axis computed from the grasp cloud

#: Flags whose metrics are NaN (the trial could not be measured).
UNMEASURED_FLAGS: Final = (
    FLAG_EMPTY_CLOUD,
    FLAG_ALL_NAN,
    FLAG_TOO_FEW_POINTS,
    FLAG_NO_PLANE,
    FLAG_DEGENERATE_AXIS,
    FLAG_MISSING_TF,
    FLAG_MISSING_CLOUD,
    FLAG_UNREADABLE,
    FLAG_OBJECT_ABSENT,
    FLAG_NOT_EXECUTED,
    FLAG_AMBIGUOUS_PLANE,
    FLAG_INCONSISTENT_FACE,
)
#: Flags of a trial that could not be trusted although the object was in the hand.
UNTRUSTED_FACE_FLAGS: Final = (FLAG_AMBIGUOUS_PLANE, FLAG_INCONSISTENT_FACE)
#: Every flag a result may carry ("" = measured with each phase's own cloud).
FLAGS: Final = ("", *UNMEASURED_FLAGS, FLAG_GRASP_REUSED, FLAG_LIFT_REUSED)

__all__ = [
    "FLAGS",
    "FLAG_ALL_NAN",
    "FLAG_AMBIGUOUS_PLANE",
    "FLAG_DEGENERATE_AXIS",
    "FLAG_EMPTY_CLOUD",
    "FLAG_GRASP_REUSED",
    "FLAG_INCONSISTENT_FACE",
    "FLAG_LIFT_REUSED",
    "FLAG_MISSING_CLOUD",
    "FLAG_MISSING_TF",
    "FLAG_NOT_EXECUTED",
    "FLAG_NO_PLANE",
    "FLAG_OBJECT_ABSENT",
    "FLAG_TOO_FEW_POINTS",
    "FLAG_UNREADABLE",
    "UNMEASURED_FLAGS",
    "UNTRUSTED_FACE_FLAGS",
]
