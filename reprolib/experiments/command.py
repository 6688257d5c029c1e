"""``reprolib runs plan|run|status|revalidate``: the command line of the run store (wired into :mod:`reprolib.cli`)."""
from __future__ import annotations

import json
import statistics
from collections import Counter

from ..profiles import PROFILE_NAMES
from .execute import RATE_LEVELS, estimate_seconds, rate_keys, rate_level, run_specs
from .grid import LABELS, SCENARIOS, make_grid
from ..validation import ConfigError
from .store import RunStore, code_kind, plan_hash, resolved_profile, run_hash, shares_plan

__all__ = ["add_parser", "main", "status", "measured_rates", "solver_seconds", "plan_estimates"]

STATES = ("done", "stale", "running", "partial", "missing", "unavailable")


def add_parser(sub) -> None:
    """Add the ``runs`` subcommand to an ``argparse`` subparsers object."""
    p = sub.add_parser("runs", help="the experiment grid of Section V: plan, run, status, revalidate")
    p.add_argument("action", choices=["plan", "run", "status", "revalidate", "prune"],
                   help="revalidate: recompute a sample of the stale runs per method at the current code and, if "
                        "every record file is byte-identical, accept that method's stale runs as current "
                        "(reprolib/experiments/revalidate.py; evidence, not proof); prune: remove the published "
                        "runs of the profile that no run of the grid names any more (a changed spec gives a new "
                        "hash; --dry-run lists them)")
    p.add_argument("--profile", default="smoke", choices=PROFILE_NAMES, help="profile of the grid")
    p.add_argument("--scenario", action="append", choices=SCENARIOS,
                   help="scenario preset; repeat for several (default: all)")
    p.add_argument("--only", choices=list(LABELS), help="one paper label")
    p.add_argument("--method", action="append",
                   help="only the runs of this method id (repeat for several; default: every method of the grid)")
    p.add_argument("--jobs", type=int, default=1, help="local worker processes")
    p.add_argument("--scheduler", help="Dask scheduler address instead of local processes")
    p.add_argument("--store", help="store root (default: paper/results, the committed store; $REPROLIB_RUNS overrides it)")
    p.add_argument("--stale", action="store_true", help="run: also recompute stale runs")
    p.add_argument("--json", action="store_true", help="status: one JSON object keyed by label")
    p.add_argument("--bench", action="store_true",
                   help="plan: measure a rate (the projection of short runs, now, on this machine: reprolib bench "
                        "train's for a PPO learner, per preset for MATD3 and DRL-SCA) for every learned method without "
                        "a finished run of its own in the store; cached per code version")
    p.add_argument("--sample", type=int, default=1, help="revalidate: runs recomputed per method and code version")
    p.add_argument("--seed", type=int, default=0, help="revalidate: seed of the sample's choice")
    p.add_argument("--dry-run", action="store_true",
                   help="revalidate: only list the stale groups and the sample; prune: only list the orphans")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=main)


def status(labels: dict, store: RunStore) -> dict:
    """``{label: {state: count}}`` plus each state's runs (``runs``) for every label of ``labels``; ``revalidated``
    counts the done runs of earlier code accepted by ``reprolib runs revalidate``."""
    cache: dict = {}
    out = {}
    for lab, specs in labels.items():
        states = [cache.setdefault(s, store.state(s)) for s in specs]
        c = Counter(states)
        out[lab] = {**{k: c.get(k, 0) for k in STATES}, "total": len(specs),
                    "revalidated": sum(v == "done" and _revalidated(s, store) for s, v in zip(specs, states)),
                    "runs": {k: [s.name() for s, v in zip(specs, states) if v == k] for k in STATES if c.get(k)}}
    return out


def orphans(profile: str, scenarios: tuple, store: RunStore) -> list:
    """Published run directories of ``profile`` and ``scenarios`` in ``store`` that no run of the whole grid
    (every label) names: left behind when a configuration change gave a run a new hash. Sorted paths."""
    names = set()
    for s in _distinct(make_grid(profile, scenarios, None)):
        try:
            names.add(store.path(s).name)
        except ConfigError:  # preset not defined: it has no directory
            pass
    root = store.profile_root(profile)
    return sorted(p for sc in scenarios if (root / profile / sc).is_dir() for p in (root / profile / sc).iterdir()
                  if p.is_dir() and (p / "run.json").is_file() and p.name not in names)


def _stale_figures(store: RunStore) -> list[str]:
    """:func:`reprolib.figures.verify_runs` of the committed figures (none for another store than the default: the
    committed figures were made from the committed results)."""
    from .. import figures

    if store.root is not None:
        return []
    figs = figures.default_figures_dir("paper")
    if not (figs / figures.MANIFEST_NAME).is_file():
        return []
    return figures.verify_runs(figs)


def _only_methods(labels: dict, wanted: list[str] | None) -> dict:
    """``labels`` with only the runs of the method ids ``wanted`` (all for None); labels left without runs are dropped."""
    if not wanted:
        return labels
    from ..cli import UsageError

    known = sorted({s.method for specs in labels.values() for s in specs})
    bad = [m for m in wanted if m not in known]
    if bad:
        raise UsageError(f"--method {', '.join(bad)} is invalid here: the selected labels have the methods "
                         f"{', '.join(known)}")
    out = {lab: [s for s in specs if s.method in wanted] for lab, specs in labels.items()}
    return {lab: specs for lab, specs in out.items() if specs}


def _revalidated(spec, store: RunStore) -> bool:
    """A done run computed by other code (accepted through the store's equivalence file)."""
    from .store import spec_code_version

    return store.meta(spec)["code_version"] != spec_code_version(spec)


def _checkpointed_episodes(store: RunStore, spec) -> int | None:
    """Training episodes an unfinished run has behind its last checkpoint (its work directory's ``episodes.csv``)."""
    path = store.work(spec) / "episodes.csv"
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        return None
    if len(lines) < 2 or not lines[0].startswith("episode,"):
        return None
    return int(lines[-1].split(",", 1)[0]) + 1


def measured_rates(labels: dict, store: RunStore, evaluation: dict | None = None) -> dict:
    """Seconds per training episode, the median over the store's finished runs, keyed by the levels of
    :func:`~reprolib.experiments.execute.rate_keys`: the run's configuration (method and overrides) on its
    preset, the method on the preset, the method, and its setting (``model-free``/``model-based``) among the
    methods of its code kind (the fallback for an unmeasured method; a measured bench rate,
    :func:`bench_rates`, comes before it).

    The finer levels matter: a MATD3 run on the coupled preset costs about twice one on ``paper`` (a larger
    critic input), and a Fig. 9 sweep cell with more branches or longer rollouts more than the default.

    A run's seconds are its training plus its held-out evaluation phase (``timing.evaluation_seconds``); for
    a stale run (older code) only its training counts, plus the median evaluation phase of the current
    code's finished runs of the same profile and code kind, else (learners) ``evaluation[profile]`` (seconds,
    e.g. :func:`bench_evaluation`), else nothing.
    """
    seen: dict = {}
    states = {s: store.state(s) for s in _distinct(labels)}
    evals: dict = {}  # (code kind, profile) -> evaluation seconds of the current code's runs
    for s, state in states.items():
        ev = (store.meta(s) or {}).get("timing", {}).get("evaluation_seconds") if state == "done" else None
        if ev is not None:
            evals.setdefault((code_kind(s.method), s.profile), []).append(ev)
    evals = {**{("learner", p): v for p, v in (evaluation or {}).items()},
             **{k: statistics.median(v) for k, v in evals.items()}}
    for s, state in states.items():
        if state in ("done", "stale"):
            meta = store.meta(s)
            timing = meta.get("timing", {})
            secs = timing.get("seconds")
            if secs:
                secs += timing.get("evaluation_seconds", 0.0) if state == "done" else \
                    evals.get((code_kind(s.method), s.profile), 0.0)
                rate = secs / meta["key"]["profile"]["episodes"]
                for key in rate_keys(s):
                    seen.setdefault(key, {})[s] = rate
    return {k: statistics.median(v.values()) for k, v in seen.items()}


def spent_seconds(labels: dict, store: RunStore) -> tuple[int, float]:
    """``(runs, seconds)``: how many of ``labels``' distinct runs are in the store (done or stale) and the core
    seconds they took by their own ``timing``: a learner's training over all its resumed calls (``seconds``), a
    solver's call (``call_seconds``, its plan included where it computed it), plus the held-out evaluation. A
    revalidated run counts its first computation."""
    n, total = 0, 0.0
    for s in _distinct(labels):
        if store.state(s) not in ("done", "stale"):
            continue
        t = store.meta(s).get("timing", {})
        n += 1
        total += (t.get("seconds") or t.get("call_seconds", 0.0)) + t.get("evaluation_seconds", 0.0)
    return n, total


def solver_seconds(labels: dict, store: RunStore) -> dict:
    """Seconds a solver's plan took, the median over the store's finished runs that computed one, keyed by
    ``(method, profile)`` (the runs that reused a plan took none)."""
    seen: dict = {}
    for s in _distinct(labels):
        if shares_plan(s) and store.state(s) in ("done", "stale"):
            meta = store.meta(s)
            secs = meta.get("timing", {}).get("solver_seconds")
            if secs is not None and meta.get("plan", {}).get("computed"):
                seen.setdefault((s.method, s.profile), []).append(secs)
    return {k: statistics.median(v) for k, v in seen.items()}


def plan_estimates(todo: list, store: RunStore, labels: dict) -> tuple[dict, int]:
    """``({spec: seconds or None}, plans)`` for the solver runs of ``todo``: the first run of each plan not in
    the store computes it (:func:`solver_seconds`, None if no run of the method and profile computed one), the
    others only score it (0 s); ``plans``: how many plans are to compute."""
    rates, out, first = solver_seconds(labels, store), {}, set()
    for s in todo:
        if not shares_plan(s):
            continue
        h = plan_hash(s)
        if h in first or store.plan_path(s).is_dir():
            out[s] = 0.0
        else:
            first.add(h)
            out[s] = rates.get((s.method, s.profile))
    return out, len(first)


def _bench_cache(store: RunStore):
    """Where bench rates are cached: the store root, else ``build/runs`` (host-specific: never paper/results)."""
    from ..provenance import repo_root

    return (store.root if store.root is not None else repo_root() / "build" / "runs") / "bench_rates.json"


def bench_rates(todo: list, store: RunStore, measure: bool) -> dict:
    """Measured seconds per episode for the learned methods of ``todo``, for the current code version and this
    host: a PPO learner's from ``reprolib.learners.bench.rate`` keyed ``(method, profile)`` (about ten
    iterations' time each), an off-policy competitor's (MATD3, DRL-SCA) from
    ``reprolib.competitors.bench.rate`` keyed ``(method, preset, profile)`` (three short runs and one held-out
    evaluation phase: several minutes at the paper profile), as :func:`measured_rates` keys them. Cached in the
    store root (``bench_rates.json``); with ``measure``, the ones missing from the cache are measured and
    added."""
    import platform

    from .. import methods
    from ..provenance import atomic_write_bytes
    from .store import code_version

    path = _bench_cache(store)
    cache = json.loads(path.read_text()) if path.is_file() else {}
    host = platform.node()
    wanted = set()
    for s in todo:
        kind = code_kind(s.method)
        if kind == "learner":
            wanted.add((s.method, None, s.profile, kind))
        elif methods.get(s.method).setting != "solver":
            wanted.add((s.method, s.scenario, s.profile, kind))
    out = {}
    for method, scenario, profile, kind in sorted(wanted, key=lambda w: (w[0], w[1] or "", w[2])):
        key = "|".join([method] + ([scenario] if scenario else []) + [profile, code_version(kind), host])
        if key not in cache and measure:
            where = f"{profile} profile" + (f", {scenario} preset" if scenario else "")
            print(f"bench rate: {method} ({where}) ...", flush=True)
            if scenario is None:
                from ..learners.bench import rate
                cache[key] = rate(method, profile)
            else:
                from ..competitors.bench import rate
                cache[key] = rate(method, profile, scenario)
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, json.dumps(cache, indent=2, sort_keys=True).encode())
        if key in cache:
            out[(method, profile) if scenario is None else (method, scenario, profile)] = cache[key]["s_per_episode"]
    return out


def bench_evaluation(profile: str, store: RunStore, measure: bool) -> dict:
    """``{profile: seconds}`` of a learner run's held-out evaluation phase (``reprolib.learners.bench.
    held_out_evaluation``, batched, ours-mb), cached like :func:`bench_rates`; ``{}`` if not measured."""
    import platform

    from .store import code_version

    path = _bench_cache(store)
    cache = json.loads(path.read_text()) if path.is_file() else {}
    key = f"evaluation|{profile}|{code_version('learner')}|{platform.node()}"
    if key not in cache and measure:
        from ..learners.bench import held_out_evaluation
        from ..provenance import atomic_write_bytes

        print(f"bench: held-out evaluation phase ({profile} profile) ...", flush=True)
        cache[key] = held_out_evaluation("ours-mb", profile, one_at_a_time=False)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, json.dumps(cache, indent=2, sort_keys=True).encode())
    return {profile: cache[key]["batched_s"]} if key in cache else {}


def _distinct(labels: dict) -> list:
    """The grid's runs, one per run directory (labels share runs; two specs can compute the same thing)."""
    out: dict = {}
    for specs in labels.values():
        for s in specs:
            try:
                out.setdefault(run_hash(s), s)
            except ConfigError:  # unknown preset: one entry per spec
                out.setdefault(s, s)
    return list(out.values())


def _fmt_h(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h"


def main(args) -> int:
    from .. import methods
    from ..cli import UsageError

    if args.jobs < 1:
        raise UsageError(f"--jobs = {args.jobs} is invalid: must be >= 1")
    grid = make_grid(args.profile, tuple(args.scenario or SCENARIOS), args.only)
    labels = _only_methods(grid, args.method)
    store = RunStore(args.store)
    st = status(labels, store)
    if args.action == "status":
        if args.json:
            print(json.dumps({k: {s: v[s] for s in (*STATES, "total", "revalidated")} for k, v in st.items()},
                             indent=2))
        else:
            print(f"{'label':<17}" + "".join(f"{s:>12}" for s in (*STATES, "total")))
            for lab, v in st.items():
                print(f"{lab:<17}" + "".join(f"{v[s]:>12}" for s in (*STATES, "total")))
            distinct = Counter(store.state(s) for s in _distinct(labels))
            print(f"{'distinct runs':<17}" + "".join(f"{distinct.get(s, 0):>12}" for s in STATES)
                  + f"{sum(distinct.values()):>12}")
            plans = {plan_hash(s): store.plan_path(s).is_dir() for s in _distinct(labels)
                     if shares_plan(s) and store.state(s) != "unavailable"}
            for s in _distinct(labels):
                state = store.state(s)
                if state in ("running", "partial"):
                    done = _checkpointed_episodes(store, s)
                    print(f"{state}: {s.name()} - " + (f"{done} of {resolved_profile(s).episodes} episodes at its last "
                          "checkpoint" if done is not None else "no checkpoint yet"))
            n_spent, spent = spent_seconds(labels, store)
            if n_spent:
                print(f"the {n_spent} done and stale runs took {_fmt_h(spent)} of one core (their own timing: training or "
                      f"solving, and the held-out evaluation; about {_fmt_h(spent / 2)} of wall time with --jobs 2)")
            rv = sum(store.state(s) == "done" and _revalidated(s, store) for s in _distinct(labels))
            if rv:
                print(f"{rv} of the done runs were computed by earlier code and accepted by `reprolib runs revalidate` "
                      "(code-equivalence.json in the store root)")
            lost = orphans(args.profile, tuple(args.scenario or SCENARIOS), store)
            if lost:
                print(f"{len(lost)} published runs in the store belong to no run of the grid (their spec changed since; "
                      f"`reprolib runs prune --profile {args.profile}` removes them)")
            if plans:
                print(f"solver plans (shared by a solver's runs of all seeds): {sum(plans.values())} of {len(plans)} "
                      "in the store")
            for w in _stale_figures(store):
                print(f"stale figure: {w}")
        return 0
    if args.action == "revalidate":
        return _revalidate(args, labels, store)
    if args.action == "prune":
        return _prune(args, store)
    want = ("missing", "partial", "stale") if args.stale else ("missing", "partial")
    todo = [s for s in _distinct(labels) if store.state(s) in want]
    if args.action == "plan":
        stale_learners = any(store.state(s) == "stale" and code_kind(s.method) == "learner" for s in todo)
        ev_bench = bench_evaluation(args.profile, store, args.bench) if stale_learners else {}
        rates = measured_rates(grid, store, ev_bench)  # rates from every finished run, not only the listed methods
        solver, n_plans = plan_estimates(todo, store, grid)
        # a run's own method measured (store, or bench) before the median of other methods of its setting
        coarse = {s for s in todo if s not in solver and rate_level(s, rates) in (None, "setting")}
        benched = bench_rates(sorted(coarse, key=lambda s: s.name()), store, args.bench)
        source = {s: ("plan" if solver[s] is not None else None) if s in solver else
                  "bench" if s in coarse and estimate_seconds(s, benched) is not None else
                  "store" if estimate_seconds(s, rates) is not None else None for s in todo}
        secs = {s: solver[s] if source[s] == "plan" else estimate_seconds(s, rates) if source[s] == "store"
                else estimate_seconds(s, benched) for s in todo if source[s]}
        known = list(secs.values())
        for lab, v in st.items():
            todo_l = [n for k in want for n in v["runs"].get(k, [])]
            print(f"{lab}: {v['done']} done, {len(todo_l)} to compute, {v['stale']} stale, "
                  f"{v['unavailable']} unavailable (method not implemented or preset not defined)")
            for n in todo_l:
                print(f"  {n}")
        by_method = {}
        for s in todo:
            n, h, k = by_method.get(s.method, (0, 0.0, 0))
            by_method[s.method] = (n + 1, h + (secs.get(s) or 0.0), k + (s not in secs))
        if by_method:
            print("by method (runs, core hours; the most expensive first): " + ", ".join(
                f"{m} {n} run{'s' if n != 1 else ''} {_fmt_h(h)}" + (f" (+{k} without a rate)" if k else "")
                for m, (n, h, k) in sorted(by_method.items(), key=lambda kv: -kv[1][1])))
        unknown = len(todo) - len(known)
        levels = Counter(rate_level(s, rates) for s in todo if source[s] == "store")
        n_src = Counter(v for v in source.values() if v)
        print(f"{len(todo)} distinct runs to compute; estimated {_fmt_h(sum(known))} on one core, "
              f"{_fmt_h(sum(known) / args.jobs)} with --jobs {args.jobs} (ideal scaling)"
              + (f" (+{unknown} runs without a rate: no finished run of the same setting, code kind and profile"
                 + ("" if args.bench else "; --bench measures one for learned methods") + ")" if unknown else "")
              + f"; rates of {n_src.get('store', 0)} runs: median s/episode (training + held-out evaluation) of the "
              "store's finished runs of the finest match (runs per match: "
              + ", ".join(f"{levels.get(lv, 0)} same {lv}" for lv in RATE_LEVELS)
              + "; setting: model-free / model-based), measured "
              f"under whatever load the machine had; of {n_src.get('bench', 0)} runs: the projection of short runs "
              "of the method measured by --bench (`reprolib bench train`'s for the PPO learners; records, "
              "checkpoints and the held-out evaluation included; taken before another method's setting median; "
              f"cached in {_bench_cache(store)})"
              + (f"; {len(solver)} solver runs share {n_plans} plan(s) to compute (one per method, preset and profile: "
                 "the median seconds of the store's runs that computed one; the other seeds' runs only score it)"
                 if solver else ""))
        return 0
    skipped = [s for specs in labels.values() for s in specs if store.state(s) == "unavailable"]
    if skipped:
        print(f"skipping {len(set(skipped))} unavailable runs "
              f"({', '.join(sorted({s.method for s in skipped if not methods.get(s.method).implemented}))}"
              " not implemented)")
    res = run_specs(todo, store, jobs=args.jobs, scheduler=args.scheduler, progress=not args.no_progress)
    failed = [r for r in res if r["status"] == "failed"]
    c = Counter(r["status"] for r in res)
    print(", ".join(f"{v} {k}" for k, v in sorted(c.items())) or "nothing to compute")
    for r in failed:
        print(f"failed: {r['spec']['method']}/s{r['spec']['seed']}: {r['error']}")
    return 1 if failed else 0


def _revalidate(args, labels: dict, store: RunStore) -> int:
    from .revalidate import revalidate

    report = revalidate(_distinct(labels), store, sample=args.sample, seed=args.seed, jobs=args.jobs,
                        scheduler=args.scheduler, progress=not args.no_progress, dry_run=args.dry_run)
    if not report:
        print("no stale runs: nothing to revalidate")
        return 0
    for r in report:
        head = (f"{r['profile']}/{r['method']}: {r['runs']} stale runs of code {r['old']}; "
                f"{len(r['sample'])} recomputed at {r['new']}")
        if r["identical"] is None:
            print(f"{r['profile']}/{r['method']}: {r['runs']} stale runs of code {r['old']}; would recompute "
                  f"{', '.join(r['sample'])} at {r['new']}")
        elif r["identical"]:
            print(f"{head}: every record file identical, accepted ({', '.join(r['sample'])})")
        else:
            print(f"{head}: DIFFERENT, the runs stay stale - "
                  + "; ".join(f"{k}: {', '.join(v)}" for k, v in r["differing"].items()))
    return 0 if all(r["identical"] is not False for r in report) else 1


def _prune(args, store: RunStore) -> int:
    import shutil

    if args.only or args.method:
        from ..cli import UsageError

        raise UsageError(f"{'--only' if args.only else '--method'} is invalid with prune: orphans are runs that no "
                         "label of the grid names")
    lost = orphans(args.profile, tuple(args.scenario or SCENARIOS), store)
    for p in lost:
        meta = json.loads((p / "run.json").read_text())
        print(f"{'would remove' if args.dry_run else 'removing'} {p} ({meta.get('name', '?')})")
        if not args.dry_run:
            shutil.rmtree(p)
    print(f"{len(lost)} orphaned runs" + (" (dry run: nothing removed)" if args.dry_run else " removed"))
    return 0
