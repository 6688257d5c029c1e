"""pytest configuration for the notebook tests (nbval).

Notebooks executed by the test suite must not overwrite the committed figures/: their figures go to a
throwaway directory. The kernels inherit this environment.

The Section V notebooks that read training runs (notebook metadata ``reprolib.needs_runs``): before the first of
them executes, the smoke run
set (every label of :mod:`reprolib.experiments.grid` at the smoke profile, paper preset) is brought up to date
in the store (``paper/results/smoke``, or ``$REPROLIB_RUNS``) by :func:`reprolib.paper.section5.ensure_runs`: the
runs are committed, so only the missing or stale ones (computed by other code) are computed here - real runs,
reused while the code version is unchanged; xdist workers share the work under a lock.
"""
import functools
import json
import os
import tempfile

import pytest

_done = []


@functools.lru_cache(maxsize=None)
def _needs_runs(path) -> bool:
    return path.suffix == ".ipynb" and json.loads(path.read_text()).get("metadata", {}).get("reprolib", {}).get("needs_runs", False)


def pytest_configure(config):
    os.environ.setdefault("REPROLIB_FIGURES", tempfile.mkdtemp(prefix="reprolib-test-figures-"))
    os.environ.setdefault("REPROLIB_PROFILE", "smoke")
    os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    if _done or not _needs_runs(item.path):
        return
    from reprolib.paper.section5 import ensure_runs

    failed = [r for r in ensure_runs("smoke", jobs=2) if r["status"] == "failed"]
    _done.append(True)
    if failed:
        raise RuntimeError(f"smoke runs failed: {[(r['spec']['method'], r.get('error')) for r in failed]}")
