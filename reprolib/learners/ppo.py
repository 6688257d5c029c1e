"""PPO pieces: TD residual, GAE and return targets, clipped-surrogate and value losses.

Implements Eqs. (56), (57), (58), (60), (61) of Section IV-D, with two
reading fixes recorded in paper/errata (learner-policy-loss-sign.toml): the surrogate is clipped at
``1 +- clip`` (Section V's "clipping ratio 0.2"), and the entropy enters a minimised loss with a minus
sign (a bonus), since the printed ``+ beta H`` would drive the policy's entropy down.
All functions are batched: leading axes are free (agents first, by convention).
"""
from __future__ import annotations

import math

import torch

__all__ = ["td_residual", "gae", "policy_loss", "value_loss", "approx_kl", "masked_mean",
           "gaussian_logp_entropy", "categorical_logp_entropy"]


def masked_mean(v, mask=None):
    """Mean over the last axis, of the entries where ``mask`` is 1 (all entries if ``mask`` is None).

    Sequence minibatches pad chunks shorter than the chunk length; the padding has ``mask = 0``.
    """
    if mask is None:
        return v.mean(-1)
    return (v * mask).sum(-1) / mask.sum(-1).clamp(min=1.0)


def td_residual(reward, value, next_value, done, gamma: float):
    """Eq. (56): ``delta_t = r_t + gamma (1 - d_t) V(s_{t+1}) - V(s_t)``.

    ``done`` is 1 where the trajectory terminates *or a branch ends* at ``t``.
    """
    return reward + gamma * (1.0 - done) * next_value - value


def gae(reward, value, next_value, done, gamma: float, lam: float, terminated=None):
    """Generalised advantage estimates and return targets along the last axis (time).

    Eq. (57): ``A_t = sum_l (gamma lam)^l prod_{j<l} (1 - d_{t+j}) delta_{t+l}``, computed by the
    equivalent backward recursion ``A_t = delta_t + gamma lam (1 - d_t) A_{t+1}``; the sum stops at the
    first ``d = 1`` (termination or branch end) and at the end of the stored sequence.
    Eq. (58): ``R_t = A_t + V(s_t)``.

    Parameters
    ----------
    reward, value, next_value, done : Tensor [..., T]
        Per-step reward, ``V(s_t)``, ``V(s_{t+1})`` and the 0/1 end flag.
    terminated : Tensor [..., T] or None
        0/1 flag that drops the bootstrap in ``delta_t`` (Eq. (56)); None = ``done``. A time-limit
        truncation has ``done = 1`` (the sum stops: the next row belongs to another episode) but
        ``terminated = 0``, with ``next_value`` = V of the truncated episode's last observation.

    Returns
    -------
    (advantage, return_target) : Tensor [..., T] each
    """
    delta = td_residual(reward, value, next_value, done if terminated is None else terminated, gamma)
    adv = torch.zeros_like(delta)
    last = torch.zeros_like(delta[..., 0])
    for t in range(delta.shape[-1] - 1, -1, -1):  # loop over time, not agents
        last = delta[..., t] + gamma * lam * (1.0 - done[..., t]) * last
        adv[..., t] = last
    return adv, adv + value


def policy_loss(logp, logp_old, adv, clip: float, mask=None):
    """Clipped surrogate ``mean(max(-rho A, -clip(rho, 1-e, 1+e) A))`` over the last axis.

    Returns the per-leading-index loss (e.g. ``[U]``) and the clip fraction (means over the entries
    with ``mask = 1``, see :func:`masked_mean`).
    """
    ratio = torch.exp(logp - logp_old)
    loss = masked_mean(torch.maximum(-adv * ratio, -adv * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)), mask)
    clipfrac = masked_mean(((ratio - 1.0).abs() > clip).float(), mask)
    return loss, clipfrac


def value_loss(value, ret, value_old=None, clip: float | None = None, scale: float = 1.0, mask=None):
    """Eq. (61) ``scale * mean (V - R)^2`` (CleanRL's clipped variant when ``clip`` is given)."""
    err = (value - ret) ** 2
    if clip is not None:
        v_clipped = value_old + torch.clamp(value - value_old, -clip, clip)
        err = torch.maximum(err, (v_clipped - ret) ** 2)
    return scale * masked_mean(err, mask)


def approx_kl(logp, logp_old, mask=None):
    """Low-variance KL(old || new) estimator ``mean((rho - 1) - log rho)`` (Schulman; CleanRL)."""
    logratio = logp - logp_old
    return masked_mean((torch.exp(logratio) - 1.0) - logratio, mask)


_LOG_2PI = math.log(2.0 * math.pi)


def gaussian_logp_entropy(action, mean, log_std):
    """Log-density and entropy of a diagonal Gaussian, summed over the action axis (last)."""
    var = torch.exp(2.0 * log_std)
    logp = (-0.5 * ((action - mean) ** 2 / var + 2.0 * log_std + _LOG_2PI)).sum(-1)
    ent = (0.5 + 0.5 * _LOG_2PI + log_std).sum(-1).expand_as(logp)
    return logp, ent


def categorical_logp_entropy(action, logits):
    """Log-probability of integer ``action`` and entropy under ``softmax(logits)``."""
    logq = torch.log_softmax(logits, dim=-1)
    logp = logq.gather(-1, action.long().unsqueeze(-1)).squeeze(-1)
    ent = -(logq.exp() * logq).sum(-1)
    return logp, ent
