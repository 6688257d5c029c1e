"""Integration tests of the learners: registry, env adapters, training records, determinism, resume."""
from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch

from reprolib import profiles
from reprolib.validation import ConfigError

import importlib

train_mod = importlib.import_module("reprolib.learners.train")
from reprolib.learners.agent import ActorCritic, Dims
from reprolib.learners.config import RolloutConfig
from reprolib.learners.methods import METHODS, describe, get_method
from reprolib.learners.ppo import gae
from reprolib.learners.rollout import STATE_KEYS
from reprolib.learners.toy import CueMemoryEnv, SwarmEnv
from reprolib.learners.algorithm import branch, collect
from reprolib.learners.train import Learner, train
from reprolib.learners.vec import GymVecCore, ParallelVecCore, make_core

torch.set_num_threads(1)  # as in training: tiny ops, and multi-threaded LAPACK stalls on a busy 2-core box


def swarm(**kw):
    kw = {"num_agents": 3, "kappa": 2, "horizon": 8, **kw}
    return lambda: SwarmEnv(**kw)


# -- registry -------------------------------------------------------------------------------------------------

def _diff(a, b):
    return {f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)} - {"name", "description"}



def _killed_at(monkeypatch, iteration: int, run) -> None:
    """Run ``run()`` with training killed (KeyboardInterrupt) at the start of ``iteration``, then un-patch."""
    orig = train_mod.run_iteration

    def dying(lr):
        if lr.iteration == iteration:
            raise KeyboardInterrupt("killed")
        return orig(lr)

    with monkeypatch.context() as m:
        m.setattr(train_mod, "run_iteration", dying)
        with pytest.raises(KeyboardInterrupt):
            run()

def test_registry_names_and_descriptions():
    expected = {"cppo", "dppo", "ic3net", "ours-mf", "ic3net-gated", "cppo-mb", "dppo-mb", "ic3net-mb", "ours-mb",
                "no-br", "no-lm", "no-kh"}
    assert set(METHODS) == expected
    for name, m in METHODS.items():
        assert m.name == name and m.description and "\n" not in m.description
    assert len(describe().splitlines()) == len(METHODS)
    with pytest.raises(KeyError, match="valid methods: .*ours-mb"):
        get_method("nope")


def test_methods_differ_only_where_the_paper_says():
    o, omb = METHODS["ours-mf"], METHODS["ours-mb"]
    twin = {"model_based", "branched_rollouts", "rollout"}  # rollout: bootstrap_branch_end only (erratum)
    for s in ("cppo", "dppo", "ic3net"):
        assert _diff(METHODS[s], METHODS[f"{s}-mb"]) == twin
        assert _diff(METHODS[s].rollout, METHODS[f"{s}-mb"].rollout) == {"bootstrap_branch_end"}
    assert _diff(o, omb) == twin
    assert _diff(METHODS["no-br"], omb) == {"branched_rollouts"}
    assert _diff(METHODS["no-lm"], omb) == {"local_behaviours"}
    assert _diff(METHODS["no-kh"], omb) == {"kappa"} and METHODS["no-kh"].kappa == 0
    assert _diff(METHODS["ic3net"], o) == {"local_behaviours"}      # Eq. (i3cnet) vs Eq. (ours)
    assert _diff(METHODS["dppo"], METHODS["ic3net"]) == {"actor_input"}  # s_u vs s_N
    assert _diff(METHODS["no-lm"], METHODS["ic3net-mb"]) == set()    # the two equations coincide


def test_overrides_resolve_and_reject():
    m = get_method("ours-mb", T=3, branches=2, kappa=0, ppo__lr=1e-3)
    assert (m.rollout.T, m.rollout.branches, m.kappa, m.ppo.lr) == (3, 2, 0, 1e-3)
    with pytest.raises(ValueError, match="ambiguous"):
        get_method("ours-mf", hidden=8)
    with pytest.raises(ValueError, match="no such field"):
        get_method("ours-mf", bogus=1)
    with pytest.raises(ValueError, match="PPOConfig.clip"):
        get_method("ours-mf", clip=1.5)


# -- adapters -----------------------------------------------------------------------------------------------

def test_swarm_env_passes_pettingzoo_parallel_api_test():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(SwarmEnv(num_agents=3, kappa=1), num_cycles=20)


def test_parallel_adapter_layout_and_autoreset():
    core = ParallelVecCore(swarm(horizon=3), 2)
    obs = core.reset(seed=5)
    assert obs.shape == (2, 3, 6 + 4 * 2) and core.local_obs_dim == 6 and core.kappa == 2
    env = SwarmEnv(num_agents=3, kappa=2, horizon=3)
    ref, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs[0], np.stack([ref[a] for a in env.possible_agents]))
    nb = core.neighbours
    assert nb.shape == (2, 3, 2)
    # neighbour block 1 of agent 0 is the relative position of its nearest agent
    j = nb[0, 0, 0]
    np.testing.assert_allclose(obs[0, 0, 6:8], obs[0, j, 0:2] - obs[0, 0, 0:2], atol=1e-6)
    a = np.zeros((2, 3, 2), np.float32)
    for t in range(3):
        obs2, r, done, info = core.step(a)
    assert done.all() and r.shape == (2, 3)
    assert not np.array_equal(info["final_obs"], obs2)  # obs2 is the first observation of the next episode


def test_gym_adapter_rescales_box_actions():
    core = GymVecCore(lambda: gym.make("Pendulum-v1"), 1)
    core.reset(seed=0)
    ref = gym.make("Pendulum-v1")
    ref.reset(seed=0)
    o, *_ = core.step(np.array([[[0.5]]], np.float32))        # 0.5 in [-1, 1] -> torque 1.0 in [-2, 2]
    o_ref, *_ = ref.step(np.array([1.0], np.float32))
    np.testing.assert_allclose(o[0, 0], o_ref, rtol=1e-6)
    cp = make_core(lambda: gym.make("CartPole-v1"), 2)
    assert (cp.action_kind, cp.num_actions, cp.num_agents) == ("discrete", 2, 1)


def test_kappa_slicing_and_bounds():
    core = ParallelVecCore(swarm(kappa=2), 1)
    core.reset(seed=0)
    for kappa, dim in ((0, 6), (1, 10), (None, 14)):
        lr = Learner(get_method("ours-mf", kappa=kappa), core, seed=0, steps=2, total_iterations=1)
        assert lr.dims.x_dim == dim
    assert Learner(get_method("dppo"), core, seed=0, steps=2, total_iterations=1).dims.x_dim == 6
    with pytest.raises(ValueError, match="kappa=3"):
        Learner(get_method("ours-mf", kappa=3), core, seed=0, steps=2, total_iterations=1)


def test_cppo_critic_reads_all_agents_and_actor_reads_global_state():
    U = 3
    g = torch.Generator().manual_seed(0)
    ac = ActorCritic(get_method("cppo"), Dims(U, 7, "box", 2), generator=g)
    x = torch.randn(1, 2, 7, generator=g).expand(U, 2, 7)
    st = ac.initial_state(2)
    st2 = dict(st)
    ja = st["ja"].clone()
    ja[..., 4:6] = 1.0  # agent 2's previous action changes
    st2["ja"] = ja
    v1 = ac(x, st, action=torch.zeros(U, 2, 2))["value"]
    v2 = ac(x, st2, action=torch.zeros(U, 2, 2))["value"]
    assert torch.all(v1[0] != v2[0])  # agent 0's value depends on agent 2's action: one centralised critic
    x2 = x.clone()
    x2[..., 0] += 1.0  # the global state changes -> every actor's mean changes
    m1 = ac(x, st, action=torch.zeros(U, 2, 2))["pi"]
    m2 = ac(x2, st, action=torch.zeros(U, 2, 2))["pi"]
    assert torch.all((m1 - m2).abs().sum(-1) > 0)


# -- training ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", list(METHODS))
def test_every_method_trains_and_records(method):
    rec = train(method, swarm(), profile="smoke", seed=0, episodes=6, profile_overrides={"num_envs": 2})
    ep, ag, sl = rec.episodes, rec.agents, rec.slots
    # 2 whole episodes per iteration: 3 iterations, each recorded under its last episode
    assert list(ep.iteration) == [0, 1, 2] and list(ep.episode) == [1, 3, 5] and len(ag) == 3 * 3
    assert (ep.episodes_completed == 2).all()
    for col in ("policy_loss", "value_loss", "total_loss", "entropy", "approx_kl", "reward"):
        assert np.isfinite(ag[col]).all(), col
    np.testing.assert_allclose(ag.total_loss, ag.policy_loss + ag.value_loss)
    assert np.isfinite(ep["return"]).all()
    # the episode return is the sum of the agents' rewards
    np.testing.assert_allclose(ep["return"], ag.groupby("episode").reward.sum(), rtol=1e-5)
    assert set(sl.agent) == {0, 1, 2} and sl.slot.max() == 7
    if METHODS[method].model_based:
        assert np.isfinite(ep.model_loss).all() and np.isfinite(ep.model_val_error.iloc[1:]).all()
    if METHODS[method].branched_rollouts:
        assert (ep.model_rows.iloc[1:] > 0).all() and (ep.model_rows_used.iloc[1:] > 0).all()
    else:
        assert (ep.model_rows == 0).all()


def test_discrete_actions_train():
    for m in ("ours-mb", "cppo"):
        rec = train(m, swarm(discrete=True), profile="smoke", seed=1, episodes=2)
        assert np.isfinite(rec.agents.policy_loss).all()


def test_same_seed_byte_identical_records(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    train("ours-mb", swarm(), profile="smoke", seed=3, episodes=3, out=a)
    train("ours-mb", swarm(), profile="smoke", seed=3, episodes=3, out=b)
    train("ours-mb", swarm(), profile="smoke", seed=4, episodes=3, out=c)
    for f in ("episodes.csv", "agents.csv", "slots.csv"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    assert (a / "agents.csv").read_bytes() != (c / "agents.csv").read_bytes()


def test_killed_run_resumes_to_identical_records(tmp_path, monkeypatch):
    full, cut = tmp_path / "full", tmp_path / "cut"
    kw = dict(profile="smoke", seed=2, episodes=4, profile_overrides={"checkpoint_every": 1})
    train("ours-mb", swarm(), out=full, **kw)
    _killed_at(monkeypatch, 2, lambda: train("ours-mb", swarm(), out=cut, **kw))
    assert len(pd.read_csv(cut / "episodes.csv")) == 2
    rec = train("ours-mb", swarm(), out=cut, **kw)
    assert len(rec.episodes) == 4
    for f in ("episodes.csv", "agents.csv", "slots.csv"):
        assert (full / f).read_bytes() == (cut / f).read_bytes(), f
    with pytest.raises(ValueError, match="different configuration"):
        train("ours-mb", swarm(), out=cut, **{**kw, "seed": 9})


def test_generic_env_resume_carries_env_state(tmp_path, monkeypatch):
    kw = dict(profile="smoke", seed=0, episodes=3, profile_overrides={"checkpoint_every": 1, "steps": 16})
    def cartpole():
        return gym.make("CartPole-v1")

    full = train("dppo", cartpole, out=tmp_path / "f", **kw)
    _killed_at(monkeypatch, 1, lambda: train("dppo", cartpole, out=tmp_path / "c", **kw))
    rec = train("dppo", cartpole, out=tmp_path / "c", **kw)
    pd.testing.assert_frame_equal(rec.agents, full.agents)


def test_no_br_learns_exactly_like_model_free_ours():
    a = train("ours-mf", swarm(), profile="smoke", seed=5, episodes=3)
    b = train("no-br", swarm(), profile="smoke", seed=5, episodes=3)
    pd.testing.assert_frame_equal(a.agents, b.agents)  # the model is fitted on its own random stream
    assert np.isfinite(b.episodes.model_val_error.iloc[1:]).all()


def test_ppo_learns_a_simple_task():
    # one agent steering straight to a target: the return must improve clearly within 3200 steps
    env = swarm(num_agents=1, kappa=0, horizon=10, crowd=0.0, inertia=0.0, dt=0.3)
    rec = train("ours-mf", env, profile="smoke", seed=0, episodes=320, profile_overrides={"num_envs": 8},
                method_overrides={"ppo__lr": 1e-3})  # 40 iterations
    r = rec.episodes["return"].to_numpy()
    assert r[-5:].mean() > r[:5].mean() + 0.1 * abs(r[:5].mean()), (r[:5].mean(), r[-5:].mean())


def test_threads_restored_and_bad_profile():
    n = torch.get_num_threads()
    train("dppo", swarm(), profile="smoke", seed=0, episodes=1)
    assert torch.get_num_threads() == n
    with pytest.raises(ValueError, match="profile='huge'"):
        train("dppo", swarm(), profile="huge")
    assert set(profiles.PROFILES) == {"smoke", "quick", "paper"}
    assert profiles.PROFILES["paper"].episodes == 2000


# -- parallel episodes (Profile.num_envs, paper/errata/learner-parallel-episodes.toml) ---------------------------

def test_paper_profile_num_envs_and_iterations():
    prof = profiles.PROFILES["paper"]
    assert prof.num_envs == profiles.PAPER_NUM_ENVS > 1
    assert all(p.num_envs == 1 for n, p in profiles.PROFILES.items() if n != "paper")
    with pytest.raises(ConfigError, match="Profile.num_envs = 0 is invalid: must be an integer >= 1"):
        dataclasses.replace(prof, num_envs=0)
    # a B-copy core with steps = N collects B whole episodes per iteration; open-ended envs count iterations
    core = make_core(swarm(), 4)
    lr = Learner(get_method("dppo"), core, seed=0, steps=8, total_iterations=1)
    assert lr.episodes_per_iteration == 4 and lr.episode_index(0) == 3 and lr.episode_index(2) == 11
    assert Learner(get_method("dppo"), core, seed=0, steps=5, total_iterations=1).episodes_per_iteration == 1


def test_num_envs_schedule_and_evaluation():
    # 7 episodes with 3 copies: ceil(7 / 3) = 3 iterations (the last one completes episodes 6..8)
    rec = train("dppo", swarm(), profile="smoke", seed=0, episodes=7,
                profile_overrides={"num_envs": 3, "eval_every": 4})
    ep = rec.episodes
    assert list(ep.iteration) == [0, 1, 2] and list(ep.episode) == [2, 5, 8]
    assert list(ep.env_steps) == [3 * 8, 6 * 8, 9 * 8] and (ep.episodes_completed == 3).all()
    # evaluations where a multiple of 4 episodes was crossed (after episodes 6 and 9) and after the last
    assert sorted(rec.slots.episode.unique()) == [5, 8]


def test_train_keyword_groups_are_checked():
    with pytest.raises(ConfigError, match=r"profile_overrides key\(s\) \['batch'\] are invalid: allowed keys are episodes"):
        train("dppo", swarm(), profile_overrides={"batch": 2})
    with pytest.raises(ConfigError, match="episodes is given twice"):
        train("dppo", swarm(), episodes=2, profile_overrides={"episodes": 3})
    with pytest.raises(ConfigError, match="override 'num_envs': no such field"):
        train("dppo", swarm(), method_overrides={"num_envs": 2})
    with pytest.raises(TypeError):
        train("dppo", swarm(), num_envs=2)  # noqa - no catch-all keyword arguments
    with pytest.raises(ConfigError, match="scenario = 'paper' is invalid with env_fn given"):
        train("dppo", swarm(), scenario="paper")


def test_warmup_counts_episodes_not_iterations():
    # warm-up of 3 episodes with 2 copies: no rollouts in iteration 0 (0 episodes before), then rollouts
    rec = train("ours-mb", swarm(), profile="smoke", seed=1, episodes=6, profile_overrides={"num_envs": 2},
                method_overrides={"rollout__warmup_episodes": 3})
    assert list(rec.episodes.model_rows > 0) == [False, False, True]


def test_num_envs_same_seed_identical_and_resume(tmp_path, monkeypatch):
    kw = dict(profile="smoke", seed=6, episodes=8, profile_overrides={"num_envs": 2, "checkpoint_every": 2})
    a, b, cut = tmp_path / "a", tmp_path / "b", tmp_path / "cut"
    train("ours-mb", swarm(), out=a, **kw)
    train("ours-mb", swarm(), out=b, **kw)
    for f in ("episodes.csv", "agents.csv", "slots.csv"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    _killed_at(monkeypatch, 2, lambda: train("ours-mb", swarm(), out=cut, **kw))
    assert list(pd.read_csv(cut / "episodes.csv").episode) == [1, 3]
    train("ours-mb", swarm(), out=cut, **kw)
    for f in ("episodes.csv", "agents.csv", "slots.csv"):
        assert (a / f).read_bytes() == (cut / f).read_bytes(), f


def test_stored_state_reproduces_collection_logp_and_value():
    # the one-step re-evaluation from the stored LSTM state gives the behaviour policy's log-prob
    core = ParallelVecCore(swarm(), 2)
    lr = Learner(get_method("ours-mf"), core, seed=0, steps=8, total_iterations=3)
    lr.run_iteration()
    rows, _ = collect(lr)
    st = {k: rows[k] for k in ("pi", "ah", "ac", "ch", "cc")}
    out = lr.ac(rows["x"], st, action=rows["a"])
    torch.testing.assert_close(out["logp"], rows["logp"], atol=1e-5, rtol=0)
    torch.testing.assert_close(out["value"], rows["value"], atol=1e-5, rtol=0)
    # and the stored state is the one carried along the trajectory: zero at each episode start
    assert torch.all(rows["ah"][:, rows["slot"][0] == 0] == 0)
    assert torch.any(rows["ah"][:, rows["slot"][0] > 0] != 0)


def test_stored_model_rows_reproduce_their_logp_and_value():
    # every row pushed into D^M carries the recurrent state its branch step was generated from
    core = ParallelVecCore(swarm(), 2)
    lr = Learner(get_method("ours-mb", T=3, branches=2, rollout__warmup_episodes=0, model__steps=5), core,
                 seed=1, steps=8, total_iterations=4)
    for _ in range(2):
        lr.run_iteration()
    n = branch(lr, 16)  # with the current networks, stored under lr.iteration
    pos = lr.DM.positions(lr.iteration)
    assert len(pos) == n > 0
    b = lr.DM.gather(pos)
    out = lr.ac(b["x"], {k: b[k] for k in STATE_KEYS if k in b}, action=b["a"])
    torch.testing.assert_close(out["logp"], b["logp"], atol=1e-5, rtol=0)
    torch.testing.assert_close(out["value"], b["value"], atol=1e-5, rtol=0)
    assert torch.any(b["ah"] != 0) and torch.any(b["pi"] != 0)


# -- time-limit truncation (PPOConfig.bootstrap_truncation, paper/errata/learner-truncation-bootstrap.toml) ------

class _Ticker(gym.Env):
    """Episodes of ``limit`` steps that end by truncation only (as Pendulum-v1); with ``terminate_odd``
    every second episode terminates one step earlier instead. Observation ``(t / limit, c)``."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, limit: int = 5, terminate_odd: bool = False):
        self.limit, self.terminate_odd, self.t, self.k, self.c = limit, terminate_odd, 0, -1, 0.0

    def _obs(self):
        return np.array([self.t / self.limit, self.c], np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.k, self.c = 0, self.k + 1, float(self.np_random.uniform(-1, 1))
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        term = self.terminate_odd and self.k % 2 == 1 and self.t == self.limit - 1
        return self._obs(), -abs(float(action[0]) - self.c), term, (not term) and self.t >= self.limit, {}


def _collect(bootstrap: bool, terminate_odd: bool = False):
    core = GymVecCore(lambda: _Ticker(5, terminate_odd), 2)
    lr = Learner(get_method("dppo", ppo__bootstrap_truncation=bootstrap), core, seed=3, steps=13,
                 total_iterations=2)
    rows, _ = collect(lr)
    return lr, rows


def test_truncation_bootstraps_the_final_value():
    lr, rows = _collect(True)
    _, rows_f = _collect(False)
    for k in ("x", "a", "value", "done", "x_next"):  # same data, only the targets differ
        torch.testing.assert_close(rows[k], rows_f[k])
    gamma, lam = lr.cfg.ppo.gamma, lr.cfg.ppo.gae_lambda
    r = rows["r"] / lr.reward_scale()
    keys = [k for k in STATE_KEYS if k in rows]
    cut = torch.nonzero(rows["done"][0] > 0).flatten()
    assert len(cut) == 4 and torch.all(rows["slot"][0, cut] == 4)  # 2 copies x 2 truncations in 13 steps
    for i in cut.tolist():
        assert rows["x_next"][0, i, 0] == 1.0  # the truncated episode's last observation (t = limit)
        one = lambda k: rows[k][:, i:i + 1]  # noqa: E731
        out = lr.ac(one("x"), {k: one(k) for k in keys}, action=one("a"))  # carry the LSTM state to the cut
        v_fin = lr.ac.value_only(one("x_next"), out["state"])[0, 0]
        assert v_fin != lr.ac.value_only(one("x_next"), lr.ac.initial_state(1))[0, 0]
        expected = r[0, i] + gamma * v_fin - rows["value"][0, i]
        torch.testing.assert_close(rows["adv"][0, i], expected, atol=1e-5, rtol=0)
        torch.testing.assert_close(rows["ret"][0, i], expected + rows["value"][0, i], atol=1e-5, rtol=0)
        # the step before: A = r + gamma V(s_cut) - V + gamma lam A_cut
        d = r[0, i - 1] + gamma * rows["value"][0, i] - rows["value"][0, i - 1]
        torch.testing.assert_close(rows["adv"][0, i - 1], d + gamma * lam * expected, atol=1e-5, rtol=0)
        # CleanRL's treatment: no bootstrap
        torch.testing.assert_close(rows_f["adv"][0, i], r[0, i] - rows["value"][0, i], atol=1e-5, rtol=0)
    # rows of the episodes still running at the end of the sequence are unaffected
    tail = rows["slot"][0] > 0
    tail[cut] = False
    tail &= torch.arange(26) % 13 >= 10
    torch.testing.assert_close(rows["adv"][0, tail], rows_f["adv"][0, tail])


def test_termination_is_not_bootstrapped():
    lr, rows = _collect(True, terminate_odd=True)
    _, rows_f = _collect(False, terminate_odd=True)
    r = rows["r"] / lr.reward_scale()
    done = rows["done"][0] > 0
    term, trunc = done & (rows["slot"][0] == 3), done & (rows["slot"][0] == 4)
    assert term.any() and trunc.any() and torch.all(term | trunc == done)
    torch.testing.assert_close(rows["adv"][0, term], (r - rows["value"])[0, term], atol=1e-5, rtol=0)
    torch.testing.assert_close(rows["adv"][0, term], rows_f["adv"][0, term])
    assert torch.all(rows["adv"][0, trunc] != rows_f["adv"][0, trunc])


# -- checkpointed timing, recent branch anchors --------------------------------------------------------------

def test_resume_keeps_the_training_time(tmp_path, monkeypatch):
    cut = tmp_path / "cut"
    kw = dict(profile="smoke", seed=2, episodes=4, profile_overrides={"checkpoint_every": 1})
    _killed_at(monkeypatch, 2, lambda: train("dppo", swarm(), out=cut, **kw))
    before = json.loads((cut / "timing.json").read_text())
    assert before["iterations"] == 2 and before["seconds"] > 0
    train("dppo", swarm(), out=cut, **kw)
    after = json.loads((cut / "timing.json").read_text())
    assert after["iterations"] == 4 and after["seconds"] > before["seconds"]
    assert torch.load(cut / "checkpoint.pt", weights_only=False)["timing"] == after


@pytest.mark.parametrize("k", [None, 1, 2])
def test_branch_anchors_from_recent_iterations(k):
    core = ParallelVecCore(swarm(), 1)
    lr = Learner(get_method("ours-mb", T=1, branches=1, rollout__warmup_episodes=0, model__steps=2,
                            ppo__epochs=1, anchor_iterations=k), core, seed=0, steps=8, total_iterations=4)
    seen = []
    gather = lr.DE.gather

    def spy(idx, fields=None):
        if idx.dim() == 1:  # anchors (minibatches and model fits index per agent)
            seen.append(lr.iteration - lr.DE.iteration[idx])
        return gather(idx, fields)

    lr.DE.gather = spy
    for _ in range(4):
        lr.run_iteration()
    age = torch.cat(seen)
    assert len(seen) == 4 and len(age) == 4 * 8  # 8 anchors per iteration (T = branches = 1)
    assert age.min() == 0
    if k is None:
        assert age.max() > 1  # the default draws from all of D^E
    else:
        assert age.max() == k - 1
    with pytest.raises(ConfigError, match="RolloutConfig.anchor_iterations = 0 is invalid: must be None or an integer >= 1"):
        RolloutConfig(anchor_iterations=0)


# -- issue 16: joint model tuples, equal optimiser steps for twins, reward statistics from iteration 0 ----------

class _Clock(SwarmEnv):
    """Swarm env whose every observation (and global state) starts with the time step ``t`` and whose
    reward of agent ``u`` is ``100 u + t``: a joined row is one environment step iff they all agree."""

    def _obs(self):
        return {a: np.concatenate(([self.t], o[1:])).astype(np.float32) for a, o in super()._obs().items()}

    def state(self):
        return np.concatenate(([self.t], super().state()[1:])).astype(np.float32)

    def step(self, actions):
        t = self.t
        obs, _, terms, truncs, infos = super().step(actions)
        return obs, {a: 100.0 * u + t for u, a in enumerate(self.possible_agents)}, terms, truncs, infos


def test_joint_model_tuples_are_one_environment_step(monkeypatch):
    core = make_core(lambda: _Clock(num_agents=3, kappa=1, horizon=16), 2)
    lr = Learner(get_method("cppo-mb", model__batch=64, model__steps=3), core, seed=0, steps=16,
                 total_iterations=2)
    seen = []
    loss = lr.model.loss
    monkeypatch.setattr(lr.model, "loss", lambda x, a, xn, r, m=None: seen.append((x, r)) or loss(x, a, xn, r, m))
    lr.run_iteration()
    assert len(seen) == 3 * lr.episodes_per_iteration  # the minibatch fits (steps per episode) (no validation before the first statistics): [1, n, state], [1, n, U]
    for x, r in seen:
        t = x[0, :, 0]
        assert len(t.unique()) > 1
        for u in range(3):
            torch.testing.assert_close(r[0, :, u] - 100.0 * u, t)


TWINS = [("ours-mf", "ours-mb"), ("dppo", "dppo-mb"), ("ic3net", "ic3net-mb"), ("cppo", "cppo-mb"), ("no-br", "ours-mb")]


def _update_shape(method: str, **over) -> tuple[int, list[int]]:
    """Optimiser steps and minibatch sizes of the last of 2 iterations (rollouts active from the first)."""
    core = make_core(swarm(), 2)
    lr = Learner(get_method(method, rollout__warmup_episodes=0, model__steps=2, ppo__minibatch=8, **over), core,
                 seed=0, steps=8, total_iterations=2)
    lr.run_iteration()
    steps, sizes = [0], []
    step, fwd = lr.opt.step, lr.ac.forward
    lr.opt.step = lambda *a, **k: steps.__setitem__(0, steps[0] + 1) or step(*a, **k)
    lr.ac.forward = lambda x, st, **k: (sizes.append(x.shape[1]) if k.get("action") is not None else None) or fwd(x, st, **k)
    lr.run_iteration()
    return steps[0], sizes


@pytest.mark.parametrize("mf, mb", TWINS)
def test_twins_take_the_same_optimiser_steps(mf, mb):
    # 16 fresh real rows per agent, minibatch 8 (4 real + 4 model rows for -mb), 2 epochs (smoke): 2 x 2 steps
    n_mf, s_mf = _update_shape(mf, ppo__epochs=2, ppo__chunk_len=1)
    n_mb, s_mb = _update_shape(mb, ppo__epochs=2, ppo__chunk_len=1)
    assert n_mf == n_mb == 2 * 2 and s_mf == s_mb == [8] * 4
    # truncated BPTT over chunks of 4 steps: the same optimiser steps
    assert _update_shape(mf, ppo__epochs=2, ppo__chunk_len=4)[0] == _update_shape(mb, ppo__epochs=2, ppo__chunk_len=4)[0] == 4
    # the earlier reading: every epoch passes all real rows, so the -mb twin took twice the steps
    assert _update_shape(mb, ppo__epochs=2, ppo__mixed_minibatches="all-real-rows")[0] == 2 * 4


def test_iteration_zero_rewards_are_scaled():
    def rows_of(reading):
        core = make_core(lambda: _Clock(num_agents=3, kappa=1, horizon=8), 2)
        lr = Learner(get_method("dppo", net__reward_stats=reading), core, seed=4, steps=8, total_iterations=1)
        return lr, collect(lr)[0]

    lr, new = rows_of("before-targets")
    _, old = rows_of("after-update")
    torch.testing.assert_close(new["r"], old["r"])
    rms = new["r"].pow(2).mean(1, keepdim=True).sqrt()  # [U, 1]: this iteration's rewards only
    assert torch.all((rms - 1).abs() > 0.1)  # else scaling would not show
    torch.testing.assert_close(lr.reward_scale(), rms, rtol=1e-5, atol=0)
    # GAE is linear in the rewards: the two readings differ by the GAE of (r / rms - r) with zero values
    U = new["r"].shape[0]
    seq = lambda t: t.reshape(U, 2, 8)  # noqa: E731  [U, B, S]
    zero = torch.zeros(U, 2, 8)
    dr = seq(new["r"] / rms - new["r"])
    d_adv, _ = gae(dr, zero, zero, seq(new["done"]), lr.cfg.ppo.gamma, lr.cfg.ppo.gae_lambda)
    torch.testing.assert_close(seq(new["adv"] - old["adv"]), d_adv, atol=1e-5, rtol=1e-5)


def test_buffers_keep_only_what_later_iterations_read():
    core = make_core(swarm(), 2)
    free = Learner(get_method("dppo", ppo__recent_iterations=2), core, seed=0, steps=8, total_iterations=3)
    mb = Learner(get_method("ours-mb", rollout__warmup_episodes=0, model__steps=1), make_core(swarm(), 2), seed=0,
                 steps=8, total_iterations=3)
    for _ in range(3):
        free.run_iteration()
        mb.run_iteration()
    # model-free: D^E holds the next update's window only (the last recent_iterations - 1 = 1 iteration)
    assert len(free.DE) == 16 and set(free.DE.iteration[:16].tolist()) == {2}
    # model-based: all of D^E (model fits, anchors), D^M only the window (recent_iterations = 1: nothing)
    assert len(mb.DE) == 3 * 16 and len(mb.DM) == 0


def test_single_agent_collection_keeps_the_next_episodes_first_observation():
    # with U = 1 the network input must not alias the environment's observation array: writing the
    # final observation of an ended episode into x_next once overwrote the next episode's first one
    core = make_core(lambda: CueMemoryEnv(2), 3)
    lr = Learner(get_method("dppo"), core, seed=0, steps=9, total_iterations=1)
    rows, _ = collect(lr)
    x, xn, done = rows["x"][0], rows["x_next"][0], rows["done"][0] > 0
    start = torch.zeros_like(done)
    start[1:] = done[:-1]
    start[torch.arange(len(done)) % 9 == 0] = False  # copy boundaries
    assert start.sum() >= 3
    assert torch.all(x[start, 0].abs() == 1) and torch.all(x[start, 1] == 0)  # a cue, no query
    assert torch.all(xn[done, 1] == 1)                                         # the answering step


def _actor_after_update(method: str, clip_groups: str, vf_coef: float) -> list[torch.Tensor]:
    core = make_core(swarm(), 2)
    lr = Learner(get_method(method, ppo__clip_groups=clip_groups, ppo__vf_coef=vf_coef, ppo__max_grad_norm=0.05),
                 core, seed=0, steps=8, total_iterations=2)
    lr.run_iteration()
    return [p.detach().clone() for p in lr.ac.agent_parameters("actor")]


@pytest.mark.parametrize("method", ["dppo", "ic3net"])
def test_network_clip_groups_make_the_actor_update_independent_of_the_value_loss(method):
    # With separate actor and critic networks the total loss's gradient on the actor is the policy term's
    # alone; only a clip that covers both networks lets the value loss's size reach the actor's step.
    same = [_actor_after_update(method, "network", v) for v in (1.0, 50.0)]
    for a, b in zip(*same):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    joint = [_actor_after_update(method, "agent", v) for v in (1.0, 50.0)]
    assert any(not torch.equal(a, b) for a, b in zip(*joint))


def test_clip_groups_is_checked():
    with pytest.raises(ConfigError, match="clip_groups"):
        get_method("dppo", ppo__clip_groups="both")


@pytest.mark.parametrize("batch", [1, 3])
def test_model_fit_takes_its_steps_per_collected_episode(batch):
    # ModelConfig.steps counts per episode: B whole episodes in one iteration give B * steps fits
    # (paper/errata/learner-parallel-episodes.toml), and B = 1 keeps the literal per-episode schedule
    env = lambda: SwarmEnv(num_agents=2, horizon=6)  # noqa: E731
    lr = Learner(get_method("ours-mb", rollout__warmup_episodes=0, model__steps=4), make_core(env, batch), seed=0,
                 steps=6, total_iterations=2)
    assert lr.episodes_per_iteration == batch
    calls = []
    step = lr.model_opt.step
    lr.model_opt.step = lambda *a, **k: (calls.append(1), step(*a, **k))[1]
    lr.run_iteration()
    assert len(calls) == 4 * batch


def test_model_based_methods_bootstrap_branch_ends():
    # the registered model-based methods bootstrap V at a branch end (erratum learner-branch-end); the
    # RolloutConfig field keeps the reading as written, so the model-free configurations are unchanged
    assert RolloutConfig().bootstrap_branch_end is False
    for name, m in METHODS.items():
        if m.branched_rollouts:
            assert m.rollout.bootstrap_branch_end, name
        elif not m.model_based:
            assert m.rollout == RolloutConfig(), name
