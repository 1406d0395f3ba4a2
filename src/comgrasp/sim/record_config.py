"""What a twin recording is asked (``comgrasp record``): plain values, checked before anything
heavy loads.

:class:`RecordConfig` holds one field per option of the command, as a user types it. Its
defaults are written once: the twin's here (:class:`comgrasp.sim.cell.TwinConfig` takes its
own from :data:`RECORD_DEFAULTS`), the learner's in :class:`QLearningParams` and
:data:`TWIN_POLICY`. The module is free of numpy, so the CLI shows these defaults in its help
and a refused option answers before numpy or MuJoCo load. A :class:`RecordConfig` is checked
when made, the one check of the options (each refusal a :class:`OptionError` naming the
field); :meth:`RecordConfig.twin_config` builds the session's
:class:`~comgrasp.sim.cell.TwinConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Final, cast

from comgrasp import wellknown as wk
from comgrasp.dataset.qlearning_params import (
    BOOTSTRAP_MODES,
    Bootstrap,
    QLearningParams,
)
from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.errors import OptionError
from comgrasp.grasping.state_keys import YAW_BINS, YAW_BINS_FLOOR
from comgrasp.protocol.policy_params import (
    POLICIES,
    POLICY_EPSILON_GREEDY,
    POLICY_IDENTIFY,
    EpsilonSchedule,
)

if TYPE_CHECKING:
    from comgrasp.sim.cell import TwinConfig

#: Exploration of the twin: start fully random and decay slowly, so that training covers every
#: valid action several times as the seed's protocol does (5.2.1: N_a trials per action).
TWIN_POLICY: Final = EpsilonSchedule(epsilon=1.0, epsilon_decay=0.95, epsilon_min=0.1)
#: Where the twin puts the object each episode: its default spot, or a seeded random one.
PLACEMENTS: Final = ("default", "random")
#: The strategies the protocol plans candidates for.
STRATEGIES: Final = (wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID)

_LEARNER: Final = QLearningParams()


@dataclass(frozen=True)
class RecordConfig:
    """The options of a twin recording (``comgrasp record``), with the library's defaults."""

    object_id: str = "bar_a_center"
    #: slots holding a slug, comma-separated (None: the catalogue entry's)
    filled: str | None = None
    #: the catalogue folder layered over the built-ins (None: the built-ins)
    catalog: Path | None = None
    strategy: str = wk.STRATEGY_MAJOR_AXIS
    trials: int = 25
    validate: int = 5
    seed: int = 0
    episodes: int = 1
    placement: str = "default"
    epsilon: float = TWIN_POLICY.epsilon
    epsilon_decay: float = TWIN_POLICY.epsilon_decay
    epsilon_min: float = TWIN_POLICY.epsilon_min
    alpha: float = _LEARNER.alpha
    gamma: float = _LEARNER.gamma
    bootstrap: str = _LEARNER.bootstrap
    compression: str = "zstd"
    #: ``NAME=VALUE`` stability assignments over the twin's parameters
    stability: tuple[str, ...] = ()
    #: ``NAME=VALUE`` reward assignments over the seed's constants
    reward: tuple[str, ...] = ()
    #: exported grasps to validate (no training trials)
    grasps_file: Path | None = None
    policy: str = POLICY_EPSILON_GREEDY
    state_yaw_bins: str = YAW_BINS_FLOOR

    def __post_init__(self) -> None:
        """Refuse a bad option at once (:class:`OptionError`), before anything is created
        or loaded: a refused recording leaves nothing behind."""

        def bad(name: str, value: object, want: str) -> None:
            raise OptionError(name, value, want)

        choices = {
            "strategy": (self.strategy, STRATEGIES),
            "compression": (self.compression, wk.COMPRESSIONS),
            "placement": (self.placement, PLACEMENTS),
            "bootstrap": (self.bootstrap, BOOTSTRAP_MODES),
            "policy": (self.policy, POLICIES),
            "state_yaw_bins": (self.state_yaw_bins, YAW_BINS),
        }
        for name, (choice, allowed) in choices.items():
            if choice not in allowed:
                bad(name, choice, f"must be one of {', '.join(allowed)}")
        if self.grasps_file is None and self.trials < 1:  # exported grasps: validation only
            bad("trials", self.trials, "must be at least 1")
        if self.validate < 0:
            bad("validate", self.validate, "must be 0 or more")
        if self.episodes < 1:
            bad("episodes", self.episodes, "must be at least 1")
        for name, value in (("epsilon", self.epsilon), ("epsilon_min", self.epsilon_min)):
            if not 0.0 <= value <= 1.0:
                bad(name, value, "must lie in [0, 1]")
        if not 0.0 < self.epsilon_decay <= 1.0:
            bad("epsilon_decay", self.epsilon_decay, "must lie in (0, 1]")
        if self.policy == POLICY_IDENTIFY and self.strategy != wk.STRATEGY_MAJOR_AXIS:
            reason = f"chooses offsets along the major axis: strategy {wk.STRATEGY_MAJOR_AXIS}"
            bad("policy", self.policy, reason)
        if not 0.0 < self.alpha <= 1.0:
            bad("alpha", self.alpha, "must lie in (0, 1]")
        if not 0.0 <= self.gamma <= 1.0:
            bad("gamma", self.gamma, "must lie in [0, 1]")

    def twin_config(self) -> TwinConfig:
        """The session's :class:`TwinConfig`: the catalogue opened, the object and its slots
        looked up, the assignments applied, exported grasps read.

        Raises :class:`OptionError` for a bad ``stability`` or ``reward`` assignment and
        ValueError / KeyError / TypeError (one line naming the argument) for the rest.
        """
        # heavy (numpy, trimesh, MuJoCo): loaded only once the options passed their check
        from comgrasp.catalog import open_catalog  # numpy, trimesh
        from comgrasp.dataset.session_config import parse_reward  # numpy
        from comgrasp.grasping.knowledge import validation_grasps  # numpy
        from comgrasp.sim.cell import TWIN_STABILITY, TwinConfig  # MuJoCo; imports this module

        policy = EpsilonSchedule(
            epsilon=self.epsilon, epsilon_decay=self.epsilon_decay, epsilon_min=self.epsilon_min
        )
        bootstrap = cast("Bootstrap", self.bootstrap)  # checked: one of BOOTSTRAP_MODES
        qlearning = QLearningParams(alpha=self.alpha, gamma=self.gamma, bootstrap=bootstrap)
        try:
            stability = TWIN_STABILITY.replace_from_strings(self.stability)
        except ValueError as err:
            raise OptionError("stability", None, str(err)) from None
        try:
            reward = RewardConstants().with_values(**parse_reward(self.reward))
        except ValueError as err:
            raise OptionError("reward", None, str(err)) from None
        catalog = open_catalog(self.catalog)
        entry = catalog.entry(self.object_id)  # unknown names: one line listing the known
        filled = None
        if self.filled is not None:
            filled = entry.check_filled([f for f in self.filled.split(",") if f])
        strategy, trials, grasps = self.strategy, self.trials, None
        if self.grasps_file is not None:  # validation of exported grasps only: no training
            grasps = validation_grasps(self.grasps_file, self.object_id)
            strategy, trials = grasps.strategy, 0
        return TwinConfig(
            object_id=self.object_id,
            strategy=strategy,
            trials=trials,
            validate=self.validate,
            seed=self.seed,
            episodes=self.episodes,
            placement=self.placement,
            policy=policy,
            qlearning=qlearning,
            reward=reward,
            stability=stability,
            compression=self.compression,
            grasps=grasps,
            filled=filled,
            catalog=catalog,
            exploration=self.policy,
            state_yaw_bins=self.state_yaw_bins,
        )


#: The defaults of a twin recording; :class:`~comgrasp.sim.cell.TwinConfig` takes its own from it.
RECORD_DEFAULTS: Final = RecordConfig()


__all__ = [
    "PLACEMENTS",
    "RECORD_DEFAULTS",
    "STRATEGIES",
    "TWIN_POLICY",
    "RecordConfig",
]
