"""Reading the run store: what the Section V notebooks call (they never train).

:func:`load` returns one tidy table over every run a paper label needs; a run that is not in the store makes
it raise :class:`MissingRunsError`, whose message names the runs and the command that computes them.

Every run :func:`load` reads is logged for the process (:func:`runs_read`): a figure or table saved afterwards
records those runs and their records' digests in its manifest entry (:func:`reprolib.figures.save_figure`), so
that :func:`reprolib.figures.verify_runs` can tell when a committed figure was made from runs that are no longer
in the store or were recomputed since.
"""
from __future__ import annotations

import hashlib
import json
import warnings

import pandas as pd

from ..validation import ConfigError
from .grid import RunSpec, specs
from .store import RunStore, run_key

__all__ = ["MissingRunsError", "StaleRunsWarning", "load", "sweep_values", "command_for", "runs_read", "forget_reads",
           "records_digest"]

#: Runs read by :func:`load` in this process: ``{"<profile>/<scenario>": {run hash: records digest}}``.
_READ: dict[str, dict[str, str]] = {}


class MissingRunsError(ConfigError):
    """Runs a label needs are not in the store (the message says which and how to compute them)."""


class StaleRunsWarning(UserWarning):
    """Runs were computed by other code (``reprolib runs status`` lists them)."""


def command_for(label: str, profile: str, scenario: str) -> str:
    """The command that computes the runs of ``label``."""
    return f"reprolib runs run --profile {profile} --scenario {scenario} --only {label}"


def records_digest(meta: dict) -> str:
    """12-hex digest of a published run's records (the SHA-256 of each table file, from its ``run.json``)."""
    return hashlib.sha256(json.dumps(meta["files"], sort_keys=True).encode()).hexdigest()[:12]


def runs_read() -> dict[str, dict[str, str]]:
    """The runs :func:`load` has read in this process, ``{"<profile>/<scenario>": {run hash: records digest}}``
    (sorted; a copy)."""
    return {g: dict(sorted(v.items())) for g, v in sorted(_READ.items())}


def forget_reads() -> None:
    """Empty the log of :func:`runs_read` (e.g. between independent notebooks run in one process)."""
    _READ.clear()


def sweep_values(spec: RunSpec) -> dict:
    """``kappa``, ``branches`` and ``T`` a learned run actually used (None for other methods)."""
    from ..scenario import Scenario

    key = run_key(spec)
    cfg = key["method"]
    if "rollout" not in cfg:
        return {"kappa": None, "branches": None, "T": None}
    kappa = cfg["kappa"]
    if kappa is None:
        kappa = key["profile"]["env_options"].get("kappa") or Scenario.preset(spec.scenario).kappa
    return {"kappa": int(kappa), "branches": cfg["rollout"]["branches"], "T": cfg["rollout"]["T"]}


def load(label: str, table: str = "episodes", *, profile: str = "paper", scenario: str = "paper",
         methods: list[str] | tuple[str, ...] | None = None, store: RunStore | str | None = None,
         stale: str = "warn") -> pd.DataFrame:
    """All runs of ``label`` for one profile and preset, stacked into one table.

    Parameters
    ----------
    label : str
        A key of :data:`reprolib.experiments.grid.LABELS` (``fig:convergence``, ``tab:ablation``, ...).
    table : {"episodes", "agents", "slots", "evaluations"}
    profile, scenario : str
    methods : list of str, optional
        Only these method ids (e.g. the implemented ones of ``tab:sota``).
    store : RunStore or path, optional
        Default: the committed results (``paper/results/``, or ``$REPROLIB_RUNS``).
    stale : {"warn", "error", "allow"}
        What to do with runs computed by other code.

    Returns
    -------
    pandas.DataFrame
        The table's columns plus ``method``, ``seed``, ``scenario``, ``profile``, ``run`` (its hash) and
        ``kappa``, ``branches``, ``T`` (the values the run used; None for solvers).

    Raises
    ------
    MissingRunsError
        Naming every missing run and the ``reprolib runs run ...`` command that computes them.
    """
    if stale not in ("warn", "error", "allow"):
        raise ConfigError(f"stale = {stale!r} is invalid: must be one of 'warn', 'error', 'allow'")
    st = store if isinstance(store, RunStore) else RunStore(store)
    todo = [s for s in specs(label, profile, scenario) if methods is None or s.method in methods]
    states = {s: st.state(s) for s in todo}
    missing = [s for s, v in states.items() if v not in ("done", "stale")]
    if missing:
        names = "\n  ".join(f"{s.name()} ({states[s]})" for s in missing)
        how = f"compute them with: {command_for(label, profile, scenario)}"
        if any(states[s] == "unavailable" for s in missing):
            how += ("\n(unavailable runs need a method that is implemented and a defined scenario preset; "
                    "pass methods=[...] to load the others)")
        raise MissingRunsError(f"{len(missing)} of {len(todo)} runs of {label} ({profile}, {scenario}) are not in "
                               f"the store {st.base(todo[0])}:\n  {names}\n{how}")
    old = [s for s, v in states.items() if v == "stale"]
    if old and stale == "error":
        raise MissingRunsError(f"{len(old)} runs of {label} were computed by other code; recompute with "
                               f"{command_for(label, profile, scenario)} --stale")
    if old and stale == "warn":
        warnings.warn(f"{len(old)} of {len(todo)} runs of {label} are stale (computed by other code); "
                      f"see `reprolib runs status --profile {profile}`", StaleRunsWarning, stacklevel=2)
    parts = []
    for s in todo:
        df = st.read(s, table)
        name = st.path(s).name
        _READ.setdefault(f"{s.profile}/{s.scenario}", {})[name] = records_digest(st.meta(s))
        meta = {"method": s.method, "seed": s.seed, "scenario": s.scenario, "profile": s.profile,
                "run": name, **sweep_values(s)}
        parts.append(df.assign(**meta))
    return pd.concat(parts, ignore_index=True)
