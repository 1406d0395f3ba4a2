"""The options several commands share, one definition each: ``--stability NAME=VALUE`` and
``--reward NAME=VALUE`` (record, replay stability, replay learning, summary, ablate, report),
the cache, ``--allow-damaged``, the session inputs and the ``--out`` / ``--overwrite`` pairs.

Their help names every parameter, read from numpy-free modules: ``--help`` stays quick.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from comgrasp.dataset.reward_constants import field_names as reward_names
from comgrasp.dataset.stability_params import field_names as stability_names


def _naming(text: str, names: tuple[str, ...]) -> str:
    """An option's help that ends by listing the names it takes."""
    return f"{text} Names: {', '.join(names)}."


_STABILITY_HELP = _naming(
    "Stability parameter NAME=VALUE (repeatable): re-measures the clouds.", stability_names()
)
_REWARD_HELP = _naming(
    "Reward constant NAME=VALUE (repeatable): recomputes regime and reward.", reward_names()
)
#: ``record`` measures every trial online: the values set what is recorded, not a replay.
_RECORD_STABILITY_HELP = _naming(
    "Stability parameter NAME=VALUE (repeatable): every trial's in-hand clouds are measured "
    "with it while recording; the trial's regime, reward and Q update follow from that "
    "measurement, and the session's config records it (a replay uses it by default).",
    stability_names(),
)
_RECORD_REWARD_HELP = _naming(
    "Reward constant NAME=VALUE (repeatable): every trial's regime and reward, and so what "
    "the learner learns, use it while recording; the session's config records it.",
    reward_names(),
)
_STABILITY_SWEEP_HELP = _naming(
    "Stability parameter to sweep, NAME=V1,V2,... (repeatable).", stability_names()
)
_REWARD_SWEEP_HELP = _naming(
    "Reward constant to sweep, NAME=V1,V2,... (repeatable).", reward_names()
)

Stability = Annotated[list[str] | None, typer.Option("--stability", help=_STABILITY_HELP)]
Reward = Annotated[list[str] | None, typer.Option("--reward", help=_REWARD_HELP)]
RecordStability = Annotated[
    list[str] | None, typer.Option("--stability", help=_RECORD_STABILITY_HELP)
]
RecordReward = Annotated[list[str] | None, typer.Option("--reward", help=_RECORD_REWARD_HELP)]
StabilitySweep = Annotated[
    list[str] | None, typer.Option("--stability", help=_STABILITY_SWEEP_HELP)
]
RewardSweep = Annotated[list[str] | None, typer.Option("--reward", help=_REWARD_SWEEP_HELP)]
#: The inputs of the commands that read sessions only (their clouds or scene).
SessionPaths = Annotated[
    list[Path],
    typer.Argument(help="Session directories, folders of sessions, or trial .mcap files."),
]
#: ``--overwrite`` of a command writing one table or file (``cli/outputs.py`` checks the mark).
OverwriteOut = Annotated[
    bool, typer.Option("--overwrite", help="Replace an --out file comgrasp wrote.")
]
#: ``--out`` / ``--overwrite`` of an import writing a session directory.
SessionOut = Annotated[Path, typer.Option("--out", "-o", help="Session directory to write.")]
ReplaceSession = Annotated[bool, typer.Option("--overwrite", help="Replace OUT.")]
Cache = Annotated[
    Path | None,
    typer.Option(
        "--cache",
        help="Folder of cached measurements (default $COMGRASP_CACHE or "
        "~/.cache/comgrasp/stability).",
    ),
]
#: ``--n-boot`` of the commands that bootstrap the CoM interval (com, report).
NBoot = Annotated[int, typer.Option("--n-boot", help="Bootstrap resamples.")]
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
    "NBoot",
    "NoCache",
    "OverwriteOut",
    "RecordReward",
    "RecordStability",
    "ReplaceSession",
    "Reward",
    "RewardSweep",
    "SessionOut",
    "SessionPaths",
    "Stability",
    "StabilitySweep",
]
