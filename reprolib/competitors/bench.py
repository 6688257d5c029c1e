"""``reprolib bench competitors``: solver time per iteration and per slot on the paper scenario.

Times each block of :mod:`reprolib.competitors.blocks` (cvxpy model building + solve + the scorer's
acceptance check) from the solvers' starting point, and one iteration of each solver: a Qin BCD cycle
(time shares + RIS + trajectory) and a Song SCA iteration (RIS + trajectory); per slot = per call / N.
For the learned competitors: DRL-SCA's per-slot inner solver (:class:`~reprolib.competitors.drl_sca.SlotSolver`,
one call plans one slot of every copy; for 1 copy and for ``PAPER_NUM_ENVS`` copies), and one TD3 gradient
update of MATD3 (U actors, 2U critics) and of DRL-SCA (one agent) at the paper's sizes. Timings are
measured side by side in one process (best of ``rounds``). The numbers depend on the machine; compare the
ratios.

:func:`rate` is the run planner's measured rate of an off-policy competitor's run (``reprolib runs plan
--bench``), as :func:`reprolib.learners.bench.rate` is a PPO learner's.
"""
from __future__ import annotations

import math
import platform
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from ..profiles import PAPER_NUM_ENVS
from ..scenario import Scenario
from . import blocks

__all__ = ["run", "format", "rate", "project"]


def _best(fn, rounds: int) -> float:
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(quick: bool = False) -> dict:
    """Time the blocks on :meth:`Scenario.paper` (``quick``: one round instead of three)."""
    scn = Scenario.paper()
    prob = blocks.Problem.of(scn)
    rounds = 1 if quick else 3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        st = blocks.start(prob)
        lam = st.ee
        times = {"time_shares": _best(lambda: blocks.time_shares(prob, st, lam), rounds),
                 "ris": _best(lambda: blocks.ris(prob, st, lam), rounds),
                 "trajectory_step": _best(lambda: blocks._trajectory_step(prob, st, lam, 100.0, "CLARABEL"), rounds)}
    times["qin_bcd_cycle"] = times["time_shares"] + times["ris"] + times["trajectory_step"]
    times["song_sca_iteration"] = times["ris"] + times["trajectory_step"]
    n = scn.num_slots
    learned = _learned(scn, rounds)
    return {"scenario": {"U": scn.num_uavs, "K": scn.num_ues, "N": n, "M": scn.num_ris},
            "seconds_per_call": times, "seconds_per_slot": {k: v / n for k, v in times.items()},
            "ratio_qin_cycle_over_song_iteration": times["qin_bcd_cycle"] / times["song_sca_iteration"],
            "learned": learned, "rounds": rounds, "machine": platform.processor() or platform.machine()}


def _learned(scn: Scenario, rounds: int) -> dict:
    """Seconds of DRL-SCA's slot solver per call (1 and PAPER_NUM_ENVS copies) and of one TD3 update."""
    from ..env.core import UavMecCore
    from .drl_sca import SlotSolver, reference_lambda
    from .td3 import TD3, TD3Config, Replay

    out = {}
    lam = reference_lambda(scn)
    rng = np.random.default_rng(0)
    for b in (1, PAPER_NUM_ENVS):
        core = UavMecCore(scenario=scn, batch=b, seed=0)
        solver = SlotSolver(core, lam)
        accel = rng.uniform(-1, 1, (b, scn.num_uavs, 3)) * scn.a_max
        solver.plan(core, accel)  # compile once (cvxpy parameters), as in a run
        out[f"drl_sca_slot_{b}_copies"] = _best(lambda: solver.plan(core, accel), rounds)
    core = UavMecCore(scenario=scn, batch=1, seed=0)
    cfg = TD3Config()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in a run
    try:
        for name, (agents, x_dim, act) in {"matd3": (scn.num_uavs, core.local_obs_dim, core.act_dim),
                                           "drl_sca": (1, core.state_dim, 3 * scn.num_uavs)}.items():
            agent = TD3(agents, x_dim, core.state_dim, act, cfg, seed=0)
            shapes = {"x": (agents, x_dim), "z": (core.state_dim,), "a": (agents, act), "r": (agents,),
                      "x2": (agents, x_dim), "z2": (core.state_dim,), "term": ()}
            replay = Replay(cfg.batch_size, shapes, seed=0)
            replay.push({k: rng.standard_normal((cfg.batch_size, *v)).astype(np.float32) for k, v in shapes.items()})
            agent.update(replay.sample(cfg.batch_size))
            # two updates: one critic-only and one with the delayed actor step (policy_delay = 2)
            out[f"td3_update_{name}"] = _best(lambda: [agent.update(replay.sample(cfg.batch_size)) for _ in range(2)],
                                              rounds) / 2
    finally:
        torch.set_num_threads(threads)
    step = _best(lambda: core.step(np.zeros((1, scn.num_uavs, core.act_dim))), rounds)
    out["env_step_1_copy"] = step
    return out


def format(result: dict) -> str:  # noqa: A001 - name fixed by the CLI interface
    s = result["scenario"]
    lines = [f"competitor solvers on the paper scenario (U={s['U']}, K={s['K']}, N={s['N']}, M={s['M']}), "
             f"best of {result['rounds']}:"]
    for k, v in result["seconds_per_call"].items():
        lines.append(f"  {k:<20} {v:8.3f} s per call   {1e3 * result['seconds_per_slot'][k]:8.2f} ms per slot")
    lines.append(f"  Qin BCD cycle / Song SCA iteration: {result['ratio_qin_cycle_over_song_iteration']:.2f}x")
    lr = result.get("learned", {})
    if lr:
        lines.append("learned competitors (per call; one call = one slot of every copy, or one gradient update):")
        for k, v in lr.items():
            lines.append(f"  {k:<24} {1e3 * v:8.2f} ms")
        lines.append(f"  DRL-SCA slot solver / env step (1 copy): {lr['drl_sca_slot_1_copies'] / lr['env_step_1_copy']:.1f}x;"
                     f" MATD3 update / DRL-SCA update: {lr['td3_update_matd3'] / lr['td3_update_drl_sca']:.1f}x")
    return "\n".join(lines)


def rate(method: str, profile: str, scenario: str) -> dict:
    """Projected seconds per training episode of an off-policy competitor's run (``matd3``, ``drl-sca``) of
    ``profile`` on ``scenario``, on this machine, now, with its held-out evaluation phase.

    Three short runs of the profile's configuration, timed from the call (set-up included): one iteration
    without gradient updates (``learning_starts`` beyond it), one and two iterations with updates from the first
    step (``learning_starts = 0``). With ``A``, ``B``, ``C`` their seconds, an updating iteration takes
    ``C - B``, the set-up ``2 B - C`` and a non-updating iteration ``A - (2 B - C)``; the run is projected as
    set-up + its vectorised steps before ``learning_starts`` at the non-updating rate + the rest at the
    updating rate, plus the final agent's held-out evaluation (timed on the two-iteration run's agent:
    :func:`reprolib.experiments.execute.evaluations`, the store's phase). Each iteration steps
    ``Profile.num_envs`` episodes at once, so the projection keeps the profile's batching; the measured
    iterations are the first ones (an empty replay buffer: sampling a minibatch costs the same).
    """
    from .. import methods
    from ..experiments.execute import evaluations
    from ..experiments.grid import RunSpec
    from ..experiments.store import code_kind
    from ..profiles import get_profile
    from ..scenario import Scenario
    from .matd3 import learning_starts_for

    if methods.get(method).runner is None or code_kind(method) == "learner" or methods.get(method).setting == "solver":
        raise ValueError(f"method = {method!r} is invalid: rate() measures the off-policy competitors "
                         "(reprolib.learners.bench.rate measures the PPO learners; a solver's plan is rated by its solve)")
    prof = get_profile(profile)
    horizon = Scenario.preset(scenario).num_slots
    steps = prof.steps or horizon
    epi = prof.num_envs if steps == horizon else 1
    iterations = math.ceil(prof.episodes / epi)
    t, rec, spec = {}, None, None
    with tempfile.TemporaryDirectory(prefix="reprolib-rate-") as d:
        for name, n_it, starts in (("A", 1, 10 ** 12), ("B", 1, 0), ("C", 2, 0)):
            over = {"episodes": n_it * epi, "eval_every": n_it * epi, "checkpoint_every": n_it * epi}
            out = Path(d) / name
            t0 = time.perf_counter()
            rec = methods.run(method, profile=profile, seed=0, out=out, scenario=scenario, progress=False,
                              method_overrides={"learning_starts": starts}, profile_overrides=over)
            t[name] = time.perf_counter() - t0
            spec = RunSpec.make(method, 0, scenario=scenario, profile=profile,
                                method_overrides={"learning_starts": starts}, profile_overrides=over)
        t0 = time.perf_counter()
        evaluations(spec, Path(d) / "C", rec)
        ev = time.perf_counter() - t0
    before = learning_starts_for(profile) / prof.num_envs  # vectorised steps before the first update
    out = project(t["A"], t["B"], t["C"], iterations, steps, before)
    return {"s_per_episode": (out["projected_s"] + ev) / prof.episodes, **out, "evaluation_s": ev,
            "measured_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def project(t_a: float, t_b: float, t_c: float, iterations: int, steps: int, before: float) -> dict:
    """:func:`rate`'s projection of a run's training seconds from its three short runs' seconds (see there):
    ``iterations`` of ``steps`` vectorised steps, the first ``before`` of them without updates. Negative
    differences (timing noise) count as 0."""
    upd = max(t_c - t_b, 0.0)
    setup = max(2 * t_b - t_c, 0.0)
    plain = max(t_a - setup, 0.0)
    total = iterations * steps
    before = min(float(total), before)
    return {"projected_s": setup + (before * plain + (total - before) * upd) / steps, "s_per_iteration": upd,
            "s_per_iteration_without_updates": plain, "setup_s": setup}
