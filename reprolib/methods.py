"""The one method registry: every method the paper compares, with its id, label, colour and setting.

Every consumer reads it: the CLI (``reprolib list methods``, ``reprolib train``), the learners (the
``MethodConfig`` of a learned method), ``reprolib.figures`` (labels and colours), ``paper/claims.toml``
(method ids are checked against it) and the tables of Section V.

Ids are chosen so that the paper's method cannot be confused with a variant: ``ours-mb`` is the paper's
MB-DRL ("Ours" in Tables III-IV and Fig. 6, "Full" in Table IV); ``ours-mf`` is the same network without
the model, the "Ours" curve of Fig. 5(a). Each baseline has a model-free id (``cppo``) and a model-based
twin (``cppo-mb``, Fig. 5(b)). The four SOTA competitors of Table III (Section V-A, "Baselines") are
reprolib's re-implementations of the cited method families (:mod:`reprolib.competitors`, each with its
own ``runner``; only entries with the learners' runner have a ``MethodConfig``); an entry with
``implemented=False`` is listed, never run.
"""
from __future__ import annotations

from dataclasses import dataclass

from .validation import ConfigError

__all__ = ["METHODS", "SETTINGS", "Method", "get", "learner_config", "run", "describe"]

#: How a method obtains its decisions.
SETTINGS = ("model-free", "model-based", "solver", "reference")

# colour-blind palette (seaborn "colorblind" order); one colour per paper family, shared by its twins
_CB = ["#0173b2", "#de8f05", "#029e73", "#d55e00", "#cc78bc", "#ca9161", "#fbafe4", "#949494",
       "#ece133", "#56b4e9"]


@dataclass(frozen=True)
class Method:
    """One registry entry.

    Attributes
    ----------
    id : str
        reprolib's id (CLI, run store, claims, figures).
    label : str
        Display name in figures and tables.
    setting : str
        One of :data:`SETTINGS`.
    role : str
        ``proposed``, ``baseline``, ``ablation``, ``sota`` or ``variant`` (not in the paper's comparisons).
    family : str
        The paper's method this entry instantiates (``ours``, ``cppo``, ..., ``wu``); twins share it.
    color : str
        Hex colour used for this method in every figure.
    description : str
    implemented : bool
        False for a method the paper names that reprolib cannot run yet.
    runner : str
        ``"module:function"`` that produces this method's records: called by :func:`run` as
        ``function(method_id, **kwargs)`` (the learners' :func:`reprolib.learners.train.train` for learned
        methods; a competitor's own entry point for solvers).
    """

    id: str
    label: str
    setting: str
    role: str
    family: str
    color: str
    description: str
    implemented: bool = True
    runner: str = "reprolib.learners.train:train"

    @property
    def learned(self) -> bool:
        """Trained by :func:`reprolib.train` (model-free or model-based RL)."""
        return self.setting in ("model-free", "model-based")


def _twins(family: str, label: str, role: str, color: str, what: str) -> tuple[Method, Method]:
    return (Method(family, label, "model-free", role, family, color, f"{what} (model-free)"),
            Method(f"{family}-mb", f"{label} (MB)", "model-based", role, family, color,
                   f"{what} + local models and branched rollouts (Algorithm 1)"))


_ENTRIES: tuple[Method, ...] = (
    Method("ours-mb", "Ours (MB-DRL)", "model-based", "proposed", "ours", _CB[3],
           "the paper's method: Eq. (52) networks + Algorithm 1 (Table IV 'Full')"),
    Method("ours-mf", "Ours (model-free)", "model-free", "variant", "ours", _CB[3],
           "Eq. (52) networks without the model: the 'Ours' curve of Fig. 5(a)"),
    *_twins("cppo", "CPPO", "baseline", _CB[0], "centralised PPO: global state, joint critic"),
    *_twins("dppo", "DPPO", "baseline", _CB[1], "decentralised PPO on the own local state"),
    *_twins("ic3net", "IC3Net", "baseline", _CB[2], "IC3Net as in Eq. (51)"),
    Method("ic3net-gated", "IC3Net (gated)", "model-free", "variant", "ic3net", _CB[2],
           "the original IC3Net: mean of talking agents' hidden states and a talk/silent gate"),
    Method("no-br", "No-BR", "model-based", "ablation", "ours", _CB[8],
           "Table IV: ours-mb without branched rollouts"),
    Method("no-lm", "No-LM", "model-based", "ablation", "ours", _CB[4],
           "Table IV: ours-mb without pi[n-1], h[n-1] in Eq. (52)"),
    Method("no-kh", "No-KH", "model-based", "ablation", "ours", _CB[7],
           "Table IV: ours-mb with kappa = 0"),
    Method("matd3", "Wu (MATD3)", "model-free", "sota", "wu", _CB[4],
           "Wu et al.: decentralised MATD3 without communication (reprolib re-implementation)",
           runner="reprolib.competitors.matd3:train"),
    Method("dinkelbach-bcd", "Qin (Dinkelbach-BCD)", "solver", "sota", "qin", _CB[5],
           "Qin et al.: Dinkelbach over block-coordinate descent (reprolib re-implementation)",
           runner="reprolib.competitors.runner:solve"),
    Method("drl-sca", "Yang (DRL-SCA)", "model-free", "sota", "yang", _CB[6],
           "Yang et al.: centralised DRL trajectory + per-slot solver resources (reprolib re-implementation)",
           runner="reprolib.competitors.drl_sca:train"),
    Method("sca", "Song (SCA)", "solver", "sota", "song", _CB[9],
           "Song et al.: SCA over trajectory and RIS phases (reprolib re-implementation)",
           runner="reprolib.competitors.runner:solve"),
    Method("reference", "Reference plan", "reference", "variant", "reference", "#000000",
           "straight line, equal time shares, aligned RIS (reprolib.system.objective.reference_plan)"),
)

#: id -> :class:`Method`, in the order figures and tables list them.
METHODS: dict[str, Method] = {m.id: m for m in _ENTRIES}


def get(method_id: str) -> Method:
    """The registry entry ``method_id``; :class:`ConfigError` listing the known ids otherwise."""
    if method_id not in METHODS:
        raise ConfigError(f"method = {method_id!r} is invalid: must be one of {', '.join(METHODS)}")
    return METHODS[method_id]


def learner_config(method_id: str, **overrides):
    """The ``MethodConfig`` of a learned method, with ``overrides`` applied (see :func:`~reprolib.learners.config.apply_overrides`)."""
    m = get(method_id)
    if not m.learned or not m.implemented or m.runner != Method.runner:
        raise ConfigError(f"method = {method_id!r} is invalid: it is not a learned method reprolib can train "
                          f"(setting {m.setting!r}{'' if m.implemented else ', not implemented yet'}"
                          f"{'' if m.runner == Method.runner else ', own runner ' + m.runner})")
    from .learners.methods import get_method

    return get_method(method_id, **overrides)


def run(method_id: str, **kwargs):
    """Produce the records of ``method_id`` through its registered runner (``reprolib.train`` is this)."""
    import importlib

    m = get(method_id)
    if not m.implemented:
        raise ConfigError(f"method = {method_id!r} is invalid: it is not implemented yet (see `reprolib list methods`)")
    module, _, func = m.runner.partition(":")
    return getattr(importlib.import_module(module), func)(method_id, **kwargs)


def describe() -> str:
    """One line per method (what ``reprolib list methods`` prints)."""
    w = max(len(i) for i in METHODS)
    lines = []
    for m in METHODS.values():
        note = "" if m.implemented else "  [not implemented yet]"
        lines.append(f"{m.id:<{w}}  {m.setting:<11}  {m.label}: {m.description}{note}")
    return "\n".join(lines)
