"""Solver competitors (reprolib.competitors): SCA bounds, Dinkelbach, BCD/SCA plans, records, registry.

Each check is against something independent of the solver: the true term at random points (bounds),
the one scorer (feasibility, monotonicity) and a grid search of the same tiny problem (optimality).
"""
import dataclasses
import warnings

import numpy as np
import pandas as pd
import pytest

from reprolib import methods
from reprolib.competitors import SolverConfig, bcd, blocks, bounds, model, runner, sca
from reprolib.competitors.dinkelbach import dinkelbach
from reprolib.scenario import Scenario
from reprolib.system import channels, geometry, kinematics, objective, offloading
from reprolib.validation import ConfigError


def _small():
    """2 UAVs, 2 UEs, 12 slots: every solver block is exercised in well under a second."""
    return Scenario.paper().replace(num_uavs=2, num_ues=2, num_slots=12, uav_end=(80.0, 60.0, 20.0), kappa=1)


# ----------------------------------------------------------------------------- SCA surrogates
def test_rate_lower_bound_is_global_and_tight():
    rng = np.random.default_rng(1)
    for _ in range(20):
        gain, a = 10 ** rng.uniform(2, 9), rng.uniform(0.5, 2.0)
        p = np.append(rng.uniform(-500, 500, 2), 0.0)
        q_r = np.append(rng.uniform(-500, 500, 2), rng.uniform(10, 200))
        q = np.column_stack([rng.uniform(-800, 800, (500, 2)), rng.uniform(1, 300, 500)])
        true = bounds.rate(np.sum((q - p) ** 2, -1), gain, a)
        lb = bounds.rate_lower_bound(q, p, q_r, gain, a)
        assert np.all(lb <= true + 1e-9 * np.abs(true))
        assert bounds.rate_lower_bound(q_r, p, q_r, gain, a) == pytest.approx(bounds.rate(np.sum((q_r - p) ** 2), gain, a))


def test_rate_slope_matches_finite_difference():
    d2, g, a = 1.7e4, 3.2e7, 1.1
    h = 1e-3 * d2
    fd = (bounds.rate(d2 + h, g, a) - bounds.rate(d2 - h, g, a)) / (2 * h)
    assert bounds.rate_slope(d2, g, a) == pytest.approx(fd, rel=1e-6)


def test_inv_speed_bound_is_global_and_tight():
    rng = np.random.default_rng(2)
    v_r = rng.normal(size=(200, 3)) * 10
    v = rng.normal(size=(200, 3)) * 10
    ub = bounds.inv_speed_upper_bound(v, v_r, floor=0.1)
    true = 1.0 / np.maximum(np.linalg.norm(v, axis=-1), 0.1)
    assert np.all(ub >= true - 1e-12)
    assert np.allclose(bounds.inv_speed_upper_bound(v_r, v_r, floor=0.1), 1 / np.linalg.norm(v_r, axis=-1))


def test_numerator_minorizer_is_global_and_tight():
    rng = np.random.default_rng(3)
    L = 2e5
    o = rng.uniform(0, 5e5, 1000)
    o_r = rng.uniform(0, 5e5, 1000)
    assert np.all(bounds.numerator_minorizer(o, o_r, L) <= np.maximum(L, o))
    assert np.allclose(bounds.numerator_minorizer(o_r, o_r, L), np.maximum(L, o_r))


def test_los_model_snr_is_a_power_of_the_distance():
    """The rate bounds assume gamma = g D^(-alpha/2): exact on the LoS-limit model (draws = 0) with MRC."""
    scn = _small()
    q, _, _ = kinematics.straight_line_plan(scn)
    snr, d2 = model.offload_gains(scn, q, draws=0)
    g = snr * d2 ** (scn.alpha_ue_uav / 2)
    assert np.allclose(g, g.flat[0], rtol=1e-9)


@pytest.mark.parametrize("preset", ["paper", "coupled"])
def test_model_rate_is_the_sample_mean_the_scorer_gives(preset):
    """offload_snr's rate B log2(1 + gamma) is the mean over the model's draws of the rate the one scorer
    computes on each draw (checked through the bits of a plan too small for C13 to cut), and it estimates
    the expected rate: within 5 standard errors (of a mean of MODEL_DRAWS draws) of the mean over 400
    independent draws of the same channel law, on every link."""
    scn = Scenario.preset(preset).replace(num_uavs=2, num_ues=2, num_slots=12, uav_end=(80.0, 60.0, 20.0))
    plan = objective.reference_plan(scn)
    plan = plan.replace(tau_o=plan.tau_o * 1e-3)
    snr, _ = model.offload_gains(scn, plan.q)
    res = model.score_model(scn, plan)
    assert np.allclose(res.l_o, plan.tau_o * scn.bandwidth * np.log2(1 + snr), rtol=1e-9)
    w = geometry.ue_positions(scn, np.arange(1, scn.num_slots + 1))
    ch = channels.sample_channels(model.model_scenario(scn, 1), np.broadcast_to(plan.q[1:], (400,) + plan.q[1:].shape),
                                  w, np.random.default_rng(123))
    rate = np.log2(1 + offloading.snr_uav(model.model_scenario(scn, 1), ch.h_uk, h_ju=ch.h_ju))
    se = rate.std(axis=0) / np.sqrt(model.MODEL_DRAWS)
    assert np.all(np.abs(np.log2(1 + snr) - rate.mean(axis=0)) <= 5 * se)
    assert np.any(np.abs(np.log2(1 + snr) - rate.mean(axis=0)) > 0.01 * se)  # a sample mean, not the 400-draw one


def test_sample_average_model_keeps_the_coupled_sinr():
    """On the coupled preset (MMSE against the jammer) the LoS limit is far below the fading SINR, the
    sample-average model is not (paper/investigations/solvers-on-coupled.md: 0.65 vs 33.6 dB median)."""
    scn = Scenario.preset("coupled")
    plan = objective.reference_plan(scn)
    env = model.score_env(scn, plan, 0, 1)[1].snr_uav
    db = lambda x: 10 * np.log10(np.median(x))  # noqa: E731
    assert abs(db(model.offload_gains(scn, plan.q)[0]) - db(env)) < 1.0
    assert db(model.offload_gains(scn, plan.q, draws=0)[0]) < db(env) - 20.0


@pytest.mark.parametrize("admission", ["cap", "cap-relay"])
def test_time_shares_respect_the_environments_admission_rule(admission):
    """The time-share LP offloads per UAV and slot at most what the environment admits (model.admission_caps)
    at the model's rates: the rule its plans are scored under (on the paper preset ``cap`` binds: the
    reference plan offloads more than the on-board CPU computes in a slot)."""
    scn = _small().replace(admission=admission)
    prob = blocks.Problem.of(scn)
    st = blocks.start(prob)
    new = blocks.time_shares(prob, st, st.ee)
    assert new is not st
    snr, _ = model.offload_gains(scn, new.plan.q)
    l_o = new.plan.tau_o * scn.bandwidth * np.log2(1 + snr)
    cap = model.admission_caps(scn, new.result.l_r_capacity)
    assert np.all(l_o.sum(axis=-1, keepdims=True)[:-1] <= cap[:-1] * (1 + 1e-3))  # LP: LoS relay rate, scorer: mean
    ref = objective.reference_plan(scn)
    assert np.any(ref.tau_o * scn.bandwidth * np.log2(1 + model.offload_gains(scn, ref.q)[0]) > cap.max())


def test_mean_result_averages_bits_and_energy():
    """The model's EE is mean counted bits / mean energy over the draws, and its bits are C13-feasible."""
    scn = _small()
    plan = objective.reference_plan(scn)
    res = model.score_model(scn, plan)
    batch = objective.Plan(**{f.name: model._tile(getattr(plan, f.name), 3) for f in dataclasses.fields(plan)})
    per = model.score(scn, batch, np.random.default_rng(5))
    m = model.mean_result(per)
    assert float(m.ee) == pytest.approx(float(np.mean(per.ee * per.total_energy) / np.mean(per.total_energy)), rel=1e-12)
    assert np.allclose(m.l_o, per.l_o.mean(axis=0))
    assert objective.check_constraints(scn, plan, res)["C13"] <= model.TOLERANCES["C13"]


# ----------------------------------------------------------------------------- solvers
@pytest.fixture(scope="module")
def solved():
    scn = _small()
    return scn, {"sca": sca.solve(scn, SolverConfig(max_outer=4, max_inner=2)),
                 "dinkelbach-bcd": bcd.solve(scn, SolverConfig(max_outer=10, max_inner=2))}


@pytest.mark.parametrize("method", ["sca", "dinkelbach-bcd"])
def test_objective_non_decreasing_and_final_plan_feasible(solved, method):
    scn, runs = solved
    state, trace = runs[method]
    ee = [r["ee"] for r in trace]
    assert all(b >= a * (1 - 1e-12) for a, b in zip(ee, ee[1:])), ee
    assert ee[-1] > ee[0]  # the iterations improve on the reference plan
    res = model.score_model(scn, state.plan)
    viol = objective.check_constraints(scn, state.plan, res)
    assert all(viol[c] <= model.TOLERANCES[c] for c in viol), {c: v for c, v in viol.items() if v > 0}


def test_dinkelbach_lambda_monotone_and_gap_vanishes(solved):
    scn, runs = solved
    _, trace = runs["dinkelbach-bcd"]
    rows = [r for r in trace if r["phase"] == "dinkelbach"]
    lam = [r["lambda"] for r in rows] + [rows[-1]["ee"]]
    assert all(b >= a for a, b in zip(lam, lam[1:]))
    assert all(r["F"] >= 0 for r in rows)
    f = [r["F"] for r in rows]
    assert all(b < a for a, b in zip(f, f[1:]))  # R - lambda E -> 0 ...
    assert f[-1] <= 1e-3 * rows[-1]["bits"]  # ... down to 0.1 % of the bits within 10 updates


def _tiny(n_slots: int, **kw) -> Scenario:
    """U = K = 1, two RIS elements; the UE stands still near the path. The paper's problem as printed (C13,
    no admission rule): with the env's ``cap`` a slot admits only what the on-board CPU computes, and
    relaying could not compete with offloading."""
    base = dict(num_uavs=1, num_ues=1, ris_rows=2, ris_cols=1, num_slots=n_slots, kappa=0, admission="none",
                ue_positions=((12.0, 15.0),), ue_velocity=(0.0, 0.0), uav_end=(40.0, 0.0, 20.0))
    base.update(kw)
    return Scenario.paper().replace(**base)


def test_time_share_block_matches_grid_search():
    """N = 3, on-board CPU binding, jammer off: relaying slot-1 bits competes with offloading in slot 2."""
    scn = _tiny(3, slot_duration=4.0, cpu_uav=3e6, interference_model="none")
    prob = blocks.Problem.of(scn)
    st = blocks.start(prob)
    best, _ = dinkelbach(st, lambda s, lam: blocks.time_shares(prob, s, lam), max_iter=20, tol=1e-9)
    # grid over (tau_o[1], tau_o[2], tau_r[2]) with C10 in slot 2
    g = np.linspace(0.0, scn.slot_duration, 41)
    to1, to2, tr2 = (x.ravel() for x in np.meshgrid(g, g, g, indexing="ij"))
    keep = to2 + tr2 <= scn.slot_duration
    to1, to2, tr2 = to1[keep], to2[keep], tr2[keep]
    b = to1.size
    tau_o = np.zeros((b, 3, 1, 1))
    tau_r = np.zeros((b, 3, 1, 1))
    tau_o[:, 0, 0, 0], tau_o[:, 1, 0, 0], tau_r[:, 1, 0, 0] = to1, to2, tr2
    p = best.plan
    batch = objective.Plan(q=np.broadcast_to(p.q, (b,) + p.q.shape), v=np.broadcast_to(p.v, (b,) + p.v.shape),
                           a=np.broadcast_to(p.a, (b,) + p.a.shape), tau_o=tau_o, tau_r=tau_r,
                           power=np.broadcast_to(p.power, (b,) + p.power.shape),
                           refl=np.broadcast_to(p.refl, (b,) + p.refl.shape))
    res = model.score_model(scn, batch)
    viol = objective.check_constraints(scn, batch, res)
    ok = np.all([viol[c] <= model.TOLERANCES[c] for c in viol], axis=0)
    grid_best = float(res.ee[ok].max())
    assert best.ee >= 0.99 * grid_best
    assert best.ee <= grid_best * 1.05  # the grid is fine enough to come close to the optimum


def _grid_two_slots(scn: Scenario, refl, step: float, centre=None, half=None):
    """All plans of the N = 2 instance on a grid of A[0] (A[1] then hits q_F), full offloading time in slot 1."""
    dt = scn.slot_duration
    if centre is None:  # q[2] = q0 + 1.5 A0 dt^2 + A1 dt^2 / 2 with |A1| <= a_max: A0 in a ball of radius a_max / 3
        centre, half = (np.asarray(scn.uav_end) - scn.uav_start) / (1.5 * dt ** 2), scn.a_max / 3
    axes = [np.arange(c - half, c + half + 1e-9, step) for c in centre]
    a0 = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    q0 = np.asarray(scn.uav_start)
    q1 = q0 + 0.5 * a0 * dt ** 2
    v1 = a0 * dt
    a1 = 2.0 * (np.asarray(scn.uav_end) - q1 - v1 * dt) / dt ** 2
    b = a0.shape[0]
    q = np.stack([np.broadcast_to(q0, (b, 3)), q1, np.broadcast_to(scn.uav_end, (b, 3))], 1)[:, :, None, :]
    v = np.stack([np.zeros((b, 3)), v1, v1 + a1 * dt], 1)[:, :, None, :]
    a = np.stack([a0, a1], 1)[:, :, None, :]
    tau_o = np.zeros((b, 2, 1, 1))
    tau_o[:, 0] = dt
    plan = objective.Plan(q=q, v=v, a=a, tau_o=tau_o, tau_r=np.zeros_like(tau_o),
                          power=np.full_like(tau_o, scn.uav_power_max), refl=np.broadcast_to(refl, (b, 2, 2)))
    res = model.score_model(scn, plan)
    viol = objective.check_constraints(scn, plan, res)
    ok = np.all([viol[c] <= model.TOLERANCES[c] for c in viol], axis=0)
    i = int(np.argmax(np.where(ok, res.ee, -np.inf)))
    return float(res.ee[i]), a0[i]


@pytest.mark.parametrize("method", ["sca", "dinkelbach-bcd"])
def test_tiny_instance_within_one_percent_of_grid_search(method, monkeypatch):
    """U = K = 1, N = 2 (slot 1 offloads, slot 2 computes): the only freedom is A[0] and tau^o[1].
    On the LoS-limit model (MODEL_DRAWS = 0, solver and grid alike): the check is of the solver's
    optimality on a given model, and the sample-average model would cost the three grids 16 evaluations
    each (the time-share grid above runs on it)."""
    monkeypatch.setattr(model, "MODEL_DRAWS", 0)
    scn = _tiny(2, slot_duration=4.0, cpu_uav=1e11)
    cfg = SolverConfig(max_outer=30, max_inner=3, trust_radius=10.0, tol=1e-7)
    state, _ = runner.SOLVER_METHODS[method].solve(scn, cfg)
    best, a0, step = -np.inf, None, 0.02
    for _ in range(3):  # a grid, then two finer grids around its best point
        ee, a0 = _grid_two_slots(scn, state.plan.refl, step, centre=a0, half=None if a0 is None else 2 * step)
        best, step = max(best, ee), step / 10
    assert state.ee >= 0.99 * best


# ----------------------------------------------------------------------------- records, registry
def test_records_deterministic_and_resumed(tmp_path, monkeypatch):
    scn = _small()
    kw = dict(profile="smoke", seed=3, scenario=scn)
    r1 = runner.solve("sca", out=tmp_path / "a", **kw)
    r2 = runner.solve("sca", out=tmp_path / "b", **kw)
    for f in ("agents", "slots", "evaluations"):
        pd.testing.assert_frame_equal(getattr(r1, f), getattr(r2, f))
    pd.testing.assert_frame_equal(r1.episodes.drop(columns="seconds"), r2.episodes.drop(columns="seconds"))
    for f in ("episodes.csv", "agents.csv", "slots.csv", "evaluations.csv"):
        assert (tmp_path / "a" / f).read_text().count("\n") == (tmp_path / "b" / f).read_text().count("\n")
    monkeypatch.setattr(sca, "solve", lambda *a, **k: pytest.fail("a finished plan must be read back"))
    r3 = runner.solve("sca", out=tmp_path / "a", **kw)
    assert np.array_equal(r3.plan.q, r1.plan.q)
    for f in ("episodes", "agents", "slots", "evaluations"):  # floats read back exactly
        pd.testing.assert_frame_equal(getattr(r3, f), getattr(r1, f), check_exact=True)
    assert r1.agents["policy_loss"].isna().all() and r1.episodes["return"].isna().all()  # n/a, not invented
    r4 = runner.solve("sca", out=tmp_path / "a", **{**kw, "seed": 4})  # the plan has no seed: reused
    assert r4.config["seed"] == 4 and r4.evaluations["seed"].eq(4).all()
    assert not r4.evaluations["ee_bits_per_j"].equals(r1.evaluations["ee_bits_per_j"])  # its own episode
    with pytest.raises(ConfigError, match="different configuration"):
        runner.solve("sca", out=tmp_path / "a", method_overrides={"max_outer": 2}, **kw)


def test_evaluations_on_model_and_env_channels():
    scn = _small()
    state, _ = sca.solve(scn, SolverConfig(max_outer=1))
    rows = runner.evaluation_rows(scn, state.plan, seed=0)
    assert [r["channels"] for r in rows] == ["model", "env"]
    assert rows[0]["feasible"]
    again = runner.evaluation_rows(scn, state.plan, seed=0)
    other = runner.evaluation_rows(scn, state.plan, seed=1)
    assert again[1]["ee_bits_per_j"] == rows[1]["ee_bits_per_j"]
    assert other[1]["ee_bits_per_j"] != rows[1]["ee_bits_per_j"]
    assert rows[1]["energy_total_j"] == pytest.approx(rows[0]["energy_total_j"], rel=1e-3)  # flight dominates


def test_clarabel_solves_the_paper_scale_trajectory_step(monkeypatch):
    """The scaled trajectory step of the full paper scenario is solved by Clarabel itself (no fall-back)."""
    monkeypatch.setattr(blocks, "SOLVERS", ("CLARABEL",))
    prob = blocks.Problem.of(Scenario.paper())
    st = blocks.start(prob)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # cvxpy's canonicalisation-backend notice
        cand = blocks._trajectory_step(prob, st, st.ee, 100.0, "CLARABEL")
    assert cand is not None and model.feasible(prob.scn, cand.plan, cand.result)


def test_held_out_rows_depend_only_on_the_episode_reset_seed():
    scn = _small()
    plan = objective.reference_plan(scn)
    rows = runner.held_out_rows(scn, plan, [11, 12])
    assert [(r["episode"], r["env_seed"]) for r in rows] == [(0, 11), (1, 12)]
    assert rows[0]["ee_bits_per_j"] != rows[1]["ee_bits_per_j"]
    # the same episode of a core built with another seed (as the learners' PettingZoo evaluation env is)
    other = model.score_env(scn, plan, 12345, 12)[1].summary()
    assert other["ee_bits_per_joule"] == rows[1]["ee_bits_per_j"]


@pytest.mark.parametrize("admission", ["cap", "cap-relay", "none"])
def test_plans_on_fading_are_scored_under_the_environments_admission_rule(admission):
    """A plan that offloads more than a UAV can serve: admitted as the env admits, nothing is left to drop."""
    scn = _small().replace(admission=admission)
    ref = objective.reference_plan(scn)
    greedy = ref.replace(tau_o=ref.tau_o * 1.9)  # more than the CPU and the relay of the next slot take
    fading = model.env_fading(scn, 0, 12)
    raw = model.score(scn, greedy, fading())
    plan, res = model.score_env(scn, greedy, 0, 12)
    served = scn.cpu_uav * scn.slot_duration / scn.cycles_per_bit_uav + (
        np.concatenate([raw.l_r_capacity.sum(-1)[:-1], np.zeros((1, scn.num_uavs))]) if admission == "cap-relay" else 0.0)
    over = raw.l_o.sum(-1) > served * (1 + 1e-12)
    assert raw.dropped[:-1].sum() > 0  # the test plan does overload the UAVs
    if admission == "none":
        assert plan is greedy and res.ee == raw.ee
        return
    assert over.any() and (~over).any()
    np.testing.assert_allclose(res.l_o.sum(-1)[over], np.broadcast_to(served, over.shape)[over], rtol=1e-12)
    np.testing.assert_array_equal(plan.tau_o[~over], greedy.tau_o[~over])  # what fits is left alone
    if admission == "cap":  # what a UAV receives its CPU computes in the next slot: C13 drops nothing
        assert res.dropped[:-1].sum() <= 1e-6 * raw.dropped[:-1].sum()


def test_registry_runs_the_solvers():
    for mid in ("sca", "dinkelbach-bcd"):
        m = methods.get(mid)
        assert m.implemented and m.runner == "reprolib.competitors.runner:solve"
    rec = methods.run("dinkelbach-bcd", profile="smoke", scenario=_small())
    assert {"episode", "return", "ee", "lambda", "F"} <= set(rec.episodes.columns)
    with pytest.raises(ConfigError, match="not trained"):
        methods.run("sca", profile="smoke", scenario=_small(), episodes=3)


def test_bad_settings_are_named():
    with pytest.raises(ConfigError, match="SolverConfig.max_outer"):
        SolverConfig(max_outer=0)
    with pytest.raises(ConfigError, match="SolverConfig fields"):
        SolverConfig.for_profile("smoke", nonsense=1)
