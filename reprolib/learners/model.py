"""Local transition models p_hat_u (+ reward heads r_hat_u) fitted by the regression of Eq. (59).

All agents' models are one stacked MLP (``G = U`` groups; ``G = 1`` for CPPO's centralised model of
the global state, which then has ``U`` reward outputs and reads the joint action). Inputs and targets
are standardised with running statistics of D^E; the network predicts the standardised change
``s' - s`` (``ModelConfig.residual``) and the reward. The loss is Eq. (59) in standardised
units: a squared state error plus ``eta`` times the squared reward error.
"""
from __future__ import annotations

import torch
from torch import nn

from .agent import RunningMoments
from .config import ModelConfig
from .nets import StackedLinear

__all__ = ["LocalModel"]


class LocalModel(nn.Module):
    """Stacked one-step predictors ``(s, a) -> (s', r)``.

    Parameters
    ----------
    groups : int
        Number of independent models (agents, or 1 for a centralised model).
    x_dim, a_dim, n_reward : int
        State length, action-feature length and number of predicted rewards per model.
    cfg : ModelConfig
    generator : torch.Generator
    """

    def __init__(self, groups: int, x_dim: int, a_dim: int, n_reward: int, cfg: ModelConfig, *,
                 generator: torch.Generator):
        super().__init__()
        self.cfg, self.G, self.x_dim, self.a_dim, self.n_reward = cfg, groups, x_dim, a_dim, n_reward
        dims = [x_dim + a_dim] + [cfg.hidden] * cfg.layers
        self.layers = nn.ModuleList(StackedLinear(groups, i, o, generator=generator) for i, o in zip(dims, dims[1:]))
        self.out = StackedLinear(groups, cfg.hidden, x_dim + n_reward, generator=generator, gain=1.0)
        self.in_rms = RunningMoments(groups, x_dim + a_dim)
        self.tgt_rms = RunningMoments(groups, x_dim)
        self.rew_rms = RunningMoments(groups, n_reward)

    def _net(self, x, a):
        z = self.in_rms.normalise(torch.cat((x, a), -1))
        for layer in self.layers:
            z = torch.nn.functional.silu(layer(z))
        y = self.out(z)
        return y[..., : self.x_dim], y[..., self.x_dim:]

    def _target(self, x, x_next):
        return x_next - x if self.cfg.residual else x_next

    @torch.no_grad()
    def update_stats(self, x, a, x_next, r) -> None:
        """Fold new real transitions (``[G, n, ...]``) into the standardisation statistics."""
        self.in_rms.update(torch.cat((x, a), -1))
        self.tgt_rms.update(self._target(x, x_next))
        self.rew_rms.update(r)

    def loss(self, x, a, x_next, r, mask=None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Eq. (59) per group in standardised units.

        Parameters
        ----------
        x, a, x_next : Tensor [G, n, ...]
        r : Tensor [G, n, n_reward]
        mask : Tensor [G, n] or None
            1 where ``x_next`` is a valid target.

        Returns
        -------
        (total, state_term, reward_term) : Tensor [G] each
        """
        ps, pr = self._net(x, a)
        ts = self.tgt_rms.normalise(self._target(x, x_next))
        tr = self.rew_rms.normalise(r)
        se = ((ps - ts) ** 2).mean(-1)   # mean over features: eta weighs the reward against one feature
        re = ((pr - tr) ** 2).mean(-1)
        if mask is None:
            mask = torch.ones_like(se)
        n = mask.sum(-1).clamp(min=1.0)
        s_term = (se * mask).sum(-1) / n
        r_term = (re * mask).sum(-1) / n
        return s_term + self.cfg.eta * r_term, s_term, r_term

    @torch.no_grad()
    def predict(self, x, a) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted next state and reward(s) in raw units (``[G, n, x_dim]``, ``[G, n, n_reward]``)."""
        ps, pr = self._net(x, a)
        t_mean, t_std = self.tgt_rms.moments32()
        r_mean, r_std = self.rew_rms.moments32()
        d = ps * t_std + t_mean
        x_next = x + d if self.cfg.residual else d
        r = pr * r_std + r_mean
        return x_next, r
