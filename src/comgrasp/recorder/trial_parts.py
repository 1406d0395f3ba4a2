"""What one live trial holds, and what it lacks to count as ``complete``.

A trial the lab ended is complete only when the analysis can use it: its action and outcome,
the in-hand clouds at grasp and lift, /tf over both moments (the grasp frame and the lift
height come from it), and no message of it lost on the way (cache full, transport, bad
bytes). Anything short of that makes it ``incomplete`` with the list as its reason, and the
analysis skips it with a note (docs/session-format.md, "Damaged sessions").
"""

from __future__ import annotations

import bisect
import collections
from dataclasses import dataclass, field
from typing import Final

from comgrasp import wellknown as wk

#: The in-hand clouds a trial must have, and the milestone that marks the same moment.
MOMENTS: Final = (
    ("cloud_grasp", wk.EVENT_GRASP_CLOSED, "grasp"),
    ("cloud_lift", wk.EVENT_LIFT_DONE, "lift"),
)
#: /tf must be stamped this close to the grasp and the lift moment (a TF buffer
#: interpolates between neighbours; a gap wider than this is not the pose at that moment).
TF_COVER_NS: Final = 250_000_000


@dataclass
class TrialParts:
    """The parts a trial file received so far (roles, moments, /tf stamps, losses)."""

    roles: set[str] = field(default_factory=set)
    #: stamp of each in-hand cloud role and milestone event, the first one received
    moments: dict[str, int] = field(default_factory=dict)
    tf_stamps: list[int] = field(default_factory=list)
    #: messages written, by role
    counts: collections.Counter[str] = field(default_factory=collections.Counter)
    #: the outcome's ``valid``: False for a candidate never executed (no clouds, no
    #: motion, penalized), None while no outcome was received
    executed: bool | None = None
    #: messages lost while the trial was open: (topic, reason) -> count
    lost: collections.Counter[tuple[str, str]] = field(default_factory=collections.Counter)

    def saw(self, role: str, stamp_ns: int, *, event: str = "") -> None:
        """Note a message written into the trial file."""
        self.roles.add(role)
        self.counts[role] += 1
        if role == "tf":
            bisect.insort(self.tf_stamps, stamp_ns)
        name = event or role
        self.moments.setdefault(name, stamp_ns)

    def missing(self, subscribed: set[str], required: tuple[str, ...]) -> list[str]:
        """The parts not received, in a fixed order: the ``required`` roles (action,
        outcome), the in-hand clouds, /tf over grasp and lift (only for roles recorded, and
        not for a candidate the outcome says was never executed)."""
        out = [r for r in required if r in subscribed and r not in self.roles]
        if self.executed is False:
            return out
        for role, _, moment in MOMENTS:
            if role in subscribed and role not in self.roles:
                out.append(f"{moment} cloud")
        if "tf" in subscribed:
            for role, event, moment in MOMENTS:
                at = self.moments.get(role, self.moments.get(event))
                if at is None:
                    if not self.tf_stamps and moment == "grasp":
                        out.append("/tf")
                    continue
                if not self._tf_near(at):
                    out.append(f"/tf over the {moment}")
        return out

    def _tf_near(self, at_ns: int) -> bool:
        stamps = self.tf_stamps
        i = bisect.bisect_left(stamps, at_ns)
        near = [stamps[j] for j in (i - 1, i) if 0 <= j < len(stamps)]
        return any(abs(s - at_ns) <= TF_COVER_NS for s in near)

    def lost_text(self) -> str:
        """The losses as one phrase ("" when none), e.g. ``lost 2 message(s) (/tf: 2 cache
        full)``."""
        if not self.lost:
            return ""
        listed = ", ".join(f"{topic}: {n} {why}" for (topic, why), n in sorted(self.lost.items()))
        return f"lost {sum(self.lost.values())} message(s) ({listed})"


__all__ = ["MOMENTS", "TF_COVER_NS", "TrialParts"]
