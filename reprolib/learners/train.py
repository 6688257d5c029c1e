"""Training runs: ``train()``, the iteration loop, tidy records, checkpoints and resume.

Each iteration is :func:`reprolib.learners.algorithm.run_iteration` (Algorithm 1 steps I-IV) on the run's
:class:`~reprolib.learners.learner.Learner`. Records (tidy CSVs, written atomically into ``out``):

* ``episodes.csv`` - one row per iteration (= per training episode when ``B = 1``), ``episode`` being
  the index of the last episode it collected: mean return of its episodes, energy efficiency and the
  episode sums (averaged over the ``B`` copies) of every per-slot metric the environment reports
  (throughput, data rate, energy terms, ...), model loss and validation error for ``-mb`` methods;
* ``agents.csv`` - one row per (iteration, agent): reward, policy/value/total loss, entropy, approx-KL,
  clip fraction, gradient norm;
* ``slots.csv`` - one row per (evaluation, slot, agent) of deterministic evaluation episodes: reward,
  per-slot metrics and, when the environment reports them, positions (Fig. 8);
* ``references.csv`` - one row per evaluation: its return next to the returns of the random policy and
  (UAV env) the straight-line heuristic on the same environment seed (:func:`~reprolib.learners.policy.reference_returns`);
* ``policies/<episode>.pt`` - the policy (actor-critic weights and statistics) at every evaluation, so that
  checkpointed policies can be evaluated on many held-out episodes afterwards
  (``reprolib.load_policy(out, checkpoint=...)``, :func:`policy_snapshots`).

``torch.set_num_threads(1)`` is set for the run: the networks are tiny, so intra-op threads cost more
in synchronisation than they save, one thread makes the float reductions run in a fixed order (same
seed -> byte-identical records), and parallel sweeps get one core per run.
"""
from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import time
from dataclasses import dataclass
from typing import Any, Mapping

import pandas as pd
import torch

from reprolib.profiles import TRAINING_FIELDS, Profile, get_profile
from reprolib.provenance import atomic_open, atomic_write_bytes
from reprolib.validation import ConfigError

from .algorithm import run_iteration
from .config import MethodConfig, apply_overrides
from .learner import Learner, seed_int
from .policy import reference_returns
from .vec import make_core

__all__ = ["RunRecord", "Learner", "train", "make_uav_core", "resolve_scenario", "PROFILE_OVERRIDES",
           "POLICY_DIR", "policy_snapshots"]

#: Folder (in a run's ``out``) of the policy snapshots taken at every evaluation.
POLICY_DIR = "policies"


def policy_snapshots(out) -> dict[int, pathlib.Path]:
    """``episode -> snapshot file`` of the policies a run saved at its evaluations (oldest first)."""
    d = pathlib.Path(out) / POLICY_DIR
    return {int(p.stem): p for p in sorted(d.glob("*.pt"), key=lambda p: int(p.stem))}


#: Profile fields a run may override (``train(profile_overrides=...)``).
PROFILE_OVERRIDES = tuple(k for k in TRAINING_FIELDS if k not in ("name", "method_overrides"))


@dataclass
class RunRecord:
    """Result of ``train``: tidy records, the resolved configuration and the output folder."""

    episodes: pd.DataFrame
    agents: pd.DataFrame
    slots: pd.DataFrame
    config: dict
    out: pathlib.Path | None = None
    references: pd.DataFrame | None = None

    def summary(self) -> dict:
        """Last training return, last evaluation return and where it lies between the references.

        ``relative_to_references = (R - R_random) / (R_straight_line - R_random)`` of the last evaluation:
        0 is the random policy's return, 1 the straight-line heuristic's (on the same environment seed).
        """
        last = self.episodes.tail(1).to_dict("records")
        out = {"last_episode": last[0] if last else None}
        if self.references is not None and len(self.references):
            ref = self.references.iloc[-1].to_dict()
            out["evaluation"] = ref
            if "straight_line_return" in ref and ref["straight_line_return"] != ref["random_return"]:
                out["relative_to_references"] = ((ref["eval_return"] - ref["random_return"])
                                                 / (ref["straight_line_return"] - ref["random_return"]))
        return out


def resolve_scenario(scenario):
    """``(Scenario, preset name or None)`` from a ``Scenario``, a preset name or None (the paper's)."""
    from reprolib.scenario import PRESETS, Scenario

    if scenario is None:
        scenario = "paper"
    if isinstance(scenario, str):
        return Scenario.preset(scenario), scenario
    if not isinstance(scenario, Scenario):
        raise ConfigError(f"scenario = {scenario!r} is invalid: must be a reprolib.Scenario, a preset name "
                          f"({', '.join(PRESETS)}) or None")
    h = scenario.content_hash()
    return scenario, next((n for n, f in PRESETS.items() if f().content_hash() == h), None)


def make_uav_core(batch: int, seed: int, scenario=None, **options):
    """The paper's environment (``reprolib.env.core.UavMecCore``) on ``scenario`` (default: the paper's)."""
    from reprolib.env.core import UavMecCore

    return UavMecCore(scenario=resolve_scenario(scenario)[0], batch=batch, seed=seed, **options)


def _env_name(env_fn) -> str:
    if env_fn is None:
        return "reprolib.env.core.UavMecCore"
    return getattr(env_fn, "__qualname__", type(env_fn).__name__)


def _resolve_profile(profile: str, episodes, profile_overrides) -> Profile:
    over = dict(profile_overrides or {})
    bad = sorted(set(over) - set(PROFILE_OVERRIDES))
    if bad:
        raise ConfigError(f"profile_overrides key(s) {bad} are invalid: allowed keys are {', '.join(PROFILE_OVERRIDES)}")
    if episodes is not None:
        if "episodes" in over:
            raise ConfigError("episodes is given twice: as episodes= and in profile_overrides; give one")
        over["episodes"] = episodes
    return dataclasses.replace(get_profile(profile), **over)


def train(method: str, env_fn=None, *, profile: str = "smoke", seed: int = 0, out: str | pathlib.Path | None = None,
          scenario=None, episodes: int | None = None, method_overrides: Mapping[str, Any] | None = None,
          profile_overrides: Mapping[str, Any] | None = None, progress: bool = False) -> RunRecord:
    """Train ``method`` and return its records.

    Parameters
    ----------
    method : str
        A learned method of the registry :data:`reprolib.methods.METHODS` (e.g. ``ours-mb``).
    env_fn : callable or None
        None: the paper's UAV environment on ``scenario``. Otherwise a zero-argument factory returning a
        PettingZoo ``ParallelEnv`` (or a Gymnasium env) with Box observations and Box or Discrete actions.
    profile : {"smoke", "quick", "paper"}
        Amount of compute (:func:`reprolib.profiles.get_profile`); the paper profile is Section V's
        2000 episodes x 100 slots.
    seed : int
        Run seed (same seed -> byte-identical CSV records).
    out : path or None
        Folder for ``config.json``, the CSV records and ``checkpoint.pt``; re-running with the same
        arguments resumes from the checkpoint.
    scenario : Scenario, str or None
        The UAV environment's scenario: a ``reprolib.Scenario``, a preset name
        (``Scenario.preset(name)``) or None (the paper's). Its content hash and preset name are recorded
        in ``config.json``. Only with ``env_fn=None``.
    episodes : int or None
        Convenience for ``profile_overrides={"episodes": episodes}``.
    method_overrides : mapping or None
        Fields of the method's ``MethodConfig`` (``{"kappa": 2, "T": 5, "ppo__lr": 1e-3}``; see
        :func:`reprolib.learners.config.apply_overrides`), applied after the profile's own method overrides.
    profile_overrides : mapping or None
        Fields of the profile (:data:`PROFILE_OVERRIDES`: ``episodes``, ``num_envs``, ``steps``,
        ``eval_every``, ``checkpoint_every``, ``env_options``).
    progress : bool
        Show a progress bar.

    Returns
    -------
    RunRecord
    """
    prof = _resolve_profile(profile, episodes, profile_overrides)
    from reprolib.methods import learner_config

    m_over = dict(method_overrides or {})
    cfg = apply_overrides(learner_config(method), {**prof.method_overrides, **m_over})
    config, scn = run_config(method, prof, seed, env_fn, scenario, m_over, cfg.to_dict())
    out_path, ckpt = open_run_folder(out, config, scn)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run(cfg, env_fn, scn, prof, int(seed), config, out_path, ckpt, progress)
    finally:
        torch.set_num_threads(threads)


def run_config(method: str, prof: Profile, seed: int, env_fn, scenario, method_overrides: Mapping[str, Any],
               method_config: dict) -> tuple[dict, Any]:
    """A run's ``config.json`` content and its scenario (None with ``env_fn``); shared with the competitors' runs."""
    config = {"method": method, "profile": prof.training(), "seed": int(seed), "env": _env_name(env_fn),
              "method_overrides": {k: repr(v) for k, v in sorted(method_overrides.items())},
              "method_config": method_config}
    scn = None
    if env_fn is None:
        scn, preset = resolve_scenario(scenario)
        config["scenario"] = {"preset": preset, "content_hash": scn.content_hash()}
    elif scenario is not None:
        raise ConfigError(f"scenario = {scenario!r} is invalid with env_fn given: the scenario configures the UAV "
                          "environment only (env_fn=None)")
    return config, scn


def open_run_folder(out, config: dict, scn) -> tuple[pathlib.Path | None, dict | None]:
    """Create or reopen the run folder ``out``: ``(path, checkpoint or None)``.

    A new folder gets ``config.json`` (and ``scenario.toml``); an existing one must hold the same
    configuration (:class:`ConfigError` naming the differences otherwise) and yields its checkpoint.
    """
    out_path = pathlib.Path(out) if out is not None else None
    ckpt = None
    if out_path is not None:
        out_path.mkdir(parents=True, exist_ok=True)
        cfile = out_path / "config.json"
        text = json.dumps(config, indent=2, sort_keys=True, default=repr)
        if cfile.exists():
            if cfile.read_text() != text:
                raise ConfigError(f"out = {str(out_path)!r} is invalid: it holds a run with a different "
                                  f"configuration (differs in {_differences(cfile.read_text(), text)}); "
                                  "use another out folder or delete it")
            if (out_path / "checkpoint.pt").exists():
                ckpt = torch.load(out_path / "checkpoint.pt", weights_only=False)
        else:
            atomic_write_bytes(cfile, text.encode())
        if scn is not None:  # what reprolib.load_policy rebuilds the environment from
            atomic_write_bytes(out_path / "scenario.toml", scn.to_toml(comments=False).encode())
    return out_path, ckpt


def _differences(old_json: str, new_json: str) -> str:
    """The top-level (and one level down) keys in which two config.json texts differ."""
    try:
        old, new = json.loads(old_json), json.loads(new_json)
    except ValueError:
        return "everything: the stored config.json is not JSON"
    keys = []
    for k in sorted(old.keys() | new.keys()):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            keys += [f"{k}.{j}" for j in sorted(a.keys() | b.keys()) if a.get(j) != b.get(j)]
        elif a != b:
            keys.append(k)
    return ", ".join(keys) or "formatting"


def _build_core(env_fn, scenario, batch: int, seed: int, env_options: dict):
    if env_fn is None:
        return make_uav_core(batch, seed, scenario, **dict(env_options))
    return make_core(env_fn, batch)


class EpisodeBar:
    """The training loops' progress bar over episodes (tqdm), or nothing with ``show=False``."""

    def __init__(self, show: bool, total: int, initial: int, desc: str):
        self.bar = None
        if show:
            from tqdm.auto import tqdm
            self.bar = tqdm(total=total, initial=initial, desc=desc, unit="ep")

    def update(self, episodes: int, ret: float) -> None:
        if self.bar is not None:
            self.bar.update(episodes)
            self.bar.set_postfix(ret=f"{ret:.4g}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def crossed(every: int, before: int, after: int) -> bool:
    """A multiple of ``every`` episodes was reached during an iteration (episodes ``(before, after]``)."""
    return bool(every) and after // every > before // every


def evaluation_point(evaluator, eval_core, seed: int, episode: int, slot_rows: list, ref_rows: list,
                     refs: dict | None) -> dict:
    """Record one evaluation point of a run (the learners' and the off-policy competitors' loops).

    Runs :meth:`Learner.evaluate` of ``evaluator`` (an object with the learner's ``evaluate`` interface) on
    ``eval_core`` with episode seed ``seed_int(seed, 2000)``, appends its per-slot rows (tagged ``episode``)
    to ``slot_rows`` and its return, with the reference policies' returns, to ``ref_rows``. ``refs``: the
    references' returns computed at an earlier point (None: computed here; they depend only on the seed, so
    they are regenerated on resume, never checkpointed). Returns ``refs``.
    """
    ev = Learner.evaluate(evaluator, eval_core, seed=seed_int(seed, 2000))
    slot_rows.extend({"episode": episode, **r} for r in ev)
    if refs is None:
        refs = reference_returns(eval_core, seed_int(seed, 2000))
    ref_rows.append({"episode": episode, "eval_return": float(sum(r["reward"] for r in ev)),
                     **{f"{k}_return": v for k, v in refs.items()}})
    return refs


def _run(cfg: MethodConfig, env_fn, scenario, prof: Profile, seed: int, config: dict, out_path, ckpt,
         progress: bool):
    core = _build_core(env_fn, scenario, prof.num_envs, seed_int(seed, 10), prof.env_options)
    eval_core = _build_core(env_fn, scenario, 1, seed_int(seed, 11), prof.env_options)
    steps = prof.steps or core.horizon or 128
    epi = core.batch if core.horizon is not None and steps == core.horizon else 1
    iterations = math.ceil(prof.episodes / epi)
    learner = Learner(cfg, core, seed=seed, steps=steps, total_iterations=iterations)
    ep_rows, ag_rows, slot_rows, ref_rows, refs = [], [], [], [], None
    if ckpt is not None:
        learner.load_state_dict(ckpt["learner"])
        ep_rows, ag_rows, slot_rows = ckpt["episodes"], ckpt["agents"], ckpt["slots"]
        ref_rows = list(ckpt.get("references", []))
    timing = {"seconds": 0.0, "iterations": 0}
    if ckpt is not None:  # wall time up to the checkpoint (iterations after it are redone, not counted)
        timing.update(ckpt.get("timing", {}))
    bar = EpisodeBar(progress, iterations * epi, learner.iteration * epi, cfg.name)

    def checkpoint():
        if out_path is None:
            return
        e, a, s = _frames(ep_rows, ag_rows, slot_rows)
        _write_csv(e, out_path / "episodes.csv")
        _write_csv(a, out_path / "agents.csv")
        _write_csv(s, out_path / "slots.csv")
        _write_csv(pd.DataFrame(ref_rows), out_path / "references.csv")
        _save_checkpoint({"learner": learner.state_dict(), "episodes": ep_rows, "agents": ag_rows,
                          "slots": slot_rows, "references": ref_rows, "timing": dict(timing)},
                         out_path / "checkpoint.pt")
        atomic_write_bytes(out_path / "timing.json", json.dumps(timing, indent=2).encode())

    while learner.iteration < iterations:
        t0 = time.perf_counter()
        ep, agents = run_iteration(learner)
        timing["seconds"] += time.perf_counter() - t0
        timing["iterations"] += 1
        ep_rows.append(ep)
        ag_rows.extend(agents)
        it = learner.iteration
        last = it == iterations
        before, after = (it - 1) * epi, it * epi  # episodes completed before / after this iteration
        if last or crossed(prof.eval_every, before, after):
            refs = evaluation_point(learner, eval_core, seed, ep["episode"], slot_rows, ref_rows, refs)
            if out_path is not None:  # rewritten identically if the iteration is redone after a resume
                _save_checkpoint({"ac": learner.ac.state_dict(), "episode": ep["episode"],
                                  "iteration": learner.iteration},
                                 out_path / POLICY_DIR / f"{ep['episode']}.pt")
        bar.update(epi, ep["return"])
        if last or crossed(prof.checkpoint_every, before, after):
            checkpoint()
    bar.close()
    e, a, s = _frames(ep_rows, ag_rows, slot_rows)
    return RunRecord(episodes=e, agents=a, slots=s, config=config, out=out_path, references=pd.DataFrame(ref_rows))


# -- records ---------------------------------------------------------------------------------------------------

def _write_csv(df: pd.DataFrame, path: pathlib.Path) -> None:
    with atomic_open(path, "w") as fh:
        df.to_csv(fh, index=False)


def _save_checkpoint(obj: dict, path: pathlib.Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as fh:
        torch.save(obj, fh)


def _frames(ep_rows, ag_rows, slot_rows):
    return pd.DataFrame(ep_rows), pd.DataFrame(ag_rows), pd.DataFrame(slot_rows)


