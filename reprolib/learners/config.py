"""Frozen, validated configuration of a learner (PPO, local model, branched rollouts, networks).

Defaults are the Section V values where the paper gives one ("RL hyperparameters": clip 0.2,
entropy 0.01, gamma 0.99, lambda_GAE 0.95, lr 3e-4, batch 32 model / 64 policy, |D^E| = |D^M| = 1e5,
rollout horizon 10, kappa = 1); every other default is a documented choice (paper/errata/learner-*.toml).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..validation import ConfigError, require


def _check(cond: bool, cls: str, name: str, value, allowed: str) -> None:
    require(cond, f"{cls}.{name}", value, allowed)


@dataclass(frozen=True)
class PPOConfig:
    """PPO update of Eqs. (60), (61) with GAE targets Eqs. (56)-(58).

    Attributes
    ----------
    clip : float
        Surrogate clipping ratio epsilon (Section V: 0.2).
    ent_coef : float
        Entropy bonus weight beta (Section V: 0.01).
    gamma, gae_lambda : float
        Discount and GAE parameter (Section V: 0.99, 0.95).
    lr : float
        Adam learning rate for actor and critic (Section V: 3e-4).
    minibatch : int
        Transitions per agent per minibatch (Section V: 64).
    epochs : int
        Passes over the fresh real data per iteration (open; 4 as CleanRL/MAPPO).
    vf_coef : float
        Weight of the value loss in the total loss (Eq. (61) has none: 1.0).
    value_loss_scale : float
        Factor inside the value loss: 1.0 gives Eq. (61) ``mean (V - R)^2``; CleanRL uses 0.5.
    clip_vloss : bool
        CleanRL's clipped value loss (off: Eq. (61) has no clip).
    max_grad_norm : float
        Per-agent gradient-norm clip (open; 0.5 as CleanRL/MAPPO).
    clip_groups : {"agent", "network"}
        What one ``max_grad_norm`` clip covers (paper/errata/learner-gradient-clip-groups.toml).
        ``"agent"``: an agent's actor and critic together, so a large value gradient shrinks the actor's
        step; ``"network"``: each agent's actor and its critic separately, so the actor's update does
        not depend on the value loss's scale (as for CPPO's central critic, which is always clipped on
        its own).
    norm_adv : bool
        Normalise advantages per agent per minibatch.
    anneal_lr : bool
        Linear learning-rate decay to 0 over the run (CleanRL; off in the paper profile).
    adam_eps : float
        Adam epsilon (1e-5, CleanRL/MAPPO).
    recent_iterations : int
        How many most recent iterations of real and model data the PPO update reads (1 = on-policy).
    bootstrap_truncation : bool
        True: where a real episode is cut by a time limit (``done`` but not ``info["terminated"]``, e.g.
        Gymnasium's ``TimeLimit``), the TD residual bootstraps ``gamma V(final_obs)``, evaluated with
        the recurrent state carried to that step; the GAE sum still stops there. False: every ``done``
        is a termination (CleanRL ``ppo.py``). No effect on the UAV env, which terminates at slot N
        (paper/errata/learner-truncation-bootstrap.toml).
    mixed_minibatches : {"equal-steps", "all-real-rows"}
        Optimiser steps per epoch when minibatches mix real and model rows. ``"equal-steps"``:
        ``ceil(n_real / minibatch)``, as for a model-free method on the same real rows, so twins take the
        same number of steps of the same size and differ only in what a minibatch holds (each epoch then
        reads a ``1 - f`` share of the real rows). ``"all-real-rows"``: every epoch passes every fresh
        real row, ``ceil(n_real / (minibatch (1 - f)))`` steps: 1 / (1 - f) = 2x as many as the twin
        (paper/errata/learner-mixed-minibatch-steps.toml).
    chunk_len : int
        Recurrent training (paper/errata/learner-recurrent-training.toml). ``L > 1``: minibatches are
        chunks of ``L`` consecutive steps of one trajectory (or one branch), each starting from the LSTM
        state stored with its first row, and the loss back-propagates through the chunk (truncated
        BPTT); a minibatch holds about ``minibatch`` rows as whole chunks. ``1`` (default): shuffled
        single steps, one LSTM step from each row's stored state (no gradient through time).
    """

    clip: float = 0.2
    ent_coef: float = 0.01
    gamma: float = 0.99
    gae_lambda: float = 0.95
    lr: float = 3e-4
    minibatch: int = 64
    epochs: int = 4
    vf_coef: float = 1.0
    value_loss_scale: float = 1.0
    clip_vloss: bool = False
    max_grad_norm: float = 0.5
    clip_groups: str = "network"
    norm_adv: bool = True
    anneal_lr: bool = False
    adam_eps: float = 1e-5
    recent_iterations: int = 1
    bootstrap_truncation: bool = True
    mixed_minibatches: str = "equal-steps"
    chunk_len: int = 1

    def __post_init__(self):
        c = "PPOConfig"
        _check(not isinstance(self.chunk_len, bool) and isinstance(self.chunk_len, int) and self.chunk_len >= 1,
               c, "chunk_len", self.chunk_len, "an integer >= 1")
        _check(self.mixed_minibatches in ("equal-steps", "all-real-rows"), c, "mixed_minibatches",
               self.mixed_minibatches, "'equal-steps', 'all-real-rows'")
        _check(0 < self.clip < 1, c, "clip", self.clip, "0 < clip < 1")
        _check(self.ent_coef >= 0, c, "ent_coef", self.ent_coef, ">= 0")
        _check(0 <= self.gamma <= 1, c, "gamma", self.gamma, "[0, 1]")
        _check(0 <= self.gae_lambda <= 1, c, "gae_lambda", self.gae_lambda, "[0, 1]")
        _check(self.lr > 0, c, "lr", self.lr, "> 0")
        _check(self.minibatch >= 2, c, "minibatch", self.minibatch, ">= 2")
        _check(self.epochs >= 1, c, "epochs", self.epochs, ">= 1")
        _check(self.clip_groups in ("agent", "network"), c, "clip_groups", self.clip_groups, "'agent', 'network'")
        _check(self.max_grad_norm > 0, c, "max_grad_norm", self.max_grad_norm, "> 0")
        _check(self.recent_iterations >= 1, c, "recent_iterations", self.recent_iterations, ">= 1")


@dataclass(frozen=True)
class ModelConfig:
    """Local transition model p_hat_u of Eq. (59).

    Attributes
    ----------
    hidden, layers : int
        MLP width and depth (open; 2 x 128).
    batch : int
        Minibatch size B_E (Section V: 32).
    steps : int
        Gradient steps per collected episode (open; an iteration of ``num_envs`` whole episodes takes
        ``num_envs * steps``).
    eta : float
        Weight of the reward head term of Eq. (59) (open, > 0 needed for rollouts).
    lr : float
        Adam learning rate (Section V: 3e-4).
    residual : bool
        Predict ``s' - s`` rather than ``s'`` (standard for dynamics models; open in the paper).
    capacity : int
        FIFO capacity of D^E per agent (Section V: 1e5).
    """

    hidden: int = 128
    layers: int = 2
    batch: int = 32
    steps: int = 20
    eta: float = 1.0
    lr: float = 3e-4
    residual: bool = True
    capacity: int = 100_000

    def __post_init__(self):
        c = "ModelConfig"
        _check(self.hidden >= 1, c, "hidden", self.hidden, ">= 1")
        _check(self.layers >= 1, c, "layers", self.layers, ">= 1")
        _check(self.batch >= 1, c, "batch", self.batch, ">= 1")
        _check(self.steps >= 0, c, "steps", self.steps, ">= 0")
        _check(self.eta >= 0, c, "eta", self.eta, ">= 0")
        _check(self.lr > 0, c, "lr", self.lr, "> 0")
        _check(self.capacity >= 1, c, "capacity", self.capacity, ">= 1")


@dataclass(frozen=True)
class RolloutConfig:
    """Branched rollouts (Section IV-E, Algorithm 1 step III).

    Attributes
    ----------
    T : int
        Model steps per branch (Section V "rollout horizon of 10 steps").
    branches : int
        Branches per anchor state (Fig. 9; open, 4 = where the paper's gain saturates).
    model_fraction : float
        Share of each PPO minibatch drawn from D^M (real:model ratio ``1 - f : f``; open, 0.5).
    warmup_episodes : int
        Episodes of real data before the first rollout (open).
    bootstrap_branch_end : bool
        False: a branch end is a termination (d = 1, Eq. (56) as written). True: bootstrap ``V(s_T)``,
        which every registered model-based method uses (chosen by experiment at the paper profile,
        paper/errata/learner-branch-end.toml; set in :mod:`reprolib.learners.methods`).
    capacity : int
        FIFO capacity of D^M per agent (Section V: 1e5).
    anchor_iterations : int or None
        None: branch anchors are drawn uniformly from all of D^E. ``k``: only from the rows of the
        ``k`` most recent iterations, whose stored LSTM states come from recent actors
        (paper/errata/learner-lstm-minibatch.toml).
    """

    T: int = 10
    branches: int = 4
    model_fraction: float = 0.5
    warmup_episodes: int = 5
    bootstrap_branch_end: bool = False
    capacity: int = 100_000
    anchor_iterations: int | None = None

    def __post_init__(self):
        c = "RolloutConfig"
        _check(self.T >= 1, c, "T", self.T, ">= 1")
        _check(self.branches >= 1, c, "branches", self.branches, ">= 1")
        _check(0 < self.model_fraction < 1, c, "model_fraction", self.model_fraction, "0 < f < 1")
        _check(self.warmup_episodes >= 0, c, "warmup_episodes", self.warmup_episodes, ">= 0")
        _check(self.capacity >= 1, c, "capacity", self.capacity, ">= 1")
        _check(self.anchor_iterations is None or (not isinstance(self.anchor_iterations, bool)
                                                    and isinstance(self.anchor_iterations, int)
                                                    and self.anchor_iterations >= 1),
               c, "anchor_iterations", self.anchor_iterations, "None or an integer >= 1")


@dataclass(frozen=True)
class NetConfig:
    """Actor/critic networks (widths and input handling are open in the paper).

    Attributes
    ----------
    hidden : int
        Encoder width and LSTM hidden size.
    trunk : {"lstm", "mlp"}
        Recurrent trunk of Section IV-C, or CleanRL's two-layer tanh MLP (parity check only).
    encoder : {"linear-relu", "raw-relu"}
        Reading of ``relu(s)`` in Eqs. (51), (52): ``relu(W s + b)`` or literally ``relu(s)``.
    obs_norm, reward_norm : bool
        Running observation standardisation; reward division by a running per-agent root-mean-square
        (not the std, which vanishes for constant rewards; open).
    cppo_critic_action : {"previous", "current", "none"}
        Which joint action enters the CPPO critic ``LSTM(concat{s_u, a_u})``.
    reward_stats : {"before-targets", "after-update"}
        When an iteration's real rewards join the running reward statistics: before its GAE targets
        (and its branched rollouts) are computed, so iteration 0 is scaled too; or after its PPO update
        (then iteration 0 learns from unscaled rewards; paper/errata/learner-reward-statistics.toml).
    """

    hidden: int = 64
    trunk: str = "lstm"
    encoder: str = "linear-relu"
    obs_norm: bool = True
    reward_norm: bool = True
    cppo_critic_action: str = "previous"
    reward_stats: str = "before-targets"

    def __post_init__(self):
        c = "NetConfig"
        _check(self.reward_stats in ("before-targets", "after-update"), c, "reward_stats", self.reward_stats,
               "'before-targets', 'after-update'")
        _check(self.hidden >= 1, c, "hidden", self.hidden, ">= 1")
        _check(self.trunk in ("lstm", "mlp"), c, "trunk", self.trunk, "'lstm', 'mlp'")
        _check(self.encoder in ("linear-relu", "raw-relu"), c, "encoder", self.encoder, "'linear-relu', 'raw-relu'")
        _check(self.cppo_critic_action in ("previous", "current", "none"), c, "cppo_critic_action",
               self.cppo_critic_action, "'previous', 'current', 'none'")


@dataclass(frozen=True)
class MethodConfig:
    """One learner: a communication scheme plus optional model-based training.

    Attributes
    ----------
    name, description : str
        Registry key and one-line description.
    actor_input : {"local", "neighbourhood", "global"}
        What each agent's networks read: its own local features ``s_u`` (DPPO), its observation with
        kappa neighbour blocks ``s_N`` (IC3Net, Ours), or the global state (CPPO).
    local_behaviours : bool
        Concatenate ``relu(pi_u[n-1])`` and ``relu(h_u[n-1])`` (Eq. (52)).
    critic : {"per-agent", "central"}
        Per-agent critic of the same structure as the actor, or the CPPO centralised critic.
    gate : bool
        Original IC3Net talk/silent gate and mean-of-others message (Singh et al. 2018; IC3Net/IC3Net).
    kappa : int or None
        Neighbour blocks read (None: all the environment provides; 0: none).
    model_based, branched_rollouts : bool
        Fit p_hat_u on D^E (Algorithm 1 step II); generate branched rollouts into D^M (step III).
    """

    name: str
    description: str
    actor_input: str = "neighbourhood"
    local_behaviours: bool = False
    critic: str = "per-agent"
    gate: bool = False
    kappa: int | None = None
    model_based: bool = False
    branched_rollouts: bool = False
    ppo: PPOConfig = field(default_factory=PPOConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    net: NetConfig = field(default_factory=NetConfig)

    def __post_init__(self):
        c = "MethodConfig"
        _check(self.actor_input in ("local", "neighbourhood", "global"), c, "actor_input", self.actor_input,
               "'local', 'neighbourhood', 'global'")
        _check(self.critic in ("per-agent", "central"), c, "critic", self.critic, "'per-agent', 'central'")
        _check(self.kappa is None or self.kappa >= 0, c, "kappa", self.kappa, "None or >= 0")
        _check(not (self.branched_rollouts and not self.model_based), c, "branched_rollouts",
               self.branched_rollouts, "False unless model_based")
        _check(not (self.branched_rollouts and self.model.eta <= 0), "ModelConfig", "eta", self.model.eta,
               "> 0 when branched rollouts need the reward head")
        _check(not (self.gate and self.model_based), c, "gate", self.gate,
               "False for model-based methods (the gated message needs all agents' live hidden states)")
        _check(not (self.critic == "central" and self.actor_input != "global"), c, "critic", self.critic,
               "'central' only with actor_input='global' (CPPO)")
        _check(not (self.net.trunk == "mlp" and (self.local_behaviours or self.gate)), "NetConfig", "trunk",
               self.net.trunk, "'lstm' when local_behaviours or gate is set")

    def to_dict(self) -> dict:
        """Plain nested dict (JSON-serialisable)."""
        return dataclasses.asdict(self)


SECTIONS = {"ppo": PPOConfig, "model": ModelConfig, "rollout": RolloutConfig, "net": NetConfig}


def apply_overrides(cfg, overrides: dict):
    """Return ``cfg`` with ``overrides`` applied.

    Keys are top-level field names (``kappa``), ``section__field`` (``ppo__lr``) or a field name that
    exists in exactly one section (``T`` -> ``rollout.T``). Unknown or ambiguous keys raise.
    """
    top = {f.name for f in dataclasses.fields(cfg)}
    nested: dict[str, dict] = {}
    flat = {}
    for key, value in overrides.items():
        if "__" in key:
            sec, fld = key.split("__", 1)
            if sec not in SECTIONS or fld not in {f.name for f in dataclasses.fields(SECTIONS[sec])}:
                raise ConfigError(f"override {key!r}: unknown section or field (sections: {sorted(SECTIONS)})")
            nested.setdefault(sec, {})[fld] = value
        elif key in top and key not in SECTIONS:
            flat[key] = value
        else:
            owners = [s for s, cls in SECTIONS.items() if key in {f.name for f in dataclasses.fields(cls)}]
            if len(owners) == 1:
                nested.setdefault(owners[0], {})[key] = value
            elif not owners:
                raise ConfigError(f"override {key!r}: no such field; top-level fields: {sorted(top)}, "
                                 f"or use section__field with sections {sorted(SECTIONS)}")
            else:
                raise ConfigError(f"override {key!r} is ambiguous (in {owners}); write e.g. {owners[0]}__{key}")
    for sec, kv in nested.items():
        flat[sec] = dataclasses.replace(getattr(cfg, sec), **kv)
    return dataclasses.replace(cfg, **flat)
