"""CleanRL-parity check of the PPO core on CartPole-v1.

Reference: CleanRL ``ppo.py`` reaches an episodic return of 490.04 +- 6.12 on CartPole-v1 after 500k
steps (vwxyzjn/cleanrl, ``docs/rl-algorithms/ppo.md``, "Experiment results"; an older version of the
same table gives 488.75 +- 18.40).

The check trains the ``dppo`` learner (the core the paper methods use) with every setting of CleanRL
``ppo.py`` switched in through its configuration, nothing re-implemented: 4 envs x 128 steps, 500k
steps, Adam (eps 1e-5) at lr 2.5e-4 linearly annealed to 0, 4 epochs x 4 minibatches over the fresh
batch only, clip 0.2, entropy 0.01, value coefficient 0.5 on ``0.5 max((V - R)^2, (V_clip - R)^2)``,
global gradient-norm clip 0.5, GAE 0.95, gamma 0.99, advantages normalised per minibatch, separate
actor and critic of two 64-unit tanh layers with orthogonal init (sqrt 2, 0.01 policy head, 1 value
head), no observation or reward normalisation, truncation at 500 steps treated as termination (CleanRL
does not bootstrap through ``truncated``; ``PPOConfig.bootstrap_truncation = False``). ``tests/test_learners_slow.py`` checks that one update of the
core equals a literal CleanRL update on the same data.
"""
from __future__ import annotations

import time

import numpy as np
import torch

from .config import apply_overrides
from .methods import get_method
from .learner import Learner
from .vec import GymVecCore

__all__ = ["CLEANRL_PPO", "CLEANRL_MINIBATCHES", "cleanrl_config", "cleanrl_cartpole"]

#: CleanRL ``ppo.py`` defaults as overrides of the learner configuration (minibatch size excluded:
#: CleanRL fixes the number of minibatches, see ``cleanrl_config``).
CLEANRL_PPO = {
    "ppo__lr": 2.5e-4, "ppo__anneal_lr": True, "ppo__adam_eps": 1e-5, "ppo__epochs": 4, "ppo__clip": 0.2,
    "ppo__ent_coef": 0.01, "ppo__vf_coef": 0.5, "ppo__value_loss_scale": 0.5, "ppo__clip_vloss": True,
    "ppo__max_grad_norm": 0.5, "ppo__clip_groups": "agent",  # one clip over actor and critic
    "ppo__gae_lambda": 0.95, "ppo__gamma": 0.99, "ppo__norm_adv": True,
    "ppo__recent_iterations": 1, "ppo__bootstrap_truncation": False,  # CleanRL ignores `truncated`
    "net__trunk": "mlp", "net__hidden": 64, "net__obs_norm": False, "net__reward_norm": False,
}

#: CleanRL ``--num-minibatches``.
CLEANRL_MINIBATCHES = 4


def cleanrl_config(num_envs: int = 4, steps: int = 128):
    """The ``dppo`` method configuration with CleanRL ``ppo.py``'s settings.

    Parameters
    ----------
    num_envs, steps : int
        Environment copies and steps per copy per iteration; the minibatch holds
        ``num_envs * steps // CLEANRL_MINIBATCHES`` transitions, as in CleanRL.
    """
    batch = num_envs * steps
    if batch % CLEANRL_MINIBATCHES:
        raise ValueError(f"num_envs * steps = {batch} must be a multiple of {CLEANRL_MINIBATCHES} "
                         "(CleanRL's number of minibatches)")
    return apply_overrides(get_method("dppo"), {**CLEANRL_PPO, "ppo__minibatch": batch // CLEANRL_MINIBATCHES})


def cleanrl_cartpole(seed: int = 1, total_steps: int = 500_000, num_envs: int = 4, steps: int = 128,
                     last: int = 20) -> dict:
    """Train CartPole-v1 with CleanRL's settings; report the mean return of the last ``last`` episodes.

    Parameters
    ----------
    seed : int
        Run seed (networks, sampling, minibatch order and environment resets derive from it).
    total_steps : int
        Environment steps (CleanRL ``--total-timesteps``); ``total_steps // (num_envs * steps)``
        iterations are run.
    num_envs, steps : int
        CleanRL ``--num-envs``, ``--num-steps``.
    last : int
        Number of final training episodes averaged.

    Returns
    -------
    dict
        ``mean_last``, ``std_last``, ``episodes``, ``env_steps``, ``seconds`` and the return history.
    """
    import gymnasium as gym

    cfg = cleanrl_config(num_envs, steps)
    core = GymVecCore(lambda: gym.make("CartPole-v1"), num_envs)
    iters = total_steps // (num_envs * steps)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    try:
        lr = Learner(cfg, core, seed=seed, steps=steps, total_iterations=iters)
        for _ in range(iters):
            lr.run_iteration()
    finally:
        torch.set_num_threads(threads)
    r = np.asarray(lr.completed_returns)
    return {"mean_last": float(r[-last:].mean()), "std_last": float(r[-last:].std()), "episodes": int(r.size),
            "env_steps": iters * num_envs * steps, "seconds": time.perf_counter() - t0, "returns": r.tolist()}


if __name__ == "__main__":  # pragma: no cover
    import json
    import sys

    res = cleanrl_cartpole(seed=int(sys.argv[1]) if len(sys.argv) > 1 else 1)
    res.pop("returns")
    print(json.dumps(res, indent=2))
