"""reprolib.paper.section5 / verdicts / report: the reductions of Section V and the claim verdicts."""
import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from reprolib.experiments import RunStore, code_version
from reprolib.experiments.grid import SMOKE_SWEEP, specs
from reprolib.experiments.results import sweep_values
from reprolib.paper import load_claims, section5 as s5, verdicts
from reprolib.validation import ConfigError


def test_smooth_is_a_trailing_mean():
    y = np.array([1.0, 3.0, 2.0, 6.0, 4.0])
    assert np.allclose(s5.smooth(y, 2), [1.0, 2.0, 2.5, 4.0, 5.0])
    assert s5.smoothing_window(2000 // 16) == 6 and s5.smoothing_window(3) == 1


def test_mean_ci_is_the_student_t_interval():
    x = np.array([1.0, 2.0, 4.0, 7.0])
    m, lo, hi = s5.mean_ci(x)
    ref = stats.t.interval(0.95, 3, loc=x.mean(), scale=stats.sem(x))
    assert np.isclose(m, 3.5) and np.allclose((lo, hi), ref)
    assert np.isnan(s5.mean_ci([5.0])[1]) and np.isnan(s5.mean_ci([])[0])


def test_episodes_to_90pct_and_roughness():
    e = np.arange(11)
    assert s5.episodes_to_90pct(e, e * 10.0) == 9.0          # 90 % of the way 0 -> 100 at episode 9
    assert s5.episodes_to_90pct(e, 100 - e * 10.0) == 9.0    # falling curves too
    assert np.isnan(s5.episodes_to_90pct(e, np.ones(11)))
    assert s5.curve_roughness(e * 2.0) == 0.0                 # a straight line has constant differences
    zig = np.array([0.0, 1.0, 0.0, 1.0, 0.0])
    assert np.isclose(s5.curve_roughness(zig), np.std([1, -1, 1, -1], ddof=1) / 1.0)


def _slots(xy, method="m", seed=0):
    n = len(xy)
    return pd.DataFrame({"run": f"{method}{seed}", "method": method, "seed": seed, "episode": 4, "slot": np.arange(n),
                         "agent": 0, "position_x": xy[:, 0], "position_y": xy[:, 1]})


def test_trajectory_measures_on_a_staircase_and_a_line():
    stair = np.array([[0, 0], [1, 0], [1, 1], [2, 1], [2, 2]], float) * 10
    line = np.array([[0, 0], [10, 10], [20, 20]], float)
    df = pd.concat([_slots(stair, "stair"), _slots(line, "line")])
    m = s5.trajectory_measures(df).set_index("method")
    assert np.isclose(m.loc["stair", "mean_turn_angle"], np.pi / 2)
    assert np.isclose(m.loc["stair", "excess_path_length"], 40 / np.hypot(20, 20) - 1)
    assert np.isclose(m.loc["line", "mean_turn_angle"], 0) and np.isclose(m.loc["line", "excess_path_length"], 0)
    assert m.loc["stair", "uav"] == 1  # 1-based like the paper


def test_checkpoint_table_windows_and_unreached_rows():
    ep = pd.DataFrame({"method": "a", "seed": 0, "episode": np.arange(100), "episode_reward": np.arange(100.0),
                       "ee": np.arange(100.0), "throughput": 1.0, "data_rate": 1.0, "energy": 1.0})
    ag = pd.DataFrame({"method": "a", "seed": 0, "episode": np.repeat(np.arange(100), 2), "agent": [0, 1] * 100,
                       "policy_loss": 1.0, "total_loss": 2.0})
    ct = s5.checkpoint_table(ep, ag).set_index("checkpoint")
    w = s5.smoothing_window(100)
    assert np.isclose(ct.loc[0, "ee"], np.mean(np.arange(w)))             # the first window
    assert np.isclose(ct.loc[100, "ee"], np.mean(np.arange(100 - w, 100)))  # the window ending after 100 episodes
    assert not ct.loc[200, "reached"] and np.isnan(ct.loc[200, "ee"]) and ct.loc[100, "policy_loss"] == 1.0
    solver = ep.assign(method="s", episode_reward=np.nan)
    cs = s5.checkpoint_table(solver, ag.iloc[:0])
    assert cs.reached.all() and (cs.ee == 99.0).all() and cs.policy_loss.isna().all() and not cs.trained.any()


def test_side_by_side_marks_missing_methods_na():
    ours = pd.DataFrame({"method": ["a", "a"], "seed": [0, 1], "ee": [1.0, 3.0]})
    paper = pd.DataFrame({"method": ["a", "b"], "metric": ["ee", "ee"], "value": [5.0, 6.0]})
    t = s5.side_by_side(ours, paper, ["method"], ["ee"]).set_index("method")
    assert t.loc["a", "ee"].startswith("5 | 2 ± ") and t.loc["b", "ee"] == "6 | n/a"
    assert np.isclose(t.loc["a", "ee_ci_high"] - 2, stats.t.ppf(0.975, 1) * np.std([1, 3], ddof=1) / np.sqrt(2))


def _wide(d):
    return pd.DataFrame(d, index=pd.Index(range(len(next(iter(d.values())))), name="order"))


@pytest.mark.parametrize("check,data,better,sign", [
    ({"kind": "better", "methods": ["a"], "than": ["b", "c"]}, {"a": [3], "b": [1], "c": [2]}, "higher", 1),
    ({"kind": "better", "methods": ["a"], "than": ["b"]}, {"a": [3], "b": [1]}, "lower", -1),
    ({"kind": "best", "method": "a", "among": ["a", "b"]}, {"a": [3, 1], "b": [1, 2]}, "higher", -1),
    ({"kind": "rank", "method": "a", "rank": 2, "among": ["a", "b", "c"]}, {"a": [2], "b": [3], "c": [1]}, "higher", 1),
    ({"kind": "order", "order": ["a", "b", "c"]}, {"a": [3], "b": [2], "c": [1]}, "higher", 1),
    ({"kind": "close", "method": "a", "reference": "b", "rel_tol": 0.1}, {"a": [1.05], "b": [1.0]}, "higher", 1),
    ({"kind": "close", "method": "a", "reference": "b", "rel_tol": 0.1}, {"a": [1.2], "b": [1.0]}, "higher", -1),
    ({"kind": "trend", "direction": "increasing"}, {"a": [1, 2, 3]}, "higher", 1),
    ({"kind": "trend", "direction": "increasing"}, {"a": [1, 3, 2]}, "higher", -1),
    ({"kind": "faster", "method": "a", "than": ["b"]}, {"a": [0, 5], "b": [0, 1]}, "higher", 1),
])
def test_margin_sign_is_the_check(check, data, better, sign):
    m = verdicts.margin(check, _wide(data), better)
    assert np.sign(m) == sign, m


def test_margin_values():
    assert np.isnan(verdicts.margin({"kind": "faster", "method": "a", "than": ["b"]}, _wide({"a": [1], "b": [0]}), "higher"))
    assert np.isnan(verdicts.margin({"kind": "trend", "direction": "increasing"}, _wide({"a": [1]}), "higher"))
    assert verdicts.margin({"kind": "better", "methods": ["a"], "than": ["b", "c"]},
                           _wide({"a": [3], "b": [1], "c": [2]}), "higher") == 1
    assert np.isclose(verdicts.margin({"kind": "close", "method": "a", "reference": "b", "rel_tol": 0.1},
                                      _wide({"a": [1.05], "b": [1.0]}), "higher"), 0.05)
    dim = pd.DataFrame({"a": [1.0, 3.0, 5.0, 5.5]}, index=pd.Index([1, 2, 4, 8], name="order"))
    assert np.isclose(verdicts.margin({"kind": "diminishing", "knee": 4}, dim, "higher"), (4 / 3) - (0.5 / 4))
    spread = _wide({"a": [1.0], "b": [2.0]})  # stat std: smaller spread is better even for a 'higher' metric
    assert verdicts.margin({"kind": "better", "methods": ["a"], "than": ["b"], "stat": "std"}, spread, "higher") == 1


def _values(a, b):
    rows = [{"method": "a", "seed": i, "order": 0, "value": v} for i, v in enumerate(a)]
    return pd.DataFrame(rows + [{"method": "b", "seed": i, "order": 0, "value": v} for i, v in enumerate(b)])


def test_verdict_rule_from_data():
    claim = {"id": "x", "check": {"kind": "better", "metric": "ee", "methods": ["a"], "than": ["b"], "stat": "mean"}}
    kw = dict(scenario="paper", results_profile="smoke")
    clear = verdicts.verdict(claim, _values([10, 11, 12, 10.5], [1, 2, 1.5, 1]), "higher", **kw)
    assert clear.verdict == "holds" and clear.ci_low > 0 and clear.seeds == 4
    noisy = verdicts.verdict(claim, _values([10, 0, 20, 1], [5, 6, 7, 8]), "higher", **kw)
    assert noisy.verdict == "holds only qualitatively" and noisy.statistic > 0 >= noisy.ci_low
    wrong = verdicts.verdict(claim, _values([1, 2], [5, 6]), "higher", **kw)
    assert wrong.verdict == "does not hold" and wrong.statistic < 0
    na = verdicts.verdict(claim, _values([1, 2], [5, 6]), "higher", unavailable=["b"], **kw)
    assert na.verdict == "not checkable" and "b" in na.detail
    solver = verdicts.verdict(claim, _values([1, 2], [np.nan, np.nan]), "higher", **kw)
    assert solver.verdict == "not checkable"  # a metric a method does not have is never filled in
    again = verdicts.verdict(claim, _values([10, 0, 20, 1], [5, 6, 7, 8]), "higher", **kw)
    assert (again.ci_low, again.ci_high) == (noisy.ci_low, noisy.ci_high)  # fixed bootstrap generator


def test_every_claim_kind_of_claims_toml_has_a_margin_or_is_qualitative():
    kinds = {c["check"]["kind"] for c in load_claims()["claims"]}
    assert kinds <= {"order", "best", "rank", "better", "close", "faster", "trend", "diminishing", "qualitative"}


def test_smoke_sweep_is_smaller_and_complete():
    vals = [sweep_values(s) for s in specs("fig:ablation", "smoke", "paper")]
    assert {v["kappa"] for v in vals} == set(SMOKE_SWEEP["kappa"])
    cells = {(v["branches"], v["T"]) for v in vals if v["kappa"] == 1}
    assert cells == {(b, t) for b in SMOKE_SWEEP["branches"] for t in SMOKE_SWEEP["T"]}
    assert s5.presets("smoke") == ("paper",) and s5.presets("paper") == ("paper", "coupled")


def _fake_done(store, spec):
    """A published run directory with the current code version (what RunStore.state reads)."""
    p = store.path(spec)
    p.mkdir(parents=True)
    (p / "run.json").write_text(json.dumps({"code_version": code_version()}))


def test_results_profile_falls_back_from_paper_to_quick(tmp_path):
    store = RunStore(tmp_path)
    with pytest.raises(ConfigError, match="reprolib runs run --profile paper"):
        s5.results_profile("tab:ablation", "paper", "paper", store)
    for s in specs("tab:ablation", "quick", "paper"):
        _fake_done(store, s)
    assert s5.results_profile("tab:ablation", "paper", "paper", store) == "quick"
    for s in specs("tab:ablation", "paper", "paper"):
        _fake_done(store, s)
    assert s5.results_profile("tab:ablation", "paper", "paper", store) == "paper"
    with pytest.raises(ConfigError, match="profile"):
        s5.results_profile("tab:ablation", "huge", "paper", store)


def test_results_profile_of_some_methods_needs_only_their_runs(tmp_path):
    store = RunStore(tmp_path)
    for s in specs("tab:sota", "quick", "paper"):
        if s.method == "sca":
            _fake_done(store, s)
    assert s5.results_profile("tab:sota", "paper", "paper", store, methods=["sca"]) == "quick"
    with pytest.raises(ConfigError, match="no complete set of runs for tab:sota"):
        s5.results_profile("tab:sota", "paper", "paper", store)  # the whole label is not complete
    with pytest.raises(ConfigError, match="no complete set of runs of matd3 for tab:sota"):
        s5.results_profile("tab:sota", "paper", "paper", store, methods=["matd3"])


def test_evaluation_metrics_learners_and_solvers():
    ev = pd.DataFrame([
        {"run": "r1", "method": "ours-mb", "seed": 0, "scenario": "paper", "policy_episode": 50, "episode": 0,
         "throughput_bits": 1e8, "offloaded_bits": 5e7, "energy_total_j": 2e5, "ee_bits_per_j": 500.0},
        {"run": "r1", "method": "ours-mb", "seed": 0, "scenario": "paper", "policy_episode": 100, "episode": 0,
         "throughput_bits": 2e8, "offloaded_bits": 1e8, "energy_total_j": 2e5, "ee_bits_per_j": 1000.0},
        {"run": "r2", "method": "sca", "seed": 0, "scenario": "paper", "policy_episode": np.nan, "episode": 0,
         "throughput_bps": 3e6, "data_rate_bps": 2e6, "energy_total_j": 1e5, "ee_bits_per_j": 3000.0}])
    m = s5.evaluation_metrics(ev).set_index("method")
    T = 100.0  # N * delta_t of the paper preset
    assert len(m) == 2 and m.loc["ours-mb", "ee"] == 1000.0               # the final policy only
    assert np.isclose(m.loc["ours-mb", "throughput"], 2e8 / T / 1e3) and np.isclose(m.loc["ours-mb", "data_rate"], 1e8 / T / 1e3)
    assert np.isclose(m.loc["sca", "throughput"], 3e3) and np.isclose(m.loc["sca", "energy"], 100.0)
    held = s5.evaluation_metrics(ev).query("method == 'sca'")
    trace = pd.DataFrame({"method": "sca", "seed": 0, "episode": [0, 1], "episode_reward": np.nan, "ee": [1.0, 2.0],
                          "throughput": 1.0, "data_rate": 1.0, "energy": 1.0})
    ct = s5.checkpoint_table(trace, pd.DataFrame(columns=["method", "seed", "episode", "policy_loss", "total_loss"]),
                             checkpoints=(0,), solver_episodes=held)
    assert ct.ee.iloc[0] == 3000.0  # the held-out evaluation, not the model-channel trace


def test_report_names_every_claim_its_notebook_and_verdict(tmp_path):
    from reprolib.paper import report

    claims = load_claims()["claims"]
    vt = pd.DataFrame([{**verdicts.Verdict(c["id"], "paper", "not checkable", np.nan, np.nan, np.nan, 0.0, 0, "",
                                           "runs missing").row(), "source": c["source"]} for c in claims])
    text = report.render(vt, "smoke", RunStore(tmp_path))
    for c in claims:
        assert f"### `{c['id']}` ({c['source']}, {report.label_notebook(c['source'])})" in text
    assert report.label_notebook("fig:convergence") == "10_convergence.ipynb"
    assert report.label_notebook("tab:sota") == "12_sota_table.ipynb"
    assert "| paper | " in text and "not checkable" in text
    assert "Compute, `smoke` profile: 0 of the grid's" in text and "they took 0.0 core-hours" in text  # empty store
    assert [report._count(v) for v in (5.0, 5, "", 2.5)] == ["5", "5", "", "2.5"]  # seeds of a column with blanks


def test_zero_action_returns_equal_one_pettingzoo_episode_per_seed():
    """The batched zero-action reference equals stepping the PettingZoo env with zeros, seed by seed."""
    from reprolib.env.pz import parallel_env
    from reprolib.scenario import Scenario

    seeds = [11, 12345]
    got = s5.zero_action_returns("coupled", seeds)
    for s, g in zip(seeds, got):
        env = parallel_env(Scenario.preset("coupled"))
        env.reset(seed=s)
        total = 0.0
        while env.agents:
            _, r, _, _, _ = env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
            total += sum(float(v) for v in r.values())
        assert g == pytest.approx(total, rel=1e-9)
    assert got[0] != got[1]  # different episodes
    with pytest.raises(ConfigError, match="env_seeds"):
        s5.zero_action_returns("coupled", [])


def test_reference_levels_count_each_env_seed_once():
    ev = pd.DataFrame({"env_seed": [5, 5, 7], "random_return": [1.0, 1.0, 4.0],
                       "straight_line_return": [2.0, 2.0, 6.0]})
    lv = s5.reference_levels(ev, "paper", "smoke")
    assert lv["random"] == 2.5 and lv["straight line"] == 4.0
    assert lv["zero action"] == pytest.approx(float(np.mean(s5.zero_action_returns("paper", [5, 7]))))


def test_finished_runs_reports_the_final_policy_of_each_done_run(tmp_path):
    from reprolib.paper import report

    store = RunStore(tmp_path)
    spec = next(s for s in specs("fig:comparison", "paper", "paper") if s.method == "dppo" and s.seed == 0)
    store.path(spec).mkdir(parents=True)
    (store.path(spec) / "run.json").write_text(json.dumps({"code_version": code_version("learner"),
                                                          "timing": {"seconds": 12.5}}))
    pd.DataFrame({"policy_episode": [49, 49, 99, 99, 99, 99], "action": ["mode", "sampled"] * 3,
                  "env_seed": [1, 1, 1, 1, 2, 2], "return": [1.0, 2.0, 10.0, 20.0, 30.0, 40.0],
                  "random_return": [5.0, 5.0, 5.0, 5.0, 7.0, 7.0], "straight_line_return": 8.0}
                 ).to_csv(store.path(spec) / "evaluations.csv.gz", index=False)
    # a solver: one plan, no return and no policy_episode, its EE and solve time
    sol = next(s for s in specs("tab:sota", "paper", "paper") if s.method == "sca" and s.seed == 0)
    store.path(sol).mkdir(parents=True)
    (store.path(sol) / "run.json").write_text(json.dumps({"code_version": code_version("other"),
                                                         "timing": {"solver_seconds": 149.0}}))
    pd.DataFrame({"action": "mode", "episode": [0, 1], "env_seed": [1, 2], "ee_bits_per_j": [3000.0, 3010.0]}
                 ).to_csv(store.path(sol) / "evaluations.csv.gz", index=False)
    fr = report.finished_runs("paper", store).set_index("method")
    assert len(fr) == 2  # every other run of the grid is missing
    r = fr.loc["dppo"]
    assert (r.scenario, r.seed) == ("paper", 0)
    assert (r["mode"], r["sampled"], r["random"], r["straight_line"]) == (20.0, 30.0, 6.0, 8.0)  # final policy only
    assert r.train_seconds == 12.5
    r = fr.loc["sca"]
    assert r.ee == 3005.0 and r.train_seconds == 149.0 and np.isnan(r["mode"]) and np.isnan(r["random"])
    text = "\n".join(report._finished_section("paper", store))
    assert "dppo | paper | 0 |" in text and "sca | paper | 0 |  | 149 |  |  |  |  | 3005 |" in text


def test_report_row_of_a_label_without_a_complete_set_counts_the_done_runs(tmp_path):
    from reprolib.paper.report import runs_summary

    store = RunStore(tmp_path)
    vt = pd.DataFrame({"source": ["tab:ablation"], "scenario": ["paper"], "results_profile": [""]})
    rows, versions = runs_summary(vt, store, profile="smoke")
    n = len(specs("tab:ablation", "smoke", "paper"))
    assert rows.iloc[0]["profile"] == "none complete" and rows.iloc[0]["runs"] == 0 and versions == {}
    assert rows.iloc[0]["progress"] == f"smoke 0 of {n} done"
