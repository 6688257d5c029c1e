"""``reprolib bench runs``: how the run store's wall time scales from 1 to 2 workers, local and on Dask.

The same set of short runs (``runs`` seeds of one learned method on the quick profile, cut to ``episodes``
training episodes; each run still does its whole held-out evaluation) is computed three times into fresh
temporary stores: one local worker, ``workers`` local processes, and a ``distributed.LocalCluster`` of
``workers`` single-threaded worker processes. Reported per setting: wall seconds of
:func:`~reprolib.experiments.execute.run_specs` (process start, imports and record writing included), the
scaling efficiency ``T_1 / (workers * T_w)`` (1 = ideal), and, to tell a slow worker from an idle one, the
mean seconds one run spends inside its worker (``run_seconds``, from each run's ``run.json``) and the
``utilisation`` ``sum of run seconds / (workers * T_w)``: low utilisation is scheduling or start-up overhead,
a high ``run_seconds`` against ``local_1`` is a slower process (contention, allocator, threads). As a
reproducibility check, every setting must publish byte-identical record files (``records_identical``). The three settings run back to back in one
process, so they see the same machine; on a loaded machine the efficiency is an underestimate.
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from .execute import run_specs
from .grid import RunSpec
from .store import RunStore
from ..validation import check_int

__all__ = ["run", "format"]


def _fingerprint(root: Path) -> dict[str, str]:
    """SHA-256 of every published record file under ``root`` (run.json excluded: it holds timings)."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and rel.parts[0] not in (".work", ".plans", ".locks") and p.name != "run.json":
            out[rel.as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _run_seconds(root: Path) -> list[float]:
    """Seconds each published run under ``root`` spent training and evaluating in its worker (``run.json``)."""
    timings = [json.loads(p.read_text())["timing"] for p in sorted(root.rglob("run.json")) if ".work" not in p.parts]
    return [t["call_seconds"] + t["evaluation_seconds"] for t in timings]


def _timed(specs: list[RunSpec], root: Path, **kw) -> float:
    t0 = time.perf_counter()
    res = run_specs(specs, RunStore(root), progress=False, **kw)
    seconds = time.perf_counter() - t0
    bad = [r for r in res if r.get("status") != "computed"]
    if bad:
        raise RuntimeError(f"bench runs: {len(bad)} run(s) failed, first: {bad[0]}")
    return seconds


def run(quick: bool = False, *, method: str = "dppo", runs: int = 4, episodes: int = 8, workers: int = 2,
        dask: bool = True, profile: str = "quick",
        overrides: dict | None = None) -> dict:
    """Wall time of ``runs`` short runs of ``profile`` with 1 worker, ``workers`` processes and a LocalCluster.

    ``quick``: 2 smoke-profile runs of 2 episodes (a check of the command, not a measurement).
    ``overrides``: further profile fields of every run (e.g. ``{"steps": 10}``).
    """
    if quick:
        runs, episodes, profile = 2, 2, "smoke"
    check_int("runs", runs, low=1)
    check_int("episodes", episodes, low=1)
    check_int("workers", workers, low=1)
    specs = [RunSpec.make(method, seed, profile=profile, profile_overrides={**(overrides or {}), "episodes": episodes})
             for seed in range(runs)]
    settings: dict[str, dict] = {}
    prints: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="reprolib-bench-runs-") as tmp:
        tmp = Path(tmp)
        plan = [("local_1", {"jobs": 1}), (f"local_{workers}", {"jobs": workers})]
        if dask:
            plan.append((f"dask_local_cluster_{workers}", {"dask_workers": workers}))
        for name, kw in plan:
            root = tmp / name
            if "dask_workers" in kw:
                import distributed

                with distributed.LocalCluster(n_workers=kw["dask_workers"], threads_per_worker=1, processes=True,
                                              dashboard_address=None, local_directory=str(tmp / "dask")) as cl, \
                        distributed.Client(cl) as client:
                    seconds = _timed(specs, root, scheduler=client)
            else:
                seconds = _timed(specs, root, jobs=kw["jobs"])
            w = kw.get("jobs", kw.get("dask_workers"))
            per_run = _run_seconds(root)
            settings[name] = {"seconds": seconds, "workers": w, "run_seconds": sum(per_run) / len(per_run),
                              "utilisation": sum(per_run) / (w * seconds)}
            prints[name] = _fingerprint(root)
    t1 = settings["local_1"]["seconds"]
    for s in settings.values():
        s["speedup"] = t1 / s["seconds"]
        s["efficiency"] = s["speedup"] / s["workers"]
    first = next(iter(prints.values()))
    return {"method": method, "profile": profile, "runs": runs, "episodes": episodes, "settings": settings,
            "records_identical": all(p == first for p in prints.values()) and bool(first),
            "record_files": len(first), "cpus": os.cpu_count(), "load_average": list(os.getloadavg()),
            "machine": platform.processor() or platform.machine()}


def format(result: dict) -> str:  # noqa: A001 - name fixed by the CLI interface
    lines = [f"run store scaling: {result['runs']} {result['method']} runs of {result['episodes']} quick-profile "
             f"episodes (+ held-out evaluation), {result['cpus']} CPUs, load before "
             f"{', '.join(f'{x:.2f}' for x in result['load_average'])}"]
    for name, s in result["settings"].items():
        lines.append(f"  {name:<24} {s['seconds']:8.1f} s   speedup {s['speedup']:5.2f}x   "
                     f"efficiency {100 * s['efficiency']:5.1f}%   {s['run_seconds']:6.1f} s per run in its worker, "
                     f"utilisation {100 * s['utilisation']:5.1f}%")
    lines.append(f"  records byte-identical across settings: {result['records_identical']} "
                 f"({result['record_files']} files)")
    return "\n".join(lines)
