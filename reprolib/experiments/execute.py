"""Computing runs of the store: one run in a worker (:func:`execute`), many in local processes or on Dask.

:func:`execute` is the unit of work: it takes the run's lock, trains (resuming from the work directory's
checkpoint when an earlier attempt was killed), publishes the records and removes the checkpoint. It is
idempotent, so a rerun after ``kill -9`` of the driver or of a worker computes only what is missing, and
because the learners give byte-identical records for one seed whether or not they were resumed, so does
the store. :func:`run_specs` schedules it on a process pool (``jobs`` processes, one torch thread each) or,
given a scheduler address or a ``distributed.Client``, on a Dask cluster (a laptop's ``LocalCluster``, a
workstation, or Slurm via dask-jobqueue: the store root must then be on a file system the workers share).

A solver's runs of all seeds share one plan (:func:`solver_plan`): the first run computes it under the plan's
lock, the others read it back. :func:`run_specs` first tries a run without waiting for a plan another
worker is computing and, if it is busy, queues the run again at the end (then waiting), so a worker does
other runs meanwhile.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Iterable

from .grid import RunSpec
from ..provenance import atomic_write_text
from .store import (SLOT_COLUMNS, Busy, PlanBusy, RunStore, code_kind, equivalent, eval_episodes, plan_key,
                    resolved_profile, shares_plan, spec_code_version)

__all__ = ["execute", "run_specs", "train_records", "solver_plan", "evaluations", "progress_episodes", "THREAD_ENV"]

#: Environment that keeps every native thread pool at one thread in a worker.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def train_records(spec: RunSpec, out: Path, store: RunStore, wait: bool = True) -> tuple[dict, dict]:
    """Train ``spec`` into ``out`` through :func:`reprolib.methods.run`; ``(tables, info)``.

    The one adapter between the store and the runners' public API (``train(method, *, profile, seed, out,
    scenario, method_overrides, profile_overrides, progress)``): it turns the returned record (``episodes``,
    ``agents``, ``slots`` frames, ``config``) into the store's tables and adds :func:`evaluations`. A solver
    (:func:`~reprolib.experiments.store.shares_plan`) takes its plan from :func:`solver_plan` in ``store``
    instead (``wait``: for a plan another process is computing, else :class:`PlanBusy`); its trace's
    wall-clock ``seconds`` go to ``info`` (``timing.solver_seconds``), not into the records, which are thus
    the same bytes whichever seed's run computed the plan.
    """
    from .. import methods

    mo, po = spec.overrides()
    if "env_options" in po:  # the store merges env_options into the profile's; train replaces them
        po["env_options"] = dict(resolved_profile(spec).env_options)
    kwargs = dict(profile=spec.profile, seed=spec.seed, out=out, progress=False, scenario=spec.scenario,
                  method_overrides=mo, profile_overrides=po)
    t0 = time.perf_counter()
    extra = {}
    if shares_plan(spec):
        rec, extra["plan"] = solver_plan(spec, store, wait=wait)
        extra["timing"] = {"solver_seconds": float(rec.episodes["seconds"].sum())}
        rec.episodes = rec.episodes.drop(columns="seconds")
    else:
        rec = methods.run(spec.method, **kwargs)
    slots = rec.slots
    if len(slots):
        slots = slots[slots["episode"] == slots["episode"].max()]
        slots = slots[[c for c in SLOT_COLUMNS if c in slots.columns]].reset_index(drop=True)
    t1 = time.perf_counter()
    evals = evaluations(spec, out, rec)
    timing = json.loads((out / "timing.json").read_text()) if (out / "timing.json").is_file() else {}
    info = {"timing": {**timing, **extra.pop("timing", {}), "call_seconds": t1 - t0,
                       "evaluation_seconds": time.perf_counter() - t1},
            "checkpoint_bytes": _size(out / "checkpoint.pt"), "train_config": rec.config, **extra}
    return {"episodes": rec.episodes, "agents": rec.agents, "slots": slots, "evaluations": evals}, info


def solver_plan(spec: RunSpec, store: RunStore, wait: bool = True) -> tuple:
    """The plan of the solver run ``spec`` and its seed-free records
    (:func:`reprolib.competitors.runner.solve_plan`), computed once per
    :func:`~reprolib.experiments.store.plan_key` and shared by the runs of every seed; ``(record, info)``.

    The first run computes the plan in ``<root>/.plans/.work/<plan hash>`` under the plan's lock (a killed
    attempt is redone) and renames the finished folder to :meth:`RunStore.plan_path`; every run then reads
    the plan back from there, so a run that computed it and one that reused it see the same numbers.
    ``wait``: wait for a plan another process is computing (else :class:`PlanBusy`). ``info``: the plan's
    hash, whether this call ``computed`` it, and the seconds it took (``solver_seconds``).
    """
    from ..competitors.runner import solve_plan

    mo, _ = spec.overrides()
    kwargs = dict(profile=spec.profile, scenario=spec.scenario, method_overrides=mo)
    final = store.plan_path(spec)
    computed = False
    if not final.is_dir():
        with store.claim_plan(spec, wait=wait) as work:
            if not final.is_dir():  # not published by another process while this one waited
                rec = solve_plan(spec.method, out=work, **kwargs)
                atomic_write_text(work / "plan.json", json.dumps(
                    {"key": plan_key(spec), "computed_by": spec.name(),
                     "solver_seconds": float(rec.episodes["seconds"].sum())}, indent=2, sort_keys=True))
                os.replace(work, final)
                computed = True
    rec = solve_plan(spec.method, out=final, **kwargs)
    return rec, {"hash": final.name, "computed": computed, "computed_by":
                 json.loads((final / "plan.json").read_text())["computed_by"]}


def evaluations(spec: RunSpec, out: Path, rec) -> "pd.DataFrame":
    """Per-episode metrics on :func:`~reprolib.experiments.store.eval_episodes` held-out episodes
    (environment seeds ``seed_int(seed, EVAL_STREAM, k)``, the same for every method of one seed).

    Column ``action``: ``"mode"`` (the deterministic action: a learner's mean or argmax, an off-policy
    competitor's actor, a solver's plan) or ``"sampled"`` (a learner's stochastic policy, the one PPO trains;
    its action noise from the policy's own generator, so reproducible).

    * a PPO learner: every policy the run saved at an evaluation point, in both action modes
      (:func:`reprolib.learners.train.policy_snapshots`; column ``policy_episode``, the training episode it
      followed; the largest is the final policy) through :func:`reprolib.learners.policy.evaluate`, with the
      reference returns computed once (:func:`reprolib.learners.policy.reference_table`);
    * an off-policy competitor (``matd3``, ``drl-sca``): its final agent, deterministic, through
      :func:`reprolib.competitors.offpolicy.evaluation_slots` (the same episode sums);
    * a solver: its final plan on the same episodes' stochastic channels
      (:func:`reprolib.competitors.runner.held_out_rows`).
    """
    import pandas as pd

    from ..learners.learner import seed_int
    from ..learners.policy import EVAL_STREAM, evaluate, reference_table
    from ..learners.train import policy_snapshots
    from ..scenario import Scenario

    n = eval_episodes(spec.profile)
    seeds = [seed_int(spec.seed, EVAL_STREAM, k) for k in range(n)]
    if code_kind(spec.method) == "learner":
        # the reference returns depend on the episodes only: once for all the run's policies
        refs = reference_table(Scenario.preset(spec.scenario), seeds, resolved_profile(spec).env_options)
        # the mode action and the sampled policy PPO optimises: for an undertrained Gaussian policy they are
        # different policies (paper/investigations/coupled-vs-random.md), so both are recorded
        parts = [evaluate(out, episodes=n, seed=spec.seed, checkpoint=path, references=refs, deterministic=mode,
                          out=out / f"evaluation-{ep}-{name}.csv").assign(policy_episode=ep, action=name)
                 for ep, path in policy_snapshots(out).items() for name, mode in (("mode", True), ("sampled", False))]
        return _lead(pd.concat(parts, ignore_index=True))
    scn = Scenario.preset(spec.scenario)
    if getattr(rec, "agent", None) is not None:
        from ..competitors.offpolicy import evaluation_slots

        eps = evaluation_slots(rec, seeds, scn, resolved_profile(spec).env_options)
        last = int(rec.episodes["episode"].max())
        return _lead(pd.DataFrame([{"policy_episode": last, "action": "mode", "episode": k, "env_seed": s,
                                    **episode_sums(rows)} for k, (s, rows) in enumerate(zip(seeds, eps))]))
    if getattr(rec, "plan", None) is None:
        raise RuntimeError(f"{spec.name()}: its runner returned neither learner snapshots, an agent nor a plan")
    from ..competitors.runner import held_out_rows

    return _lead(pd.DataFrame(held_out_rows(scn, rec.plan, seeds)).assign(action="mode"))


def _lead(df: "pd.DataFrame") -> "pd.DataFrame":
    """``df`` with the columns that identify an evaluation (``policy_episode``, ``action``) first."""
    first = [c for c in ("policy_episode", "action") if c in df.columns]
    return df[[*first, *[c for c in df.columns if c not in first]]].reset_index(drop=True)


def episode_sums(rows: list[dict]) -> dict:
    """``return`` and the episode sums of one evaluation episode's per-slot rows (``Learner.evaluate``), by
    :func:`reprolib.learners.policy.evaluate`'s rule: metrics in bits or joules, summed over agents and slots,
    per-copy ones once; ``ee_bits_per_j`` = throughput / energy."""
    from ..env.core import COPY_INFO_KEYS

    out = {"return": float(sum(r["reward"] for r in rows))}
    for r in rows:
        for k, v in r.items():
            if ("bits" in k or k.endswith("_j")) and (r["agent"] == 0 or k not in COPY_INFO_KEYS):
                out[k] = out.get(k, 0.0) + float(v)
    if out.get("energy_total_j", 0.0) > 0 and "throughput_bits" in out:
        out["ee_bits_per_j"] = out["throughput_bits"] / out["energy_total_j"]
    return out


def _size(p: Path) -> int | None:
    return p.stat().st_size if p.is_file() else None


def execute(spec: dict, root: str | None = None, wait_plan: bool = True) -> dict:
    """Compute one run (a :meth:`RunSpec.to_dict`) into the store at ``root``; a summary dict.

    Safe to call for a run that is done (returns at once), busy elsewhere (``status: busy``) or was
    interrupted (resumes). ``wait_plan``: a solver run whose plan another process is computing waits for it;
    with False it returns at once with ``status: deferred``.
    """
    import torch

    os.environ.update(THREAD_ENV)
    torch.set_num_threads(1)
    s = RunSpec.from_dict(spec)
    store = RunStore(root)
    try:
        with store.claim(s) as work:
            meta = store.meta(s)
            if meta is not None and store.is_current(s, meta):
                status = "done"
            else:
                _fresh_work(work, spec_code_version(s), store, s)
                try:
                    tables, info = train_records(s, work, store, wait=wait_plan)
                except PlanBusy:  # nothing computed: leave the run "missing", not "partial"
                    shutil.rmtree(work)
                    return {"spec": spec, "status": "deferred"}
                store.publish(s, tables, info)
                status = "computed"
        store.clean(s)
    except Busy:
        return {"spec": spec, "status": "busy"}
    return {"spec": spec, "status": status, "path": str(store.path(s)),
            "seconds": (store.meta(s) or {}).get("timing", {}).get("seconds")}


def _fresh_work(work: Path, version: str, store: RunStore, spec: RunSpec) -> None:
    """Keep an interrupted run's checkpoint only if the same code (``version``) wrote it, or code that
    ``reprolib runs revalidate`` accepted as equivalent to it for this method and profile (its runs' records
    came back byte-identical, so its checkpoints hold the same state); otherwise start afresh."""
    tag = work / "code_version"
    if tag.is_file():
        old = tag.read_text()
        if old == version or equivalent(store.base(spec), spec.profile, spec.method, old, version) is not None:
            return
    shutil.rmtree(work)
    work.mkdir(parents=True)
    atomic_write_text(tag, version)


def _init_worker() -> None:
    """Pool initialiser: one thread, and die with the driver (Linux ``PR_SET_PDEATHSIG``)."""
    os.environ.update(THREAD_ENV)
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def progress_episodes(store: RunStore, spec: RunSpec) -> int:
    """Training episodes completed so far by a run in progress (from its last checkpoint's timing)."""
    p = store.work(spec) / "timing.json"
    try:
        its = json.loads(p.read_text()).get("iterations", 0)
    except (OSError, ValueError):
        return 0
    prof = resolved_profile(spec)
    return min(prof.episodes, its * prof.num_envs)


def run_specs(specs: Iterable[RunSpec], store: RunStore, *, jobs: int = 1, scheduler=None,
              progress: bool = True, poll: float = 2.0) -> list[dict]:
    """Compute ``specs`` (skipping published ones) in ``jobs`` local processes or on a Dask scheduler.

    Parameters
    ----------
    specs : iterable of RunSpec
    store : RunStore
    jobs : int
        Local worker processes (ignored with ``scheduler``).
    scheduler : str, distributed.Client or None
        A Dask scheduler address (``tcp://host:8786``) or client; None: local processes.
    progress : bool
        One bar for the grid (training episodes, with ETA) whose postfix shows the runs in progress.

    Returns
    -------
    list of dict
        One summary per spec (``status``: ``computed``, ``done``, ``busy`` or ``failed`` with ``error``).
    """
    specs = list(dict.fromkeys(specs))
    root = str(store.root) if store.root is not None else None
    total = sum(resolved_profile(s).episodes for s in specs)
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=total, unit="ep", desc=f"{len(specs)} runs", dynamic_ncols=True)
    results, finished = [], 0
    if scheduler is not None:
        from distributed import Client

        client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        submit, owned = (lambda s, w: client.submit(execute, s.to_dict(), root, w, pure=False)), \
            client is not scheduler
    else:
        import multiprocessing

        pool = ProcessPoolExecutor(max(1, jobs), mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker)
        submit = lambda s, w: pool.submit(execute, s.to_dict(), root, w)  # noqa: E731
    # first without waiting for a plan another worker computes; a deferred run is queued again, then waits
    futures = {submit(s, False): s for s in specs}
    try:
        pending = set(futures)
        while pending:
            done, pending = _wait(pending, poll, scheduler is not None)
            for f in done:
                s = futures[f]
                try:
                    r = f.result()
                except Exception as e:  # a failed run is reported, the others go on
                    r = {"spec": s.to_dict(), "status": "failed", "error": f"{type(e).__name__}: {e}"}
                if r["status"] == "deferred":
                    g = submit(s, True)
                    futures[g] = s
                    pending.add(g)
                    continue
                results.append(r)
                finished += resolved_profile(s).episodes
            if bar is not None:
                live = {futures[f]: progress_episodes(store, futures[f]) for f in pending}
                bar.n = finished + sum(live.values())
                busy = [f"{s.method}/s{s.seed} {n}/{resolved_profile(s).episodes}" for s, n in live.items() if n]
                bar.set_postfix_str("; ".join(busy[:4]), refresh=False)
                bar.refresh()
    finally:
        if bar is not None:
            bar.close()
        if scheduler is None:
            pool.shutdown(cancel_futures=True)
        elif owned:
            client.close()
    return results


def _wait(pending: set, timeout: float, dask: bool) -> tuple[set, set]:
    if dask:
        from distributed import wait as dwait

        try:
            r = dwait(list(pending), timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return set(), pending
        return set(r.done), set(r.not_done)
    d, nd = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
    return set(d), set(nd)


#: Names of the levels of :func:`rate_keys`, finest first (``reprolib runs plan`` counts the runs per level).
RATE_LEVELS = ("configuration and preset", "method and preset", "method", "setting")


def rate_keys(spec: RunSpec) -> tuple:
    """The keys of ``spec``'s rate in :func:`~reprolib.experiments.command.measured_rates`, finest first (one per
    :data:`RATE_LEVELS`): its method with its overrides on its preset, the method on the preset, the method,
    and the method's setting among the methods of its code kind (:func:`~reprolib.experiments.store.code_kind`:
    a PPO learner's rate says nothing of an off-policy competitor's, whose quick runs cost 10-60x more per
    episode), each with the profile."""
    from .. import methods

    return ((spec.method, spec.method_overrides, spec.profile_overrides, spec.scenario, spec.profile),
            (spec.method, spec.scenario, spec.profile), (spec.method, spec.profile),
            (methods.get(spec.method).setting, code_kind(spec.method), spec.profile))


def rate_level(spec: RunSpec, rates: dict) -> str | None:
    """The finest of :data:`RATE_LEVELS` at which ``rates`` has a rate for ``spec`` (None if at none)."""
    for level, key in zip(RATE_LEVELS, rate_keys(spec)):
        r = rates.get(key)
        if r is not None and not math.isnan(r):
            return level
    return None


def estimate_seconds(spec: RunSpec, rates: dict) -> float | None:
    """Expected training time of ``spec`` from ``rates`` (s/episode keyed by :func:`rate_keys`; see
    :func:`~reprolib.experiments.command.measured_rates`) at the finest level known, None if none is."""
    level = rate_level(spec, rates)
    if level is None:
        return None
    return rates[rate_keys(spec)[RATE_LEVELS.index(level)]] * resolved_profile(spec).episodes
