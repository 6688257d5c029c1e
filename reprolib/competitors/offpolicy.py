"""The training run of the off-policy competitors (``matd3``, ``drl-sca``): episodes, records, checkpoints.

A run has the learners' shape (:func:`reprolib.learners.train.train`): one *iteration* collects
``Profile.num_envs`` whole episodes from the batched core (environment seeds ``seed_int(seed, 1000 + i)``,
as the PPO learners), ``ceil(episodes / num_envs)`` iterations in all, with TD3 updates interleaved with
the environment steps (``TD3Config.updates_per_step`` per vectorised step once ``learning_starts``
transitions are stored). The critics read the core's global state (``global_state()``, the input of the
learners' centralised critics). The records are the learners':

* ``episodes.csv`` - one row per iteration: ``episode`` (index of its last episode), ``iteration``,
  ``env_steps``, ``return`` (mean over its episodes of the sum over UAVs and slots of the env reward, as
  the PPO learners), the episode sums of every per-slot metric of the environment (the learners' own
  accumulator), ``ee_bits_per_j``, and the critic/actor update counts;
* ``agents.csv`` - one row per (iteration, UAV): its reward, ``policy_loss`` (actor loss ``-Q``),
  ``value_loss`` (critic loss) and ``total_loss`` (their sum, as the learners'), means over the
  iteration's updates (NaN before the first update);
* ``slots.csv`` - the deterministic evaluation episodes (every ``eval_every`` episodes and after the
  last), through the learners' own evaluation (:meth:`reprolib.learners.learner.Learner.evaluate`);
* ``references.csv`` - their returns next to the random and straight-line references.

``checkpoint.pt`` (networks, optimisers, random streams, replay, records) is written every
``checkpoint_every`` episodes; re-running with the same arguments resumes, and gives the same records.
"""
from __future__ import annotations

import json
import math
import pathlib
import pickle
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pandas as pd
import torch

from ..learners.algorithm import _accumulate
from ..learners.learner import Learner, seed_int
from ..learners.train import (EpisodeBar, RunRecord, _resolve_profile, _save_checkpoint, _write_csv, crossed,
                              evaluation_point, make_uav_core, open_run_folder, run_config)
from ..learners.vec import make_core
from ..provenance import atomic_write_bytes
from ..validation import ConfigError
from .td3 import TD3, Replay

__all__ = ["OffPolicyRecord", "train_offpolicy", "evaluate_returns", "evaluation_slots"]


@dataclass
class OffPolicyRecord(RunRecord):
    """A :class:`~reprolib.learners.train.RunRecord` plus the trained agent and its adapter factory."""

    agent: TD3 | None = None
    adapter_factory: object = None


def _build(env_fn, scn, batch: int, seed: int, env_options: dict):
    if env_fn is None:
        return make_uav_core(batch, seed, scn, **dict(env_options))
    return make_core(env_fn, batch)


class _Evaluator:
    """What :meth:`Learner.evaluate` reads of a learner, for a TD3 agent (deterministic actions)."""

    def __init__(self, agent: TD3, adapter, core):
        self.agent, self.adapter, self.core, self.U = agent, adapter, core, core.num_agents
        self.ac = self

    def initial_state(self, batch: int) -> dict:
        return {}

    def __call__(self, x, state, deterministic=True):
        return {"action": self.agent.act(self.adapter.actor_input(*x), explore=False), "state": state}

    def make_x(self, obs, core=None):
        return obs, (core or self.core).global_state()

    def env_action(self, a):
        return self.adapter.env_action(self.core, a)


def train_offpolicy(method_id: str, adapter_factory, cfg, *, env_fn=None, profile: str = "smoke", seed: int = 0,
                    out=None, scenario=None, episodes: int | None = None, method_overrides=None,
                    profile_overrides=None, progress: bool = False) -> RunRecord:
    """Train an off-policy competitor; the learners' arguments and records (see the module docstring).

    ``adapter_factory(core, scn)`` builds the method's adapter (actor inputs, joint critic input, rewards
    of the agents, env actions); ``cfg`` is its resolved configuration (``cfg.td3`` a
    :class:`~reprolib.competitors.td3.TD3Config`; ``cfg.to_dict()`` goes into ``config.json``).
    """
    prof = _resolve_profile(profile, episodes, profile_overrides)
    config, scn = run_config(method_id, prof, seed, env_fn, scenario, dict(method_overrides or {}), cfg.to_dict())
    out_path, ckpt = open_run_folder(out, config, scn)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run(adapter_factory, cfg, env_fn, scn, prof, int(seed), config, out_path, ckpt, progress)
    finally:
        torch.set_num_threads(threads)


def _run(adapter_factory, cfg, env_fn, scn, prof, seed, config, out_path, ckpt, progress):
    core = _build(env_fn, scn, prof.num_envs, seed_int(seed, 10), prof.env_options)
    eval_core = _build(env_fn, scn, 1, seed_int(seed, 11), prof.env_options)
    adapter = adapter_factory(core, scn)
    eval_adapter = adapter_factory(eval_core, scn)
    B, U = core.batch, core.num_agents
    steps = prof.steps or core.horizon or 128
    epi = B if core.horizon is not None and steps == core.horizon else 1
    iterations = math.ceil(prof.episodes / epi)
    tcfg = cfg.td3
    agent = TD3(adapter.agents, adapter.x_dim, adapter.z_dim, adapter.act_dim, tcfg, seed)
    replay = Replay(min(tcfg.buffer_size, iterations * steps * B),
                    {"x": (adapter.agents, adapter.x_dim), "z": (adapter.z_dim,), "a": (adapter.agents, adapter.act_dim),
                     "r": (adapter.agents,), "x2": (adapter.agents, adapter.x_dim), "z2": (adapter.z_dim,), "term": ()},
                    seed_int(seed, 7))
    st = {"iteration": 0, "transitions": 0}
    carry = {}  # open-ended cores (no horizon): episodes run across iterations, as the learners'
    ep_rows, ag_rows, slot_rows, ref_rows, refs = [], [], [], [], None
    timing = {"seconds": 0.0, "iterations": 0}
    if ckpt is not None:
        agent.restore(ckpt["agent"])
        replay.load_state_dict(ckpt["replay"])
        st = dict(ckpt["state"])
        if ckpt.get("carry"):
            carry = dict(ckpt["carry"])
            core = pickle.loads(carry.pop("core"))
            adapter = adapter_factory(core, scn)
        ep_rows, ag_rows, slot_rows, ref_rows = ckpt["episodes"], ckpt["agents"], ckpt["slots"], ckpt["references"]
        timing.update(ckpt.get("timing", {}))
    bar = EpisodeBar(progress, iterations * epi, st["iteration"] * epi, config["method"])

    def checkpoint():
        if out_path is None:
            return
        frames = [pd.DataFrame(r) for r in (ep_rows, ag_rows, slot_rows, ref_rows)]
        for name, df in zip(("episodes", "agents", "slots", "references"), frames):
            _write_csv(df, out_path / f"{name}.csv")
        kept = {"core": pickle.dumps(core), **carry} if carry else None
        _save_checkpoint({"agent": agent.checkpoint(), "replay": replay.state_dict(), "state": dict(st), "carry": kept,
                          "episodes": ep_rows, "agents": ag_rows, "slots": slot_rows, "references": ref_rows,
                          "timing": dict(timing)}, out_path / "checkpoint.pt")
        atomic_write_bytes(out_path / "timing.json", json.dumps(timing, indent=2).encode())

    while st["iteration"] < iterations:
        t0 = time.perf_counter()
        it = st["iteration"]
        ep, agents = _iteration(agent, replay, core, adapter, tcfg, seed, it, steps, st, carry)
        ep = {"episode": (it + 1) * epi - 1, "iteration": it, "env_steps": (it + 1) * steps * B, **ep}
        timing["seconds"] += time.perf_counter() - t0
        timing["iterations"] += 1
        st["iteration"] = it + 1
        ep_rows.append(ep)
        ag_rows.extend({"episode": ep["episode"], **a} for a in agents)
        before, after, last = it * epi, (it + 1) * epi, it + 1 == iterations
        if last or crossed(prof.eval_every, before, after):
            refs = evaluation_point(_Evaluator(agent, eval_adapter, eval_core), eval_core, seed, ep["episode"],
                                    slot_rows, ref_rows, refs)
        bar.update(epi, ep["return"])
        if last or crossed(prof.checkpoint_every, before, after):
            checkpoint()
    bar.close()
    return OffPolicyRecord(episodes=pd.DataFrame(ep_rows), agents=pd.DataFrame(ag_rows),
                           slots=pd.DataFrame(slot_rows), config=config, out=out_path,
                           references=pd.DataFrame(ref_rows), agent=agent, adapter_factory=adapter_factory)


def evaluate_returns(rec: OffPolicyRecord, env_fn, episodes: int, seed: int, scn=None) -> list[float]:
    """Returns of ``episodes`` deterministic episodes of the trained agent of ``rec`` (episode ``i`` seeded
    ``seed + i``) on ``env_fn`` (or the UAV env on ``scn`` with ``env_fn=None``)."""
    core = _build(env_fn, scn, 1, seed, {})
    ev = _Evaluator(rec.agent, rec.adapter_factory(core, scn), core)
    return [float(sum(r["reward"] for r in Learner.evaluate(ev, core, seed=seed + i))) for i in range(episodes)]


def evaluation_slots(rec: OffPolicyRecord, env_seeds, scn=None, env_options=None) -> list[list[dict]]:
    """Per-slot rows (:meth:`Learner.evaluate`) of one deterministic episode of the trained agent of ``rec``
    per environment seed in ``env_seeds``, on the UAV env on ``scn`` with ``env_options``."""
    core = _build(None, scn, 1, 0, dict(env_options or {}))
    ev = _Evaluator(rec.agent, rec.adapter_factory(core, scn), core)
    return [Learner.evaluate(ev, core, seed=s) for s in env_seeds]


def _final_state(core, z_next, final_obs, done, term, info) -> np.ndarray:
    """Global state after the step; for copies that ended, the state before their reset.

    ``info["final_state"]`` where the core gives it; a terminated copy's next state is never read (the
    target does not bootstrap), so it stays as is; a truncated copy of a core whose global state is the
    joint observation (:class:`reprolib.learners.vec.GymVecCore`) takes its final observation.
    """
    if not done.any():
        return z_next
    z2 = np.array(z_next, copy=True)
    if "final_state" in info:
        z2[done] = np.asarray(info["final_state"])[done]
        return z2
    trunc = done & ~term
    if trunc.any():
        if core.state_dim != core.num_agents * core.obs_dim:
            raise ConfigError("env is invalid for the TD3 competitors: a copy was truncated and the core reports "
                              "neither info['final_state'] nor a global state equal to the joint observation")
        z2[trunc] = np.asarray(final_obs, np.float32)[trunc].reshape(int(trunc.sum()), -1)
    return z2


def _iteration(agent: TD3, replay: Replay, core, adapter, tcfg, seed: int, it: int, steps: int, st: dict,
               carry: dict):
    """Collect ``steps`` steps of every copy with interleaved TD3 updates; the episode and agent rows.

    A fixed-horizon core starts fresh episodes (seed ``seed_int(seed, 1000 + it)``); an open-ended one
    continues its episodes from ``carry`` (observations, running returns), updated in place.
    """
    B, U = core.batch, core.num_agents
    if core.horizon is not None or not carry:
        obs, ret = core.reset(seed=seed_int(seed, 1000 + it)), np.zeros(B)
    else:
        obs, ret = carry["obs"], carry["ret"]
    completed, sums = [], {}
    reward_u = np.zeros(U)
    losses = {"critic_loss": [], "actor_loss": []}
    shim = SimpleNamespace(core=core, U=U, steps=steps)
    z = core.global_state()
    for _ in range(steps):
        x = adapter.actor_input(obs, z)                               # [A, B, x_dim]
        if st["transitions"] < tcfg.learning_starts:
            a = agent.random_action((adapter.agents, B, adapter.act_dim))
        else:
            a = agent.act(x, explore=True)
        nobs, r, done, info = core.step(adapter.env_action(core, a))
        done = np.asarray(done, bool)
        nxt = np.array(nobs, copy=True)
        if done.any():
            nxt[done] = np.asarray(info["final_obs"])[done]
        term = np.asarray(info.get("terminated", done), bool)
        z_next = core.global_state()
        z2 = _final_state(core, z_next, nxt, done, term, info)
        r = np.asarray(r, np.float64)
        replay.push({"x": x.transpose(0, 1).numpy(), "z": z, "a": a.transpose(0, 1).numpy(),
                     "r": adapter.rewards(r), "x2": adapter.actor_input(nxt, z2).transpose(0, 1).numpy(),
                     "z2": z2, "term": term.astype(np.float32)})
        _accumulate(shim, info, sums, done)
        reward_u += r.sum(0) / B
        ret += r.sum(1)
        for b in np.flatnonzero(done):
            completed.append(ret[b])
            ret[b] = 0.0
        st["transitions"] += B
        for _ in range(tcfg.updates_per_step if st["transitions"] >= tcfg.learning_starts else 0):
            res = agent.update(replay.sample(tcfg.batch_size))
            for k, v in res.items():
                losses[k].append(v)
        obs, z = nobs, z_next
    if core.horizon is None:
        carry.update(obs=obs, ret=ret)
    stats = {"return": float(np.mean(completed)) if completed else float("nan"), "episodes_completed": len(completed),
             **{k: (float(np.mean(v)) if isinstance(v, list) else v) for k, v in sums.items()}}
    if sums.get("energy_total_j", 0) > 0 and "throughput_bits" in sums:
        stats["ee_bits_per_j"] = sums["throughput_bits"] / sums["energy_total_j"]
    stats.update(critic_updates=len(losses["critic_loss"]), actor_updates=len(losses["actor_loss"]),
                 transitions=st["transitions"])
    per_agent = {k: (torch.stack(v).mean(0).tolist() if v else [float("nan")] * adapter.agents)
                 for k, v in losses.items()}
    rows = []
    for u in range(U):
        i = adapter.agent_of(u)
        pl, vl = per_agent["actor_loss"][i], per_agent["critic_loss"][i]
        rows.append({"agent": u, "reward": float(reward_u[u]), "policy_loss": pl, "value_loss": vl,
                     "total_loss": pl + vl})
    return stats, rows
