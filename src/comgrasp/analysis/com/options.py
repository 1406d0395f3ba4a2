"""The options of a centre-of-mass estimate apart from its numpy code: the bootstrap's seed
and resamples, and the pivot model's rules.

Kept free of numpy (as :mod:`comgrasp.dataset.reward_constants`) so that ``comgrasp com`` and
``comgrasp report`` take their defaults from here and refuse a bad rule before numpy and scipy
load. The defaults are written once: :class:`comgrasp.analysis.com.model.PivotParams`,
:func:`comgrasp.analysis.pipeline.estimate_com` and the report's options take theirs from
:data:`COM_DEFAULTS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from comgrasp.errors import OptionError

#: How the pivot model draws the held / pitched line (:class:`PivotParams.held_rule`).
HELD_RULES: Final = ("fixed", "evidence")
#: Whether the model lets the CoM lie off the grasp line's height (:class:`PivotParams`).
HEIGHT_RULES: Final = ("none", "fit")


@dataclass(frozen=True, slots=True)
class ComOptions:
    """``comgrasp com``'s options: the bootstrap (``seed``, ``n_boot`` resamples) and the
    pivot model's ``held_rule`` and ``height_rule``; checked when made (:class:`OptionError`
    naming the field)."""

    seed: int = 0
    n_boot: int = 1000
    held_rule: str = "fixed"
    height_rule: str = "none"

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("held_rule", self.held_rule, HELD_RULES),
            ("height_rule", self.height_rule, HEIGHT_RULES),
        ):
            if value not in allowed:
                raise OptionError(name, value, f"must be one of {', '.join(allowed)}")


#: The defaults of a CoM estimate.
COM_DEFAULTS: Final = ComOptions()


__all__ = ["COM_DEFAULTS", "HEIGHT_RULES", "HELD_RULES", "ComOptions"]
