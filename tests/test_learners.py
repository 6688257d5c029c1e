"""Unit and oracle tests of the learner building blocks (nets, PPO maths, buffers, model, rollouts)."""
from __future__ import annotations

import collections
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from reprolib.learners.agent import ActorCritic, Dims, RunningMoments
from reprolib.learners.buffers import FifoBuffer
from reprolib.learners.config import ModelConfig
from reprolib.learners.methods import get_method
from reprolib.learners.model import LocalModel
from reprolib.learners.nets import StackedLinear, StackedLSTMCell, clip_grad_norm_per_group_
from reprolib.learners.ppo import (approx_kl, categorical_logp_entropy, gae, gaussian_logp_entropy,
                                   policy_loss, value_loss)
from reprolib.learners.reference import LoopActorCritic
from reprolib.learners.rollout import STATE_KEYS, branched_rollout, open_loop_error

torch.set_num_threads(1)  # as in training: tiny ops, and multi-threaded LAPACK stalls on a busy 2-core box


def gen(seed=0):
    return torch.Generator().manual_seed(seed)


# -- stacked layers vs. per-agent torch modules -------------------------------------------------------

def test_stacked_linear_equals_per_group_matmul():
    lin = StackedLinear(5, 7, 3, generator=gen())
    with torch.no_grad():
        lin.bias.normal_(generator=gen(1))
    x = torch.randn(5, 11, 7, generator=gen(2))
    y = lin(x)
    for g in range(5):
        ref = torch.nn.functional.linear(x[g], lin.weight[g].T, lin.bias[g, 0])
        torch.testing.assert_close(y[g], ref)


def test_stacked_init_is_orthogonal_per_group():
    lin = StackedLinear(4, 16, 16, generator=gen(), gain=2.0)
    for g in range(4):
        w = lin.weight[g].detach()
        torch.testing.assert_close(w.T @ w, 4.0 * torch.eye(16), atol=1e-4, rtol=0)


def test_stacked_lstm_equals_torch_lstmcell():
    G, d, H, N = 3, 5, 4, 6
    cell = StackedLSTMCell(G, d, H, generator=gen())
    with torch.no_grad():
        cell.bias.normal_(generator=gen(1))
    x, h, c = (torch.randn(G, N, k, generator=gen(i)) for i, k in ((2, d), (3, H), (4, H)))
    h2, c2 = cell(x, h, c)
    for g in range(G):
        ref = torch.nn.LSTMCell(d, H)
        with torch.no_grad():
            ref.weight_ih.copy_(cell.weight[g, :d].T)
            ref.weight_hh.copy_(cell.weight[g, d:].T)
            ref.bias_ih.copy_(cell.bias[g, 0])
            ref.bias_hh.zero_()
        rh, rc = ref(x[g], (h[g], c[g]))
        torch.testing.assert_close(h2[g], rh)
        torch.testing.assert_close(c2[g], rc)


@pytest.mark.parametrize("method", ["dppo", "ic3net", "ours-mf"])
def test_actor_critic_equals_per_agent_module_loop(method):
    U, dx, A, N = 4, 9, 2, 5
    ac = ActorCritic(get_method(method), Dims(U, dx, "box", A), generator=gen())
    ac.obs_rms.update(torch.randn(U, 50, dx, generator=gen(7)) * 3 + 1)
    loop = LoopActorCritic(ac)
    x = torch.randn(U, N, dx, generator=gen(1))
    st = {k: torch.randn(v.shape, generator=gen(2)) for k, v in ac.initial_state(N).items()}
    a = torch.randn(U, N, A, generator=gen(3))
    out = ac(x, st, action=a)
    lp, v, h = loop(x, st, a)
    torch.testing.assert_close(out["logp"], lp, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["value"], v, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["state"]["ah"], h, atol=1e-5, rtol=1e-5)


def test_agents_gradients_are_independent():
    U = 3
    ac = ActorCritic(get_method("ours-mf"), Dims(U, 6, "box", 2), generator=gen())
    st = {k: torch.randn(v.shape, generator=gen(3)) for k, v in ac.initial_state(4).items()}
    out = ac(torch.randn(U, 4, 6, generator=gen(1)), st, action=torch.randn(U, 4, 2, generator=gen(2)))
    (out["logp"][1].mean() + out["value"][1].pow(2).mean()).backward()
    for p in ac.agent_parameters():
        assert p.grad is not None
        assert torch.all(p.grad[[0, 2]] == 0), "agent 1's loss leaked into agents 0/2"
        assert torch.any(p.grad[1] != 0)


def test_per_group_clip_equals_torch_clip_on_each_agent():
    torch.manual_seed(0)
    ps = [torch.nn.Parameter(torch.zeros(3, 4, 5)), torch.nn.Parameter(torch.zeros(3, 1, 2))]
    grads = [torch.randn(p.shape) * s for p, s in zip(ps, (3.0, 0.1))]
    for p, g in zip(ps, grads):
        p.grad = g.clone()
    norms = clip_grad_norm_per_group_(ps, 1.0)
    for u in range(3):
        sub = [torch.nn.Parameter(torch.zeros_like(g[u])) for g in grads]
        for s, g in zip(sub, grads):
            s.grad = g[u].clone()
        n = torch.nn.utils.clip_grad_norm_(sub, 1.0)
        assert math.isclose(norms[u].item(), n.item(), rel_tol=1e-5)
        for s, p in zip(sub, ps):
            torch.testing.assert_close(p.grad[u], s.grad, atol=1e-6, rtol=1e-5)


# -- PPO maths ---------------------------------------------------------------------------------------------

def gae_literal(r, v, vn, d, gamma, lam):
    """Eq. (gae) written out: double sum with the product of (1 - d) and truncation at the sequence end."""
    T = len(r)
    delta = [r[t] + gamma * (1 - d[t]) * vn[t] - v[t] for t in range(T)]
    out = []
    for t in range(T):
        s = 0.0
        for ell in range(T - t):
            prod = 1.0
            for j in range(ell):
                prod *= 1 - d[t + j]
            s += (gamma * lam) ** ell * prod * delta[t + ell]
        out.append(s)
    return np.array(out)


@settings(max_examples=25, deadline=None)
@given(T=st.integers(1, 12), gamma=st.floats(0, 1), lam=st.floats(0, 1), seed=st.integers(0, 10_000))
def test_gae_equals_literal_sum(T, gamma, lam, seed):
    rng = np.random.default_rng(seed)
    r, v, vn = rng.normal(size=(3, T))
    d = (rng.random(T) < 0.3).astype(float)
    adv, ret = gae(*(torch.tensor(a, dtype=torch.float64) for a in (r, v, vn, d)), gamma, lam)
    ref = gae_literal(r, v, vn, d, gamma, lam)
    np.testing.assert_allclose(adv.numpy(), ref, atol=1e-10)
    np.testing.assert_allclose(ret.numpy(), ref + v, atol=1e-10)


def test_gae_limits():
    rng = np.random.default_rng(0)
    r, v, vn = (torch.tensor(a) for a in rng.normal(size=(3, 8)))
    d = torch.zeros(8)
    adv0, _ = gae(r, v, vn, d, 0.9, 0.0)  # lambda = 0: one-step TD residual
    torch.testing.assert_close(adv0, r + 0.9 * vn - v)
    dT = torch.zeros(8)
    dT[-1] = 1.0  # lambda = 1 with termination at the end and V = 0: discounted reward-to-go
    z = torch.zeros(8, dtype=r.dtype)
    adv1, _ = gae(r, z, z, dT.to(r.dtype), 0.9, 1.0)
    ref = torch.tensor([sum(0.9 ** k * r[t + k].item() for k in range(8 - t)) for t in range(8)], dtype=r.dtype)
    torch.testing.assert_close(adv1, ref)


def test_branch_end_stops_bootstrap():
    # d = 1 at the last step: the last advantage is r - V, whatever V(s_{T}) is
    r, v, vn = torch.tensor([1.0, 2.0]), torch.tensor([0.5, 0.25]), torch.tensor([9.0, 1e6])
    adv, ret = gae(r, v, vn, torch.tensor([0.0, 1.0]), 0.99, 0.95)
    assert adv[1].item() == pytest.approx(2.0 - 0.25)
    assert adv[0].item() == pytest.approx(1.0 + 0.99 * 9.0 - 0.5 + 0.99 * 0.95 * 1.75)


def test_clipped_surrogate_closed_form():
    logp_old = torch.zeros(4)
    ratio = torch.tensor([0.5, 0.9, 1.1, 1.5])
    adv = torch.tensor([1.0, 1.0, -1.0, 1.0])
    logp = torch.log(ratio).requires_grad_(True)
    loss, clipfrac = policy_loss(logp, logp_old, adv, 0.2)
    # per element: max(-rho A, -clip(rho) A)
    ref = torch.tensor([-0.5, -0.9, 1.1, -1.2]).mean()
    assert loss.item() == pytest.approx(ref.item())
    assert clipfrac.item() == pytest.approx(0.5)
    loss.backward()
    g = logp.grad * 4
    assert g[3].item() == 0.0  # clipped with A > 0 above 1 + eps: no gradient
    assert g[0].item() == pytest.approx(-0.5)  # unclipped branch is the max for rho < 1 - eps, A > 0


def test_value_loss_and_kl():
    v, R = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 4.0])
    assert value_loss(v, R).item() == pytest.approx((1 + 4) / 2)
    assert value_loss(v, R, scale=0.5).item() == pytest.approx(1.25)
    lp_old = torch.log(torch.tensor([0.2, 0.8]))
    assert approx_kl(lp_old, lp_old).item() == 0.0
    # estimator is unbiased for KL(old||new) when averaging over samples from old: check one Bernoulli
    p, q = 0.3, 0.6
    kl = p * math.log(p / q) + (1 - p) * math.log((1 - p) / (1 - q))
    lr_ = torch.tensor([math.log(q / p), math.log((1 - q) / (1 - p))])
    w = torch.tensor([p, 1 - p])
    est = (w * ((lr_.exp() - 1) - lr_)).sum().item()
    assert est == pytest.approx(kl, rel=1e-6)


def test_distributions_match_torch():
    g = gen()
    mean, log_std, a = torch.randn(3, 5, 2, generator=g), torch.randn(3, 1, 2, generator=g) * 0.3, torch.randn(3, 5, 2, generator=g)
    lp, ent = gaussian_logp_entropy(a, mean, log_std.expand_as(mean))
    d = torch.distributions.Normal(mean, log_std.exp().expand_as(mean))
    torch.testing.assert_close(lp, d.log_prob(a).sum(-1))
    torch.testing.assert_close(ent, d.entropy().sum(-1))
    logits, act = torch.randn(3, 5, 4, generator=g), torch.randint(0, 4, (3, 5), generator=g)
    lp, ent = categorical_logp_entropy(act, logits)
    c = torch.distributions.Categorical(logits=logits)
    torch.testing.assert_close(lp, c.log_prob(act))
    torch.testing.assert_close(ent, c.entropy())


# -- buffers and statistics ----------------------------------------------------------------------------------

@settings(max_examples=20, deadline=None)
@given(cap=st.integers(1, 40), sizes=st.lists(st.integers(1, 25), min_size=1, max_size=8))
def test_fifo_buffer_matches_deque(cap, sizes):
    buf = FifoBuffer(cap, 2)
    ref = [collections.deque(maxlen=cap) for _ in range(2)]
    k = 0
    for it, n in enumerate(sizes):
        vals = torch.arange(k, k + n, dtype=torch.float32)
        rows = {"v": torch.stack([vals, -vals]), "w": torch.stack([vals, vals]).unsqueeze(-1).repeat(1, 1, 3)}
        buf.push(rows, it)
        for u, sgn in enumerate((1, -1)):
            ref[u].extend((sgn * vals).tolist())
        k += n
    assert len(buf) == len(ref[0])
    got = buf.gather(buf.positions())["v"]
    for u in range(2):
        assert sorted(got[u].tolist()) == sorted(ref[u])
    newest = buf.positions(len(sizes) - 1)
    last = min(sizes[-1], cap)
    assert sorted(buf.gather(newest)["v"][0].tolist()) == list(map(float, range(k - last, k)))


def test_running_moments_matches_numpy():
    rm = RunningMoments(2, 3)
    rng = np.random.default_rng(0)
    chunks = [rng.normal(2, 3, size=(2, n, 3)) for n in (5, 17, 1, 40)]
    for c in chunks:
        rm.update(torch.tensor(c))
    allx = np.concatenate(chunks, axis=1)
    np.testing.assert_allclose(rm.mean.numpy()[:, 0], allx.mean(1), rtol=1e-10)
    np.testing.assert_allclose(rm.var.numpy()[:, 0], allx.var(1), rtol=1e-10)


# -- local model and branched rollouts -------------------------------------------------------------------

def _linear_system(n, gen_):
    x = torch.randn(2, n, 3, generator=gen_)
    a = torch.rand(2, n, 1, generator=gen_) * 2 - 1
    A = torch.tensor([[0.9, 0.1, 0.0], [0.0, 0.95, 0.1], [0.05, 0.0, 0.9]])
    xn = x @ A.T + 0.3 * a
    r = -(x ** 2).sum(-1, keepdim=True) + 0.1 * a
    return x, a, xn, r


def test_model_fit_learns_linear_dynamics():
    g = gen()
    model = LocalModel(2, 3, 1, 1, ModelConfig(hidden=32, lr=1e-2), generator=g)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    x, a, xn, r = _linear_system(1000, g)
    model.update_stats(x, a, xn, r)
    xv, av, xnv, rv = _linear_system(500, gen(9))
    before = model.loss(xv, av, xnv, rv)[0].detach()
    for i in range(300):
        idx = torch.randint(0, 1000, (64,), generator=g)
        loss = model.loss(x[:, idx], a[:, idx], xn[:, idx], r[:, idx])[0].sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = model.loss(xv, av, xnv, rv)[0].detach()
    assert torch.all(after < 0.05 * before), (before, after)
    pred, pr = model.predict(xv, av)
    assert ((pred - xnv) ** 2).mean() < 0.05 * xnv.var()
    err = open_loop_error(model, ActorCritic(get_method("dppo"), Dims(2, 3, "box", 1), generator=g),
                          torch.stack([xv[:, :50], xnv[:, :50]], 2), av[:, :50].unsqueeze(2))
    assert err.shape == (2, 50, 2) and torch.all(err[..., 0] == 0) and err[..., 1].mean() < 0.1


class _ExactModel(LocalModel):
    """Model with known dynamics x' = x + 1, r = slot-independent constant, for index checks."""

    def predict(self, x, a):
        return x + 1.0, torch.full(x.shape[:-1] + (self.n_reward,), 2.0)


@pytest.mark.parametrize("horizon", [None, 6])
def test_branched_rollout_structure(horizon):
    U, T, branches = 2, 4, 3
    g = gen()
    ac = ActorCritic(get_method("ours-mf"), Dims(U, 3, "box", 1), generator=g)
    model = _ExactModel(U, 3, 1, 1, ModelConfig(), generator=g)
    slots = torch.tensor([[0.0, 4.0]]).expand(U, 2)  # second anchor: 2 steps left before N = 6
    anchors = {"x": torch.zeros(U, 2, 3), "slot": slots, **ac.initial_state(2)}
    rows = branched_rollout(ac, model, anchors, T=T, branches=branches, gamma=0.9, lam=0.8, generator=g,
                            horizon=horizon, bootstrap_branch_end=False)
    n_expected = 2 * branches * T if horizon is None else branches * T + branches * 2
    assert rows["x"].shape[:2] == (U, n_expected)
    # states advance by exactly one model step per branch step
    torch.testing.assert_close(rows["x"][..., 0], rows["t"])
    # every branch ends with d = 1, at its last step or at the real episode end
    ends = rows["done"].sum(1)
    assert torch.all(ends == 2 * branches)
    last = rows["done"] == 1
    torch.testing.assert_close(rows["adv"][last], (rows["r"] - rows["value"])[last])  # no bootstrap


def test_branch_rows_carry_their_recurrent_state_and_bootstrap_the_end():
    U, n, T, branches, gamma, lam = 2, 3, 4, 2, 0.9, 0.8
    g = gen(3)
    ac = ActorCritic(get_method("ours-mf"), Dims(U, 3, "box", 1), generator=g)
    model = _ExactModel(U, 3, 1, 1, ModelConfig(), generator=g)
    anchors = {"x": torch.randn(U, n, 3, generator=g),
               **{k: torch.randn(v.shape, generator=g) for k, v in ac.initial_state(n).items()}}
    rows = branched_rollout(ac, model, anchors, T=T, branches=branches, gamma=gamma, lam=lam, generator=g,
                            bootstrap_branch_end=True)
    M = n * branches
    R = {k: v.reshape(U, M, T, *v.shape[2:]) for k, v in rows.items()}  # open-ended: every step is kept
    keys = [k for k in STATE_KEYS if k in rows]
    assert set(keys) == {"pi", "ah", "ac", "ch", "cc"}
    for k in keys:  # a branch starts from its anchor's stored state
        torch.testing.assert_close(R[k][:, :, 0], anchors[k].repeat_interleave(branches, dim=1))
    for t in range(T):
        # the state stored with model row t reproduces its log-prob and value ...
        out = ac(R["x"][:, :, t], {k: R[k][:, :, t] for k in keys}, action=R["a"][:, :, t])
        torch.testing.assert_close(out["logp"], R["logp"][:, :, t], atol=1e-5, rtol=0)
        torch.testing.assert_close(out["value"], R["value"][:, :, t], atol=1e-5, rtol=0)
        if t < T - 1:  # ... and is the state the networks produced at row t - 1
            for k in keys:
                torch.testing.assert_close(out["state"][k], R[k][:, :, t + 1])
    # bootstrap at the branch end: A_{T-1} = r + gamma V(s_T) - V(s_{T-1}), s_T = s_{T-1} + 1 (exact model),
    # V(s_T) from the recurrent state after step T - 1
    v_T = ac.value_only(R["x"][:, :, T - 1] + 1.0, out["state"])
    expected = 2.0 + gamma * v_T - R["value"][:, :, T - 1]
    assert torch.all(R["done"] == 0)
    torch.testing.assert_close(R["adv"][:, :, T - 1], expected, atol=1e-5, rtol=0)
    torch.testing.assert_close(R["ret"][:, :, T - 1], expected + R["value"][:, :, T - 1], atol=1e-5, rtol=0)
    # one step earlier the GAE recursion carries it: A_{T-2} = delta_{T-2} + gamma lam A_{T-1}
    d = 2.0 + gamma * R["value"][:, :, T - 1] - R["value"][:, :, T - 2]
    torch.testing.assert_close(R["adv"][:, :, T - 2], d + gamma * lam * expected, atol=1e-5, rtol=0)


def test_rollout_cppo_centralised_model_shapes():
    U = 3
    g = gen()
    ac = ActorCritic(get_method("cppo"), Dims(U, 5, "box", 2), generator=g)
    model = LocalModel(1, 5, U * 2, U, ModelConfig(hidden=8), generator=g)
    anchors = {"x": torch.randn(1, 4, 5, generator=g).expand(U, 4, 5), "slot": torch.zeros(U, 4), **ac.initial_state(4)}
    rows = branched_rollout(ac, model, anchors, T=2, branches=2, gamma=0.9, lam=0.9, generator=g)
    assert rows["x"].shape == (U, 16, 5)
    torch.testing.assert_close(rows["x"][0], rows["x"][2])  # one global state shared by all agents
    assert rows["r"].shape == (U, 16)


def _filled(cap=10, pushes=4, n=4):
    """A buffer with ``pushes`` iterations of ``n`` rows each; x_next is the next row's x within a push."""
    buf = FifoBuffer(cap, 2)
    for it in range(pushes):
        x = torch.arange(it * n, (it + 1) * n, dtype=torch.float32).expand(2, n).unsqueeze(-1).contiguous()
        xn = x + 1
        xn[:, -1] = -1.0  # the push's last row ends an episode: its successor is another episode's start
        buf.push({"x": x, "x_next": xn, "adv": x * 10}, it)
    return buf


def test_buffer_keep_from_keeps_order_after_wrapping():
    buf = _filled()  # 16 rows into 10: iterations 1 (rows 4..7, partly overwritten), 2, 3 remain
    pos = buf.chronological()
    assert buf.data["x"][0, pos, 0].tolist() == list(range(6, 16))
    buf.keep_from(2)
    assert len(buf) == 8 and buf.data["x"][0, buf.positions(), 0].tolist() == list(range(8, 16))
    buf.push({k: v[:, :1] for k, v in buf.gather(buf.positions()[:1]).items()}, 4)
    assert buf.data["x"][0, buf.positions(), 0].tolist() == list(range(8, 16)) + [8]


def test_buffer_checkpoint_stores_only_what_is_read_again():
    buf = _filled(cap=64)
    sd = buf.state_dict(recent_fields=("adv",), min_iteration=3, successor=("x_next", "x"))
    assert sd["data"]["x"].shape[1] == 16 and "adv" not in sd["data"] and "x_next" not in sd["data"]
    assert len(sd["sparse"]["adv"][0]) == 4 and len(sd["sparse"]["x_next"][0]) == 4  # recent rows; episode ends
    back = FifoBuffer(1, 1)
    back.load_state_dict(sd)
    pos = buf.positions()
    for k in ("x", "x_next"):
        torch.testing.assert_close(back.gather(pos, [k])[k], buf.gather(pos, [k])[k], rtol=0, atol=0)
    recent = buf.positions(3)
    torch.testing.assert_close(back.gather(recent, ["adv"])["adv"], buf.gather(recent, ["adv"])["adv"])
    assert torch.all(back.gather(buf.positions()[:4], ["adv"])["adv"] == 0)  # never read again: not stored
    assert back.data["x"].shape[1] == buf.data["x"].shape[1] and back.head == buf.head


def _pushes(buf, iterations=5, n=4, U=3, seed=0):
    """``iterations`` pushes of ``n`` rows: ``x`` the same for every agent, ``y`` per agent."""
    g = torch.Generator().manual_seed(seed)
    for it in range(iterations):
        x = torch.randn(1, n, 2, generator=g).expand(U, n, 2)
        buf.push({"x": x, "y": torch.randn(U, n, 3, generator=g)}, it)
    return buf


def test_shared_fields_are_stored_once_and_read_back_as_per_agent_copies():
    shared, plain = _pushes(FifoBuffer(10, 3, shared=("x",))), _pushes(FifoBuffer(10, 3))  # 20 rows into 10
    assert shared.data["x"].shape[0] == 1 and plain.data["x"].shape[0] == 3 and shared.data["y"].shape[0] == 3
    g = torch.Generator().manual_seed(1)
    for idx in (torch.randint(0, 10, (7,), generator=g), torch.randint(0, 10, (3, 7), generator=g)):
        a, b = shared.gather(idx), plain.gather(idx)
        for k in ("x", "y"):
            assert torch.equal(a[k], b[k]) and a[k].is_contiguous() and a[k].stride() == b[k].stride(), k
    for buf in (shared, plain):
        buf.keep_from(3)
    pos = plain.positions()
    assert torch.equal(shared.gather(pos)["x"], plain.gather(pos)["x"])
    # checkpoints: a shared one, and one written before the field was shared, both load into a shared buffer
    for sd in (shared.state_dict(), plain.state_dict()):
        back = FifoBuffer(1, 1, shared=("x",))
        back.load_state_dict(sd)
        assert back.data["x"].shape[0] == 1 and torch.equal(back.gather(pos)["x"], plain.gather(pos)["x"])
    with pytest.raises(ValueError, match="'x' is declared shared"):
        shared.push({"x": torch.randn(3, 2, 2), "y": torch.randn(3, 2, 3)}, 9)


def test_cppo_stores_the_global_state_and_joint_action_once_without_changing_a_number(monkeypatch):
    from reprolib.learners import learner as learner_mod
    from reprolib.learners.methods import get_method
    from reprolib.learners.toy import SwarmEnv
    from reprolib.learners.train import Learner
    from reprolib.learners.vec import make_core

    def run():
        core = make_core(lambda: SwarmEnv(num_agents=3, kappa=1, horizon=8), 2)
        lr = Learner(get_method("cppo-mb", model__steps=3, rollout__warmup_episodes=0), core, seed=4, steps=8,
                     total_iterations=3)
        return lr, [lr.run_iteration() for _ in range(3)]

    lr, rows = run()
    assert {k for k, v in lr.DE.data.items() if v.shape[0] == 1} == {"x", "x_next", "ja"}
    assert {k for k, v in lr.DM.data.items() if v.shape[0] == 1} == {"x", "ja"}  # model rows were pushed
    monkeypatch.setattr(learner_mod, "CENTRAL_SHARED_FIELDS", ())
    lr_plain, rows_plain = run()
    assert all(v.shape[0] == 3 for v in lr_plain.DE.data.values())
    assert repr(rows) == repr(rows_plain)  # every episode and per-agent record, exactly (repr: NaN == NaN)
