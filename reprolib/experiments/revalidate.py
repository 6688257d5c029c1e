"""``reprolib runs revalidate``: keep stale runs whose numbers a code change did not change, on evidence.

A change to a hashed module (:func:`~reprolib.experiments.store.code_version`) makes every run it could affect
stale, also when it cannot change a number (a bit-identical speed-up). Recomputing a grid costs core-hours;
this module recomputes a seeded sample of the stale runs instead - by default one run per method and profile
- at the current code in a scratch store, and compares every record file (``files`` in ``run.json``: the
SHA-256 of each table) with the stored run. When all sampled runs of a method match byte for byte, it adds an
entry to the store root's :data:`~reprolib.experiments.store.EQUIVALENCE_FILE`::

    {"profile": "quick", "method": "dppo", "old": <code version of the runs>, "new": <current code version>,
     "sample": [{"name": ..., "hash": ..., "files": {...}}], "runs": <stale runs of the group in the selection>,
     "created": ..., "git": ...}

and :meth:`RunStore.is_current` then counts *every* run of that method and profile made by ``old`` as done
under ``new`` (also runs of labels outside the selection, e.g. the sweep variants of ``ours-mb``; ``--sample``
raises the coverage). A mismatch
writes nothing: those runs stay stale and must be recomputed.

This is evidence, not proof. A sampled run exercises the code paths its own configuration and seed reach; a
change that alters the numbers only in states the sample never visits goes unnoticed. An entry is therefore
scoped to one method and one profile (never transitive), lists its sample, and ``paper/REPORT.md`` names the
runs it accepts. Similar in spirit to Snakemake's ``--touch`` or ``dvc commit`` after a no-op change, except that
those mark outputs current unchecked.
"""
from __future__ import annotations

import json
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..provenance import atomic_write_bytes, file_lock, git_state, utc_now
from ..validation import ConfigError, check_int
from .grid import RunSpec
from .store import EQUIVALENCE_FILE, RunStore, equivalences, run_hash, spec_code_version

__all__ = ["revalidate", "stale_groups", "compare"]


def stale_groups(specs, store: RunStore) -> dict[tuple[str, str, str, str], list]:
    """The stale runs among ``specs`` (one per run directory), grouped by ``(root, profile, method, old version)``."""
    out: dict = defaultdict(list)
    seen = set()
    for s in specs:
        path = store.path(s)
        if path in seen or store.state(s) != "stale":
            continue
        seen.add(path)
        out[(str(store.base(s)), s.profile, s.method, store.meta(s)["code_version"])].append(s)
    return dict(out)


def revalidate(specs, store: RunStore, sample: int = 1, seed: int = 0, jobs: int = 1, scheduler=None,
               progress: bool = False, dry_run: bool = False) -> list[dict]:
    """Recompute a sample of the stale runs of ``specs`` and accept the methods whose records match.

    Parameters
    ----------
    specs : iterable of RunSpec
        The runs to consider (the stale ones are used; a grid's labels may share runs).
    store : RunStore
    sample : int
        Runs recomputed per (profile, method, old code version); all of them if the group is smaller.
    seed : int
        Seeds the choice of the sample (``numpy.random.default_rng``).
    jobs, scheduler, progress
        As for :func:`reprolib.experiments.execute.run_specs`.
    dry_run : bool
        Only choose the sample: nothing is computed or written (``identical`` and ``entry`` are None).

    Returns
    -------
    list of dict
        One per group: ``profile``, ``method``, ``old``, ``new``, ``runs`` (stale runs in the group), ``sample``
        (names), ``identical`` (bool), ``differing`` (``{run name: [file names]}``; a failed recomputation lists
        ``"failed: <error>"``) and ``entry`` (the equivalence written, or None).
    """
    from .execute import run_specs

    check_int("sample", sample, low=1)
    check_int("seed", seed, low=0)
    groups = stale_groups(specs, store)
    rng = np.random.default_rng(seed)
    chosen = {}
    for key, runs in sorted(groups.items()):
        runs = sorted(runs, key=lambda s: s.name())
        idx = sorted(rng.choice(len(runs), size=min(sample, len(runs)), replace=False))
        chosen[key] = [runs[i] for i in idx]
    if not chosen:
        return []
    if dry_run:
        return [{"profile": k[1], "method": k[2], "old": k[3], "new": spec_code_version(v[0]), "runs": len(groups[k]),
                 "sample": [s.name() for s in v], "identical": None, "differing": {}, "entry": None}
                for k, v in chosen.items()]
    bases = {Path(k[0]) for k in chosen}
    if len(bases) != 1:
        raise ConfigError(f"the stale runs lie in {len(bases)} store roots ({sorted(map(str, bases))}); "
                          "revalidate one store at a time (--store)")
    base = bases.pop()
    (base / ".work").mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix="revalidate-", dir=base / ".work"))  # shared with Dask workers
    try:
        fresh = RunStore(scratch)
        todo = [s for v in chosen.values() for s in v]
        errors = {run_hash(RunSpec.from_dict(r["spec"])): r.get("error") or r["status"]
                  for r in run_specs(todo, fresh, jobs=jobs, scheduler=scheduler, progress=progress)
                  if r["status"] not in ("computed", "done")}
        report = []
        for (root, profile, method, old), runs in chosen.items():
            new = spec_code_version(runs[0])
            differing = {}
            for s in runs:
                got = fresh.meta(s)
                if got is None:
                    differing[s.name()] = [f"failed: {errors.get(run_hash(s), 'not computed')}"]
                    continue
                bad = compare(store.meta(s), got, new)
                if bad:
                    differing[s.name()] = bad
            entry = None
            if not differing:
                entry = {"profile": profile, "method": method, "old": old, "new": new,
                         "runs": len(groups[(root, profile, method, old)]),
                         "sample": [{"name": s.name(), "hash": store.path(s).name, "files": store.meta(s)["files"]}
                                    for s in runs],
                         "created": utc_now(), "git": git_state()}
                _add_entry(Path(root), entry)
            report.append({"profile": profile, "method": method, "old": old, "new": new,
                           "runs": len(groups[(root, profile, method, old)]), "sample": [s.name() for s in runs],
                           "identical": not differing, "differing": differing, "entry": entry})
        return report
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def compare(stored: dict, fresh: dict, new: str) -> list[str]:
    """What differs between a stored run and its recomputation (both ``run.json``): the record files whose
    SHA-256 differ, or why the recomputation does not count (made by code other than ``new``, e.g. a worker
    that imported another checkout). Empty: identical."""
    if fresh["code_version"] != new:
        return [f"recomputed by code {fresh['code_version']}, not {new}"]
    want, got = stored["files"], fresh["files"]
    return sorted(f for f in set(want) | set(got) if want.get(f) != got.get(f))


def _add_entry(root: Path, entry: dict) -> None:
    """Append ``entry`` to ``root``'s equivalence file atomically, under its lock (replacing an equal key)."""
    path = root / EQUIVALENCE_FILE
    with file_lock(root / f".{EQUIVALENCE_FILE}.lock"):
        key = ("profile", "method", "old", "new")
        keep = [e for e in equivalences(root) if tuple(e[k] for k in key) != tuple(entry[k] for k in key)]
        data = {"about": "code versions accepted as equivalent by `reprolib runs revalidate` "
                         "(reprolib/experiments/revalidate.py): per profile and method, old -> new, with the "
                         "sampled runs whose records were recomputed byte for byte",
                "entries": [*keep, entry]}
        atomic_write_bytes(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())
