"""The PPO core against CleanRL ``ppo.py`` on CartPole-v1.

* ``test_core_update_equals_cleanrl_update`` (fast): with CleanRL's settings switched in, the core's
  GAE targets and its parameter updates equal a literal, independently written CleanRL update on the
  same data and minibatch order.
* ``test_cleanrl_parity_cartpole`` (``pytest -m slow``, deselected by default; about 3 x 1.5-7 min on
  one core): full 500k-step runs reach CleanRL's published level (490.04 +- 6.12, CleanRL docs
  ``rl-algorithms/ppo.md``).
"""
from __future__ import annotations

import numpy as np
import pytest
import torch
from pettingzoo.utils.env import ParallelEnv
from torch import nn

from reprolib.learners import algorithm
from reprolib.learners.parity import CLEANRL_MINIBATCHES, cleanrl_cartpole, cleanrl_config
from reprolib.learners.train import Learner
from reprolib.learners.vec import GymVecCore


def _as_sequential(trunk, head) -> nn.Sequential:
    """A plain ``nn.Sequential`` tanh MLP holding a copy of one stacked (G = 1) network's weights."""
    layers = []
    for src in (trunk.l1, trunk.l2, head):
        lin = nn.Linear(src.in_features, src.out_features)
        with torch.no_grad():
            lin.weight.copy_(src.weight[0].T)
            lin.bias.copy_(src.bias[0, 0])
        layers += [lin, nn.Tanh()]
    return nn.Sequential(*layers[:-1])


def _cleanrl_gae(r, v, done, v_last, gamma, lam):
    """CleanRL's loop, time-major ``[S, B]``; ``done[t]`` ends the episode at step t (terminated or
    truncated: CleanRL does not bootstrap through a truncation)."""
    S = r.shape[0]
    adv = torch.zeros_like(r)
    last = torch.zeros_like(r[0])
    for t in reversed(range(S)):
        nxt = v_last if t == S - 1 else v[t + 1]
        live = 1.0 - done[t]
        last = r[t] + gamma * nxt * live - v[t] + gamma * lam * live * last
        adv[t] = last
    return adv, adv + v


def test_core_update_equals_cleanrl_update():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the training loop: fixed reduction order
    try:
        _check_core_update_equals_cleanrl_update()
    finally:
        torch.set_num_threads(threads)


def _check_core_update_equals_cleanrl_update():
    import gymnasium as gym

    B, S, iters, total = 4, 32, 3, 10
    # 12-step episodes: many truncations, so the done/bootstrap rule is exercised
    core = GymVecCore(lambda: gym.make("CartPole-v1", max_episode_steps=12), B)
    cfg = cleanrl_config(B, S)
    lr = Learner(cfg, core, seed=5, steps=S, total_iterations=total)
    actor, critic = _as_sequential(lr.ac.actor, lr.ac.mu), _as_sequential(lr.ac.critic, lr.ac.v)
    params = list(actor.parameters()) + list(critic.parameters())
    opt = torch.optim.Adam(params, lr=2.5e-4, eps=1e-5)
    n, mb = B * S, B * S // CLEANRL_MINIBATCHES
    saw_truncation = False
    collected = []
    collect = algorithm.collect
    for it in range(iters):
        order = lr.gens["ppo"].get_state()
        with pytest.MonkeyPatch.context() as m:  # keep the rows run_iteration sees
            m.setattr(algorithm, "collect", lambda lr_: collected.append(collect(lr_)) or collected[-1])
            algorithm.run_iteration(lr)  # the whole iteration (collect, push, update, running statistics)
        rows = collected[-1][0]
        tm = lambda t: t[0].reshape(B, S, *t.shape[2:]).transpose(0, 1)  # noqa: E731  [U, B*S] -> [S, B]
        obs, r, done = tm(rows["x"]), tm(rows["r"]), tm(rows["done"])
        saw_truncation |= bool(((rows["done"] > 0) & (rows["slot"] == 11)).any())  # cut at 12 steps
        with torch.no_grad():
            v = critic(obs).squeeze(-1)
            v_last = critic(torch.as_tensor(lr._obs[:, 0])).squeeze(-1)
        torch.testing.assert_close(v, tm(rows["value"]), atol=1e-5, rtol=0)
        adv, ret = _cleanrl_gae(r, v, done, v_last, 0.99, 0.95)  # CleanRL gamma, lambda
        torch.testing.assert_close(adv.transpose(0, 1).reshape(-1), rows["adv"][0], atol=1e-4, rtol=0)
        b_x, b_a, b_lp, b_v = rows["x"][0], rows["a"][0], rows["logp"][0], rows["value"][0]
        b_adv, b_ret = adv.transpose(0, 1).reshape(-1), ret.transpose(0, 1).reshape(-1)
        opt.param_groups[0]["lr"] = 2.5e-4 * (1.0 - it / total)
        g = torch.Generator()
        g.set_state(order)  # the same minibatch order as the core
        for _ in range(4):  # CleanRL update epochs
            perm = torch.argsort(torch.rand(1, n, generator=g), dim=1)[0]
            for j in range(CLEANRL_MINIBATCHES):
                i = perm[j * mb:(j + 1) * mb]
                dist = torch.distributions.Categorical(logits=actor(b_x[i]))
                ratio = torch.exp(dist.log_prob(b_a[i]) - b_lp[i])
                a = (b_adv[i] - b_adv[i].mean()) / (b_adv[i].std() + 1e-8)
                pg = torch.max(-a * ratio, -a * torch.clamp(ratio, 0.8, 1.2)).mean()
                new_v = critic(b_x[i]).view(-1)
                v_clip = b_v[i] + torch.clamp(new_v - b_v[i], -0.2, 0.2)
                v_loss = 0.5 * torch.max((new_v - b_ret[i]) ** 2, (v_clip - b_ret[i]) ** 2).mean()
                loss = pg - 0.01 * dist.entropy().mean() + 0.5 * v_loss
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(params, 0.5)
                opt.step()
        assert lr.opt.param_groups[0]["lr"] == pytest.approx(2.5e-4 * (1.0 - it / total))
        for mine, ref in ((_as_sequential(lr.ac.actor, lr.ac.mu), actor), (_as_sequential(lr.ac.critic, lr.ac.v), critic)):
            for a_, b_ in zip(mine.parameters(), ref.parameters()):
                torch.testing.assert_close(a_, b_, atol=1e-6, rtol=1e-5)
    assert saw_truncation


@pytest.mark.slow
def test_cleanrl_parity_cartpole():
    # CleanRL ppo.py: 490.04 +- 6.12 over seeds at 500k steps. A run that has learned CartPole but
    # is not yet stable sits around 300-450, so a 3-seed mean >= 450 of the last-20-episode returns
    # fails when even one seed falls clearly short of CleanRL's level.
    means = [cleanrl_cartpole(seed=s)["mean_last"] for s in (1, 2, 3)]
    assert np.mean(means) >= 450.0, means


class _OneAgentParallel(ParallelEnv):
    """A Gymnasium env as a one-agent PettingZoo ``ParallelEnv`` (the adapter path of ``reprolib.train``)."""

    metadata = {"name": "gym_as_parallel"}

    def __init__(self, env_id: str):
        import gymnasium as gym

        self.env = gym.make(env_id)
        self.possible_agents, self.agents = ["agent_0"], []

    def observation_space(self, agent):
        return self.env.observation_space

    def action_space(self, agent):
        return self.env.action_space

    def reset(self, seed=None, options=None):
        obs, info = self.env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return {"agent_0": obs}, {"agent_0": info}

    def step(self, actions):
        obs, r, term, trunc, info = self.env.step(int(actions["agent_0"]))
        if term or trunc:
            self.agents = []
        return {"agent_0": obs}, {"agent_0": float(r)}, {"agent_0": term}, {"agent_0": trunc}, {"agent_0": info}

    def close(self):
        self.env.close()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.xfail(strict=True, reason=(
    "measured: peak 500, last 20 iterations 433.2 (0.866 of the peak; above the 400 floor): oscillation at the "
    "constant learning rate that Section V prescribes, documented in paper/investigations/cartpole-stability.md; "
    "strict, so a change that makes it pass shows up and the document gets updated"))), 2])
def test_cartpole_with_package_defaults_keeps_its_peak(seed):
    # issue 16: with the package defaults (dppo, LSTM trunk, no lr annealing) CartPole-v1 peaked near
    # 150k steps and declined to 105-187 by 500k. 4 copies x 128 steps, 976 iterations (500k steps);
    # per-iteration mean episode return: the last 20 iterations must hold >= 90% of the best
    # 20-iteration mean and reach 400. Minutes per seed on a free core.
    # Measured (peak / last 20): clip over actor + critic together ("agent", before 3fada8e) 500/451, 500/228,
    # 379/187; per network ("network", the default since) 500/488.1, 500/433.2 (fails: the last 100 iterations
    # oscillate between 384 and 500 at the constant learning rate), 500/495.1 (16 min per seed, 3 in parallel).
    import pandas as pd

    from reprolib.learners.train import train

    rec = train("dppo", lambda: _OneAgentParallel("CartPole-v1"), profile="quick", seed=seed, episodes=976,
                profile_overrides={"num_envs": 4, "steps": 128, "eval_every": 0, "checkpoint_every": 100_000})
    r = pd.Series(rec.episodes["return"].to_numpy()).ffill()
    peak, last = float(r.rolling(20).mean().max()), float(r.tail(20).mean())
    print(f"cartpole defaults seed {seed}: peak 20-iteration mean {peak:.1f}, last 20 {last:.1f}")
    assert last >= 0.9 * peak and last >= 400.0, (seed, peak, last)
