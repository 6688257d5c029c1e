"""The one profile table: how much to compute for ``smoke`` (CI), ``quick`` (minutes) and ``paper`` (Section V).

Every consumer reads :func:`get_profile`: the CLI (``--profile``), the notebook runner (cell timeouts), the
learners (episodes, parallel episodes, checkpoints) and the notebooks (their sample sizes, from
``Profile.samples``). A profile says how much to run; a method's hyperparameters live in its
``MethodConfig`` (:mod:`reprolib.methods`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

from .validation import ConfigError, check_int

__all__ = ["PROFILES", "PROFILE_NAMES", "PAPER_NUM_ENVS", "TRAINING_FIELDS", "Profile", "get_profile"]


@dataclass(frozen=True)
class Profile:
    """One row of the profile table.

    Attributes
    ----------
    name : str
    episodes : int
        Training episodes. On a fixed-horizon environment with ``steps == N`` (the UAV env) one
        iteration collects ``num_envs`` whole episodes, so the run has ``ceil(episodes / num_envs)``
        iterations; on other environments (open-ended, or ``steps != N``) this counts iterations.
    num_envs : int
        Parallel copies of the environment stepped together by the batched core: ``num_envs``
        episodes are collected per iteration and followed by one model fit, one round of branched
        rollouts and one PPO update (Algorithm 1 steps II-IV). ``num_envs = 1`` is the literal
        Algorithm-1 schedule (one update per episode); the paper profile uses 16
        (paper/errata/learner-parallel-episodes.toml).
    steps : int or None
        Steps per iteration and copy; None = the environment's horizon N (else 128).
    eval_every : int
        Deterministic evaluation every this many episodes (0: only after the last one); checked at
        the end of each iteration.
    checkpoint_every : int
        Checkpoint (and records) every this many episodes, checked at the end of each iteration.
    method_overrides : mapping
        Overrides applied to the method for this profile (e.g. a shorter warm-up for smoke runs).
    env_options : mapping
        Options for the UAV environment constructor.
    seeds : int
        Training seeds per configuration of the main comparisons (Figs. 5-6, Tables III-IV).
    sweep_seeds : int
        Training seeds per configuration of the parameter sweeps (Fig. 9).
    cell_timeout : float
        Seconds allowed per notebook cell by ``reprolib reproduce``.
    samples : mapping
        The notebooks' sample sizes (Monte Carlo draws, fading seeds, instances, ...), by name.
    """

    name: str
    episodes: int
    num_envs: int = 1
    steps: int | None = None
    eval_every: int = 0
    checkpoint_every: int = 50
    method_overrides: Mapping[str, Any] = field(default_factory=dict)
    env_options: Mapping[str, Any] = field(default_factory=dict)
    seeds: int = 1
    sweep_seeds: int = 1
    cell_timeout: float = 300.0
    samples: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        check_int("Profile.episodes", self.episodes, low=1)
        check_int("Profile.num_envs", self.num_envs, low=1)
        if self.steps is not None:
            check_int("Profile.steps", self.steps, low=1)
        check_int("Profile.eval_every", self.eval_every, low=0)
        check_int("Profile.checkpoint_every", self.checkpoint_every, low=0)
        check_int("Profile.seeds", self.seeds, low=1)
        check_int("Profile.sweep_seeds", self.sweep_seeds, low=1)
        if not isinstance(self.cell_timeout, (int, float)) or isinstance(self.cell_timeout, bool) \
                or not self.cell_timeout > 0:
            raise ConfigError(f"Profile.cell_timeout={self.cell_timeout!r}; allowed: a number of seconds > 0")

    def sample(self, name: str) -> Any:
        """The notebook sample size ``name`` (``KeyError`` listing the known names if absent)."""
        try:
            return self.samples[name]
        except KeyError:
            raise KeyError(f"profile {self.name!r} has no sample size {name!r}; known: "
                           f"{', '.join(sorted(self.samples))}") from None

    def training(self) -> dict:
        """The fields that shape a training run (recorded in a run's ``config.json``)."""
        return {k: (dict(v) if isinstance(v, Mapping) else v)
                for k, v in dataclasses.asdict(self).items() if k in TRAINING_FIELDS}


#: Fields of :class:`Profile` that a training run depends on (the rest steer notebooks and the grid).
TRAINING_FIELDS = ("name", "episodes", "num_envs", "steps", "eval_every", "checkpoint_every",
                   "method_overrides", "env_options")

#: Default number of parallel episodes of the paper profile (paper/errata/learner-parallel-episodes.toml).
PAPER_NUM_ENVS = 16

PROFILES: Mapping[str, Profile] = MappingProxyType({
    "smoke": Profile(
        "smoke", episodes=3, checkpoint_every=1,
        method_overrides={"rollout__warmup_episodes": 1, "model__steps": 10, "ppo__epochs": 2},
        seeds=2, sweep_seeds=1, cell_timeout=300.0,
        samples={"kinematics_episodes": 16, "kinematics_oracle_states": 4,   # notebook 01
                 "channel_scalar_draws": 20_000, "channel_slot_draws": 2_000,  # notebook 02
                 "offloading_draws": 400,                                     # notebook 03
                 "plan_fading_seeds": [0],                                    # notebook 04
                 "env_seeds": [0],                                            # notebook 05
                 "algorithm_episodes": 6,                                     # notebook 06
                 "theory": {"instances": 20, "steps": 40, "bases": 3, "xi_steps": 160}}),  # notebook 07
    "quick": Profile(
        "quick", episodes=100, eval_every=50, checkpoint_every=25,
        method_overrides={"rollout__warmup_episodes": 2},
        seeds=5, sweep_seeds=3, cell_timeout=3600.0,
        samples={"kinematics_episodes": 128, "kinematics_oracle_states": 20,
                 "channel_scalar_draws": 100_000, "channel_slot_draws": 10_000,
                 "offloading_draws": 4_000,
                 "plan_fading_seeds": list(range(5)),
                 "env_seeds": list(range(4)),
                 "algorithm_episodes": 40,
                 "theory": {"instances": 200, "steps": 600, "bases": 20, "xi_steps": 2000}}),
    # Section V: 2000 episodes x N = 100 slots; PAPER_NUM_ENVS episodes per iteration (num_envs=1: Algorithm 1).
    # Checkpoints every 500 episodes: once D^E is full (1e5 rows per agent) a checkpoint is ~2.2 GB and takes
    # as long to write as several training iterations (`reprolib bench train`: record_writing), so every 50 episodes
    # cost more than the training itself; what is computed does not depend on it (resume granularity only).
    "paper": Profile(
        "paper", episodes=2000, num_envs=PAPER_NUM_ENVS, eval_every=250, checkpoint_every=500,
        seeds=5, sweep_seeds=3, cell_timeout=48 * 3600.0,
        samples={"kinematics_episodes": 1000, "kinematics_oracle_states": 100,
                 "channel_scalar_draws": 400_000, "channel_slot_draws": 40_000,
                 "offloading_draws": 40_000,
                 "plan_fading_seeds": list(range(20)),
                 "env_seeds": list(range(16)),
                 "algorithm_episodes": 200,
                 "theory": {"instances": 1000, "steps": 2000, "bases": 60, "xi_steps": 24000}}),
})

#: The profile names, cheapest first (the CLI's ``--profile`` choices).
PROFILE_NAMES = tuple(PROFILES)


def get_profile(name: str) -> Profile:
    """The profile called ``name``; :class:`~reprolib.validation.ConfigError` naming the allowed ones."""
    if not isinstance(name, str) or name not in PROFILES:
        raise ConfigError(f"profile={name!r}; allowed: {', '.join(PROFILES)}")
    return PROFILES[name]
