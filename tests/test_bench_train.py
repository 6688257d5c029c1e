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
    assert f"estimated {hours:.2f} h on one core" in out and f"of {runs} runs: `reprolib bench train`" in out
    calls.clear()
    assert main(argv) == 0  # cached: not measured again
    assert not calls and f"estimated {hours:.2f} h on one core" in capsys.readouterr().out
