"""TD3 for ``A`` stacked agents: the off-policy learner of Wu's MATD3 and of Yang's DRL-SCA.

reprolib's implementation of twin delayed DDPG (Fujimoto, van Hoof and Meger, "Addressing Function
Approximation Error in Actor-Critic Methods", ICML 2018) for several agents with centralised critics
(MADDPG's scheme, Lowe et al., NeurIPS 2017; with TD3's three fixes this is MATD3, Ackermann et al.,
"Reducing Overestimation Bias in Multi-Agent Domains Using Double Centralized Critics", 2019):

* agent ``i``'s deterministic actor ``mu_i(x_i)`` reads only its own input ``x_i`` (no communication);
* agent ``i`` has two centralised critics ``Q_i^1, Q_i^2(z, a_1..a_A)`` on the global state ``z`` and the
  joint action;
* **clipped double-Q**: the target is ``y_i = r_i + gamma (1 - d) min_j Q'_i^j(z', a~')``
  (:func:`clipped_double_q_target`);
* **target-policy smoothing**: ``a~'_i = clip(mu'_i(x'_i) + clip(eps, -c, c), -1, 1)``,
  ``eps ~ N(0, sigma^2)`` (:func:`smoothed_action`);
* **delayed actor updates**: actors and all target networks are updated every ``policy_delay``-th critic
  update (:func:`actor_update_due`), targets by Polyak averaging with rate ``tau`` (:func:`polyak_`).

All agents' networks run at once with :class:`reprolib.learners.nets.StackedLinear` (one group per agent;
the critics have ``2 A`` groups: agent ``i``'s twins are groups ``2 i`` and ``2 i + 1``). Agent ``i``'s
actor maximises ``Q_i^1`` with the other agents' actions taken from the batch (MADDPG's decentralised
gradient); parameters of different agents never meet, so summing the agents' losses gives each its own
gradient.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ..learners.learner import make_adam
from ..learners.nets import StackedLinear

__all__ = ["TD3Config", "StackedMLP", "TD3", "Replay", "smoothed_action", "clipped_double_q_target",
           "actor_update_due", "polyak_"]


@dataclass(frozen=True)
class TD3Config:
    """Hyperparameters of TD3 (defaults: Fujimoto et al. 2018, Table 3, except the layers and the batch).

    ``hidden = (64, 64)`` are MADDPG's actor and critic layers (Lowe et al. 2017, Sec. 5; the TD3 paper's
    400-300 cost ~6x more per update with the paper env's ~1300-entry critic input), ``batch_size = 256``
    is Stable-Baselines3's TD3 default (the TD3 paper used 100).

    Attributes
    ----------
    hidden : tuple of int
        Hidden layer widths of actors and critics (ReLU).
    actor_lr, critic_lr : float
        Adam step sizes.
    gamma : float
        Discount.
    tau : float
        Polyak rate of the target networks.
    batch_size : int
        Replay minibatch per update.
    buffer_size : int
        Replay capacity in transitions (one transition = one step of one copy, all agents). The TD3 paper
        kept 10^6 MuJoCo transitions; one transition of the paper env holds ~4 000 floats for MATD3
        (~10 000 on the coupled preset), so 50 000 (500 episodes of N = 100, a quarter of the paper run)
        take ~0.8 GB (~2 GB).
    exploration_noise : float
        Std of the Gaussian noise added to the actors' actions while collecting (actions in [-1, 1]).
    policy_noise, noise_clip : float
        Target-policy smoothing: noise std ``sigma`` and clip ``c``.
    policy_delay : int
        Critic updates per actor/target update.
    learning_starts : int
        Transitions collected with uniformly random actions before the actors act and updates start.
    updates_per_step : int
        Gradient updates per vectorised environment step (``B`` transitions) once ``learning_starts``
        transitions are in the replay (``1`` with ``B = 1``: one update per transition, as in the TD3 paper).
    """

    hidden: tuple = (64, 64)
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 256
    buffer_size: int = 50_000
    exploration_noise: float = 0.1
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2
    learning_starts: int = 10_000
    updates_per_step: int = 1

    def __post_init__(self):
        from ..validation import check_int, check_value, require

        require(isinstance(self.hidden, tuple) and len(self.hidden) > 0
                and all(isinstance(h, int) and h > 0 for h in self.hidden),
                "TD3Config.hidden", self.hidden, "a non-empty tuple of positive integers")
        for name in ("actor_lr", "critic_lr", "tau", "exploration_noise", "policy_noise", "noise_clip"):
            check_value(f"TD3Config.{name}", getattr(self, name), lo=0.0)
        check_value("TD3Config.gamma", self.gamma, lo=0.0, hi=1.0)
        check_value("TD3Config.tau", self.tau, lo=0.0, hi=1.0)
        check_int("TD3Config.batch_size", self.batch_size, low=1)
        check_int("TD3Config.buffer_size", self.buffer_size, low=1)
        check_int("TD3Config.policy_delay", self.policy_delay, low=1)
        check_int("TD3Config.learning_starts", self.learning_starts, low=0)
        check_int("TD3Config.updates_per_step", self.updates_per_step, low=0)


def smoothed_action(target_action: torch.Tensor, noise_std: float, noise_clip: float,
                    generator: torch.Generator) -> torch.Tensor:
    """Target-policy smoothing: ``clip(a' + clip(eps, -c, c), -1, 1)`` with ``eps ~ N(0, noise_std^2)``."""
    eps = torch.randn(target_action.shape, generator=generator) * noise_std
    return torch.clamp(target_action + torch.clamp(eps, -noise_clip, noise_clip), -1.0, 1.0)


def clipped_double_q_target(reward: torch.Tensor, q1_next: torch.Tensor, q2_next: torch.Tensor,
                            gamma: float, terminal: torch.Tensor) -> torch.Tensor:
    """Clipped double-Q target ``r + gamma (1 - terminal) min(Q'_1, Q'_2)`` (TD3, Eq. (10) of Fujimoto et al.).

    ``terminal`` is 1 only where the episode ended by termination (a time-limit truncation bootstraps).
    """
    return reward + gamma * (1.0 - terminal) * torch.minimum(q1_next, q2_next)


def actor_update_due(critic_updates: int, policy_delay: int) -> bool:
    """Delayed policy update: true after every ``policy_delay``-th critic update (1-based count)."""
    return critic_updates % policy_delay == 0


@torch.no_grad()
def polyak_(target: nn.Module, source: nn.Module, tau: float) -> None:
    """``theta' <- tau theta + (1 - tau) theta'`` in place."""
    for t, s in zip(target.parameters(), source.parameters()):
        t.mul_(1.0 - tau).add_(s, alpha=tau)


class StackedMLP(nn.Module):
    """``G`` independent ReLU MLPs ``[G, N, in] -> [G, N, out]``; ``tanh`` output with ``squash``."""

    def __init__(self, groups: int, in_dim: int, hidden: tuple, out_dim: int, *, generator: torch.Generator,
                 squash: bool = False):
        super().__init__()
        dims = (in_dim, *hidden)
        self.hidden = nn.ModuleList(StackedLinear(groups, a, b, generator=generator) for a, b in zip(dims, dims[1:]))
        self.out = StackedLinear(groups, dims[-1], out_dim, generator=generator, gain=0.01 if squash else 1.0)
        self.squash = squash

    def forward(self, x: torch.Tensor, groups: slice = slice(None)) -> torch.Tensor:
        """``x [G', N, in]`` through the networks ``groups`` (default all ``G``)."""
        def layer(lin, h):
            return torch.baddbmm(lin.bias[groups], h, lin.weight[groups])
        for lin in self.hidden:
            x = torch.relu(layer(lin, x))
        y = layer(self.out, x)
        return torch.tanh(y) if self.squash else y


class Replay:
    """Uniform replay of transitions ``(x [A, in], z, a [A, act], r [A], z', x', terminal)`` in numpy arrays.

    Sampling uses its own ``numpy.random.Generator`` (checkpointed with the buffer). A checkpoint stores
    ``x2`` and ``z2`` only where they differ from ``x`` and ``z`` of the row one push later (the same
    environment copy's next step: every push holds one row per copy), i.e. at episode ends and the newest
    rows; the rest is rebuilt on load, bit for bit.
    """

    FIELDS = ("x", "z", "a", "r", "x2", "z2", "term")
    #: ``(next-state field, state field)`` pairs a checkpoint rebuilds from the successor row.
    SUCCESSORS = (("x2", "x"), ("z2", "z"))

    def __init__(self, capacity: int, shapes: dict, seed: int):
        self.capacity = int(capacity)
        self.data = {k: np.zeros((self.capacity, *shapes[k]), np.float32) for k in self.FIELDS}
        self.size = 0
        self.pos = 0
        self.stride = 1  # rows per push (environment copies): a row's successor is ``stride`` rows later
        self.rng = np.random.default_rng(seed)

    def push(self, batch: dict) -> None:
        """Append ``n`` transitions (arrays with leading dimension ``n``), overwriting the oldest."""
        n = len(batch["r"])
        self.stride = n
        idx = (self.pos + np.arange(n)) % self.capacity
        for k in self.FIELDS:
            self.data[k][idx] = batch[k]
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.capacity, self.size + n))

    def sample(self, n: int) -> dict:
        idx = self.rng.integers(0, self.size, size=n)
        return {k: torch.from_numpy(v[idx]) for k, v in self.data.items()}

    def _successor(self) -> np.ndarray:
        """Storage position ``stride`` rows later, within the valid rows."""
        n = self.size
        return (np.arange(n) + self.stride) % max(n, 1)

    def state_dict(self) -> dict:
        n, data, sparse = self.size, {}, {}
        succ = self._successor()
        for k, v in self.data.items():
            v = v[:n]
            pair = dict(self.SUCCESSORS).get(k)
            if pair is None:
                data[k] = v
                continue
            same = (v == self.data[pair][:n][succ]).reshape(n, -1).all(-1)
            rows = np.flatnonzero(~same)
            sparse[k] = (rows, v[rows])
        return {"data": data, "sparse": sparse, "stride": self.stride, "size": n, "pos": self.pos,
                "rng": self.rng.bit_generator.state}

    def load_state_dict(self, sd: dict) -> None:
        for k, v in sd["data"].items():
            self.data[k][: len(v)] = v
        self.size, self.pos = sd["size"], sd["pos"]
        self.stride = sd.get("stride", 1)
        succ = self._successor()
        for k, (rows, vals) in sd.get("sparse", {}).items():  # absent in checkpoints that stored x2, z2 whole
            self.data[k][: self.size] = self.data[dict(self.SUCCESSORS)[k]][: self.size][succ]
            self.data[k][rows] = vals
        self.rng.bit_generator.state = sd["rng"]


class TD3(nn.Module):
    """``A`` actors on inputs of size ``x_dim`` and ``2 A`` critics on ``z_dim + A act_dim`` (see the module docstring).

    Parameters
    ----------
    agents, x_dim, z_dim, act_dim : int
    cfg : TD3Config
    seed : int
        Seeds the initialisation, exploration and smoothing streams.
    """

    def __init__(self, agents: int, x_dim: int, z_dim: int, act_dim: int, cfg: TD3Config, seed: int):
        super().__init__()
        from ..learners.learner import seed_int

        self.A, self.act_dim, self.cfg = agents, act_dim, cfg
        init = torch.Generator().manual_seed(seed_int(seed, 1))
        self.actor = StackedMLP(agents, x_dim, cfg.hidden, act_dim, generator=init, squash=True)
        self.critic = StackedMLP(2 * agents, z_dim + agents * act_dim, cfg.hidden, 1, generator=init)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self.actor_opt = make_adam(self.actor.parameters(), cfg.actor_lr, 1e-8)
        self.critic_opt = make_adam(self.critic.parameters(), cfg.critic_lr, 1e-8)
        self.gens = {"explore": torch.Generator().manual_seed(seed_int(seed, 3)),
                     "smooth": torch.Generator().manual_seed(seed_int(seed, 6))}
        self.critic_updates = 0

    # -- acting ----------------------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, x: torch.Tensor, explore: bool) -> torch.Tensor:
        """Actions ``[A, B, act_dim]`` for inputs ``[A, B, x_dim]``; Gaussian exploration noise with ``explore``."""
        a = self.actor(x)
        if explore and self.cfg.exploration_noise > 0:
            a = torch.clamp(a + self.cfg.exploration_noise * torch.randn(a.shape, generator=self.gens["explore"]),
                            -1.0, 1.0)
        return a

    @torch.no_grad()
    def random_action(self, shape) -> torch.Tensor:
        """Uniform actions in [-1, 1] (the warm-up before ``learning_starts``)."""
        return torch.rand(shape, generator=self.gens["explore"]) * 2.0 - 1.0

    # -- learning --------------------------------------------------------------------------------------------
    def _q(self, net: StackedMLP, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """Twin Q values ``[A, 2, N]`` of joint inputs ``z [N, z_dim]`` and joint actions ``a [A, N, act]``."""
        n = z.shape[0]
        joint = torch.cat((z, a.permute(1, 0, 2).reshape(n, -1)), dim=-1)
        return net(joint.unsqueeze(0).expand(2 * self.A, -1, -1)).reshape(self.A, 2, n)

    def update(self, b: dict) -> dict:
        """One critic update and, when due, one actor update and target update on the batch ``b``.

        ``b`` holds ``x [N, A, x_dim]``, ``z [N, z_dim]``, ``a [N, A, act]``, ``r [N, A]``, ``x2``, ``z2``,
        ``term [N]``. Returns the per-agent critic loss (mean of the twins' squared TD errors) and, when
        the actors were updated, the actor loss ``-Q_i^1(z, mu_i(x_i), a_-i)``.
        """
        cfg = self.cfg
        x, x2 = b["x"].transpose(0, 1), b["x2"].transpose(0, 1)   # [A, N, x_dim]
        a = b["a"].transpose(0, 1)                                # [A, N, act]
        with torch.no_grad():
            a2 = smoothed_action(self.actor_target(x2), cfg.policy_noise, cfg.noise_clip, self.gens["smooth"])
            q_next = self._q(self.critic_target, b["z2"], a2)
            y = clipped_double_q_target(b["r"].T, q_next[:, 0], q_next[:, 1], cfg.gamma, b["term"].unsqueeze(0))
        q = self._q(self.critic, b["z"], a)
        critic_loss = ((q - y.unsqueeze(1)) ** 2).mean(dim=(1, 2))    # [A]
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.sum().backward()
        self.critic_opt.step()
        self.critic_updates += 1
        out = {"critic_loss": critic_loss.detach()}
        if actor_update_due(self.critic_updates, cfg.policy_delay):
            mu = self.actor(x)                                        # [A, N, act]
            n = mu.shape[1]
            eye = torch.eye(self.A).view(self.A, self.A, 1, 1)
            # row i: agent i's own action from its actor, the others' from the batch
            joint = eye * mu.unsqueeze(0) + (1.0 - eye) * a.unsqueeze(0)   # [A(i), A(j), N, act]
            z = b["z"].unsqueeze(0).expand(self.A, -1, -1)
            inp = torch.cat((z, joint.permute(0, 2, 1, 3).reshape(self.A, n, -1)), dim=-1)
            q1 = self.critic(inp, groups=slice(0, None, 2)).squeeze(-1)     # Q_i^1 = group 2 i
            actor_loss = -q1.mean(dim=1)
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.sum().backward(inputs=list(self.actor.parameters()))  # no critic gradients
            self.actor_opt.step()
            polyak_(self.actor_target, self.actor, cfg.tau)
            polyak_(self.critic_target, self.critic, cfg.tau)
            out["actor_loss"] = actor_loss.detach()
        return out

    # -- checkpoint ------------------------------------------------------------------------------------------
    def checkpoint(self) -> dict:
        return {"nets": self.state_dict(), "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(), "gens": {k: g.get_state() for k, g in self.gens.items()},
                "critic_updates": self.critic_updates}

    def restore(self, sd: dict) -> None:
        self.load_state_dict(sd["nets"])
        self.actor_opt.load_state_dict(sd["actor_opt"])
        self.critic_opt.load_state_dict(sd["critic_opt"])
        for k, s in sd["gens"].items():
            self.gens[k].set_state(s)
        self.critic_updates = sd["critic_updates"]
