"""The guard's fast paths compute the same bits as its plain composition (reprolib.system.reachability).

``guard`` runs the cheap split test of the next and the current states as one call and, for few states, tests
all bisection points of the per-axis clip at once; both rely on every state's arithmetic reading only its own
column. The oracle here is the plain composition (separate tests, sequential bisection) of the same helpers,
on trajectories that the guard itself drives (random, often infeasible proposals; all N slots, so the exact
end-of-horizon paths run too).
"""
import numpy as np
import pytest

from reprolib.scenario import Scenario
from reprolib.system import reachability as R


def _plain_guard(scn, q, v, a, n):
    """``reachability.guard`` without its fast paths (the composition before they were added)."""
    g = R._Geo(scn)
    with np.errstate(all="ignore"):
        a_c = R._clip_ball(a, g.amax)
        ac = np.ascontiguousarray(a_c.T)
        q1, v1 = R._advance(q, v, ac, g.dt)
        ok, _, _ = R._member(g, q1, v1, n + 1, exact=False)
        last = np.flatnonzero(~ok & (n + 1 >= g.N - 1))
        if last.size:
            ok[last], _, _ = R._member(g, q1[:, last], v1[:, last], n[last] + 1, exact=True)
        out = ac.copy()
        recov = np.ones(len(n), dtype=bool)
        bad = np.flatnonzero(~ok)
        if bad.size:
            out[:, bad], recov[bad] = R._repair(g, q[:, bad], v[:, bad], ac[:, bad], n[bad])
    return out.T, a_c, recov


@pytest.mark.parametrize("copies", [1, 4])
def test_guard_fast_paths_are_bit_identical_to_the_plain_composition(copies, monkeypatch):
    scn = Scenario.paper()
    rng = np.random.default_rng(copies)
    P = copies * scn.num_uavs
    q = np.repeat(np.asarray(scn.uav_start, float)[:, None], P, axis=1)
    v = np.zeros((3, P))
    tables = 0
    table = R._bisect_table

    def counted(*a, **k):
        nonlocal tables
        tables += 1
        return table(*a, **k)
    monkeypatch.setattr(R, "_bisect_table", counted)
    for n in range(scn.num_slots):
        # proposals well beyond the ball and toward the box walls: many repairs, some brake-family states
        a = rng.uniform(-3.0, 3.0, (P, 3)) * scn.a_max
        slots = np.full(P, n)
        outs = {}
        for name, f, states in (("plain", _plain_guard, 0), ("table", R.guard, 10 ** 6), ("sequential", R.guard, 0)):
            monkeypatch.setattr(R, "_TABLE_STATES", states)
            outs[name] = f(scn, q, v, a, slots)
        for name in ("table", "sequential"):  # the default is one of them (by the number of states)
            for x, y in zip(outs["plain"], outs[name]):
                assert x.dtype == y.dtype and np.array_equal(x, y), (name, n)
        q, v = R._advance(q, v, np.ascontiguousarray(outs["plain"][0].T), scn.slot_duration)
    assert tables > 0


@pytest.mark.parametrize("states", [8, 64])
def test_guard_fast_paths_on_arbitrary_states(states, monkeypatch):
    """Random states (many unrecoverable: best effort; some near the end: exact tests), each path once."""
    scn = Scenario.paper()
    rng = np.random.default_rng(states)
    lo = np.array([scn.area_x[0], scn.area_y[0], scn.z_min])[:, None]
    hi = np.array([scn.area_x[1], scn.area_y[1], scn.z_max])[:, None]
    q = lo + (hi - lo) * rng.uniform(0.0, 1.0, (3, states))
    v = rng.uniform(-1.5, 1.5, (3, states)) * scn.v_max / np.sqrt(3.0)
    a = rng.uniform(-3.0, 3.0, (states, 3)) * scn.a_max
    n = rng.integers(0, scn.num_slots, states)
    best = []
    monkeypatch.setattr(R, "_best_effort", lambda *x, _f=R._best_effort: best.append(1) or _f(*x))
    outs = []
    for table_states in (0, 0, 10 ** 6):
        monkeypatch.setattr(R, "_TABLE_STATES", table_states)
        outs.append((_plain_guard if not outs else R.guard)(scn, q, v, a, n))
    for other in outs[1:]:
        for x, y in zip(outs[0], other):
            assert x.dtype == y.dtype and np.array_equal(x, y)
    assert best and not outs[0][2].all()  # the unrecoverable branch ran


def test_batch_stream_normals_are_fresh_copies_of_each_copys_sequence():
    """The read-ahead normals (always copied out, no overlap test) are generator b's sequence in order, in the
    environment's draw shapes (as ``sample_channels`` asks for them), each in its own memory (callers such as
    ``_rician_draw`` write into their draws)."""
    from reprolib.env.streams import BatchStreams, copy_seed_sequences

    batch = 4
    s = BatchStreams(copy_seed_sequences(5, batch))
    shapes = [(batch, 10, 10, 4, 2), (batch, 10, 4, 2), (batch, 64, 2), (batch, 10, 4, 2), (batch, 64, 2)] * 9
    draws = []
    for sh in shapes:
        d = s.standard_normal(sh)
        assert d.shape == sh and d.flags.c_contiguous and not np.shares_memory(d, s._buf)
        draws.append(d.copy())
    for b in range(batch):
        g = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(b,)))
        plain = np.concatenate([g.standard_normal(sh[1:]).ravel() for sh in shapes])
        assert np.array_equal(np.concatenate([d[b].ravel() for d in draws]), plain)


def test_paired_calls_equal_two_calls_bit_for_bit():
    """``_paired`` (one call on both argument sets side by side) against the two plain calls it replaces in
    the guard, on states with zeros, negative and huge values and mixed shapes ([3, P] with [P])."""
    scn = Scenario.paper()
    g = R._Geo(scn)
    rng = np.random.default_rng(7)
    P = 37
    v = rng.uniform(-1.5, 1.5, (3, P)) * scn.v_max
    v[:, :4] = 0.0
    d = rng.uniform(-2.0, 2.0, (3, P)) * 200.0
    m = rng.integers(0, scn.num_slots + 1, P).astype(float)
    m[:3] = [0.0, 1.0, 2.0]
    t = m * g.dt
    s0 = np.minimum(rng.uniform(0.0, 2.0, (3, P)), 1e6)
    s0[0, :5] = 0.0
    alpha = rng.uniform(0.0, 1.0, (3, P)) * scn.a_max * g.dt
    vel = rng.uniform(0.2, 1.0, (3, P)) * scn.v_max
    with np.errstate(all="ignore"):
        for kink in (0.0, g.kink):
            pair = R._paired(R._reach_root_at, (v, d, t, s0), (-v, -d, t, s0), g, kink)
            plain = (R._reach_root(g, v, d, t, kink, s0), R._reach_root(g, -v, -d, t, kink, s0))
            assert all(np.array_equal(x, y) for x, y in zip(pair, plain))
        for zero in (False, True):
            pair = R._paired(R.max_displacement, (v, m, alpha, vel), (-v, m, alpha, vel), g.dt, zero)
            plain = (R.max_displacement(v, m, alpha, vel, g.dt, zero), R.max_displacement(-v, m, alpha, vel, g.dt, zero))
            assert all(np.array_equal(x, y) for x, y in zip(pair, plain))
        # a scalar shared by both sets stays one scalar; [3, 1] columns are broadcast
        col = np.array([[0.5], [1.0], [2.0]])
        pair = R._paired(R.max_displacement, (v, m, col, 3.0), (-v, m, col, 3.0), g.dt, True)
        plain = (R.max_displacement(v, m, col, 3.0, g.dt, True), R.max_displacement(-v, m, col, 3.0, g.dt, True))
        assert all(np.array_equal(x, y) for x, y in zip(pair, plain))
