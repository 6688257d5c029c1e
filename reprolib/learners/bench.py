"""``reprolib bench train``: training speed at paper scale and the agent-batching speedup.

Measured on one thread (as training runs), side by side in one process:

* seconds per training episode for ``ours-mb``, ``ours-mf``, ``cppo`` with rollouts active, at
  ``num_envs = 1`` (Algorithm 1 literally) and at the paper profile's ``num_envs``
  (``Profile.num_envs``; an iteration then collects that many episodes), and the environment's share,
  all from one definition (:func:`_measure`: a short run of the *paper-profile configuration*, steady-state
  iterations after the rollout warm-up);
* the projected wall time of the paper profile's 2000-episode ``ours-mb`` run, for ``num_envs = 1``
  and for the default, extrapolated from the same measurement (checkpoint writing is not included);
* the speedup of the stacked per-agent networks over a Python loop over per-agent modules
  (:class:`reprolib.learners.reference.LoopActorCritic`, the same networks) at acting batch sizes
  (1 and 16 rows) and for one PPO minibatch forward+backward (64 rows), with the stacked version's
  arithmetic rate (GFLOP/s of its matrix products) to show how close to compute-bound it is;
* the held-out evaluation phase of a quick-profile run, batched against one episode at a time
  (:func:`held_out_evaluation`).
"""
from __future__ import annotations

import collections
import contextlib
import dataclasses
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

from ..bench import best_time
from .agent import ActorCritic, Dims
from .config import apply_overrides
from .methods import get_method
from .reference import LoopActorCritic
from ..profiles import PROFILES
from .learner import Learner, seed_int
from .train import _save_checkpoint, crossed, make_uav_core

__all__ = ["run", "format", "paper_run", "gemm_peak", "held_out_evaluation"]

PAPER_EPISODES = 2000

#: Parts of the PPO epochs timed inside ``ppo_epochs`` by :func:`_phase_clock` (the rest is ``ppo_other``).
PPO_PARTS = ("ppo_forward", "ppo_backward", "ppo_clip", "ppo_adam")


def _paper_core(num_envs: int = 1):
    """The UAV env at Section V scale, or the synthetic swarm stand-in when it is not importable."""
    try:
        return make_uav_core(num_envs, 0), "reprolib.env.core.UavMecCore (Scenario.paper())"
    except Exception as e:  # noqa: BLE001 - report what was measured instead
        from .toy import SwarmEnv
        from .vec import ParallelVecCore

        core = ParallelVecCore(lambda: SwarmEnv(num_agents=10, kappa=1, horizon=100), num_envs)
        core.reset(seed=0)
        return core, f"SwarmEnv(U=10, kappa=1, N=100) stand-in (UAV env unavailable: {type(e).__name__}: {e})"


def _measure(method: str, num_envs: int, steady: int) -> dict:
    """Time a short run of the paper profile's configuration of ``method`` with ``num_envs`` copies.

    The one definition of seconds per training episode used everywhere in this benchmark: the median wall
    time of a steady-state iteration (after the rollout warm-up, rollouts active) divided by the episodes it
    collects; the environment's share is measured inside the same iterations. The paper profile's full run
    is extrapolated as ``warm-up iterations x t_warm + remaining iterations x t_steady + evaluations x t_eval``
    (checkpoint writing is not included).
    """
    prof = dataclasses.replace(PROFILES["paper"], num_envs=num_envs)
    cfg = apply_overrides(get_method(method), prof.method_overrides)
    core, _ = _paper_core(num_envs)
    steps = prof.steps or core.horizon or 128
    lr = Learner(cfg, core, seed=0, steps=steps, total_iterations=1)
    epi = lr.episodes_per_iteration
    iterations = math.ceil(prof.episodes / epi)
    lr.total = iterations
    # iterations before the first branched rollout (RolloutConfig.warmup_episodes counts episodes)
    n_warm = min(iterations, math.ceil(cfg.rollout.warmup_episodes / epi)) if cfg.branched_rollouts else 0
    t_warm, t_steady, env = [], [], []
    while len(t_steady) < steady and lr.iteration < iterations:
        warm = lr.iteration < n_warm
        e0, t0 = lr.env_seconds, time.perf_counter()
        lr.run_iteration()
        (t_warm if warm else t_steady).append(time.perf_counter() - t0)
        if not warm:
            env.append(lr.env_seconds - e0)
    eval_core, _ = _paper_core(1)
    t0 = time.perf_counter()
    lr.evaluate(eval_core, seed=seed_int(0, 2000))
    t_eval = time.perf_counter() - t0
    n_eval = len(_checkpoint_points(prof, iterations, epi, prof.eval_every))
    tw = float(np.median(t_warm)) if t_warm else 0.0
    ts = float(np.median(t_steady))
    total = n_warm * tw + (iterations - n_warm) * ts + n_eval * t_eval
    return {"num_envs": num_envs, "iterations": iterations, "warmup_iterations": n_warm,
            "measured_iterations": len(t_warm) + len(t_steady), "s_per_warmup_iteration": tw,
            "s_per_iteration": ts, "s_per_episode": ts / epi, "env_s_per_episode": float(np.median(env)) / epi,
            "evaluations": n_eval, "s_per_evaluation": t_eval, "projected_s": total}


@contextlib.contextmanager
def _phase_clock(lr):
    """Seconds spent in each part of Algorithm 1 while the block runs (wrappers, restored on exit).

    Parts: ``collect`` (step I), ``acting`` (the networks' forward passes inside it), ``env_step`` (the
    core's step) and inside it the kinematic ``guard`` (:func:`reprolib.system.kinematics.project_acceleration`),
    ``model_fit`` (II), ``branched_rollouts`` (III), ``ppo_epochs`` (IV) and inside it ``ppo_forward``
    (the networks' forward passes), ``ppo_backward`` (``Tensor.backward``), ``ppo_clip`` (the per-agent
    gradient clip) and ``ppo_adam`` (the optimiser step). Wall seconds under the part's name and this
    process's CPU seconds under ``cpu/<name>`` (on a loaded machine the CPU seconds vary less: the wall time
    also counts the time other processes hold the core).
    """
    from . import algorithm
    from ..system import kinematics

    acc: dict = collections.defaultdict(float)
    stack: list = []
    saved = []

    def timed(f, label, parent=None):
        """``f`` timed as ``label`` (only when called directly inside the part ``parent``, if given)."""
        def call(*a, **k):
            if parent is not None and (not stack or stack[-1] != parent):
                return f(*a, **k)
            stack.append(label)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return f(*a, **k)
            finally:
                acc[label] += time.perf_counter() - t0
                acc["cpu/" + label] += time.process_time() - c0
                stack.pop()
        return call

    def wrap(mod, name, label):
        saved.append((mod, name, getattr(mod, name)))
        setattr(mod, name, timed(getattr(mod, name), label))

    for name, label in (("collect", "collect"), ("fit_model", "model_fit"), ("branch", "branched_rollouts"),
                        ("ppo_update", "ppo_epochs")):
        wrap(algorithm, name, label)
    wrap(kinematics, "project_acceleration", "guard")
    wrap(algorithm, "clip_grad_norm_per_group_", "ppo_clip")
    forward, step, backward = lr.ac.forward, lr.opt.step, torch.Tensor.backward
    fwd_collect, fwd_ppo = timed(forward, "acting", "collect"), timed(forward, "ppo_forward", "ppo_epochs")
    lr.ac.forward = lambda *a, **k: (fwd_ppo if stack and stack[-1] == "ppo_epochs" else fwd_collect)(*a, **k)
    lr.opt.step = timed(step, "ppo_adam", "ppo_epochs")
    torch.Tensor.backward = timed(backward, "ppo_backward", "ppo_epochs")
    lr.core.step = timed(lr.core.step, "env_step", "collect")
    try:
        yield acc
    finally:
        torch.Tensor.backward = backward
        del lr.ac.forward, lr.opt.step, lr.core.step
        for mod, name, f in saved:
            setattr(mod, name, f)


def _breakdown(acc: dict, total: float, prefix: str = "") -> dict:
    """One iteration's parts from :func:`_phase_clock`'s sums (``prefix = "cpu/"``: its CPU seconds)."""
    a = {k[len(prefix):]: v for k, v in acc.items() if k.startswith(prefix) and "/" not in k[len(prefix):]}
    a = collections.defaultdict(float, a)
    return {"env_step": a["env_step"], "guard": a["guard"], "env_other": a["env_step"] - a["guard"],
            "acting": a["acting"], "collect_other": a["collect"] - a["env_step"] - a["acting"],
            "model_fit": a["model_fit"], "branched_rollouts": a["branched_rollouts"], "ppo_epochs": a["ppo_epochs"],
            **{k: a[k] for k in PPO_PARTS}, "ppo_other": a["ppo_epochs"] - sum(a[k] for k in PPO_PARTS),
            "iteration_other": total - a["collect"] - a["model_fit"] - a["branched_rollouts"] - a["ppo_epochs"]}


def gemm_peak(min_seconds: float = 0.2) -> float:
    """FLOP/s of a 512 x 512 float32 matrix product on this thread (the denominator of the FLOP floor)."""
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(512, 512, generator=g), torch.randn(512, 512, generator=g)
    return 2.0 * 512 ** 3 / best_time(lambda: a @ b, rounds=5, min_seconds=min_seconds)


def _count_flops(fn) -> float:
    """Matrix-product FLOPs (forward and backward) that ``fn()`` executes (``torch.utils.flop_counter``)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as fc:
        fn()
    return float(fc.get_total_flops())


def _checkpoint_points(prof, iterations: int, epi: int, every: int | None = None) -> list[int]:
    """Iterations (1-based, completed) after which ``train`` writes records and a checkpoint (or, with
    ``every = prof.eval_every``, evaluates and saves a policy)."""
    every = prof.checkpoint_every if every is None else every
    return [it for it in range(1, iterations + 1) if it == iterations or crossed(every, (it - 1) * epi, it * epi)]


def _record_writing(lr, prof, iterations: int, epi: int) -> dict:
    """Time one checkpoint as ``train`` writes it now, and project all of the run's checkpoints.

    A checkpoint's size is dominated by D^E (its rows grow by ``B x steps`` per iteration up to the
    capacity); the projection scales the measured seconds per byte to each checkpoint's D^E size
    (an extrapolation: the measured checkpoint is small). The CSV records are small and not included.
    """
    t0 = time.perf_counter()
    sd = lr.state_dict()
    with tempfile.TemporaryDirectory(prefix="reprolib-bench-") as d:
        path = pathlib.Path(d) / "checkpoint.pt"
        _save_checkpoint({"learner": sd}, path)
        nbytes = path.stat().st_size
    secs = time.perf_counter() - t0
    de = sd["DE"]
    tensors = list(de["data"].values()) + [v for _, v in de["sparse"].values()]
    de_bytes = sum(t.numel() * t.element_size() for t in tensors)
    rows = max(int(de["size"]), 1)
    per_row, fixed = de_bytes / rows, max(nbytes - de_bytes, 0)
    cap, per_it = lr.cfg.model.capacity, lr.core.batch * lr.steps
    points = _checkpoint_points(prof, iterations, epi)
    sizes = [fixed + per_row * min(cap, it * per_it) for it in points]
    return {"checkpoint_every_episodes": prof.checkpoint_every, "checkpoints": len(points),
            "measured_bytes": nbytes, "measured_s": secs, "s_per_gb": secs / nbytes * 1e9,
            "largest_checkpoint_bytes": max(sizes), "projected_bytes": sum(sizes),
            "projected_s": secs / nbytes * sum(sizes)}


def paper_run(steady: int = 2, method: str = "ours-mb", profile: str = "paper", count_flops: bool = True) -> dict:
    """Breakdown of the ``profile``'s ``method`` run (B = ``Profile.num_envs``) and its FLOP floor.

    Times the first (warm-up) iterations, ``steady`` steady-state iterations part by part
    (:func:`_phase_clock`), one evaluation episode and one checkpoint; counts the matmul FLOPs of one
    more steady iteration (untimed; skipped without ``count_flops``); extrapolates everything to the whole
    run as :func:`_measure` does and adds the projected record writing. The FLOP floor is the run's counted
    FLOPs at :func:`gemm_peak`.
    """
    from ..methods import learner_config

    prof = PROFILES[profile]
    cfg = apply_overrides(learner_config(method), prof.method_overrides)
    core, _ = _paper_core(prof.num_envs)
    steps = prof.steps or core.horizon or 128
    lr = Learner(cfg, core, seed=0, steps=steps, total_iterations=1)
    epi = lr.episodes_per_iteration
    iterations = math.ceil(prof.episodes / epi)
    lr.total = iterations
    n_warm = min(iterations, math.ceil(cfg.rollout.warmup_episodes / epi)) if cfg.branched_rollouts else 0
    t_warm = []
    for _ in range(n_warm):
        t0 = time.perf_counter()
        lr.run_iteration()
        t_warm.append(time.perf_counter() - t0)
    parts, cpu_parts, totals, cpu_totals = collections.defaultdict(list), collections.defaultdict(list), [], []
    for _ in range(steady):
        with _phase_clock(lr) as acc:
            t0, c0 = time.perf_counter(), time.process_time()
            lr.run_iteration()
            total, cpu = time.perf_counter() - t0, time.process_time() - c0
        totals.append(total)
        cpu_totals.append(cpu)
        for k, v in _breakdown(acc, total).items():
            parts[k].append(v)
        for k, v in _breakdown(acc, cpu, "cpu/").items():
            cpu_parts[k].append(v)
    eval_core, _ = _paper_core(1)
    t0 = time.perf_counter()
    lr.evaluate(eval_core, seed=seed_int(0, 2000))
    t_eval = time.perf_counter() - t0
    n_eval = len(_checkpoint_points(prof, iterations, epi, prof.eval_every))
    writing = _record_writing(lr, prof, iterations, epi)
    tw = float(np.median(t_warm)) if t_warm else 0.0
    ts = float(np.median(totals))
    training = n_warm * tw + (iterations - n_warm) * ts + n_eval * t_eval
    projected = training + writing["projected_s"]
    breakdown = {k: float(np.median(v)) for k, v in parts.items()}
    res = {"method": method, "profile": profile, "episodes": prof.episodes, "num_envs": core.batch,
           "iterations": iterations, "warmup_iterations": n_warm,
           "steady_iterations_timed": steady, "s_per_warmup_iteration": tw, "s_per_iteration": ts,
           "s_per_evaluation": t_eval, "evaluations": n_eval,
           "breakdown_s_per_iteration": breakdown,
           "breakdown_share": {k: v / ts for k, v in breakdown.items()},
           "cpu_s_per_iteration": float(np.median(cpu_totals)),
           "cpu_breakdown_s_per_iteration": {k: float(np.median(v)) for k, v in cpu_parts.items()},
           "record_writing": writing,
           "projected_training_s": training, "projected_s": projected}
    if not count_flops:
        return res
    # FLOPs of one steady iteration, split into the part a warm-up iteration also has (no rollouts)
    branch_flops = []
    from . import algorithm

    real_branch = algorithm.branch

    def counted_branch(*a, **k):
        out = []
        branch_flops.append(_count_flops(lambda: out.append(real_branch(*a, **k))))
        return out[0]
    algorithm.branch = counted_branch
    try:
        f_steady = _count_flops(lr.run_iteration)
    finally:
        algorithm.branch = real_branch
    f_warm = f_steady - sum(branch_flops)
    f_eval = _count_flops(lambda: lr.evaluate(eval_core, seed=seed_int(0, 2000)))
    peak = gemm_peak()
    flops = n_warm * f_warm + (iterations - n_warm) * f_steady + n_eval * f_eval
    floor = flops / peak
    res.update({"flops": {"per_steady_iteration": f_steady, "per_warmup_iteration": f_warm, "per_evaluation": f_eval,
                          "run": flops,
                          "counted": "matrix products (forward and backward) of the networks and local models "
                                     "(torch.utils.flop_counter); the environment's numpy arithmetic and "
                                     "elementwise tensor ops are not counted"},
                "gemm_peak_gflops": peak / 1e9, "flop_floor_s": floor,
                "flop_floor_ratio": projected / floor, "flop_floor_ratio_training_only": training / floor})
    return res


def rate(method: str, profile: str = "paper") -> dict:
    """Projected seconds per training episode of a ``method`` run of ``profile`` on this machine, now (one
    steady iteration of :func:`paper_run`, record writing included, plus the store's held-out evaluation
    phase, :func:`held_out_evaluation`, spread over the episodes): the plan's rate where the store has none."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        r = paper_run(1, method=method, profile=profile, count_flops=False)
        ev = held_out_evaluation(method, profile, one_at_a_time=False)["batched_s"]
    finally:
        torch.set_num_threads(threads)
    return {"s_per_episode": (r["projected_s"] + ev) / r["episodes"], "projected_s": r["projected_s"],
            "evaluation_s": ev, "s_per_iteration": r["s_per_iteration"],
            "measured_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def held_out_evaluation(method: str = "ours-mb", profile: str = "quick", episodes: int | None = None,
                        one_at_a_time: bool = True) -> dict:
    """Seconds of a run's held-out evaluation phase (``experiments.execute.evaluations``): every saved policy
    (one per in-training evaluation point of ``profile``) on ``eval_episodes(profile)`` episodes.

    ``batched``: the reference returns once (:func:`reprolib.learners.policy.reference_table`) and each policy's
    episodes as one batch of the core, as the store runs it; ``one_at_a_time``: per policy, episode by episode on
    a one-copy core with the references recomputed for every episode (the schedule of the PettingZoo loop it
    replaced, without that adapter's per-step dict overhead, so the ratio is a lower bound). Both on the paper
    scenario with a freshly initialised actor (the kinematic guard's work depends on the actions; a trained
    policy's may differ), per-episode results checked equal to float tolerance before the times are trusted.
    """
    import pandas as pd

    from ..experiments.store import eval_episodes
    from ..methods import learner_config
    from ..scenario import Scenario
    from . import policy as pm

    prof = PROFILES[profile]
    n = eval_episodes(profile) if episodes is None else episodes
    policies = len(_checkpoint_points(prof, math.ceil(prof.episodes / prof.num_envs), prof.num_envs, prof.eval_every))
    scn = Scenario.paper()
    core = make_uav_core(1, 0, scn)
    lr = Learner(apply_overrides(learner_config(method), prof.method_overrides), core, seed=0, steps=1,
                 total_iterations=1)
    pol = pm.Policy(lr, [f"uav_{u}" for u in range(core.num_agents)])
    pol.scenario, pol.env_options = scn, {}
    seeds = [seed_int(0, pm.EVAL_STREAM, k) for k in range(n)]

    def batched():
        refs = pm.reference_table(scn, seeds)
        return refs, [pm._policy_rows(pol, seeds, True) for _ in range(policies)]

    def sequential():
        out = []
        for _ in range(policies):
            refs = pd.concat([pm.reference_table(scn, [s]) for s in seeds], ignore_index=True)
            out.append([pm._policy_rows(pol, [s], True)[0] for s in seeds])
        return refs, out

    t0 = time.perf_counter()
    rb, pb = batched()
    t1 = time.perf_counter()
    res = {"method": method, "profile": profile, "policies": policies, "episodes_per_policy": n, "batched_s": t1 - t0}
    if not one_at_a_time:
        return res
    rs, ps = sequential()
    t2 = time.perf_counter()
    np.testing.assert_allclose(rb.to_numpy(float), rs.to_numpy(float), rtol=1e-6)
    for a, b in zip(pb, ps):
        np.testing.assert_allclose([r["return"] for r in a], [r["return"] for r in b], rtol=1e-6)
    return {**res, "one_at_a_time_s": t2 - t1, "speedup": (t2 - t1) / (t1 - t0)}


_PROBE = """
import importlib.util, json, sys
import torch
torch.set_num_threads(1)
spec = importlib.util.spec_from_file_location("reprolib.learners._bench_probe", sys.argv[1])
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
import reprolib
print(json.dumps({"reprolib": reprolib.__file__,
                  **mod.paper_run(int(sys.argv[2]), method=sys.argv[3], profile=sys.argv[4],
                                  count_flops=sys.argv[4] == "paper")}))
"""

#: ``(method, profile)`` cases of :func:`compare`: the paper profile's ours-mb run and two quick-profile runs.
COMPARE_CASES = (("ours-mb", "paper"), ("ours-mb", "quick"), ("dppo", "quick"))


def _probe(root: str, steady: int, method: str = "ours-mb", profile: str = "paper") -> dict:
    """:func:`paper_run` of the ``reprolib`` checkout at ``root``, measured by this file, in a fresh process
    (FLOPs counted for the paper profile only)."""
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _PROBE, __file__, str(steady), method, profile], env=env,
                         cwd=tempfile.gettempdir(), capture_output=True, text=True, check=False)
    if out.returncode:
        raise RuntimeError(f"bench train --baseline: the probe of {root} failed:\n{out.stderr[-2000:]}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if pathlib.Path(res["reprolib"]).resolve().parent.parent != pathlib.Path(root).resolve():
        raise RuntimeError(f"bench train --baseline: the probe imported {res['reprolib']}, not the checkout {root}")
    return res


def compare(baseline: str, rounds: int = 2, steady: int = 2, cases=COMPARE_CASES) -> dict:
    """Before/after: :func:`paper_run` of the checkout ``baseline`` and of this one for each ``(method, profile)``
    of ``cases``, alternating in fresh processes (``rounds`` each, so that a change of machine load hits both),
    the medians and their ratios (``speedup`` = baseline / current)."""
    here = str(pathlib.Path(__file__).resolve().parents[2])
    out = {"baseline_root": str(baseline), "current_root": here, "rounds": rounds, "cases": {}}
    runs = {f"{m}/{p}": {"baseline": [], "current": []} for m, p in cases}
    for _ in range(rounds):
        for m, p in cases:
            runs[f"{m}/{p}"]["baseline"].append(_probe(baseline, steady, m, p))
            runs[f"{m}/{p}"]["current"].append(_probe(here, steady, m, p))
    for case, rs in runs.items():
        keys = ("projected_s", "projected_training_s", "s_per_iteration", "cpu_s_per_iteration") + \
            (("flop_floor_ratio",) if "flop_floor_ratio" in rs["current"][0] else ())
        med = {side: {k: float(np.median([r[k] for r in v])) for k in keys} for side, v in rs.items()}
        med = {side: {**d, "s_per_episode": d["s_per_iteration"] / rs[side][0]["num_envs"]} for side, d in med.items()}
        parts, cpu_parts = ({side: {k: float(np.median([r[field][k] for r in v])) for k in v[0][field]}
                             for side, v in rs.items()}
                            for field in ("breakdown_s_per_iteration", "cpu_breakdown_s_per_iteration"))
        out["cases"][case] = {
            "median": med, "breakdown_s_per_iteration": parts, "cpu_breakdown_s_per_iteration": cpu_parts,
            "cpu_part_speedup": {k: cpu_parts["baseline"][k] / cpu_parts["current"][k] for k in cpu_parts["current"]
                                 if cpu_parts["current"][k] > 0 and cpu_parts["baseline"][k] > 0},
            "speedup": {k: med["baseline"][k] / med["current"][k] for k in med["current"] if k != "flop_floor_ratio"},
            "part_speedup": {k: parts["baseline"][k] / parts["current"][k] for k in parts["current"]
                             if parts["current"][k] > 0 and parts["baseline"][k] > 0},
            "s_per_iteration_each": {side: [r["s_per_iteration"] for r in v] for side, v in rs.items()},
            "cpu_s_per_iteration_each": {side: [r["cpu_s_per_iteration"] for r in v] for side, v in rs.items()},
            "runs": rs}
    return out


def _time_env(core, n: int) -> float:
    rng = np.random.default_rng(0)
    N = core.horizon or 100
    t0 = time.perf_counter()
    for _ in range(n):
        core.reset(seed=0)
        for _ in range(N):
            core.step(rng.uniform(-1, 1, (core.batch, core.num_agents, core.act_dim)).astype(np.float32))
    return (time.perf_counter() - t0) / n


def _speedup(U: int, x_dim: int, act_dim: int, min_seconds: float) -> dict:
    g = torch.Generator().manual_seed(0)
    cfg = get_method("ours-mf")
    ac = ActorCritic(cfg, Dims(U, x_dim, "box", act_dim), generator=g)
    loop = LoopActorCritic(ac)
    res = {}
    for n in (1, 16):
        st = ac.initial_state(n)
        x, a = torch.randn(U, n, x_dim, generator=g), torch.randn(U, n, act_dim, generator=g)
        with torch.no_grad():
            ts = best_time(lambda: ac(x, st, action=a), rounds=3, min_seconds=min_seconds)
            tl = best_time(lambda: loop(x, st, a), rounds=3, min_seconds=min_seconds)
        res[f"act_batch{n}"] = {"stacked_ms": 1e3 * ts, "loop_ms": 1e3 * tl, "speedup": tl / ts,
                                "stacked_gflops": _matmul_flops(ac, n) / ts / 1e9}
    n = 64
    st = ac.initial_state(n)
    x, a = torch.randn(U, n, x_dim, generator=g), torch.randn(U, n, act_dim, generator=g)

    def upd_s():
        ac.zero_grad(set_to_none=True)
        o = ac(x, st, action=a)
        (o["logp"].mean(-1) + o["value"].pow(2).mean(-1)).sum().backward()

    def upd_l():
        loop.zero_grad(set_to_none=True)
        lp, v, _ = loop(x, st, a)
        (lp.mean(-1) + v.pow(2).mean(-1)).sum().backward()

    ts, tl = (best_time(f, rounds=3, min_seconds=min_seconds) for f in (upd_s, upd_l))
    # backward: two products per forward one (input and weight gradients), minus the first layers' input grads
    res["update_batch64"] = {"stacked_ms": 1e3 * ts, "loop_ms": 1e3 * tl, "speedup": tl / ts,
                             "stacked_gflops": 3 * _matmul_flops(ac, n) / ts / 1e9}
    return res


def _matmul_flops(ac: ActorCritic, rows: int) -> float:
    """Multiply-add FLOPs of the stacked matrix products of one forward pass over ``rows`` rows per group."""
    return sum(2.0 * rows * p.shape[0] * p.shape[1] * p.shape[2] for n, p in ac.named_parameters()
               if n.endswith("weight") and p.dim() == 3)


def run(quick: bool = False, baseline: str | None = None, baseline_only: bool = False) -> dict:
    """Measure the training speed figures (JSON-serialisable dict).

    ``baseline``: a checkout of ``reprolib`` (e.g. ``main`` before a change) measured side by side with this
    one (:func:`compare`); with ``baseline_only`` nothing else is measured.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if baseline_only:
            if baseline is None:
                raise ValueError("baseline_only needs a baseline checkout")
            return {"threads": 1, "quick": bool(quick),
                    "before_after": compare(baseline, rounds=1 if quick else 3, steady=1 if quick else 2)}
        B = PROFILES["paper"].num_envs
        core1, env_name = _paper_core(1)
        coreB, _ = _paper_core(B)
        steady = 1 if quick else 3
        per_ep, learner_s, proj = {}, {}, {}
        for k in dict.fromkeys((1, B)):
            label = f"num_envs={k}"
            timed = {m: _measure(m, k, steady) for m in ("ours-mb", "ours-mf", "cppo")}
            per_ep[label] = {m: t["s_per_episode"] for m, t in timed.items()}
            learner_s[label] = {m: t["s_per_episode"] - t["env_s_per_episode"] for m, t in timed.items()}
            proj[label] = timed["ours-mb"]  # the same measurement: one definition of seconds per episode
        env_s = {"num_envs=1": _time_env(core1, 1 if quick else 3) / 1,
                 f"num_envs={B}": _time_env(coreB, 1) / B}
        x_dim = core1.local_obs_dim + (core1.obs_dim - core1.local_obs_dim)
        sp = _speedup(core1.num_agents, int(x_dim), int(core1.act_dim), 0.05 if quick else 0.3)
        paper = paper_run(1 if quick else 2)
        quick_run = paper_run(1 if quick else 3, profile="quick", count_flops=False)
        held_out = held_out_evaluation("ours-mb", "quick", episodes=4 if quick else None)
        res = {
            "env": env_name, "num_agents": int(core1.num_agents), "horizon": int(core1.horizon or 100),
            "obs_dim": int(core1.obs_dim), "act_dim": int(core1.act_dim), "threads": 1, "quick": bool(quick),
            "paper_num_envs": B,
            "seconds_per_episode": per_ep, "env_seconds_per_episode": env_s,
            "learner_seconds_per_episode": learner_s,
            "batching_speedup": sp,
            "projection_ours_mb_paper_profile": proj,
            "projected_2000_episodes_s": {k: v["projected_s"] for k, v in proj.items()},
            "paper_run_ours_mb": paper,
            "quick_run_ours_mb": quick_run,
            "flop_floor_ratio": paper["flop_floor_ratio"],
            "held_out_evaluation_quick_ours_mb": held_out,
            "targets": {"speedup_at_batch16_and_update": 5.0, "ours_mb_2000_episodes_s": 300.0,
                        "flop_floor_ratio": 2.0},
            "meets_targets": {
                "speedup": min(sp["act_batch16"]["speedup"], sp["update_batch64"]["speedup"]) >= 5.0,
                "projected_time": paper["projected_s"] <= 300.0,
                "flop_floor_ratio": paper["flop_floor_ratio"] <= 2.0},
        }
        if baseline is not None:
            res["before_after"] = compare(baseline, rounds=1 if quick else 2, steady=1 if quick else 2)
        return res
    finally:
        torch.set_num_threads(threads)


def format(result: dict) -> str:  # noqa: A001 - name fixed by the CLI interface
    """Human-readable summary of ``run()``."""
    lines = [f"env: {result['env']}  (U={result['num_agents']}, N={result['horizon']}, obs={result['obs_dim']}, "
             f"act={result['act_dim']}, 1 thread)"]
    lines.append("seconds per training episode (rollouts active):")
    for label, d in result["seconds_per_episode"].items():
        lr = result["learner_seconds_per_episode"][label]
        lines.append(f"  {label:<12} " + ", ".join(f"{m} {s:.3f} s (learner {lr[m]:.3f})" for m, s in d.items()))
    lines.append("  environment alone, random actions: " + ", ".join(
        f"{k} {v:.3f} s/episode" for k, v in result["env_seconds_per_episode"].items()))
    lines.append("agent-batched networks vs per-agent module loop:")
    for k, v in result["batching_speedup"].items():
        lines.append(f"  {k:<15} stacked {v['stacked_ms']:7.3f} ms ({v['stacked_gflops']:5.1f} GFLOP/s)  "
                     f"loop {v['loop_ms']:7.3f} ms  x{v['speedup']:.1f}")
    lines.append("paper profile, ours-mb, 2000 episodes (short run extrapolated; checkpoints not included):")
    for k, v in result["projection_ours_mb_paper_profile"].items():
        p = v["projected_s"]
        lines.append(f"  {k:<12} {v['iterations']} iterations x {v['s_per_iteration']:.2f} s "
                     f"({v['s_per_episode']:.3f} s/episode; {v['warmup_iterations']} warm-up x "
                     f"{v['s_per_warmup_iteration']:.2f} s; {v['evaluations']} evals x {v['s_per_evaluation']:.2f} s)"
                     f" -> {p:.0f} s ({p / 60:.1f} min; target <= 5 min)")
    for key in ("paper_run_ours_mb", "quick_run_ours_mb"):
        if result.get(key):
            lines += _breakdown_lines(result[key])
    pr = result.get("paper_run_ours_mb")
    if pr:
        w = pr["record_writing"]
        lines.append(f"  record writing: {w['checkpoints']} checkpoints (every {w['checkpoint_every_episodes']} episodes), "
                     f"largest {w['largest_checkpoint_bytes'] / 1e9:.2f} GB, {w['s_per_gb']:.1f} s/GB -> "
                     f"{w['projected_s']:.0f} s over the run")
        lines.append(f"  projected run {pr['projected_s']:.0f} s (training {pr['projected_training_s']:.0f} s + records); "
                     f"FLOP floor {pr['flop_floor_s']:.0f} s ({pr['flops']['run'] / 1e12:.2f} TFLOP at "
                     f"{pr['gemm_peak_gflops']:.1f} GFLOP/s); flop_floor_ratio {pr['flop_floor_ratio']:.2f} "
                     f"(training only {pr['flop_floor_ratio_training_only']:.2f}; target <= 2)")
    ho = result.get("held_out_evaluation_quick_ours_mb")
    if ho:
        lines.append(f"held-out evaluation of a {ho['profile']} {ho['method']} run ({ho['policies']} policies x "
                     f"{ho['episodes_per_policy']} episodes, references included): batched {ho['batched_s']:.1f} s, "
                     f"one episode at a time {ho['one_at_a_time_s']:.1f} s  x{ho['speedup']:.1f}")
    ba = result.get("before_after")
    if ba:
        lines.append(f"before ({ba['baseline_root']}) / after ({ba['current_root']}), medians of {ba['rounds']} "
                     "alternating runs each:")
        for case, c in ba["cases"].items():
            lines.append(f"  {case}:")
            for k, v in c["speedup"].items():
                lines.append(f"    {k:<22} {c['median']['baseline'][k]:8.3f} -> {c['median']['current'][k]:8.3f}  "
                             f"x{v:.2f}")
            cp = c["cpu_breakdown_s_per_iteration"]
            lines.append("    parts (CPU s per iteration): " + ", ".join(
                f"{k} {cp['baseline'][k]:.3f} -> {cp['current'][k]:.3f}" for k in cp["current"]))
    return "\n".join(lines)


#: Breakdown entries that are parts of the entry above them (indented in :func:`format`).
_SUB_PARTS = ("guard", "env_other") + PPO_PARTS + ("ppo_other",)


def _breakdown_lines(pr: dict) -> list[str]:
    lines = [f"{pr['profile']}-profile {pr['method']} run, B = {pr['num_envs']}: {pr['s_per_iteration']:.2f} s per "
             f"steady iteration ({pr['iterations']} iterations); where it goes:"]
    for k, v in pr["breakdown_s_per_iteration"].items():
        ind = "    " if k in _SUB_PARTS else "  "
        lines.append(f"{ind}{k:<18} {v:7.3f} s  {100 * pr['breakdown_share'][k]:5.1f} %")
    return lines
