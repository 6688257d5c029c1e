"""The four SOTA competitors of Table III, re-implemented by reprolib from their method families.

These are reprolib's re-implementations of the method *families* the paper names in Section V-A
("Baselines"), not the cited authors' code (which is not available): ``matd3`` (Wu et al.),
``dinkelbach-bcd`` (Qin et al.), ``drl-sca`` (Yang et al.) and ``sca`` (Song et al.). Every choice is an
erratum (``paper/errata/sota-*.toml``). The solvers see the true channel model (``model``); their plans
are scored by the one scorer on that model and on the environment's stochastic channels.

Modules: ``bounds`` (SCA surrogates), ``model`` (solver knowledge, scoring), ``blocks`` (time-share, RIS
and trajectory blocks), ``dinkelbach`` (the fractional-programming loop), ``sca`` (Song), ``bcd`` (Qin),
``runner`` (the solvers' registry entry point and records); ``td3`` (TD3 for stacked agents),
``offpolicy`` (the learned competitors' training run and records), ``matd3`` (Wu), ``drl_sca`` (Yang).
"""
from .config import SolverConfig
from .matd3 import OffPolicyConfig
from .td3 import TD3Config

__all__ = ["SolverConfig", "OffPolicyConfig", "TD3Config"]
