"""Registry entry point of the solver competitors and their records.

``reprolib.methods.run("sca", ...)`` and ``run("dinkelbach-bcd", ...)`` land in :func:`solve`, with the
keyword arguments of the learners' ``train`` (``profile, seed, out, scenario, method_overrides,
profile_overrides, progress``). A solver is not trained: it runs its iterations once (deterministic, the
seed only picks the evaluation episode): :func:`solve_plan` computes the plan and its records, which depend
on no seed (the run store computes them once for all seeds of a grid), and :func:`solve` adds the seed's
evaluation. Both return a :class:`SolverRecord`, a :class:`reprolib.learners.train.RunRecord` with

* ``episodes`` - the iteration trace, one row per iteration (``episode`` = row number, ``phase``,
  ``lambda``, ``F = R - lambda E``, EE, throughput, data rate, energy, seconds); ``return`` is NaN: the
  environment's reward of Eq. (49) is not defined for a plan (errata ``sota-policy-loss``);
* ``agents`` - one row per UAV for the final plan (its bits and flight energy); the policy, value and
  total losses are NaN: a solver has none (Table III's "n/a");
* ``slots`` - the final plan slot by slot and UAV by UAV on the model channels;
* ``evaluations`` - the final plan scored on the solver's model and on the environment's stochastic
  channels of the evaluation episode the learners use for the same seed (EE, throughput, data rate,
  energy, dropped bits, largest violation of each of C1-C16).

With ``out`` the records go to CSV files (atomic writes) plus ``plan.npz``; a folder with a finished plan of
the same configuration (``config.json``: method, profile, scenario, solver settings; no seed) is read back
instead of solved again (floats read back exactly), so a killed run resumes by re-running and the
runs of other seeds reuse the plan. ``evaluations.csv`` holds the evaluation of the last :func:`solve` call.
"""
from __future__ import annotations

import dataclasses
import json
import pathlib
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..learners.learner import seed_int
from ..learners.train import RunRecord, _write_csv, resolve_scenario
from ..profiles import get_profile
from ..provenance import atomic_open, atomic_write_bytes
from ..scenario import Scenario
from ..system import objective
from ..validation import ConfigError
from . import bcd, model, sca
from .config import SolverConfig

__all__ = ["SOLVER_METHODS", "SolverRecord", "solve", "solve_plan", "evaluation_rows", "held_out_rows"]

#: method id -> solver module.
SOLVER_METHODS = {"dinkelbach-bcd": bcd, "sca": sca}
_PLAN_FRAMES = ("episodes", "agents", "slots")  # the plan's records (no seed)


@dataclass
class SolverRecord(RunRecord):
    """A :class:`~reprolib.learners.train.RunRecord` plus the evaluations table and the final plan."""

    evaluations: pd.DataFrame | None = None
    plan: objective.Plan | None = None


def evaluation_rows(scn: Scenario, plan: objective.Plan, seed: int) -> list[dict]:
    """The final plan on the model channels and on the environment's fading of the learners' evaluation
    episode for ``seed`` (core seed ``seed_int(seed, 11)``, episode seed ``seed_int(seed, 2000)``, as in
    :func:`reprolib.learners.train.train`)."""
    return [_score_row(scn, plan, model.score_model(scn, plan), channels="model", seed=seed),
            _score_row(scn, *model.score_env(scn, plan, seed_int(seed, 11), seed_int(seed, 2000)),
                       channels="env", seed=seed)]


def held_out_rows(scn: Scenario, plan: objective.Plan, env_seeds) -> list[dict]:
    """The plan on the environment's stochastic channels of the episodes reset with ``env_seeds``: the
    held-out evaluation episodes of :func:`reprolib.learners.policy.evaluate` for the same seeds (the
    fading of an episode depends only on its reset seed), one row per episode."""
    return [_score_row(scn, *model.score_env(scn, plan, 0, s), episode=k, env_seed=s)
            for k, s in enumerate(env_seeds)]


def _score_row(scn: Scenario, plan: objective.Plan, res: objective.PlanResult, **meta) -> dict:
    s = res.summary()
    viol = model.violations(scn, plan, res)
    return {**meta, "ee_bits_per_j": s["ee_bits_per_joule"], "throughput_bps": s["throughput_bps"],
            "data_rate_bps": s["data_rate_bps"], "energy_total_j": s["energy_j"], "dropped_bits": s["dropped_bits"],
            "feasible": model.feasible(scn, plan, res), **{f"violation_{c}": v for c, v in viol.items()}}


def _agent_rows(scn: Scenario, res: objective.PlanResult, episode: int) -> list[dict]:
    nan = float("nan")
    fly = res.energy["fly"].sum(axis=0)
    return [{"episode": episode, "agent": u, "reward": nan, "policy_loss": nan, "value_loss": nan,
             "total_loss": nan, "offloaded_bits": float(res.l_o[:, u].sum()),
             "computed_bits": float(res.l_comp[:, u].sum()), "relayed_bits": float(res.l_r[:, u].sum()),
             "energy_fly_j": float(fly[u])} for u in range(scn.num_uavs)]


def _slot_rows(scn: Scenario, plan: objective.Plan, res: objective.PlanResult, episode: int) -> list[dict]:
    rows = []
    for n in range(scn.num_slots):
        for u in range(scn.num_uavs):
            q, v = plan.q[n + 1, u], plan.v[n + 1, u]
            rows.append({"episode": episode, "slot": n, "agent": u, "reward": float("nan"),
                         "position_x": q[0], "position_y": q[1], "position_z": q[2],
                         "velocity_x": v[0], "velocity_y": v[1], "velocity_z": v[2],
                         "tau_o": float(plan.tau_o[n, u].sum()), "tau_r": float(plan.tau_r[n, u].sum()),
                         "offloaded_bits": float(res.l_o[n, u].sum()), "computed_bits": float(res.l_comp[n, u].sum()),
                         "relayed_bits": float(res.l_r[n, u].sum()), "energy_fly_j": float(res.energy["fly"][n, u])})
    return rows


def _config(method_id: str, profile: str, scn: Scenario, preset, cfg: SolverConfig) -> dict:
    """What a plan depends on (no seed)."""
    from dataclasses import asdict

    return {"method": method_id, "profile": profile, "scenario": preset, "scenario_hash": scn.content_hash(),
            "solver_config": asdict(cfg)}


def _load(out: pathlib.Path, config: dict) -> SolverRecord | None:
    cfile = out / "config.json"
    if not cfile.exists():
        return None
    if json.loads(cfile.read_text()) != config:
        raise ConfigError(f"out = {str(out)!r} is invalid: it holds a run with a different configuration; "
                          "use another folder or delete it")
    if not all((out / f"{f}.csv").exists() for f in _PLAN_FRAMES) or not (out / "plan.npz").exists():
        return None
    frames = {f: pd.read_csv(out / f"{f}.csv", engine="python") for f in _PLAN_FRAMES}  # python: exact floats
    with np.load(out / "plan.npz") as z:
        plan = objective.Plan(**{k: z[k] for k in z.files})
    return SolverRecord(config=config, out=out, plan=plan, **frames)


def _save(out: pathlib.Path, rec: SolverRecord) -> None:
    for f in _PLAN_FRAMES:
        _write_csv(getattr(rec, f), out / f"{f}.csv")
    fields = {f.name: getattr(rec.plan, f.name) for f in dataclasses.fields(rec.plan)
              if getattr(rec.plan, f.name) is not None}  # None: the field's default
    with atomic_open(out / "plan.npz", "wb") as fh:  # written last: its presence marks a finished plan
        np.savez(fh, **fields)


def solve(method_id: str, *, profile: str = "smoke", seed: int = 0, out=None, scenario=None,
          method_overrides: dict | None = None, profile_overrides: dict | None = None, progress: bool = False,
          episodes: int | None = None) -> SolverRecord:
    """Run the solver competitor ``method_id`` (``sca`` or ``dinkelbach-bcd``) and return its records.

    Parameters
    ----------
    method_id : {"sca", "dinkelbach-bcd"}
    profile : {"smoke", "quick", "paper"}
        Iteration budget (:meth:`SolverConfig.for_profile`).
    seed : int
        Picks the evaluation episode on the environment's channels (the solver itself is deterministic).
    out : path, optional
        Run folder (records, ``plan.npz``); a finished plan with the same configuration is read back.
    scenario : Scenario, preset name or None (the paper's)
    method_overrides : dict, optional
        :class:`SolverConfig` fields (``max_outer=5``, ``trust_radius=50.0``, ...).
    profile_overrides : dict, optional
        Accepted for the learners' signature; a solver uses none (a non-empty dict is an error).
    progress : bool
        Print one line per iteration.
    episodes : None
        Accepted for the CLI's signature; solvers are not trained (must be None).
    """
    if profile_overrides:
        raise ConfigError(f"profile_overrides = {profile_overrides!r} is invalid: solver competitors take none")
    if episodes is not None:
        raise ConfigError(f"episodes = {episodes!r} is invalid for {method_id}: a solver is not trained "
                          "(use method_overrides={'max_outer': ...})")
    rec = solve_plan(method_id, profile=profile, scenario=scenario, method_overrides=method_overrides, out=out,
                     progress=progress)
    scn, _ = resolve_scenario(scenario)
    rec.config = {**rec.config, "seed": int(seed)}
    rec.evaluations = pd.DataFrame(evaluation_rows(scn, rec.plan, seed))
    if rec.out is not None:
        _write_csv(rec.evaluations, rec.out / "evaluations.csv")
    return rec


def solve_plan(method_id: str, *, profile: str = "smoke", scenario=None, method_overrides: dict | None = None,
               out=None, progress: bool = False) -> SolverRecord:
    """The final plan of ``method_id`` and its seed-free records (``episodes``, ``agents``, ``slots``; no
    ``evaluations``): the part of :func:`solve` that no seed changes. Parameters as in :func:`solve`; a
    finished ``out`` with the same configuration is read back instead of solved again."""
    if method_id not in SOLVER_METHODS:
        raise ConfigError(f"method = {method_id!r} is invalid: solver competitors are {', '.join(SOLVER_METHODS)}")
    get_profile(profile)
    scn, preset = resolve_scenario(scenario)
    cfg = SolverConfig.for_profile(profile, **(method_overrides or {}))
    config = _config(method_id, profile, scn, preset, cfg)
    out_path = pathlib.Path(out) if out is not None else None
    if out_path is not None:
        done = _load(out_path, config)
        if done is not None:
            return done
        out_path.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out_path / "config.json", json.dumps(config, sort_keys=True).encode())
    show = (lambda row: print(f"{method_id} {row['phase']:>11} {row['iteration']:3d}  EE {row['ee']:.6g} bit/J  "
                              f"F {row['F']:.4g}  {row['seconds']:.2f} s", flush=True)) if progress else None
    state, trace = SOLVER_METHODS[method_id].solve(scn, cfg, progress=show)
    episodes_df = pd.DataFrame(trace)
    episodes_df.insert(0, "episode", np.arange(len(episodes_df)))
    episodes_df.insert(1, "return", float("nan"))
    last = len(episodes_df) - 1
    rec = SolverRecord(episodes=episodes_df, agents=pd.DataFrame(_agent_rows(scn, state.result, last)),
                       slots=pd.DataFrame(_slot_rows(scn, state.plan, state.result, last)), config=config,
                       out=out_path, plan=state.plan)
    if out_path is not None:
        _save(out_path, rec)
    return rec
