"""The ``--stability NAME=VALUE`` and ``--reward NAME=VALUE`` options, one definition for every
command (record, replay stability, replay learning, summary, ablate, report).

Their help names every parameter, read from numpy-free modules: ``--help`` stays quick.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from comgrasp.dataset.reward_constants import field_names as reward_names
from comgrasp.dataset.stability_params import field_names as stability_names

_STABILITY_HELP = (
    "Stability parameter NAME=VALUE (repeatable): re-measures the clouds. Names: "
    + ", ".join(stability_names())
    + "."
)
_REWARD_HELP = (
    "Reward constant NAME=VALUE (repeatable): recomputes regime and reward. Names: "
    + ", ".join(reward_names())
    + "."
)

#: ``record`` measures every trial online: the values set what is recorded, not a replay.
_RECORD_STABILITY_HELP = (
    "Stability parameter NAME=VALUE (repeatable): every trial's in-hand clouds are measured "
    "with it while recording; the trial's regime, reward and Q update follow from that "
    "measurement, and the session's config records it (a replay uses it by default). Names: "
    + ", ".join(stability_names())
    + "."
)
_RECORD_REWARD_HELP = (
    "Reward constant NAME=VALUE (repeatable): every trial's regime and reward, and so what "
    "the learner learns, use it while recording; the session's config records it. Names: "
    + ", ".join(reward_names())
    + "."
)

Stability = Annotated[list[str] | None, typer.Option("--stability", help=_STABILITY_HELP)]
Reward = Annotated[list[str] | None, typer.Option("--reward", help=_REWARD_HELP)]
RecordStability = Annotated[
    list[str] | None, typer.Option("--stability", help=_RECORD_STABILITY_HELP)
]
RecordReward = Annotated[list[str] | None, typer.Option("--reward", help=_RECORD_REWARD_HELP)]
StabilitySweep = Annotated[
    list[str] | None,
    typer.Option(
        "--stability",
        help="Stability parameter to sweep, NAME=V1,V2,... (repeatable). Names: "
        + ", ".join(stability_names())
        + ".",
    ),
]
RewardSweep = Annotated[
    list[str] | None,
    typer.Option(
        "--reward",
        help="Reward constant to sweep, NAME=V1,V2,... (repeatable). Names: "
        + ", ".join(reward_names())
        + ".",
    ),
]
Cache = Annotated[
    Path | None,
    typer.Option(
        "--cache",
        help="Folder of cached measurements (default $COMGRASP_CACHE or "
        "~/.cache/comgrasp/stability).",
    ),
]
NoCache = Annotated[bool, typer.Option("--no-cache", help="Measure everything afresh.")]
AllowDamaged = Annotated[
    bool,
    typer.Option(
        "--allow-damaged",
        help="Compute without the trials whose file is missing or damaged (each is named, "
        "and the output says they are missing) instead of refusing.",
    ),
]


__all__ = [
    "AllowDamaged",
    "Cache",
    "NoCache",
    "RecordReward",
    "RecordStability",
    "Reward",
    "RewardSweep",
    "Stability",
    "StabilitySweep",
]
