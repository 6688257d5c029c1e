"""Recurrent training (PPOConfig.chunk_len; paper/errata/learner-recurrent-training.toml).

Truncated BPTT: minibatches of chunks of consecutive steps, each from the LSTM state stored with its
first row. Fast structural checks: chunking, re-evaluation, gradient paths.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from reprolib.learners import algorithm
from reprolib.learners.buffers import FifoBuffer
from reprolib.learners.config import PPOConfig
from reprolib.learners.learner import Learner
from reprolib.learners.methods import get_method
from reprolib.learners.rollout import STATE_KEYS
from reprolib.learners.toy import SwarmEnv
from reprolib.learners.vec import make_core
from reprolib.validation import ConfigError


def _chunks_by_loop(t, it, L):
    """Literal chunking: walk the rows, start a chunk at a step multiple of L or wherever the step
    sequence or the iteration breaks, and cut at L rows."""
    chunks = []
    for i in range(len(t)):
        if not chunks or t[i] % L == 0 or t[i] != t[i - 1] + 1 or it[i] != it[i - 1] or len(chunks[-1]) == L:
            chunks.append([])
        chunks[-1].append(i)
    return chunks


@pytest.mark.parametrize("L", [1, 3, 4, 16])
def test_chunks_equal_a_literal_walk_over_the_rows(L):
    rng = np.random.default_rng(L)
    buf = FifoBuffer(50, 2)  # wraps: the oldest iterations are partly overwritten
    for it in range(6):
        n = int(rng.integers(5, 14))
        # several segments, some starting mid-trajectory
        t = np.concatenate([np.arange(s, s + k) for s, k in rng.integers([0, 1], [6, 8], size=(n, 2))])[:n]
        t_rows = torch.as_tensor(t, dtype=torch.float32).expand(2, n)
        buf.push({"t": t_rows.clone(), "v": torch.randn(2, n)}, it)
    for lo in (0, 3, 5):
        idx, mask = buf.chunks(lo, L)
        pos = buf.chronological()
        pos = pos[buf.iteration[pos] >= lo]
        want = _chunks_by_loop(buf.data["t"][0, pos].long().tolist(), buf.iteration[pos].tolist(), L)
        got = [idx[c][mask[c] > 0].tolist() for c in range(len(idx))]
        assert got == [pos[w].tolist() for w in want]
        assert torch.all(idx[mask == 0] == idx[:, :1].expand_as(idx)[mask == 0])  # padding repeats row 0


def _learner(method, steps=11, **over):
    core = make_core(lambda: SwarmEnv(num_agents=3, kappa=2, horizon=8), 2)
    return Learner(get_method(method, **over), core, seed=0, steps=steps, total_iterations=4)


@pytest.mark.parametrize("method", ["ours-mf", "dppo", "cppo", "ic3net-gated", "ours-mb"])
def test_sequence_forward_reproduces_the_behaviour_policy(method):
    # 11 steps per iteration on 8-slot episodes: chunks of 4 cross episode starts (state reset inside)
    over = {"ppo__chunk_len": 4}
    if method == "ours-mb":
        over.update(rollout__warmup_episodes=0, T=3, model__steps=5)
    lr = _learner(method, **over)
    lr.run_iteration()
    rows, _ = algorithm.collect(lr)
    lr.DE.push(rows, lr.iteration)
    mb_model = 0
    if lr.model is not None:
        algorithm.fit_model(lr, rows)
        assert algorithm.branch(lr, rows["x"].shape[1]) > 0
        mb_model = 32
    keys = ["x", "a", "logp", "value", "adv", "ret"] + [k for k in STATE_KEYS if k in lr.DE.data] + \
           (["g"] if "g" in lr.DE.data else [])
    seen = 0
    for b, out, mask in algorithm._chunk_minibatches(lr, lr.iteration, 64 - mb_model, mb_model, 2, keys):
        m = mask > 0
        torch.testing.assert_close(out["logp"][m], b["logp"][m], atol=1e-5, rtol=0)
        torch.testing.assert_close(out["value"][m], b["value"][m], atol=1e-5, rtol=0)
        seen += int(m.sum())
        break  # the first minibatch: the weights are still the behaviour policy's
    assert seen > 0


def test_gradient_flows_back_through_the_chunk_and_stops_at_episode_starts():
    lr = _learner("ours-mf")
    U, n, L = lr.U, 2, 5
    x = torch.randn(U, n, L, lr.dims.x_dim, requires_grad=True)
    stored = {k: torch.zeros(U, n, L, *v.shape[2:]) for k, v in lr.ac.initial_state(1).items()}
    action = torch.zeros(U, n, L, lr.dims.act_dim)
    reset = torch.zeros(n, L, dtype=torch.bool)
    reset[1, 2] = True  # chunk 1: an episode begins at step 2
    out = lr.ac.evaluate_sequence(x, stored, action, reset)
    out["logp"][:, :, -1].sum().backward()
    g = x.grad.abs().sum(-1)  # [U, n, L]
    assert torch.all(g[:, 0, :] > 0)                                    # back to the chunk's first step
    assert torch.all(g[:, 1, :2] == 0) and torch.all(g[:, 1, 2:] > 0)    # not across the episode start
    # the one-step forward from the stored state sees only its own step
    x1 = x.detach()[:, :, -1].clone().requires_grad_(True)
    lr.ac(x1, {k: v[:, :, -1] for k, v in stored.items()}, action=action[:, :, -1])["logp"].sum().backward()
    assert x1.grad is not None and torch.all(x1.grad.abs().sum(-1) > 0)


def test_mlp_trunk_and_chunk_len_one_take_the_one_step_path(monkeypatch):
    called = []
    monkeypatch.setattr(algorithm, "_chunk_minibatches", lambda *a, **k: called.append(1) or iter(()))
    for over in ({"ppo__chunk_len": 1}, {"net__trunk": "mlp"}):
        _learner("dppo", **over).run_iteration()
    assert not called
    _learner("dppo", ppo__chunk_len=8).run_iteration()
    assert called


@pytest.mark.parametrize("bad", [0, -2, 2.5, True])
def test_chunk_len_is_checked(bad):
    with pytest.raises(ConfigError, match="chunk_len"):
        PPOConfig(chunk_len=bad)


def _memory_return(chunk_len: int, seed: int, delay: int = 8) -> float:
    """Last-10-iteration mean return of dppo on CueMemoryEnv(delay), 100 iterations of 8 x 4 episodes."""
    from reprolib.learners.toy import CueMemoryEnv
    from reprolib.learners.train import train

    rec = train("dppo", lambda: CueMemoryEnv(delay), profile="smoke", seed=seed, episodes=100,
                profile_overrides={"num_envs": 8, "steps": 4 * (delay + 1)},
                method_overrides={"ppo__chunk_len": chunk_len, "net__hidden": 16, "ppo__epochs": 4,
                                  "ppo__lr": 1e-3})
    return float(np.nanmean(rec.episodes["return"].to_numpy()[-10:]))


@pytest.mark.slow
def test_chunked_training_learns_a_memory_task_that_one_step_training_does_not():
    # the answer depends on a cue seen 8 steps earlier, with noise in between: a memoryless policy
    # returns 0, a perfect one 1. Measured (seed 0): 0.96 with chunks of 16, 0.03 one-step. With a
    # delay of 4 one-step training still learned some memory through the shared weights (0.64, 0.97).
    # A few minutes per run.
    chunked, one_step = _memory_return(16, 0), _memory_return(1, 0)
    assert chunked >= 0.8 and one_step <= 0.3, (chunked, one_step)
