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
from reprolib.learners.policy import EVAL_STREAM, evaluate, load_policy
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
