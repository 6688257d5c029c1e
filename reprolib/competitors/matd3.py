"""Wu et al. (``matd3``): decentralised MATD3 without communication, trained like the PPO learners.

reprolib's re-implementation of the method family (not the authors' code; erratum ``sota-wu-matd3``):
each UAV's actor reads only its own local observation (the first ``local_obs_dim`` entries of
Eq. (50)'s observation: no neighbour blocks, no messages) and outputs its whole action (acceleration,
time demands, RIS phase proposals); each UAV has twin centralised critics on the environment's global
state and the joint action (:mod:`reprolib.competitors.td3`), trained on its own reward ``r_u`` of
Eq. (49). Execution is decentralised; the critics exist only in training.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch

from ..validation import ConfigError, check_int, require
from .td3 import TD3Config

__all__ = ["OffPolicyConfig", "DecentralisedAdapter", "train", "learning_starts_for"]

#: Warm-up transitions (uniformly random actions) per profile: about 5-10 % of the transitions of the
#: run on the paper's env (N = 100 slots), the TD3 paper's 10^4 on the paper profile (erratum ``sota-wu-matd3``).
LEARNING_STARTS = {"smoke": 100, "quick": 1_000, "paper": 10_000}


def learning_starts_for(profile: str) -> int:
    return LEARNING_STARTS.get(profile, LEARNING_STARTS["paper"])


@dataclass(frozen=True)
class OffPolicyConfig:
    """Configuration of an off-policy competitor (``matd3``, ``drl-sca``).

    Attributes
    ----------
    name : str
        The method id.
    td3 : TD3Config
        The TD3 hyperparameters (``method_overrides`` name its fields directly: ``{"batch_size": 128}``).
    slot_ris_iters : int
        DRL-SCA: minorise-maximise iterations of the RIS phases per slot (unused by MATD3).
    slot_solver : str
        DRL-SCA: cvxpy solver of the per-slot time-share LP (``CLARABEL``; SCS and ECOS fall-backs).
    """

    name: str = "matd3"
    td3: TD3Config = field(default_factory=TD3Config)
    slot_ris_iters: int = 5
    slot_solver: str = "CLARABEL"

    def __post_init__(self):
        check_int("OffPolicyConfig.slot_ris_iters", self.slot_ris_iters, low=0)
        require(self.slot_solver in ("CLARABEL", "SCS", "ECOS"), "OffPolicyConfig.slot_solver", self.slot_solver,
                "CLARABEL, SCS or ECOS")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def for_profile(cls, name: str, profile: str, overrides: dict | None = None) -> "OffPolicyConfig":
        """The configuration of ``profile`` (its warm-up, :data:`LEARNING_STARTS`) with ``overrides``
        (fields of :class:`TD3Config` and of this class)."""
        over = dict(overrides or {})
        td3_names = {f.name for f in dataclasses.fields(TD3Config)}
        own = {"slot_ris_iters", "slot_solver"}
        bad = sorted(set(over) - td3_names - own)
        if bad:
            raise ConfigError(f"method override(s) {bad} are invalid for {name}: allowed are the TD3Config fields "
                              f"{sorted(td3_names)} and {sorted(own)}")
        if "hidden" in over:
            over["hidden"] = tuple(over["hidden"])
        t = {"learning_starts": learning_starts_for(profile), **{k: v for k, v in over.items() if k in td3_names}}
        return cls(name=name, td3=TD3Config(**t), **{k: v for k, v in over.items() if k in own})


class DecentralisedAdapter:
    """MATD3 on a vector core: one agent per UAV, own local observation in, own full action out."""

    def __init__(self, core, scn=None):
        self.agents = core.num_agents
        self.x_dim = int(core.local_obs_dim)
        self.z_dim = int(core.state_dim)
        self.act_dim = int(core.act_dim)
        if core.action_kind != "box":
            raise ConfigError(f"action_kind = {core.action_kind!r} is invalid for MATD3: it needs Box actions")

    def actor_input(self, obs, state=None) -> torch.Tensor:
        """``[U, B, local_obs_dim]`` from observations ``[B, U, obs_dim]`` (the global state is not read)."""
        o = np.asarray(obs, np.float32)[..., : self.x_dim]
        return torch.from_numpy(np.ascontiguousarray(o.transpose(1, 0, 2)))

    def rewards(self, r) -> np.ndarray:
        """Each UAV learns from its own reward: ``[B, U]``."""
        return np.asarray(r, np.float32)

    def env_action(self, core, a: torch.Tensor) -> np.ndarray:
        return np.ascontiguousarray(a.permute(1, 0, 2).numpy().astype(np.float32))

    def agent_of(self, u: int) -> int:
        return u


def train(method_id: str = "matd3", env_fn=None, *, profile: str = "smoke", seed: int = 0, out=None, scenario=None,
          episodes: int | None = None, method_overrides: dict | None = None, profile_overrides: dict | None = None,
          progress: bool = False):
    """Train Wu's MATD3 (registry runner; the arguments and records of :func:`reprolib.learners.train.train`).

    ``method_overrides`` are :class:`~reprolib.competitors.td3.TD3Config` fields; the profile's PPO
    ``method_overrides`` do not apply. ``env_fn`` (a Gymnasium or PettingZoo factory) replaces the UAV env.
    """
    from .offpolicy import train_offpolicy

    cfg = OffPolicyConfig.for_profile(method_id, profile, method_overrides)
    return train_offpolicy(method_id, DecentralisedAdapter, cfg, env_fn=env_fn, profile=profile, seed=seed, out=out,
                           scenario=scenario, episodes=episodes, method_overrides=method_overrides,
                           profile_overrides=profile_overrides, progress=progress)
