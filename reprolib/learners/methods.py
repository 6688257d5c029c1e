"""The learners' configurations: each method is a few fields over the shared parts.

The one method registry (ids, paper labels, colours, settings) is :mod:`reprolib.methods`; this module holds
the ``MethodConfig`` of every learned method it lists.

Two methods differ only in the fields written below, which are where the paper says they differ
(Section IV-C equations, Section V baselines, Table IV ablations). Everything else (PPO, GAE, the
local model, buffers, rollouts, widths) is the shared default of ``reprolib.learners.config``.

==============  ==========================================================================
scheme          per-agent networks read (actor and critic)
==============  ==========================================================================
dppo            ``LSTM(relu(s_u))``: own local features only (DPPO, Eq. (54))
ic3net          ``LSTM(relu(s_N))``: own + kappa neighbour blocks (Eq. (51))
ours-mf         ``LSTM(concat(relu(s_N), relu(pi_u[n-1]), relu(h_u[n-1])))`` (Eq. (52))
cppo            actor: ``LSTM(relu(s))`` on the global state ``s``; one centralised critic
                ``LSTM(concat(s, a))`` over all agents' states and joint action (CPPO, Eq. (53))
ic3net-gated    original IC3Net: own features + mean of talking agents' hidden states, talk gate
==============  ==========================================================================

The ``-mb`` variants add Algorithm 1 steps II-III (local model fit, branched rollouts into D^M,
mixed real:model minibatches); ``ours-mb`` is the paper's method (MB-DRL, "Ours" in Tables III-IV and
Fig. 6, "Full" in Table IV) and ``ours-mf`` its model-free twin (Fig. 5a). Table IV: ``no-br`` drops the rollouts (the
model is still fitted and logged, so the policy sees only real data); ``no-lm`` drops
``pi_u[n-1], h_u[n-1]`` (which makes it the ``ic3net-mb`` network: the paper's two equations
differ by exactly that term); ``no-kh`` sets kappa = 0.
"""
from __future__ import annotations

from dataclasses import replace

from .config import MethodConfig, ModelConfig, NetConfig, PPOConfig, RolloutConfig, apply_overrides

__all__ = ["METHODS", "get_method", "describe", "MethodConfig", "PPOConfig", "ModelConfig", "RolloutConfig", "NetConfig"]


def _mb(base: MethodConfig, name: str, description: str) -> MethodConfig:
    """The model-based twin of a model-free method (Fig. 5 right panel).

    Its branches bootstrap ``V(s_T)`` at their end (paper/errata/learner-branch-end.toml). The setting lives
    here rather than as the ``RolloutConfig`` default, so that the model-free methods' configurations (and
    their run hashes) do not change with it.
    """
    return replace(base, name=name, description=description, model_based=True, branched_rollouts=True,
                   rollout=replace(base.rollout, bootstrap_branch_end=True))


DPPO = MethodConfig(
    "dppo", "DPPO: independent agents, LSTM over own local state s_u only (model-free)",
    actor_input="local")
IC3NET = MethodConfig(
    "ic3net", "IC3Net as in Eq. (51): LSTM over relu(s_N), own + kappa neighbours (model-free)",
    actor_input="neighbourhood")
OURS_MF = MethodConfig(
    "ours-mf", "Ours without the model (Fig. 5a): Eq. (52), LSTM over relu(s_N), relu(pi[n-1]), relu(h[n-1])",
    actor_input="neighbourhood", local_behaviours=True)
CPPO = MethodConfig(
    "cppo", "CPPO: actors on the global state, one centralised critic LSTM(concat{s_u,a_u}) (model-free)",
    actor_input="global", critic="central")
IC3NET_GATED = MethodConfig(
    "ic3net-gated", "original IC3Net: own state + mean of talking agents' hidden states, talk/silent gate",
    actor_input="local", gate=True)

DPPO_MB = _mb(DPPO, "dppo-mb", "DPPO + local model, branched rollouts, mixed real:model PPO (Algorithm 1)")
IC3NET_MB = _mb(IC3NET, "ic3net-mb", "IC3Net (Eq. (51)) + local model and branched rollouts")
OURS_MB = _mb(OURS_MF, "ours-mb", "MB-DRL, the paper's method: Eq. (52) + Algorithm 1 (Table IV 'Full')")
CPPO_MB = _mb(CPPO, "cppo-mb", "CPPO + centralised model of the global state and branched rollouts")

NO_BR = replace(OURS_MB, name="no-br", branched_rollouts=False,
                description="Table IV 'No-BR': ours-mb without branched rollouts (model fitted, unused)")
NO_LM = replace(OURS_MB, name="no-lm", local_behaviours=False,
                description="Table IV 'No-LM': ours-mb without pi[n-1], h[n-1] in the fusion")
NO_KH = replace(OURS_MB, name="no-kh", kappa=0,
                description="Table IV 'No-KH': ours-mb with kappa = 0 (no neighbour information)")

METHODS: dict[str, MethodConfig] = {m.name: m for m in (
    CPPO, DPPO, IC3NET, OURS_MF, IC3NET_GATED,
    CPPO_MB, DPPO_MB, IC3NET_MB, OURS_MB,
    NO_BR, NO_LM, NO_KH,
)}


def get_method(name: str, **overrides) -> MethodConfig:
    """Look up a method and apply overrides.

    Parameters
    ----------
    name : str
        A key of ``METHODS``.
    **overrides
        Field overrides, e.g. ``kappa=2``, ``T=5``, ``branches=8`` (Fig. 9), ``ppo__lr=1e-3``.

    Raises
    ------
    KeyError
        Unknown method name (the message lists the valid ones).
    """
    if name not in METHODS:
        raise KeyError(f"unknown method {name!r}; valid methods: {', '.join(METHODS)}")
    return apply_overrides(METHODS[name], overrides) if overrides else METHODS[name]


def describe() -> str:
    """One line per method: ``name  description`` (what ``reprolib list methods`` prints)."""
    w = max(len(n) for n in METHODS)
    return "\n".join(f"{n:<{w}}  {m.description}" for n, m in METHODS.items())
