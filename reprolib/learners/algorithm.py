"""Algorithm 1 (MB-DRL) and its model-free and centralised baselines: one iteration, top to bottom.

One *iteration* collects ``steps`` environment steps from each of ``B = Profile.num_envs`` copies
stepped together by the batched core (on the UAV env: ``B`` whole episodes of ``N`` slots; with
``B = 1`` an iteration is one training episode, Algorithm 1 literally):

I.   :func:`collect` - act in the real environment, GAE targets Eqs. (56)-(58), push into D^E;
II.  :func:`fit_model` - for model-based methods, fit the local models on D^E (Eq. (59));
III. :func:`branch` - generate branched rollouts of the current policy into D^M (Section IV-E);
IV.  :func:`ppo_update` - PPO epochs on minibatches mixing fresh real and model rows (Eqs. (60), (61)).

Collection normalises observations with the statistics of the previous iterations (updated after step IV);
the rewards of an iteration join the reward statistics before its targets are computed (``NetConfig.reward_stats``).
Every function takes the run's state, a :class:`reprolib.learners.learner.Learner`; the run loop with
records and checkpoints is :mod:`reprolib.learners.train`.
"""
from __future__ import annotations

import math
import time

import numpy as np
import torch

from .agent import reset_rows
from .buffers import FifoBuffer
from .learner import seed_int
from .nets import clip_grad_norm_per_group_
from .ppo import approx_kl, gae, masked_mean, policy_loss, value_loss
from .rollout import STATE_KEYS, branched_rollout

__all__ = ["run_iteration", "collect", "fit_model", "branch", "ppo_update"]


def run_iteration(lr) -> tuple[dict, list[dict]]:
    """Algorithm 1 steps I-IV on the learner ``lr``; returns the episode row and the per-agent rows."""
    rows, stats = collect(lr)                                   # I: real interaction
    episode = lr.episode_index()
    ep = {"episode": episode, "iteration": lr.iteration,
          "env_steps": (lr.iteration + 1) * lr.steps * lr.core.batch, **stats}
    lr.DE.push(rows, lr.iteration)
    if lr.model is not None:
        ep.update(fit_model(lr, rows))                          # II: local models
    n_model = 0
    if lr.cfg.branched_rollouts and lr.iteration * lr.episodes_per_iteration >= lr.cfg.rollout.warmup_episodes:
        n_model = branch(lr, rows["x"].shape[1])                # III: branched rollouts
    ep["model_rows"] = n_model
    upd = ppo_update(lr)                                        # IV: PPO on mixed minibatches
    ep["model_rows_used"] = upd.pop("model_rows_used")
    with torch.no_grad():  # statistics for the next collection (the update used the collection's)
        lr.ac.obs_rms.update(rows["x"])
        if lr.cfg.net.reward_stats == "after-update":
            lr.ac.rew_rms.update(rows["r"].unsqueeze(-1))
    reward = (rows["r"].sum(1) / lr.core.batch).tolist()
    agents = [{"episode": episode, "agent": u, "reward": reward[u],
               **{k: v[u] for k, v in upd.items()}} for u in range(lr.U)]
    lr.iteration += 1
    forget_unneeded(lr)
    return ep, agents


def forget_unneeded(lr) -> None:
    """Drop buffered rows no later iteration reads: D^M rows (and, for model-free methods, D^E rows)
    older than the next PPO update's window (``PPOConfig.recent_iterations``)."""
    lo = lr.iteration - lr.cfg.ppo.recent_iterations + 1
    lr.DM.keep_from(lo)
    if lr.model is None:
        lr.DE.keep_from(lo)


# -- step I: real interaction --------------------------------------------------------------------------------

@torch.no_grad()
def collect(lr) -> tuple[dict, dict]:
    """Run ``lr.steps`` environment steps; return real rows ``[U, B*steps, ...]`` and episode stats."""
    core, U, B, S = lr.core, lr.U, lr.core.batch, lr.steps
    if lr._obs is None or lr.fresh_reset:
        lr._obs = core.reset(seed=seed_int(lr.seed, 1000 + lr.iteration))
        lr._st = lr.ac.initial_state(B)
        lr._slot = torch.zeros(U, B)
        lr._ret = np.zeros(B)
    obs, st, slot = lr._obs, lr._st, lr._slot
    rows = []
    terms, boots = [], []  # per step: termination flag [U, B] and V(final_obs) at truncations [U, B]
    info_sums: dict[str, float] = {}
    completed = []
    for step in range(S):
        x = lr.make_x(obs)
        out = lr.ac(x, st, generator=lr.gens["act"])
        t_env = time.perf_counter()
        nobs, r, done, info = core.step(lr.env_action(out["action"]))
        lr.env_seconds += time.perf_counter() - t_env
        done_t = torch.as_tensor(np.asarray(done, bool))
        x_next = lr.make_x(nobs)
        next_valid = torch.ones(U, B)
        if done_t.any():
            if lr.cfg.actor_input == "global":
                fs = info.get("final_state")
                if fs is not None:
                    x_next[:, done_t] = lr.make_x(None, fs)[:, done_t]
                else:
                    next_valid[:, done_t] = 0.0
            else:
                x_next[:, done_t] = lr.make_x(info["final_obs"])[:, done_t]
        term_t, boot_v = _truncation_bootstrap(lr, done_t, info, x_next, next_valid, out["state"])
        terms.append(term_t)
        boots.append(boot_v)
        row = {"x": x, "a": out["action"], "logp": out["logp"], "value": out["value"],
               "r": torch.as_tensor(np.asarray(r, np.float32)).T.contiguous(),
               "done": done_t.to(torch.float32).expand(U, B).contiguous(),
               "x_next": x_next, "next_valid": next_valid, "slot": slot.clone(),
               "t": torch.full((U, B), float(step)),  # step within this iteration: sequence chunks
               **{k: st[k] for k in STATE_KEYS if k in st}}
        if "gate" in out:
            row["g"] = out["gate"]
        rows.append(row)
        _accumulate(lr, info, info_sums, np.asarray(done, bool))
        lr._ret += np.asarray(r, np.float64).sum(1)
        for b in np.flatnonzero(np.asarray(done)):
            completed.append(lr._ret[b])
            lr.completed_returns.append(float(lr._ret[b]))
            lr._ret[b] = 0.0
        st = reset_rows(out["state"], done_t)
        slot = (slot + 1) * (~done_t).to(torch.float32)
        obs = nobs
    lr._obs, lr._st, lr._slot = obs, st, slot
    seq = {k: torch.stack([rw[k] for rw in rows], dim=2) for k in rows[0]}  # [U, B, S, ...]
    last_v = lr.ac.value_only(lr.make_x(obs), st)
    if lr.cfg.net.reward_stats == "before-targets":  # this iteration's rewards count from iteration 0 on
        lr.ac.rew_rms.update(seq["r"].reshape(U, B * S, 1))
    rew = seq["r"] / lr.reward_scale().view(U, 1, 1)
    next_v = torch.cat((seq["value"][..., 1:], last_v.unsqueeze(-1)), dim=-1)
    term = torch.stack(terms, dim=2)
    trunc = (seq["done"] > 0) & (term == 0)
    if bool(trunc.any()):  # V(final_obs) replaces the next episode's first value
        next_v = torch.where(trunc, torch.stack(boots, dim=2), next_v)
    adv, ret = gae(rew, seq["value"], next_v, seq["done"], lr.cfg.ppo.gamma, lr.cfg.ppo.gae_lambda,
                   terminated=term)
    seq.update(adv=adv, ret=ret)
    flat = {k: v.reshape(U, B * S, *v.shape[3:]) for k, v in seq.items()}
    stats = {"return": float(np.mean(completed)) if completed else float("nan"),
             "episodes_completed": len(completed),
             **{k: (float(np.mean(v)) if isinstance(v, list) else v) for k, v in info_sums.items()}}
    if "throughput_bits" in info_sums and "energy_total_j" in info_sums and info_sums["energy_total_j"] > 0:
        stats["ee_bits_per_j"] = info_sums["throughput_bits"] / info_sums["energy_total_j"]
    return flat, stats


def _truncation_bootstrap(lr, done_t: torch.Tensor, info: dict, x_next: torch.Tensor,
                          next_valid: torch.Tensor, state: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """Termination flags ``[U, B]`` of one step and ``V(final_obs)`` ``[U, B]`` where it bootstraps.

    A copy that is done but not ``info["terminated"]`` was truncated (time limit); with
    ``PPOConfig.bootstrap_truncation`` its TD residual bootstraps the critic at its last
    observation, from the recurrent ``state`` after this step (before the episode-start reset).
    Without a final observation (``next_valid = 0``, CPPO on an env without ``final_state``) or
    without ``info["terminated"]`` a done copy counts as terminated.
    """
    U, B = lr.U, done_t.shape[0]
    term = done_t.clone()
    boot = torch.zeros(U, B)
    if lr.cfg.ppo.bootstrap_truncation and bool(done_t.any()) and "terminated" in info:
        trunc = done_t & ~torch.as_tensor(np.asarray(info["terminated"], bool)) & (next_valid[0] > 0)
        if bool(trunc.any()):
            term = done_t & ~trunc
            boot[:, trunc] = lr.ac.value_only(x_next, state)[:, trunc]
    return term.to(torch.float32).expand(U, B).contiguous(), boot


def _additive(key: str) -> bool:
    """Per-slot quantities that add up over an episode (bits, joules, constraint violations)."""
    return "bits" in key or key.endswith("_j") or key.startswith("violation")


def _accumulate(lr, info: dict, sums: dict, done: np.ndarray) -> None:
    """Episode sums of additive ``[B, U]``/``[B]`` metrics, slot means of the others, and the
    ``episode_*`` values the environment reports when an episode ends."""
    B, U = lr.core.batch, lr.U
    for k, v in info.items():
        if k in ("final_obs", "final_state", "terminated", "ee", "slot"):
            continue
        a = np.asarray(v)
        if a.dtype.kind not in "fiub" or a.shape not in ((B,), (B, U)):
            continue
        if k.startswith("episode_"):
            if done.any():
                e = a[done].reshape(int(done.sum()), -1).sum(1)
                sums.setdefault(k, []).extend(e.tolist())
        elif _additive(k):
            sums[k] = sums.get(k, 0.0) + float(a.sum()) / B
        else:
            sums[k + "_mean"] = sums.get(k + "_mean", 0.0) + float(a.mean()) / lr.steps


# -- step II: model learning -----------------------------------------------------------------------------------

def _joint_model(lr) -> bool:
    """CPPO's centralised model: one tuple (global state, joint action, all rewards) per environment step."""
    return lr.model.G == 1 and lr.U > 1


def _model_io(lr, rows: dict):
    """``(x, a, x', r, mask)`` of the model regression: per agent, or one joint tuple for CPPO's model.

    A joint tuple reads agent 0's state and every agent's action and reward from the same row index, so
    the rows must be one environment step for all agents (``FifoBuffer.sample(shared=True)``).
    """
    cent = _joint_model(lr)
    a_feat = lr.ac.joint_action(rows["a"])[:1] if cent else lr.ac.action_features(rows["a"])
    x, xn, r = rows["x"], rows["x_next"], rows["r"].unsqueeze(-1)
    m = rows["next_valid"]
    if cent:
        x, xn, m = x[:1], xn[:1], m[:1]
        r = rows["r"].T.unsqueeze(0)  # [1, n, U]
    return x, a_feat, xn, r, m


def fit_model(lr, new_rows: dict) -> dict:
    """Validation error on the new rows (unseen), statistics update, then the minibatch fits.

    ``ModelConfig.steps`` counts gradient steps per collected episode: an iteration of ``B`` whole episodes
    (``Profile.num_envs``) takes ``B * steps``, so the fitting budget per episode does not depend on how
    many episodes are stepped together (paper/errata/learner-parallel-episodes.toml).
    """
    cfg = lr.cfg.model
    with torch.no_grad():
        val = lr.model.loss(*_model_io(lr, new_rows))[1].mean().item() if lr.model.in_rms.count > 0 \
            else float("nan")
        x, a, xn, r, m = _model_io(lr, new_rows)
        keep = m[0] > 0
        lr.model.update_stats(x[:, keep], a[:, keep], xn[:, keep], r[:, keep])
    losses = []
    for _ in range(cfg.steps * lr.episodes_per_iteration):
        batch = lr.DE.sample(cfg.batch, lr.gens["model"], ["x", "a", "x_next", "r", "next_valid"],
                             shared=_joint_model(lr))
        total, _, _ = lr.model.loss(*_model_io(lr, batch))
        lr.model_opt.zero_grad(set_to_none=True)
        total.sum().backward()  # per-agent losses summed; groups are disjoint
        lr.model_opt.step()
        losses.append(total.detach().mean().item())
    return {"model_loss": float(np.mean(losses)) if losses else float("nan"), "model_val_error": val}


# -- step III: branched rollouts -------------------------------------------------------------------------------

def branch(lr, n_real: int) -> int:
    """Push branched rollouts into D^M; return the number of model rows per agent."""
    rc = lr.cfg.rollout
    want = n_real * rc.model_fraction / (1.0 - rc.model_fraction)
    n_anchor = max(1, math.ceil(want / (rc.branches * rc.T)))
    if rc.anchor_iterations is None:
        idx = torch.randint(0, len(lr.DE), (n_anchor,), generator=lr.gens["rollout"])
    else:  # only recent rows: their LSTM states come from recent actors
        pos = lr.DE.positions(lr.iteration - rc.anchor_iterations + 1)
        idx = pos[torch.randint(0, len(pos), (n_anchor,), generator=lr.gens["rollout"])]
    anchors = lr.DE.gather(idx, ["x", "slot"] + [k for k in STATE_KEYS if k in lr.DE.data])
    rows = branched_rollout(lr.ac, lr.model, anchors, T=rc.T, branches=rc.branches,
                            gamma=lr.cfg.ppo.gamma, lam=lr.cfg.ppo.gae_lambda,
                            generator=lr.gens["rollout"], horizon=lr.core.horizon,
                            bootstrap_branch_end=rc.bootstrap_branch_end, reward_scale=lr.reward_scale())
    keep = ["x", "a", "logp", "value", "adv", "ret", "t"] + [k for k in STATE_KEYS if k in rows] + \
           (["g"] if "g" in rows else [])
    lr.DM.push({k: rows[k] for k in keep}, lr.iteration)
    return rows["x"].shape[1]


# -- step IV: PPO ----------------------------------------------------------------------------------------------

def _rows(buf: FifoBuffer, pos: torch.Tensor, idx: torch.Tensor, keys) -> dict:
    return buf.gather(pos[idx], keys)


def _step_minibatches(lr, real_pos, model_pos, mb_real: int, mb_model: int, n_mb: int, keys):
    """One-step reading (``chunk_len = 1``): shuffled rows, one LSTM step from each row's stored state.

    Yields ``(rows, forward output, None)`` per optimiser step; each agent draws its own rows.
    """
    U, g = lr.U, lr.gens["ppo"]
    nr, nm = len(real_pos), len(model_pos)
    for _ in range(lr.cfg.ppo.epochs):
        perm_r = torch.argsort(torch.rand(U, nr, generator=g), dim=1)
        perm_m = torch.argsort(torch.rand(U, nm, generator=g), dim=1) if mb_model else None
        for j in range(n_mb):
            ir = perm_r[:, (j * mb_real + torch.arange(mb_real)) % nr]
            b = _rows(lr.DE, real_pos, ir, keys)
            if mb_model:
                im = perm_m[:, (j * mb_model + torch.arange(mb_model)) % nm]
                bm = _rows(lr.DM, model_pos, im, keys)
                b = {k: torch.cat((b[k], bm[k]), dim=1) for k in keys}
            st = {k: b[k] for k in STATE_KEYS if k in b}
            yield b, lr.ac(b["x"], st, action=b["a"], gate=b.get("g")), None


def _chunk_rows(buf: FifoBuffer, idx: torch.Tensor, mask: torch.Tensor, sel: torch.Tensor, keys, resets: bool):
    """Rows ``[U, k, L, ...]`` of the chunks ``sel`` ``[U, k]`` (per agent), their mask and reset flags."""
    U, k = sel.shape
    L = idx.shape[1]
    b = buf.gather(idx[sel].reshape(U, k * L), list(keys) + (["done"] if resets else []))
    b = {f: v.reshape(U, k, L, *v.shape[2:]) for f, v in b.items()}
    reset = torch.zeros(U, k, L, dtype=torch.bool)
    if resets:  # an episode began at step l: the previous row was done
        reset[..., 1:] = b.pop("done")[..., :-1] > 0
    return b, mask[sel], reset


def _chunk_minibatches(lr, lo: int, mb_real: int, mb_model: int, n_mb: int, keys):
    """Truncated BPTT (``chunk_len = L > 1``): minibatches of chunks of ``L`` consecutive steps.

    Real chunks come from the collected trajectories, model chunks from the branches; each agent draws
    ``max(1, mb // L)`` chunks of each kind. Yields ``(rows [U, n], forward output, mask [U, n])``.
    """
    U, g, L = lr.U, lr.gens["ppo"], lr.cfg.ppo.chunk_len
    real = lr.DE.chunks(lo, L)
    model = lr.DM.chunks(lo, L) if mb_model else None
    # chunks per minibatch: about mb rows of each kind (chunks can be shorter than L: episode or branch ends)
    per = lambda c, mb: max(1, round(mb * len(c[1]) / max(float(c[1].sum()), 1.0)))  # noqa: E731
    kr, km = per(real, mb_real), (per(model, mb_model) if mb_model else 0)
    for _ in range(lr.cfg.ppo.epochs):
        perm_r = torch.argsort(torch.rand(U, len(real[0]), generator=g), dim=1)
        perm_m = torch.argsort(torch.rand(U, len(model[0]), generator=g), dim=1) if mb_model else None
        for j in range(n_mb):
            parts = [_chunk_rows(lr.DE, *real, perm_r[:, (j * kr + torch.arange(kr)) % len(real[0])], keys, True)]
            if mb_model:
                parts.append(_chunk_rows(lr.DM, *model, perm_m[:, (j * km + torch.arange(km)) % len(model[0])],
                                         keys, False))
            b = {f: torch.cat([q[0][f] for q in parts], dim=1) for f in keys}
            mask = torch.cat([q[1] for q in parts], dim=1)
            reset = torch.cat([q[2] for q in parts], dim=1)
            out = lr.ac.evaluate_sequence(b["x"], {k: b[k] for k in STATE_KEYS if k in b}, b["a"], reset,
                                          gate=b.get("g"))
            flat = lambda v: v.reshape(U, v.shape[1] * v.shape[2], *v.shape[3:])  # noqa: E731
            yield {f: flat(v) for f, v in b.items()}, {f: flat(v) for f, v in out.items()}, flat(mask)


def _normalise(adv: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Advantages standardised per agent over the minibatch (its real rows, where a mask is given)."""
    if mask is None:
        return (adv - adv.mean(1, keepdim=True)) / (adv.std(1, keepdim=True) + 1e-8)
    n = mask.sum(1, keepdim=True)
    mean = (adv * mask).sum(1, keepdim=True) / n
    std = torch.sqrt(((adv - mean) ** 2 * mask).sum(1, keepdim=True) / (n - 1).clamp(min=1.0))
    return (adv - mean) / (std + 1e-8)


def ppo_update(lr) -> dict:
    """PPO epochs over the freshest real rows mixed with the freshest model rows.

    Minibatches are shuffled single rows (``PPOConfig.chunk_len = 1``, or an MLP trunk) or chunks of
    consecutive steps trained by truncated BPTT (``chunk_len > 1``, LSTM trunks).
    """
    p, U = lr.cfg.ppo, lr.U
    lo = lr.iteration - p.recent_iterations + 1
    real_pos = lr.DE.positions(lo)
    model_pos = lr.DM.positions(lo) if len(lr.DM) else torch.zeros(0, dtype=torch.int64)
    use_model = lr.cfg.branched_rollouts and len(model_pos) > 0
    mb_real = p.minibatch - round(p.minibatch * lr.cfg.rollout.model_fraction) if use_model else p.minibatch
    mb_model = p.minibatch - mb_real if use_model else 0
    keys = ["x", "a", "logp", "value", "adv", "ret"] + [k for k in STATE_KEYS if k in lr.DE.data] + \
           (["g"] if "g" in lr.DE.data else [])
    if p.anneal_lr:
        for grp in lr.opt.param_groups:
            grp["lr"] = p.lr * (1.0 - lr.iteration / max(lr.total, 1))
    nr, nm = len(real_pos), len(model_pos)
    if nr == 0:
        raise RuntimeError(f"no real rows from iteration >= {lo} in D^E: push this iteration's data first")
    # optimiser steps per epoch: the same for a method and its -mb twin ("equal-steps"), or one pass
    # over the fresh real rows, which takes 1 / (1 - f) times more steps when minibatches are mixed
    n_mb = math.ceil(nr / (p.minibatch if p.mixed_minibatches == "equal-steps" else mb_real))
    if p.chunk_len > 1 and lr.cfg.net.trunk == "lstm":
        batches = _chunk_minibatches(lr, lo, mb_real, mb_model, n_mb, keys)
    else:
        batches = _step_minibatches(lr, real_pos, model_pos, mb_real, mb_model, n_mb, keys)
    groups = ([lr.ac.agent_parameters("actor"), lr.ac.agent_parameters("critic")] if p.clip_groups == "network"
              else [lr.ac.agent_parameters()])
    shared_params = lr.ac.shared_parameters()
    acc = {k: torch.zeros(U) for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac", "grad_norm")}
    count = 0
    for b, out, mask in batches:
        adv = _normalise(b["adv"], mask) if p.norm_adv else b["adv"]
        pl, clipfrac = policy_loss(out["logp"], b["logp"], adv, p.clip, mask)
        vl = value_loss(out["value"], b["ret"], b["value"], p.clip if p.clip_vloss else None,
                        p.value_loss_scale, mask)
        ent = masked_mean(out["entropy"], mask)
        loss = (pl - p.ent_coef * ent + p.vf_coef * vl).sum()  # per-agent losses summed
        lr.opt.zero_grad(set_to_none=True)
        loss.backward()
        # per-agent norms before clipping; grad_norm records their joint norm whatever the groups
        norms = [clip_grad_norm_per_group_(g, p.max_grad_norm) for g in groups if g]
        gn = norms[0] if len(norms) == 1 else torch.stack(norms).square().sum(0).sqrt()
        if shared_params:
            torch.nn.utils.clip_grad_norm_(shared_params, p.max_grad_norm)
        lr.opt.step()
        with torch.no_grad():
            for k, v in (("policy_loss", pl), ("value_loss", vl), ("entropy", ent),
                         ("approx_kl", approx_kl(out["logp"], b["logp"], mask)), ("clipfrac", clipfrac),
                         ("grad_norm", gn)):
                acc[k] += v.detach()
        count += 1
    res = {k: (v / max(count, 1)).tolist() for k, v in acc.items()}
    res["total_loss"] = [a + b for a, b in zip(res["policy_loss"], res["value_loss"])]
    res["model_rows_used"] = nm if use_model else 0
    return res
