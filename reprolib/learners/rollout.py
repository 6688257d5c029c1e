"""Branched model rollouts (Algorithm 1 step III, Section IV-E) and the model-vs-real comparison.

From anchor rows drawn from D^E, each of ``branches`` copies runs ``T`` model steps under the
*current* policy: ``a_t ~ pi(.|s_t)``, ``(s_{t+1}, r_t) = p_hat(s_t, a_t)``. The anchor supplies the
real state and the recurrent state stored with it. A branch stops after its ``T``-th step, where
``V(s_T)`` is bootstrapped (``bootstrap_branch_end``; Eq. (56) as written sets ``d = 1`` there), or
terminates earlier where the real episode would end (fixed horizon ``N``); steps past a real episode end
are discarded. Advantages and returns are computed per branch with Eqs. (56)-(58).
"""
from __future__ import annotations

import torch

from .agent import ActorCritic
from .model import LocalModel
from .ppo import gae

__all__ = ["branched_rollout", "open_loop_error"]

STATE_KEYS = ("pi", "ah", "ac", "ch", "cc", "gate", "comm", "ja")


def _model_step(ac: ActorCritic, model: LocalModel, x, a):
    """One model step for all agents: per-agent models, or CPPO's centralised one (G = 1)."""
    if model.G == ac.dims.U:
        xn, r = model.predict(x, ac.action_features(a))
        return xn, r.squeeze(-1)
    ja = ac.joint_action(a)[:1]            # [1, M, U*F]
    xn, r = model.predict(x[:1], ja)       # [1, M, x_dim], [1, M, U]
    U = ac.dims.U
    return xn.expand(U, *xn.shape[1:]), r[0].T


@torch.no_grad()
def branched_rollout(ac: ActorCritic, model: LocalModel, anchors: dict, *, T: int, branches: int,
                     gamma: float, lam: float, generator: torch.Generator, horizon: int | None = None,
                     bootstrap_branch_end: bool = False, reward_scale: torch.Tensor | None = None) -> dict:
    """Generate model transitions from anchors and their GAE targets.

    Parameters
    ----------
    ac : ActorCritic
        Current policy and critic.
    model : LocalModel
        Fitted p_hat_u.
    anchors : dict of Tensor [U, n, ...]
        Rows of D^E (fields ``x``, ``slot`` and the recurrent-state fields); the same environment step
        for every agent.
    T, branches : int
        Model steps per branch and branches per anchor.
    gamma, lam : float
        Discount and GAE parameter.
    generator : torch.Generator
        Action sampling randomness.
    horizon : int or None
        Fixed episode length N (branches stop at the real episode end), None for open-ended envs.
    bootstrap_branch_end : bool
        Bootstrap ``V`` at a branch end instead of treating it as a termination.
    reward_scale : Tensor [U, 1] or None
        Divisor applied to model rewards before GAE (the learner's reward normalisation).

    Returns
    -------
    dict of Tensor [U, m, ...]
        Flattened valid rows: ``x, a, logp, value, r, done, adv, ret, t`` (step within the branch),
        the recurrent-state fields at each step, and ``gate`` actions if the method has a gate.
    """
    rep = lambda v: v.repeat_interleave(branches, dim=1)  # noqa: E731
    x = rep(anchors["x"])
    st = {k: rep(anchors[k]) for k in STATE_KEYS if k in anchors}
    slot = rep(anchors["slot"]) if "slot" in anchors else None
    U, M = x.shape[:2]
    steps = []
    for t in range(T):
        out = ac(x, st, generator=generator)
        x_next, r = _model_step(ac, model, x, out["action"])
        end = torch.zeros(U, M)
        if horizon is not None and slot is not None:
            end = (slot + t + 1 >= horizon).to(torch.float32)
        row = {"x": x, "a": out["action"], "logp": out["logp"], "value": out["value"], "r": r,
               "real_end": end, **{k: v for k, v in st.items()}}
        if "gate" in out:
            row["g"] = out["gate"]
        steps.append(row)
        x, st = x_next, out["state"]
    last_v = ac.value_only(x, st) if bootstrap_branch_end else torch.zeros(U, M)
    stack = {k: torch.stack([s[k] for s in steps], dim=2) for k in steps[0]}  # [U, M, T, ...]
    real_end = stack.pop("real_end")
    # valid: no real episode end at an earlier step of this branch
    ended_before = torch.cumsum(real_end, dim=2) - real_end
    valid = ended_before[0] == 0  # same for all agents (shared anchors) -> [M, T]
    done = real_end.clone()
    if not bootstrap_branch_end:
        done[..., T - 1] = 1.0  # branch end = termination, Eq. (56) as written
    values = stack["value"]
    next_values = torch.cat((values[..., 1:], last_v.unsqueeze(-1)), dim=-1)
    rew = stack["r"] if reward_scale is None else stack["r"] / reward_scale.view(U, 1, 1)
    adv, ret = gae(rew, values, next_values, done, gamma, lam)
    stack.update(done=done, adv=adv, ret=ret,
                 t=torch.arange(T, dtype=torch.float32).expand(U, M, T).clone())
    flat_valid = valid.reshape(-1)
    out = {}
    for k, v in stack.items():
        v = v.reshape(U, M * T, *v.shape[3:])
        out[k] = v[:, flat_valid]
    return out


@torch.no_grad()
def open_loop_error(model: LocalModel, ac: ActorCritic, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Model error along a real continuation, as a function of the rollout step (Fig. 4 data).

    The model is rolled out from the real ``x[:, :, 0]`` with the *recorded* real actions; the error
    at step ``t`` is the mean over features of the squared difference to the real ``x[:, :, t]`` in
    units of the model's target standard deviation.

    Parameters
    ----------
    x : Tensor [U, n, T + 1, x_dim]
        Real states of ``n`` continuations.
    a : Tensor [U, n, T, ...]
        Real actions taken.

    Returns
    -------
    Tensor [U, n, T + 1]
        Normalised squared error per step (0 at the anchor).
    """
    U, n, T1 = x.shape[:3]
    xs = x[:, :, 0]
    errs = [torch.zeros(U, n)]
    scale = model.tgt_rms.std()
    for t in range(T1 - 1):
        xs, _ = _model_step(ac, model, xs, a[:, :, t])
        errs.append((((xs - x[:, :, t + 1]) / scale) ** 2).mean(-1))
    return torch.stack(errs, dim=-1)
