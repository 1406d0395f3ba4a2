"""What the episode protocol needs from a robot cell: the :class:`Cell` protocol.

The thesis's online loop (seed file 000_9de0d789c8269500.txt, chapters 4-5) asks the cell for
few things: place or find the object, look at the table with the scene camera, move the arm,
close and open the gripper, lift, look at the object in hand, and say where the frames are
(TF). The MuJoCo twin implements them (:class:`comgrasp.sim.cell.TwinCell`); a driver of the
real xArm6 with its D415 and D455 can implement the same methods, and the protocol, the
recorded topics and the analysis stay the same.

Stamps are the cell's clock (ROS time, ns): a simulated clock in the twin, the wall clock on a
real arm. Ground truth (``object_truth``, ``trial_truth``) exists only where the cell knows it;
a real cell returns None and an empty mapping.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from comgrasp.errors import ComgraspError
from comgrasp.records import Transform
from comgrasp.robot.gripper import GripperGeometry

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Capture:
    """One point cloud as a camera gave it: points in ``frame_id``, stamped by the cell."""

    points: NDArray[np.float32]
    frame_id: str
    stamp_ns: int
    rgb: NDArray[np.uint8] | None = None


class TrialAborted(ComgraspError):
    """A cell cut the trial short (a refused motion, a controller error, a lost camera).

    The protocol records the trial as aborted with this reason (nothing is measured, Q is not
    updated) and, when ``stop_session`` is true, stops: the finished trials are kept.
    """

    stop_session: bool = True

    @property
    def reason(self) -> str:
        """The one line the trial's ``detail`` carries."""
        return str(self)


class Cell(Protocol):
    """A robot cell the episode protocol runs against (the twin, or a real arm)."""

    @property
    def gripper(self) -> GripperGeometry:
        """The gripper's geometry: the candidates are validated against it."""
        ...

    def static_tf(self) -> Sequence[Transform]:
        """The fixed transforms of the cell (mounts, cameras), as ``/tf_static`` carries them."""
        ...

    def read_tf(self) -> list[Transform]:
        """The moving transforms (the arm's links) at the current joint state, stamped now."""
        ...

    def now_ns(self) -> int:
        """The cell's clock."""
        ...

    def begin_episode(self, episode: int) -> None:
        """The object is on the table and the arm at home: an episode can start."""
        ...

    def object_truth(self) -> FloatArray | None:
        """``link_base_from_object`` as the cell knows it (the twin), None on a real cell."""
        ...

    def scene_cloud(self) -> Capture:
        """One cloud of the scene camera (the D455 looking at the table)."""
        ...

    def begin_trial(self, episode: int, trial: int) -> FloatArray | None:
        """The object is put back for an executed trial; its true pose where known."""
        ...

    def move_to(self, q_rad: FloatArray, base_from_tcp: FloatArray) -> None:
        """Move the arm to a joint solution of a TCP pose (the planner's IK gave ``q_rad``)."""
        ...

    def close_gripper(self) -> None:
        """Close the jaws on the object at the grasp pose."""
        ...

    def lift(self) -> None:
        """Lift the grasped object by the cell's lift height and hold it."""
        ...

    def open_gripper(self) -> None:
        """Release the object (the trial's motion ends here)."""
        ...

    def in_hand_cloud(self) -> Capture:
        """One cloud of the in-hand camera (the D415 on the wrist) at the arm's current pose."""
        ...

    def trial_truth(self, base_from_object_est: FloatArray) -> Mapping[str, float]:
        """Ground-truth columns of the trial just run (the twin's CoM, pitch, dz), {} if none.

        ``base_from_object_est`` is the pose the candidates were placed from: truths of the
        object frame are given in it.
        """
        ...

    def end_trial(self, end_ns: int) -> None:
        """The trial ended at ``end_ns``; the arm goes home and the object is put back."""
        ...


__all__ = ["Capture", "Cell", "TrialAborted"]
