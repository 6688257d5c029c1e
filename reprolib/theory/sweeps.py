"""Parameter sweeps for notebook 07: true gap against bound as ``T``, ``gamma``, ``kappa`` and ``xi`` vary.

Each sweep takes a list of base instances, replaces one parameter along a grid, evaluates the
relevant results (as written and corrected) and returns a tidy :class:`pandas.DataFrame` with one
row per (instance, grid value, result): columns ``instance, param, value, result, gap, bound, ratio``.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from .mdp import Instance, NetworkedMDP
from .results import RESULTS
from .search import random_instance

__all__ = ["base_instances", "coupling_scaled", "sweep", "sweep_T", "sweep_gamma", "sweep_kappa", "sweep_xi", "summarise"]


def base_instances(count: int, seed: int, **fixed) -> list[Instance]:
    """``count`` random instances (``SeedSequence(seed, spawn_key=(2, j))``) with some structure fixed."""
    return [random_instance(np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2, j))), **fixed)
            for j in range(count)]


def sweep(bases: Sequence[Instance], param: str, values: Sequence, results: Sequence[str], make=None) -> pd.DataFrame:
    """Evaluate ``results`` on every base instance with ``param`` set to each of ``values``.

    ``make(inst, value)`` builds the modified instance (default ``inst.replace(**{param: value})``).
    """
    make = make or (lambda inst, v: inst.replace(**{param: v}))
    rows = []
    for j, base in enumerate(bases):
        for v in values:
            mdp = NetworkedMDP(make(base, v))
            for name in results:
                o = RESULTS[name].fn(mdp)
                rows.append({"instance": j, "param": param, "value": v, "result": name, "gap": o["gap"],
                             "bound": o["bound"], "ratio": o["ratio"], **({"xi": o["xi"]} if "xi" in o else {})})
    return pd.DataFrame(rows)


def sweep_T(bases, Ts=tuple(range(0, 11))) -> pd.DataFrame:
    """Branched rollouts: Theorem 2 (as written, corrected) and the vanilla Theorem 1 for reference."""
    return sweep(bases, "T", list(Ts), ["thm2_branched", "thm2_branched_corrected", "thm1_vanilla_corrected"])


def sweep_gamma(bases, gammas=(0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95)) -> pd.DataFrame:
    """Theorems 1 and 2, as written and corrected, against ``gamma``."""
    return sweep(bases, "gamma", list(gammas), ["thm1_vanilla", "thm1_vanilla_corrected", "thm2_branched",
                                                "thm2_branched_corrected"])


def sweep_kappa(bases, kappas=(0, 1, 2, 3, 4, 5)) -> pd.DataFrame:
    """Value concentration and policy-gradient approximation against ``kappa``."""
    return sweep(bases, "kappa", list(kappas), ["thm3_value_concentration", "thm3_value_concentration_corrected",
                                                "thm4_policy_gradient", "thm4_policy_gradient_corrected"])


def coupling_scaled(inst: Instance, s: float) -> Instance:
    """``inst`` with every ``c_i`` and the common shock scaled by ``s`` (0: the independent system).

    The base's relative couplings are kept (``c_i = s * c_i^base / max c^base``, shock ``= s/2``) so that
    ``xi`` grows with ``s`` from 0.
    """
    c = inst.coupling / inst.coupling.max() if inst.coupling.max() > 0 else np.ones(inst.n)
    g = inst.shock_logits if inst.shock_logits is not None else np.zeros((inst.m**inst.n,) * 2)
    return inst.replace(coupling=np.clip(s * c, 0, 1), shock=float(s / 2), shock_logits=g)


def sweep_xi(bases, scales=(0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)) -> pd.DataFrame:
    """Corollary 1 against the coupling strength (:func:`coupling_scaled`)."""
    return sweep(bases, "coupling", list(scales), ["cor1_xi", "cor1_xi_corrected"], make=coupling_scaled)


def summarise(df: pd.DataFrame) -> pd.DataFrame:
    """Per (result, value): median gap, median bound, worst ratio, violations."""
    g = df.groupby(["result", "value"])
    return pd.DataFrame({"median_gap": g["gap"].median(), "median_bound": g["bound"].median(),
                         "worst_ratio": g["ratio"].max(),
                         "violations": g["ratio"].apply(lambda r: int((r > 1 + 1e-9).sum()))}).reset_index()
