"""The run store with real training: kill -9 of the driver and resume, and a real 2-worker Dask LocalCluster."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from reprolib.experiments import RunSpec, RunStore
from reprolib.experiments import execute as execute_mod
from reprolib.experiments import store as store_mod
from reprolib.experiments.execute import execute, run_specs
from reprolib.experiments.store import TABLES, eval_episodes
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
from reprolib.validation import ConfigError

# smoke profile (a checkpoint after every iteration), iterations of 10 slots to keep the suite fast
LONG = RunSpec.make("ours-mb", 0, profile="smoke", profile_overrides={"episodes": 4, "steps": 10})


def _records(store: RunStore, spec: RunSpec) -> dict:
    return {t: (store.path(spec) / f"{t}.csv.gz").read_bytes() for t in TABLES}


def _wait_until(cond, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def test_kill_9_of_the_driver_then_rerun_gives_identical_records(tmp_path):
    ref, cut = RunStore(tmp_path / "ref"), RunStore(tmp_path / "cut")
    driver = (f"from reprolib.experiments import RunSpec, RunStore\n"
              f"from reprolib.experiments.execute import run_specs\n"
              f"run_specs([RunSpec.from_dict({LONG.to_dict()!r})], RunStore({str(cut.root)!r}), jobs=1, "
              f"progress=False)\n")
    proc = subprocess.Popen([sys.executable, "-c", driver])
    try:
        _wait_until(lambda: (cut.work(LONG) / "checkpoint.pt").exists() or proc.poll() is not None, 300,
                    "the first checkpoint")
        os.kill(proc.pid, signal.SIGKILL)  # the driver; its pool worker dies with it (PR_SET_PDEATHSIG)
        proc.wait()
        _wait_until(lambda: cut.state(LONG) != "running", 60, "the worker to die")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert cut.state(LONG) == "partial", "the run finished before it was killed"
    assert execute(LONG.to_dict(), str(cut.root))["status"] == "computed"  # resumes from the checkpoint
    assert execute(LONG.to_dict(), str(ref.root))["status"] == "computed"  # uninterrupted
    assert _records(cut, LONG) == _records(ref, LONG)
    assert not cut.work(LONG).exists()  # checkpoint removed once published
    assert execute(LONG.to_dict(), str(cut.root))["status"] == "done"  # a rerun computes nothing


def test_dask_local_cluster_with_two_workers_and_a_stale_rerun(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    store, ref = RunStore(tmp_path / "dask"), RunStore(tmp_path / "local")
    runs = [RunSpec.make("dppo", s, profile="smoke", profile_overrides={"episodes": 1, "steps": 10})
            for s in (0, 1)]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res = run_specs(runs, store, scheduler=client, progress=False, poll=0.5)
        workers = client.run(os.getpid)
    assert len(workers) == 2
    assert sorted(r["status"] for r in res) == ["computed", "computed"], res
    assert all(store.state(s) == "done" for s in runs)
    ev = store.read(runs[1], "evaluations")  # the final (= only) policy on the held-out episodes of seed 1
    assert list(ev.policy_episode.unique()) == [0] and len(ev) == 2 * eval_episodes("smoke") >= 4  # mode + sampled
    assert list(ev[ev.action == "mode"].env_seed) == [seed_int(1, EVAL_STREAM, k) for k in range(eval_episodes("smoke"))]
    execute(runs[1].to_dict(), str(ref.root))
    assert _records(store, runs[1]) == _records(ref, runs[1])  # same bytes as a local run
    # other code: the run is stale and a rerun recomputes it
    monkeypatch.setattr(store_mod, "code_version", lambda *a, **k: "e" * 16)
    assert ref.state(runs[1]) == "stale"
    assert execute(runs[1].to_dict(), str(ref.root))["status"] == "computed"
    assert ref.meta(runs[1])["code_version"] == "e" * 16 and _records(store, runs[1]) == _records(ref, runs[1])


def test_solver_runs_score_their_plan_on_the_learners_evaluation_episodes(tmp_path):
    from types import SimpleNamespace

    from reprolib.scenario import Scenario
    from reprolib.system.objective import reference_plan

    spec = RunSpec.make("sca", 3, profile="smoke")  # its plan stands in for the solver's (same scoring path)
    ev = execute_mod.evaluations(spec, tmp_path, SimpleNamespace(plan=reference_plan(Scenario.preset("paper"))))
    assert list(ev.env_seed) == [seed_int(3, EVAL_STREAM, k) for k in range(eval_episodes("smoke"))]
    assert list(ev.episode) == list(range(len(ev))) and ev.ee_bits_per_j.nunique() == len(ev)
    with pytest.raises(RuntimeError, match="neither"):
        execute_mod.evaluations(spec, tmp_path, SimpleNamespace())


@pytest.fixture
def fake_sca(monkeypatch):
    """Stand-in for Song's SCA (the real one takes ~15 s on the paper preset): the reference plan, scored on the
    model, and a trace whose wall-clock ``seconds`` differ on every call. Returns the list of its calls."""
    from types import SimpleNamespace

    from reprolib.competitors import model, runner
    from reprolib.system.objective import reference_plan

    calls = []

    def solve(scn, cfg, progress=None):
        plan = reference_plan(scn)
        res = model.score_model(scn, plan)
        calls.append(time.perf_counter())
        return SimpleNamespace(plan=plan, result=res), [{"phase": "start", "iteration": 0, "lambda": 0.0, "F": 0.0,
                                                          "ee": res.summary()["ee_bits_per_joule"],
                                                          "seconds": calls[-1]}]

    monkeypatch.setitem(runner.SOLVER_METHODS, "sca", SimpleNamespace(solve=solve))
    return calls


def test_a_solver_plan_is_computed_once_and_a_reused_plan_gives_the_same_records(tmp_path, monkeypatch, fake_sca):
    a, b = RunStore(tmp_path / "a"), RunStore(tmp_path / "b")
    s0, s1 = (RunSpec.make("sca", s, profile="smoke") for s in (0, 1))
    assert store_mod.plan_hash(s0) == store_mod.plan_hash(s1) and store_mod.run_hash(s0) != store_mod.run_hash(s1)
    assert execute(s0.to_dict(), str(a.root))["status"] == "computed"
    assert execute(s1.to_dict(), str(a.root))["status"] == "computed"
    assert len(fake_sca) == 1  # seed 1 reused seed 0's plan
    assert a.meta(s0)["plan"]["computed"] and not a.meta(s1)["plan"]["computed"]
    assert execute(s1.to_dict(), str(b.root))["status"] == "computed" and len(fake_sca) == 2  # computed itself
    assert _records(a, s1) == _records(b, s1)  # reused plan == computed plan, byte for byte
    r0, r1 = _records(a, s0), _records(a, s1)
    assert all(r0[t] == r1[t] for t in ("episodes", "agents", "slots")) and r0["evaluations"] != r1["evaluations"]
    assert list(a.read(s1, "evaluations").env_seed) == [seed_int(1, EVAL_STREAM, k) for k in range(eval_episodes("smoke"))]
    assert "seconds" not in a.read(s0, "episodes") and a.meta(s1)["timing"]["solver_seconds"] == fake_sca[0]
    # other code: another plan hash, so no stale plan is reused
    old = store_mod.plan_hash(s0)
    monkeypatch.setattr(store_mod, "code_version", lambda *a, **k: "e" * 16)
    assert store_mod.plan_hash(s0) != old and a.state(s0) == "stale"
    assert execute(s0.to_dict(), str(a.root))["status"] == "computed" and len(fake_sca) == 3
    with pytest.raises(ConfigError, match="only solvers"):
        store_mod.plan_key(LONG)


def test_a_run_whose_plan_another_worker_computes_is_deferred_then_waits(tmp_path, monkeypatch, fake_sca):
    distributed = pytest.importorskip("distributed")
    import contextlib
    import threading

    st = RunStore(tmp_path)
    s = RunSpec.make("sca", 2, profile="smoke")
    waits, first = [], threading.Event()
    claim = RunStore.claim_plan

    @contextlib.contextmanager
    def spy(self, spec, wait=True):
        waits.append(wait)
        try:
            with claim(self, spec, wait) as work:
                yield work
        finally:
            if not wait:  # the first try has met the held lock
                first.set()

    held = st.claim_plan(s)
    held.__enter__()  # "another worker" computes the plan
    assert execute(s.to_dict(), str(st.root), wait_plan=False)["status"] == "deferred"
    assert st.state(s) == "missing" and not fake_sca
    monkeypatch.setattr(RunStore, "claim_plan", spy)

    def release():  # once the run was tried and deferred, publish a plan and let the run's second try read it
        try:
            first.wait(120)
            execute_mod.solver_plan(RunSpec.make("sca", 0, profile="smoke"), RunStore(tmp_path / "other"))
            os.replace(RunStore(tmp_path / "other").plan_path(s), st.plan_path(s))
        finally:  # never leave the run waiting
            held.__exit__(None, None, None)

    t = threading.Thread(target=release)
    t.start()
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res = run_specs([s], st, scheduler=client, progress=False, poll=0.2)
    t.join()
    assert [r["status"] for r in res] == ["computed"] and waits[:2] == [False, True]
    assert len(fake_sca) == 1 and not st.meta(s)["plan"]["computed"]


def test_episode_sums_of_the_core_evaluation_match_the_pettingzoo_evaluation(tmp_path):
    """The off-policy competitors' evaluations (Learner.evaluate rows) sum like reprolib.learners.policy.evaluate."""
    import reprolib
    from reprolib.learners.policy import evaluate, load_policy
    from reprolib.learners.train import make_uav_core

    out = tmp_path / "run"
    reprolib.train("dppo", profile="smoke", seed=0, out=out, profile_overrides={"episodes": 1, "steps": 10})
    df = evaluate(out, episodes=1, seed=0, out=tmp_path / "e.csv").iloc[0]
    lr = load_policy(out).learner
    sums = execute_mod.episode_sums(lr.evaluate(make_uav_core(1, 0), seed=seed_int(0, EVAL_STREAM, 0)))
    common = set(sums) & set(df.index)
    assert {"return", "throughput_bits", "energy_total_j", "ee_bits_per_j"} <= common
    for k in common:
        assert sums[k] == pytest.approx(df[k], rel=1e-6), k


def test_off_policy_competitors_evaluate_their_final_agent(tmp_path):
    from reprolib import methods

    spec = RunSpec.make("matd3", 1, profile="smoke", profile_overrides={"episodes": 1})
    rec = methods.run("matd3", profile="smoke", seed=1, profile_overrides={"episodes": 1})
    ev = execute_mod.evaluations(spec, tmp_path, rec)
    assert list(ev.env_seed) == [seed_int(1, EVAL_STREAM, k) for k in range(eval_episodes("smoke"))]
    assert set(ev.policy_episode) == {0} and np.isfinite(ev[["return", "ee_bits_per_j"]].to_numpy()).all()
