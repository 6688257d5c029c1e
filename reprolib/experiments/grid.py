"""Section V's experiment grid as data: which runs each paper label needs.

A :class:`RunSpec` names one training run (method, method overrides, profile, profile overrides, scenario
preset, seed). :data:`LABELS` maps every result label of Section V to a function ``(profile, scenario) ->
specs``; :func:`grid` evaluates it. Runs that compute the same thing are declared once and shared, and the
run store (:mod:`reprolib.experiments.store`) also deduplicates by content (e.g. ``no-lm`` is the
``ic3net-mb`` network, erratum ``learner-ablations``, so both resolve to one run).

Which runs each label reads (paper/errata/grid-baselines.toml, grid-sweeps.toml):

* ``fig:convergence`` (Fig. 5): CPPO, DPPO, IC3Net, Ours, each model-free (a) and model-based (b);
* ``fig:comparison``, ``fig:q_loss``, ``fig:traj`` (Figs. 6-8): the model-free baselines and ``ours-mb``
  (:data:`BASELINE_SETTING`), the paper's Section V-A "Baselines" list;
* ``tab:sota`` (Table III): those four plus the four SOTA competitors;
* ``tab:ablation`` (Table IV): Full (= ``ours-mb``), No-BR, No-LM, No-KH;
* ``fig:ablation`` (Fig. 9): ``ours-mb`` at kappa in :data:`KAPPAS` and at branches x rollout length in
  :data:`BRANCHES` x :data:`ROLLOUT_LENGTHS`; the cell at the paper's values (kappa = 1, 4 branches,
  T = 10) is the Full run itself. The smoke profile sweeps :data:`SMOKE_SWEEP` (fewer values, same code).

Main comparisons use ``Profile.seeds`` seeds (0, 1, ...), sweeps ``Profile.sweep_seeds``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from ..profiles import get_profile
from ..validation import ConfigError

__all__ = ["RunSpec", "LABELS", "BASELINE_SETTING", "MODEL_FREE", "MODEL_BASED", "COMPETITORS", "KAPPAS",
           "BRANCHES", "ROLLOUT_LENGTHS", "SCENARIOS", "make_grid", "specs"]

#: Scenario presets every result is computed for (``Scenario.preset``).
SCENARIOS = ("paper", "coupled")
#: Which twin of CPPO/DPPO/IC3Net Figs. 6-8 and Table III compare with ``ours-mb`` (paper/errata/grid-baselines.toml).
BASELINE_SETTING = "model-free"
#: Fig. 9(a) neighbourhood sizes (kappa = 0 is No-KH, kappa = 1 is Full).
KAPPAS = (0, 1, 2, 3)
#: Fig. 9(b) branches per anchor and rollout lengths T (paper: "branches and rollout length"; T = 10 in Section V).
BRANCHES = (1, 2, 4, 8)
ROLLOUT_LENGTHS = (5, 10, 20)
_FULL = {"branches": 4, "T": 10}  # RolloutConfig defaults: the Full cell of Fig. 9(b)
#: The smoke profile (CI) sweeps each axis over fewer values: enough for every Fig. 9 panel and trend check.
SMOKE_SWEEP = {"kappa": (0, 1, 2), "branches": (1, 4), "T": (5, 10)}


def _frozen(d: Mapping[str, Any] | None) -> tuple:
    return tuple(sorted((d or {}).items()))


@dataclass(frozen=True, order=True)
class RunSpec:
    """One training run of the grid.

    Attributes
    ----------
    method : str
        Registry id (:data:`reprolib.methods.METHODS`).
    seed : int
    scenario : str
        Scenario preset name (``Scenario.preset``).
    profile : str
        Profile name (:func:`reprolib.profiles.get_profile`).
    method_overrides, profile_overrides : tuple of (key, value)
        Sorted overrides (use :meth:`make`): method fields (``kappa``, ``T``, ``branches``, ...) and profile
        fields (``episodes``, ``env_options``, ...).
    """

    method: str
    seed: int
    scenario: str = "paper"
    profile: str = "smoke"
    method_overrides: tuple = field(default=())
    profile_overrides: tuple = field(default=())

    @classmethod
    def make(cls, method: str, seed: int = 0, *, scenario: str = "paper", profile: str = "smoke",
             method_overrides: Mapping[str, Any] | None = None,
             profile_overrides: Mapping[str, Any] | None = None) -> "RunSpec":
        po = {k: (_frozen(v) if isinstance(v, Mapping) else v) for k, v in (profile_overrides or {}).items()}
        return cls(method, int(seed), scenario, profile, _frozen(method_overrides), _frozen(po))

    def overrides(self) -> tuple[dict, dict]:
        """``(method_overrides, profile_overrides)`` as plain dicts."""
        po = {k: (dict(v) if isinstance(v, tuple) else v) for k, v in self.profile_overrides}
        return dict(self.method_overrides), po

    def name(self) -> str:
        """Human-readable one-line name (CLI output, error messages)."""
        mo, po = self.overrides()
        extra = ",".join(f"{k}={json.dumps(v, sort_keys=True)}" for k, v in {**mo, **po}.items())
        return f"{self.method}[{extra}]/s{self.seed}/{self.scenario}/{self.profile}" if extra else \
            f"{self.method}/s{self.seed}/{self.scenario}/{self.profile}"

    def to_dict(self) -> dict:
        mo, po = self.overrides()
        return {"method": self.method, "seed": self.seed, "scenario": self.scenario, "profile": self.profile,
                "method_overrides": mo, "profile_overrides": po}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RunSpec":
        return cls.make(d["method"], d["seed"], scenario=d["scenario"], profile=d["profile"],
                        method_overrides=d.get("method_overrides"), profile_overrides=d.get("profile_overrides"))


def _main(profile: str) -> range:
    return range(get_profile(profile).seeds)


def _sweep(profile: str) -> range:
    return range(get_profile(profile).sweep_seeds)


def _runs(methods, seeds, profile, scenario, **mo) -> list[RunSpec]:
    return [RunSpec.make(m, s, scenario=scenario, profile=profile, method_overrides=mo or None)
            for m in methods for s in seeds]


#: The model-free / model-based twins of the paper's four methods (Fig. 5 (a) / (b)).
MODEL_FREE = ("cppo", "dppo", "ic3net", "ours-mf")
MODEL_BASED = ("cppo-mb", "dppo-mb", "ic3net-mb", "ours-mb")
#: Table III's four SOTA competitors (Section V-A).
COMPETITORS = ("matd3", "dinkelbach-bcd", "drl-sca", "sca")


def _four(profile, scenario):
    base = MODEL_FREE[:3] if BASELINE_SETTING == "model-free" else MODEL_BASED[:3]
    return _runs([*base, "ours-mb"], _main(profile), profile, scenario)


def _convergence(profile, scenario):
    return _runs(MODEL_FREE + MODEL_BASED, _main(profile), profile, scenario)


def _sota(profile, scenario):
    return _four(profile, scenario) + _runs(COMPETITORS, _main(profile), profile, scenario)


def _ablation_table(profile, scenario):
    return _runs(["ours-mb", "no-br", "no-lm", "no-kh"], _main(profile), profile, scenario)


def _sweeps(profile, scenario):
    seeds = _sweep(profile)
    out = []
    small = profile == "smoke"
    kappas, branches, lengths = (SMOKE_SWEEP["kappa"], SMOKE_SWEEP["branches"], SMOKE_SWEEP["T"]) if small \
        else (KAPPAS, BRANCHES, ROLLOUT_LENGTHS)
    for k in kappas:
        if k == 0:
            out += _runs(["no-kh"], seeds, profile, scenario)
        elif k == 1:
            out += _runs(["ours-mb"], seeds, profile, scenario)
        else:  # the environment must provide k neighbour blocks (paper/errata/grid-sweeps.toml)
            out += [RunSpec.make("ours-mb", s, scenario=scenario, profile=profile,
                                 profile_overrides={"env_options": {"kappa": k}}) for s in seeds]
    for b in branches:
        for t in lengths:
            cell = {"branches": b, "T": t}
            out += _runs(["ours-mb"], seeds, profile, scenario, **({} if cell == _FULL else cell))
    return out


#: label -> ``f(profile, scenario) -> list[RunSpec]``, in the paper's order.
LABELS: dict[str, Callable[[str, str], list[RunSpec]]] = {
    "fig:convergence": _convergence,
    "fig:comparison": _four,
    "tab:sota": _sota,
    "tab:ablation": _ablation_table,
    "fig:q_loss": _four,
    "fig:traj": _four,
    "fig:ablation": _sweeps,
}


def specs(label: str, profile: str, scenario: str) -> list[RunSpec]:
    """The runs ``label`` needs for one profile and scenario preset (deduplicated, in declaration order)."""
    if label not in LABELS:
        raise ConfigError(f"label = {label!r} is invalid: must be one of {', '.join(LABELS)}")
    return list(dict.fromkeys(LABELS[label](profile, scenario)))


def make_grid(profile: str, scenarios: tuple[str, ...] | list[str] = SCENARIOS,
         only: str | None = None) -> dict[str, list[RunSpec]]:
    """``{label: [RunSpec, ...]}`` for ``profile`` over ``scenarios`` (``only``: one label)."""
    get_profile(profile)
    labels = [only] if only else list(LABELS)
    return {lab: [s for sc in scenarios for s in specs(lab, profile, sc)] for lab in labels}
