"""``reprolib bench train``'s pieces and the plan's bench rates (no timing is asserted: only what is counted)."""
import json

import pytest
import torch

from reprolib.cli import main
from reprolib.learners import algorithm, bench
from reprolib.learners.learner import Learner
from reprolib.learners.methods import get_method
from reprolib.learners.toy import SwarmEnv
from reprolib.learners.vec import ParallelVecCore
from reprolib.profiles import PROFILES
from reprolib.system import kinematics


@pytest.mark.parametrize("name", ["smoke", "quick", "paper"])
def test_checkpoint_points_are_where_train_checkpoints(name):
    prof = PROFILES[name]
    epi = prof.num_envs
    iterations = -(-prof.episodes // epi)
    # train._run: after the last iteration and wherever a multiple of checkpoint_every episodes is crossed
    expected = [it for it in range(1, iterations + 1)
                if it == iterations or (prof.checkpoint_every
                                        and it * epi // prof.checkpoint_every > (it - 1) * epi // prof.checkpoint_every)]
    assert bench._checkpoint_points(prof, iterations, epi) == expected
    assert bench._checkpoint_points(PROFILES["paper"], 125, 16)[-1] == 125


@pytest.mark.parametrize("name", ["smoke", "quick", "paper"])
def test_evaluation_points_are_where_train_saves_policies(name):
    prof = PROFILES[name]
    iterations = -(-prof.episodes // prof.num_envs)
    e = prof.eval_every
    # train._run: after the last iteration and wherever a multiple of eval_every episodes is crossed
    expected = [it for it in range(1, iterations + 1) if it == iterations
                or (e and it * prof.num_envs // e > (it - 1) * prof.num_envs // e)]
    assert bench._checkpoint_points(prof, iterations, prof.num_envs, e) == expected
    assert len(expected) == {"smoke": 1, "quick": 2, "paper": 8}[name]


def test_held_out_evaluation_counts_the_runs_policies_and_checks_both_schedules_agree():
    torch.set_num_threads(1)
    r = bench.held_out_evaluation("ours-mf", "quick", episodes=2)
    assert r["policies"] == 2 and r["episodes_per_policy"] == 2
    assert r["batched_s"] > 0 and r["one_at_a_time_s"] > 0


def _toy_learner(method="ours-mb"):
    core = ParallelVecCore(lambda: SwarmEnv(num_agents=3, kappa=1, horizon=6), 2)
    core.reset(seed=0)
    cfg = get_method(method, rollout__warmup_episodes=0)
    return Learner(cfg, core, seed=0, steps=6, total_iterations=3)


def test_phase_clock_covers_the_parts_and_restores_what_it_wraps():
    lr = _toy_learner()
    originals = (algorithm.collect, algorithm.fit_model, algorithm.branch, algorithm.ppo_update,
                 kinematics.project_acceleration, algorithm.clip_grad_norm_per_group_, torch.Tensor.backward)
    with bench._phase_clock(lr) as acc:
        lr.run_iteration()
    parts = {"collect", "acting", "env_step", "model_fit", "branched_rollouts", "ppo_epochs", *bench.PPO_PARTS}
    assert parts <= set(acc) and {f"cpu/{k}" for k in parts} <= set(acc)
    assert all(v > 0 for k, v in acc.items() if k in parts)
    assert acc["acting"] + acc["env_step"] < acc["collect"]
    assert sum(acc[k] for k in bench.PPO_PARTS) < acc["ppo_epochs"]
    b = bench._breakdown(acc, 1e3)
    assert b["ppo_other"] == acc["ppo_epochs"] - sum(acc[k] for k in bench.PPO_PARTS) and b["env_step"] == acc["env_step"]
    assert (algorithm.collect, algorithm.fit_model, algorithm.branch, algorithm.ppo_update,
            kinematics.project_acceleration, algorithm.clip_grad_norm_per_group_, torch.Tensor.backward) == originals
    assert "forward" not in vars(lr.ac) and "step" not in vars(lr.opt) and "step" not in vars(lr.core)


def test_baseline_only_needs_a_baseline(capsys):
    assert main(["bench", "train", "--baseline-only"]) != 0
    assert "--baseline-only is invalid without --baseline" in capsys.readouterr().err


def test_flop_count_of_a_stacked_layer_forward_and_backward():
    w = torch.randn(4, 8, 16, requires_grad=True)
    x = torch.randn(4, 5, 8)
    # forward 2 G N in out; backward only the weight gradient (x needs none): the same again
    assert bench._count_flops(lambda: torch.bmm(x, w).sum().backward()) == 2 * (2 * 4 * 5 * 8 * 16)


def test_record_writing_projects_the_checkpoint_sizes(tmp_path):
    lr = _toy_learner("ours-mf")
    lr.run_iteration()
    lr.run_iteration()
    w = bench._record_writing(lr, PROFILES["smoke"], iterations=3, epi=2)
    assert w["measured_bytes"] > 0 and w["checkpoints"] == len(bench._checkpoint_points(PROFILES["smoke"], 3, 2))
    assert w["largest_checkpoint_bytes"] <= w["projected_bytes"]


def test_plan_uses_cached_bench_rates_for_learned_methods(tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(bench, "rate", lambda m, p: calls.append((m, p)) or {"s_per_episode": 2.0})
    argv = ["runs", "plan", "--profile", "smoke", "--scenario", "paper", "--only", "fig:traj", "--store", str(tmp_path)]
    assert main(argv) == 0
    assert not calls and "without a rate" in capsys.readouterr().out
    assert main(argv + ["--bench"]) == 0
    out = capsys.readouterr().out
    methods = {m for m, _ in calls}
    assert methods == {"cppo", "dppo", "ic3net", "ours-mb"} and all(p == "smoke" for _, p in calls)
    cache = json.loads((tmp_path / "bench_rates.json").read_text())
    assert len(cache) == len(methods)
    runs = 2 * len(methods)  # smoke: 2 seeds each
    hours = runs * 2.0 * PROFILES["smoke"].episodes / 3600
    assert f"estimated {hours:.2f} h on one core" in out and f"of {runs} runs: the projection of short runs" in out
    calls.clear()
    assert main(argv) == 0  # cached: not measured again
    assert not calls and f"estimated {hours:.2f} h on one core" in capsys.readouterr().out


def test_plan_rates_off_policy_competitors_by_their_own_measurement_not_the_learners_median(tmp_path, monkeypatch,
                                                                                           capsys):
    """MATD3 and DRL-SCA cost 10-60x a PPO learner per quick episode: the learners' setting median must not rate
    them. Without a run of their own they have no rate; --bench measures one per method, preset and profile
    (competitors.bench.rate), and a measured rate comes before another method's setting median."""
    import numpy as np
    import pandas as pd

    from reprolib.competitors import bench as cbench
    from reprolib.experiments import RunSpec, RunStore
    from reprolib.experiments.grid import specs

    store = RunStore(tmp_path)
    ppo = next(s for s in specs("tab:sota", "smoke", "paper") if s.method == "dppo")
    frames = {"episodes": pd.DataFrame({"episode": [1], "return": [0.0]}),
              "agents": pd.DataFrame({"episode": [1], "agent": [0], "policy_loss": [0.0]}),
              "slots": pd.DataFrame({"slot": [0], "agent": [0], "position_x": [0.0]}),
              "evaluations": pd.DataFrame({"policy_episode": [1], "episode": [0], "return": [0.0]})}
    store.publish(ppo, frames, {"timing": {"seconds": 3.0, "evaluation_seconds": 0.0}})
    calls = []
    monkeypatch.setattr(bench, "rate", lambda m, p: {"s_per_episode": 1.0})
    monkeypatch.setattr(cbench, "rate", lambda m, p, sc: calls.append((m, p, sc)) or {"s_per_episode": 100.0})
    argv = ["runs", "plan", "--profile", "smoke", "--scenario", "paper", "--only", "tab:sota", "--method", "matd3",
            "--method", "dppo", "--store", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert not calls and "+2 runs without a rate" in out  # matd3's two seeds: no off-policy run in the store
    assert main(argv + ["--bench"]) == 0
    out = capsys.readouterr().out
    assert calls == [("matd3", "smoke", "paper")]
    eps = PROFILES["smoke"].episodes
    hours = (2 * 100.0 * eps + 3.0) / 3600  # matd3 at its measured rate; dppo seed 1 at dppo's own run (seed 0)
    assert f"estimated {hours:.2f} h on one core" in out and "of 2 runs: the projection" in out
    assert f"by method (runs, core hours; the most expensive first): matd3 2 runs {2 * 100.0 * eps / 3600:.2f} h, " \
           f"dppo 1 run {3.0 / 3600:.2f} h" in out
    assert "matd3|paper|smoke|" in (tmp_path / "bench_rates.json").read_text()


def test_off_policy_rate_projection_recovers_setup_and_iteration_costs():
    """competitors.bench.project: from A = s + p (no updates), B = s + u, C = s + 2u it recovers s, p, u and
    projects s + (before p + (total - before) u) / steps; noise cannot make a cost negative."""
    from reprolib.competitors.bench import project

    s_, p_, u_ = 7.0, 2.0, 30.0
    out = project(s_ + p_, s_ + u_, s_ + 2 * u_, iterations=125, steps=100, before=625.0)
    assert out["setup_s"] == pytest.approx(s_) and out["s_per_iteration"] == pytest.approx(u_)
    assert out["s_per_iteration_without_updates"] == pytest.approx(p_)
    assert out["projected_s"] == pytest.approx(s_ + 6.25 * p_ + (125 - 6.25) * u_)
    # learning_starts beyond the run: no updating step at all
    assert project(s_ + p_, s_ + u_, s_ + 2 * u_, 3, 100, 1e9)["projected_s"] == pytest.approx(s_ + 3 * p_)
    noisy = project(1.0, 5.0, 4.0, 2, 100, 0.0)  # C < B: timing noise
    assert min(noisy["s_per_iteration"], noisy["setup_s"], noisy["s_per_iteration_without_updates"]) >= 0.0


def test_off_policy_rate_refuses_a_method_it_does_not_measure():
    from reprolib.competitors.bench import rate

    for m in ("ours-mb", "sca"):
        with pytest.raises(ValueError, match=f"method = '{m}' is invalid"):
            rate(m, "smoke", "paper")


@pytest.mark.slow
def test_off_policy_rate_projects_a_real_smoke_run(tmp_path):
    """The projection of a smoke MATD3 run against the run itself, timed back to back (about 1 min)."""
    import time

    from reprolib import methods
    from reprolib.competitors.bench import rate

    t0 = time.perf_counter()
    methods.run("matd3", profile="smoke", seed=0, out=tmp_path / "run", scenario="paper", progress=False)
    real = time.perf_counter() - t0
    r = rate("matd3", "smoke", "paper")
    assert r["projected_s"] == pytest.approx(real, rel=0.5)
