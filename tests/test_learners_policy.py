"""reprolib.load_policy, held-out evaluation (``reprolib evaluate``) and the reference returns of a run."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch

import reprolib
from reprolib.cli import main
from reprolib.env.pz import parallel_env
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM, evaluate, load_policy, reference_returns
from reprolib.validation import ConfigError


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "ours-mb"
    torch.set_num_threads(1)
    rec = reprolib.train("ours-mb", profile="smoke", seed=1, episodes=1, out=out)
    return out, rec


def test_run_records_reference_returns(run_dir):
    out, rec = run_dir
    ref = pd.read_csv(out / "references.csv")
    assert list(ref.columns) == ["episode", "eval_return", "random_return", "straight_line_return"]
    # the evaluation return is the slots' reward sum; the references are episodes on the same seed
    np.testing.assert_allclose(ref.eval_return.iloc[-1], rec.slots.reward.sum(), rtol=1e-9)
    assert ref.random_return.iloc[0] != ref.straight_line_return.iloc[0]
    s = rec.summary()
    r = s["evaluation"]
    assert s["relative_to_references"] == pytest.approx(
        (r["eval_return"] - r["random_return"]) / (r["straight_line_return"] - r["random_return"]))
    assert (out / "scenario.toml").exists()
    assert json.loads((out / "config.json").read_text())["scenario"]["preset"] == "paper"


def test_load_policy_acts_on_the_pettingzoo_env(run_dir):
    out, _ = run_dir
    pol = load_policy(out)
    env = parallel_env(pol.scenario)
    obs, _ = env.reset(seed=5)
    a = pol.act(obs)
    assert set(a) == set(env.possible_agents)
    assert all(x.shape == env.action_space(k).shape and np.all(np.abs(x) <= 1) for k, x in a.items())
    pol.reset()
    b = pol.act(obs)
    assert all(np.array_equal(a[k], b[k]) for k in a)  # the mode: deterministic after reset
    c = pol.act(obs)
    assert any(not np.array_equal(a[k], c[k]) for k in a)  # the recurrent state carries on
    pol.reset()
    d = pol.act(obs, deterministic=False)
    assert any(not np.array_equal(a[k], d[k]) for k in a)
    # the mode is the trained actor's mean action
    lr = pol.learner
    x = lr.make_x(np.stack([obs[k] for k in env.possible_agents])[None])
    mean = lr.ac(x, lr.ac.initial_state(1), deterministic=True)["action"]
    np.testing.assert_allclose(np.stack([a[k] for k in env.possible_agents]), np.clip(mean[:, 0].numpy(), -1, 1))
    with pytest.raises(KeyError, match="lack agent"):
        pol.act({})


def test_evaluate_on_held_out_seeds(run_dir, tmp_path):
    out, _ = run_dir
    df = evaluate(out, episodes=2, seed=3, out=tmp_path / "e.csv")
    assert list(df.episode) == [0, 1] and df.env_seed.nunique() == 2
    assert list(df.env_seed) == [seed_int(3, EVAL_STREAM, k) for k in range(2)]
    for c in ("return", "random_return", "straight_line_return", "throughput_bits", "energy_total_j", "ee_bits_per_j"):
        assert np.isfinite(df[c]).all(), c
    np.testing.assert_allclose(df.ee_bits_per_j, df.throughput_bits / df.energy_total_j)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "e.csv"), df, check_dtype=False)
    again = evaluate(out, episodes=1, seed=3, out=tmp_path / "f.csv")
    pd.testing.assert_frame_equal(again, df.iloc[:1])  # same seed, same evaluation
    assert main(["evaluate", str(out), "--episodes", "1", "--seed", "4", "--out", str(tmp_path / "g.csv")]) == 0
    assert len(pd.read_csv(tmp_path / "g.csv")) == 1
    with pytest.raises(ConfigError, match="config.json is missing"):
        load_policy(tmp_path)


def test_policies_saved_at_every_evaluation_can_be_evaluated(tmp_path):
    from reprolib.learners.train import policy_snapshots

    out = tmp_path / "run"
    torch.set_num_threads(1)
    reprolib.train("dppo", profile="smoke", seed=2, out=out,
                   profile_overrides={"episodes": 2, "steps": 10, "eval_every": 1})
    snaps = policy_snapshots(out)
    assert list(snaps) == [0, 1]  # one per evaluation, keyed by the episode it followed
    final = torch.load(out / "checkpoint.pt", weights_only=False)["learner"]["ac"]
    last, first = (torch.load(snaps[e], weights_only=False)["ac"] for e in (1, 0))
    assert all(torch.equal(final[k], last[k]) for k in final)
    assert any(not torch.equal(final[k], first[k]) for k in final)  # the update between them changed it
    a = evaluate(out, episodes=1, seed=0, out=tmp_path / "a.csv", checkpoint=snaps[0])
    b = evaluate(out, episodes=1, seed=0, out=tmp_path / "b.csv", checkpoint=snaps[1])
    c = evaluate(out, episodes=1, seed=0, out=tmp_path / "c.csv")
    pd.testing.assert_frame_equal(b, c)  # the last snapshot is the final policy
    assert a["return"].iloc[0] != b["return"].iloc[0]
    with pytest.raises(ConfigError, match="nope.pt is missing"):
        load_policy(out, checkpoint=out / "nope.pt")


def _pettingzoo_evaluation(run_dir, episodes: int, seed: int, deterministic: bool = True,
                           checkpoint=None) -> pd.DataFrame:
    """The held-out evaluation written out on the public per-step APIs: ``Policy.act`` on the PettingZoo env,
    one episode at a time, and :func:`reference_returns` on a one-copy core per episode (the implementation
    ``evaluate`` had before it was batched)."""
    from reprolib.env.core import COPY_INFO_KEYS
    from reprolib.learners.train import make_uav_core

    pol = load_policy(run_dir, seed=seed, checkpoint=checkpoint)
    env = parallel_env(pol.scenario, **pol.env_options)
    rows = []
    for k in range(episodes):
        s = seed_int(seed, EVAL_STREAM, k)
        obs, _ = env.reset(seed=s)
        pol.reset()
        row, sums = {"episode": k, "env_seed": s, "return": 0.0}, {}
        while env.agents:
            gs = env.state() if pol.learner.cfg.actor_input == "global" else None
            obs, rew, _, _, infos = env.step(pol.act(obs, deterministic=deterministic, global_state=gs))
            row["return"] += float(sum(rew.values()))
            for u, info in enumerate(infos.values()):
                for key, v in info.items():
                    if np.ndim(v) == 0 and ("bits" in key or key.endswith("_j")) and (u == 0 or key not in COPY_INFO_KEYS):
                        sums[key] = sums.get(key, 0.0) + float(v)
        refs = reference_returns(make_uav_core(1, 0, pol.scenario, **pol.env_options), s)
        row.update({f"{n}_return": v for n, v in refs.items()})
        row.update(sums, ee_bits_per_j=sums["throughput_bits"] / sums["energy_total_j"])
        rows.append(row)
    return pd.DataFrame(rows)


@pytest.mark.parametrize("deterministic", [True, False])
def test_batched_evaluation_equals_the_pettingzoo_loop(run_dir, tmp_path, deterministic):
    out, _ = run_dir
    got = evaluate(out, episodes=3, seed=3, deterministic=deterministic, out=tmp_path / "e.csv")
    want = _pettingzoo_evaluation(out, 3, 3, deterministic)
    assert list(got.columns) == list(want.columns)
    # bit-identical on this machine (the actor acts row by row; the core's copies equal one-copy cores)
    pd.testing.assert_frame_equal(got, want, check_exact=False, rtol=1e-9, atol=0)
    assert got["return"].nunique() == 3


def test_batched_evaluation_of_a_global_state_actor(tmp_path):
    out = tmp_path / "cppo"
    torch.set_num_threads(1)
    reprolib.train("cppo", profile="smoke", seed=0, out=out, profile_overrides={"episodes": 1, "steps": 10})
    got = evaluate(out, episodes=2, seed=1, out=tmp_path / "e.csv")
    pd.testing.assert_frame_equal(got, _pettingzoo_evaluation(out, 2, 1), check_exact=False, rtol=1e-9, atol=0)


def test_reference_table_is_computed_once_and_equals_the_one_copy_references(run_dir, tmp_path):
    from reprolib.learners.policy import reference_table
    from reprolib.learners.train import make_uav_core
    from reprolib.scenario import Scenario

    out, _ = run_dir
    seeds = [seed_int(3, EVAL_STREAM, k) for k in range(3)]
    table = reference_table(Scenario.preset("paper"), seeds)
    assert list(table.columns) == ["env_seed", "random_return", "straight_line_return"]
    for s, row in zip(seeds, table.itertuples()):
        one = reference_returns(make_uav_core(1, 0), s)
        assert row.env_seed == s
        assert row.random_return == pytest.approx(one["random"], rel=1e-9)
        assert row.straight_line_return == pytest.approx(one["straight_line"], rel=1e-9)
    given = evaluate(out, episodes=3, seed=3, references=table, out=tmp_path / "a.csv")
    pd.testing.assert_frame_equal(given, evaluate(out, episodes=3, seed=3, out=tmp_path / "b.csv"))
    with pytest.raises(ConfigError, match="references lack env_seed"):
        evaluate(out, episodes=4, seed=3, references=table, out=tmp_path / "c.csv")
    with pytest.raises(ValueError, match="batch 1"):
        reference_returns(make_uav_core(2, 0), seeds[0])


def test_store_evaluations_table_equals_per_policy_pettingzoo_evaluations(tmp_path):
    """``experiments.execute.evaluations`` (batched, references once per run) gives the table of the sequential
    per-policy evaluation, every saved policy on the same held-out episodes."""
    from reprolib import methods
    from reprolib.experiments import RunSpec
    from reprolib.experiments import execute as execute_mod
    from reprolib.experiments.store import eval_episodes
    from reprolib.learners.train import policy_snapshots

    over = {"episodes": 2, "steps": 10, "eval_every": 1}
    spec = RunSpec.make("dppo", 2, profile="smoke", profile_overrides=over)
    out = tmp_path / "run"
    torch.set_num_threads(1)
    rec = methods.run("dppo", profile="smoke", seed=2, out=out, profile_overrides=over)
    got = execute_mod.evaluations(spec, out, rec)
    n = eval_episodes("smoke")
    want = pd.concat([_pettingzoo_evaluation(out, n, 2, deterministic=mode, checkpoint=p).assign(policy_episode=ep, action=a)
                      for ep, p in policy_snapshots(out).items() for a, mode in (("mode", True), ("sampled", False))],
                     ignore_index=True)
    want = want[["policy_episode", "action", *[c for c in want.columns if c not in ("policy_episode", "action")]]]
    assert sorted(got.policy_episode.unique()) == [0, 1] and len(got) == 2 * 2 * n
    pd.testing.assert_frame_equal(got, want, check_exact=False, rtol=1e-9, atol=0)
    # the two action modes are different policies on the same episodes and references
    m, s = (got[got.action == a].reset_index(drop=True) for a in ("mode", "sampled"))
    assert (m.env_seed == s.env_seed).all() and (m.random_return == s.random_return).all()
    assert not np.allclose(m["return"], s["return"])


def test_sampled_evaluation_is_batched_where_the_draws_do_not_depend_on_the_policy(run_dir, tmp_path):
    """Sampled episodes run as one batch with per-episode generators fast-forwarded to each episode's start
    (ours-mb) and give the one-at-a-time numbers exactly; the IC3Net gate's draw (ic3net-gated) depends on the policy, so that
    method stays one episode at a time, with the same numbers as the PettingZoo loop."""
    from reprolib.learners.policy import _sampling_is_fixed

    out, _ = run_dir
    assert _sampling_is_fixed(load_policy(out))
    got = evaluate(out, episodes=4, seed=2, deterministic=False, out=tmp_path / "e.csv")
    pd.testing.assert_frame_equal(got, _pettingzoo_evaluation(out, 4, 2, deterministic=False),
                                  check_exact=False, rtol=1e-9, atol=0)
    gated = tmp_path / "ic3net-gated"
    torch.set_num_threads(1)
    reprolib.train("ic3net-gated", profile="smoke", seed=0, out=gated, profile_overrides={"episodes": 1, "steps": 10})
    assert not _sampling_is_fixed(load_policy(gated))
    got = evaluate(gated, episodes=2, seed=1, deterministic=False, out=tmp_path / "g.csv")
    pd.testing.assert_frame_equal(got, _pettingzoo_evaluation(gated, 2, 1, deterministic=False),
                                  check_exact=False, rtol=1e-9, atol=0)
