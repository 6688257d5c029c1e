"""The off-policy competitors: TD3's pieces (Fujimoto et al. 2018), MATD3's decentralisation, DRL-SCA's slot solver,
the learners' records, determinism and resume.

Each piece is checked against an independent computation: the clipped double-Q target element by element,
the smoothing noise against its clip and its distribution, the delay by counting parameter changes, the
decentralised gradient by perturbing another agent's reward, the slot solver against the env's own
reconciliation and constraints. The Pendulum-v1 learning test is ``slow``.
"""
import math

import numpy as np
import pytest
import torch

from reprolib import Scenario, methods
from reprolib.competitors import drl_sca, matd3, offpolicy, td3
from reprolib.env.core import UavMecCore
from reprolib.env.layout import decode_action
from reprolib.validation import ConfigError

SMALL = Scenario.paper().replace(num_uavs=2, num_ues=2, ris_rows=2, ris_cols=2, num_slots=10,
                                 uav_end=(50.0, 40.0, 20.0), kappa=1)
TINY_TD3 = {"hidden": (16, 16), "batch_size": 16, "learning_starts": 16}


def _batch(n, agents, x_dim, z_dim, act, gen):
    return {"x": torch.randn(n, agents, x_dim, generator=gen), "z": torch.randn(n, z_dim, generator=gen),
            "a": torch.rand(n, agents, act, generator=gen) * 2 - 1, "r": torch.randn(n, agents, generator=gen),
            "x2": torch.randn(n, agents, x_dim, generator=gen), "z2": torch.randn(n, z_dim, generator=gen),
            "term": (torch.rand(n, generator=gen) < 0.3).float()}


def test_clipped_double_q_target_elementwise():
    g = torch.Generator().manual_seed(0)
    r, q1, q2 = (torch.randn(3, 50, generator=g) for _ in range(3))
    term = (torch.rand(3, 50, generator=g) < 0.4).float()
    y = td3.clipped_double_q_target(r, q1, q2, 0.9, term)
    for i in range(3):
        for j in range(50):
            boot = 0.0 if term[i, j] else 0.9 * min(float(q1[i, j]), float(q2[i, j]))
            assert math.isclose(float(y[i, j]), float(r[i, j]) + boot, rel_tol=1e-6, abs_tol=1e-6)


def test_smoothing_noise_is_clipped_then_the_action():
    g = torch.Generator().manual_seed(1)
    zero = torch.zeros(20_000)
    wide = td3.smoothed_action(zero, noise_std=10.0, noise_clip=0.5, generator=g)
    assert float(wide.abs().max()) <= 0.5 and float((wide.abs() == 0.5).float().mean()) > 0.9
    narrow = td3.smoothed_action(zero, noise_std=0.1, noise_clip=0.5, generator=g)  # clip at 5 sigma: ~N(0, 0.01)
    assert abs(float(narrow.std()) - 0.1) < 0.005 and abs(float(narrow.mean())) < 0.005
    edge = td3.smoothed_action(torch.full((1000,), 0.95), noise_std=0.2, noise_clip=0.5, generator=g)
    assert float(edge.max()) == 1.0 and float(edge.min()) >= 0.45 - 1e-6  # action range, then at most c below


def test_actor_and_targets_move_only_every_policy_delay_updates():
    cfg = td3.TD3Config(hidden=(8,), batch_size=8, policy_delay=3)
    agent = td3.TD3(2, 4, 6, 2, cfg, seed=0)
    g = torch.Generator().manual_seed(2)
    moved = []
    for k in range(1, 8):
        before = [p.clone() for p in (*agent.actor.parameters(), *agent.actor_target.parameters(),
                                      *agent.critic_target.parameters())]
        out = agent.update(_batch(8, 2, 4, 6, 2, g))
        after = [*agent.actor.parameters(), *agent.actor_target.parameters(), *agent.critic_target.parameters()]
        changed = any(not torch.equal(a, b) for a, b in zip(before, after))
        moved.append(changed)
        assert ("actor_loss" in out) == changed == td3.actor_update_due(k, 3)
    assert moved == [False, False, True, False, False, True, False]


def test_polyak_average():
    a, b = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    wa, wb = a.weight.detach().clone(), b.weight.detach().clone()
    td3.polyak_(a, b, 0.1)
    assert torch.allclose(a.weight, 0.1 * wb + 0.9 * wa)


def test_an_agents_actor_does_not_see_another_agents_reward():
    """Decentralised MATD3: agent 0's critics and actor learn from r_0 only (separate networks per agent)."""
    cfg = td3.TD3Config(hidden=(8,), batch_size=8, policy_delay=1)
    b = _batch(8, 2, 4, 6, 2, torch.Generator().manual_seed(3))
    b2 = {k: v.clone() for k, v in b.items()}
    b2["r"][:, 1] += 100.0
    runs = []
    for batch in (b, b2):
        agent = td3.TD3(2, 4, 6, 2, cfg, seed=0)
        for _ in range(5):  # (Adam's first step is sign-like: several steps to see a different critic)
            agent.update(batch)
        runs.append(agent.actor(torch.ones(2, 1, 4)).detach())
    assert torch.equal(runs[0][0], runs[1][0]) and not torch.equal(runs[0][1], runs[1][1])


def test_replay_is_a_ring_with_its_own_stream():
    shapes = {"x": (1, 2), "z": (3,), "a": (1, 1), "r": (1,), "x2": (1, 2), "z2": (3,), "term": ()}
    rp = td3.Replay(5, shapes, seed=0)
    for i in range(7):
        rp.push({k: np.full((1, *s), i, np.float32) for k, s in shapes.items()})
    assert rp.size == 5 and sorted(rp.data["term"].tolist()) == [2, 3, 4, 5, 6]
    clone = td3.Replay(5, shapes, seed=1)
    clone.load_state_dict(rp.state_dict())
    assert torch.equal(rp.sample(4)["z"], clone.sample(4)["z"])


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="TD3Config.policy_delay"):
        td3.TD3Config(policy_delay=0)
    with pytest.raises(ConfigError, match=r"method override\(s\) \['nope'\] are invalid for matd3"):
        matd3.OffPolicyConfig.for_profile("matd3", "smoke", {"nope": 1})
    with pytest.raises(ConfigError, match="env_fn is invalid for drl-sca"):
        drl_sca.train(env_fn=lambda: None)


def test_slot_solver_shares_pass_the_env_reconciliation_unchanged_and_respect_c9_c10():
    core = UavMecCore(scenario=SMALL, batch=3, seed=0)
    solver = drl_sca.SlotSolver(core, lam=drl_sca.reference_lambda(SMALL))
    rng = np.random.default_rng(0)
    for n in range(1, SMALL.num_slots + 1):
        accel = rng.uniform(-1, 1, (3, 2, 3)) * SMALL.a_max
        act = solver.plan(core, accel)
        _, d_o, d_r, _ = decode_action(core.act_layout, SMALL, act)
        t = SMALL.slot_duration / SMALL.num_uavs  # the env's 'share' budget of one UAV
        assert np.all(d_o.sum(-1) + d_r.sum(-1) <= 1 + 1e-6)  # so the env's fit keeps tau = T d
        if n == SMALL.num_slots:
            assert np.all(d_o == 0) and np.all(d_r == 0)     # C9: nothing in slot N
        if n == 1:
            assert np.all(d_r == 0)                            # C9: no relaying in slot 1
        _, _, _, info = core.step(act)
        assert np.allclose(info["tau_r"], t * d_r.sum(-1), rtol=1e-6, atol=1e-12)
        assert np.all(info["tau_o"] <= t * d_o.sum(-1) * (1 + 1e-6) + 1e-12)  # the admission cap only scales down
        assert np.all(info["violation_C10"] <= 1e-9) and np.all(info["beam_power_w"] <= SMALL.uav_power_max + 1e-12)
    assert float(info["episode_bits"].min()) > 0


def _small_run(method, tmp=None, **kw):
    over = {"episodes": 2, "eval_every": 1, "checkpoint_every": 1, **kw.pop("profile_overrides", {})}
    return methods.run(method, profile="smoke", seed=5, scenario=SMALL, out=tmp, method_overrides=TINY_TD3,
                       profile_overrides=over, **kw)


@pytest.mark.parametrize("method", ["matd3", "drl-sca"])
def test_records_have_the_learners_columns_and_repeat_for_one_seed(method):
    a, b = _small_run(method), _small_run(method)
    for t in ("episodes", "agents", "slots", "references"):
        assert getattr(a, t).equals(getattr(b, t)), t
    ep, ag = a.episodes, a.agents
    assert {"episode", "iteration", "return", "ee_bits_per_j", "throughput_bits", "energy_total_j",
            "critic_updates", "actor_updates"} <= set(ep.columns)
    assert list(ep["episode"]) == [0, 1] and ep["critic_updates"].iloc[1] > 0
    assert {"episode", "agent", "reward", "policy_loss", "value_loss", "total_loss"} <= set(ag.columns)
    assert sorted(ag["agent"].unique()) == [0, 1] and ag["value_loss"].iloc[-1] > 0
    assert np.allclose(ag["total_loss"].dropna(), (ag["policy_loss"] + ag["value_loss"]).dropna())
    # return = sum over UAVs of the per-UAV rewards (mean over the iteration's episodes), as the learners
    assert np.allclose(ag.groupby("episode")["reward"].sum().to_numpy(), ep["return"].to_numpy(), rtol=1e-5)
    assert set(a.slots["episode"]) == {0, 1} and len(a.slots) == 2 * SMALL.num_slots * SMALL.num_uavs


def test_killed_run_resumes_to_the_same_records(tmp_path, monkeypatch):
    whole = _small_run("matd3", profile_overrides={"episodes": 3})
    real = offpolicy._iteration
    calls = {"n": 0}

    def dies_in_the_third(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(offpolicy, "_iteration", dies_in_the_third)
    with pytest.raises(KeyboardInterrupt):
        _small_run("matd3", tmp_path, profile_overrides={"episodes": 3})
    monkeypatch.setattr(offpolicy, "_iteration", real)
    resumed = _small_run("matd3", tmp_path, profile_overrides={"episodes": 3})
    for t in ("episodes", "agents", "slots"):
        assert resumed.__getattribute__(t).equals(whole.__getattribute__(t)), t


def test_open_ended_env_episodes_run_across_iterations():
    """On an env without a horizon (Pendulum-v1: 200-step time limit) episodes continue across the
    128-step iterations, as the learners': 4 iterations = 512 steps complete 2 whole episodes."""
    gym = pytest.importorskip("gymnasium")
    rec = matd3.train("matd3", env_fn=lambda: gym.make("Pendulum-v1"), profile="smoke", seed=0,
                      profile_overrides={"episodes": 4, "eval_every": 0},
                      method_overrides={"hidden": (8,), "learning_starts": 10_000})
    assert rec.episodes["episodes_completed"].tolist() == [0, 1, 0, 1]
    assert rec.episodes["return"].notna().sum() == 2 and rec.episodes["return"].max() < 0


@pytest.mark.slow
def test_td3_learns_pendulum_to_the_published_td3_return():
    """TD3 on Gymnasium Pendulum-v1 with the RL Zoo's TD3 settings reaches the published TD3 return.

    Reference: the RL Zoo's TD3 agent for Pendulum-v1 (https://huggingface.co/sb3/td3-Pendulum-v1: 20 000
    steps, gamma 0.98, lr 1e-3, 10 000 random warm-up steps, Gaussian noise 0.1, 400-300 layers) reports
    a mean return of -195.99 +/- 119.03; a random policy scores about -1200. Pass: the mean of 10
    deterministic evaluation episodes is within one reported standard deviation of that mean.
    """
    gym = pytest.importorskip("gymnasium")
    rec = matd3.train("matd3", env_fn=lambda: gym.make("Pendulum-v1"), profile="smoke", seed=0,
                      profile_overrides={"episodes": 157, "eval_every": 0},  # 157 x 128 = 20 096 steps
                      method_overrides={"hidden": (400, 300), "gamma": 0.98, "learning_starts": 10_000})
    agent_rows = rec.agents
    assert agent_rows["value_loss"].notna().any()
    returns = offpolicy.evaluate_returns(rec, lambda: gym.make("Pendulum-v1"), episodes=10, seed=123)
    print(f"TD3 Pendulum-v1 after 20 096 steps: mean return {np.mean(returns):.1f} over 10 episodes")
    assert np.mean(returns) >= -195.99 - 119.03, returns


def test_replay_checkpoint_rebuilds_the_next_states_from_the_next_push_bit_for_bit():
    """Two environment copies (2 rows per push), episodes of 3 steps, 11 pushes into 16 rows (wrapped): x2, z2
    are stored only where they are not the same copy's next x, z (episode ends, the newest rows)."""
    shapes = {"x": (2, 4), "z": (3,), "a": (2, 1), "r": (2,), "x2": (2, 4), "z2": (3,), "term": ()}
    rng = np.random.default_rng(0)
    rp = td3.Replay(16, shapes, seed=0)
    x, z = rng.normal(size=(2, 2, 4)).astype(np.float32), rng.normal(size=(2, 3)).astype(np.float32)
    for t in range(11):
        nx, nz = rng.normal(size=x.shape).astype(np.float32), rng.normal(size=z.shape).astype(np.float32)
        end = t % 3 == 2  # the stored next state is the final one; the next push starts a new episode
        x2, z2 = (rng.normal(size=x.shape).astype(np.float32), rng.normal(size=z.shape).astype(np.float32)) if end \
            else (nx, nz)
        rp.push({"x": x, "z": z, "a": rng.normal(size=(2, 2, 1)).astype(np.float32),
                 "r": np.ones((2, 2), np.float32), "x2": x2, "z2": z2, "term": np.full(2, float(end), np.float32)})
        x, z = nx, nz
    sd = rp.state_dict()
    assert "x2" not in sd["data"] and "z2" not in sd["data"]
    assert 0 < len(sd["sparse"]["x2"][0]) <= 8  # of 16 rows: 3 episode ends in the ring (2 rows each), the newest 2
    back = td3.Replay(16, shapes, seed=5)
    back.load_state_dict(sd)
    for k in shapes:
        assert np.array_equal(back.data[k], rp.data[k]), k
    assert back.stride == 2 and back.size == rp.size and back.pos == rp.pos
