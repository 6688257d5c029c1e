"""What the solver competitors know about the channels, and how their plans are scored.

The solvers (Qin's Dinkelbach-BCD, Song's SCA and the SCA half of Yang's DRL-SCA) optimise against the
*true channel model* of Section II-D without fading: every Rician link at its LoS limit
(``K -> infinity``), which keeps each link's mean power ``beta_0 d^-alpha`` (the Rician law has the same
mean power for any K) and makes the problem deterministic. This is more than the learners get (they see
fading samples through observations only) and is said next to every comparison (errata
``sota-channel-knowledge``).

Every plan is scored by the one scorer, :func:`reprolib.system.objective.evaluate_plan`:

* :func:`score_model` - on the solver's model (deterministic; what the iterations ascend and what the
  C1-C16 check of the final plan uses);
* :func:`score_env` - on the environment's own stochastic channels: the fading an evaluation episode of
  :class:`reprolib.env.core.UavMecCore` draws for the same evaluation seed the learners use
  (``reprolib.learners.train``), replayed through :func:`reprolib.env.record.replay_generator`, under the
  environment's admission rule (:func:`admitted`), so that a plan is scored as the learners' actions are.
"""
from __future__ import annotations

import numpy as np

from ..scenario import Scenario
from ..system import beamforming, channels, geometry, objective, offloading

__all__ = ["LOS_K_DB", "model_scenario", "score", "score_model", "score_env", "env_fading", "admitted", "offload_gains",
           "model_channels", "relay_snr", "ue_points", "feasible", "violations"]

#: K-factor [dB] standing for "pure LoS" in :func:`model_scenario` (NLoS weight ~ 1e-15 of the LoS one).
LOS_K_DB = 300.0

_K_FIELDS = ("k_ue_uav_db", "k_uav_ris_db", "k_ris_ap_db", "k_uav_ap_db", "k_jammer_ris_db",
             "k_jammer_uav_min_db", "k_jammer_uav_max_db")


def model_scenario(scn: Scenario) -> Scenario:
    """``scn`` with every Rician K-factor at :data:`LOS_K_DB`: the deterministic channel model of the solvers."""
    return scn.replace(**{f: LOS_K_DB for f in _K_FIELDS})


def score(scn: Scenario, plan: objective.Plan, rng) -> objective.PlanResult:
    """The one scorer (:func:`reprolib.system.objective.evaluate_plan`); the single call site of this package."""
    return objective.evaluate_plan(scn, plan, rng)


def score_model(scn: Scenario, plan: objective.Plan) -> objective.PlanResult:
    """Score ``plan`` on the solver's deterministic model (:func:`model_scenario`)."""
    return score(model_scenario(scn), plan, np.random.default_rng(0))


def env_fading(scn: Scenario, core_seed: int, episode_seed: int):
    """The fading of one evaluation episode of the environment: a function returning a new generator for
    :func:`score` on each call (each replays the same draws).

    Builds a single-copy :class:`~reprolib.env.core.UavMecCore` with ``seed=core_seed``, runs one episode
    reset with ``episode_seed`` (zero actions: the draws depend only on shapes, not on where the UAVs fly)
    and records the draws (:func:`reprolib.env.record.replay_generator`).
    """
    from ..env.core import UavMecCore
    from ..env.record import episode, replay_generator

    core = UavMecCore(scenario=scn, batch=1, seed=core_seed)
    rec = episode(core, lambda obs: np.zeros((1, core.num_agents, core.act_dim)), seed=episode_seed,
                  record_draws=True)
    return lambda: replay_generator(rec)


def admitted(scn: Scenario, plan: objective.Plan, result: objective.PlanResult) -> objective.Plan:
    """``plan`` with the environment's admission rule (``Scenario.admission``) applied on ``result``'s channels.

    As :class:`reprolib.env.core.UavMecCore` does in every slot (:func:`reprolib.env.mapping.admission_cap`):
    a UAV's offloading durations of slot n are scaled down so that it receives at most what its CPU computes
    in one slot, ``F_u delta_t / c_u`` (``cap``), plus with ``cap-relay`` the slot's relay capacity (none in
    the last slot, C9). The caps do not depend on ``tau^o``, so one pass gives the env's rule exactly.
    Without it, bits that C13 cannot serve are dropped and, with ``Scenario.ee_bits = "offloaded"``, still
    counted in the EE (paper/investigations/solvers-on-coupled.md).
    """
    from ..env.mapping import admission_cap

    if scn.admission == "none":
        return plan
    cap = np.full(plan.tau_o.shape[:-1] + (1,), scn.cpu_uav * scn.slot_duration / scn.cycles_per_bit_uav)
    if scn.admission == "cap-relay":
        relay = result.l_r_capacity.sum(axis=-1, keepdims=True)
        relay[..., -1, :, :] = 0.0
        cap = cap + relay
    tau_o, _ = admission_cap(plan.tau_o, result.l_o, cap)
    return plan.replace(tau_o=tau_o)


def score_env(scn: Scenario, plan: objective.Plan, core_seed: int,
              episode_seed: int) -> tuple[objective.Plan, objective.PlanResult]:
    """``(plan as admitted, its result)`` on the environment's stochastic channels of one evaluation episode
    (:func:`env_fading`), under the environment's admission rule (:func:`admitted`)."""
    fading = env_fading(scn, core_seed, episode_seed)
    plan = admitted(scn, plan, score(scn, plan, fading()))
    return plan, score(scn, plan, fading())


def violations(scn: Scenario, plan: objective.Plan, result: objective.PlanResult) -> dict:
    """Largest violation of each of C1-C16 (:func:`reprolib.system.objective.check_constraints`)."""
    return objective.check_constraints(scn, plan, result)


#: Violation tolerances of :func:`feasible` in each constraint's own unit (m, m/s, rad, s, W, bit, cycles).
TOLERANCES = {"C1": 1e-6, "C2a": 1e-6, "C2b": 1e-6, "C3": 1e-6, "C4a": 1e-6, "C4b": 1e-6, "C5": 1e-6,
              "A": 1e-6, "C6": 1e-9, "C7": 1e-9, "C8": 1e-9, "C9": 1e-9, "C10": 1e-7, "C11": 1e-9,
              "C12": 1e-7, "C13": 1.0, "C14": 1e-3, "C15": 1e-3, "C16": 1.0}


def feasible(scn: Scenario, plan: objective.Plan, result: objective.PlanResult) -> bool:
    """All of C1-C16 within :data:`TOLERANCES` (solver round-off; C13 and C16 within one bit)."""
    v = violations(scn, plan, result)
    return all(v[c] <= TOLERANCES[c] for c in v)


# ----------------------------------------------------------------------------- model quantities
def ue_points(scn: Scenario) -> np.ndarray:
    """UE positions of slots 1..N as 3-D points ``[N, K, 3]`` (ground level, Section II-A)."""
    w = geometry.ue_positions(scn, np.arange(1, scn.num_slots + 1))
    return np.concatenate([w, np.zeros(w.shape[:-1] + (1,))], axis=-1)


def model_channels(scn: Scenario, q) -> channels.Channels:
    """Deterministic (LoS) channels of slots 1..N at the positions ``q`` [N+1, U, 3]."""
    w = geometry.ue_positions(scn, np.arange(1, scn.num_slots + 1))
    return channels.sample_channels(model_scenario(scn), np.asarray(q)[1:], w, np.random.default_rng(0))


def offload_gains(scn: Scenario, q) -> tuple[np.ndarray, np.ndarray]:
    """Model SNR ``gamma_{u,k}[n]`` (MRC, Eq. (25)) and squared distances ``D`` [N, U, K] at ``q``.

    ``gamma = g D^(-alpha_ue_uav / 2)``: the solvers recover ``g = gamma D^a`` per link for the bounds of
    :mod:`reprolib.competitors.bounds` (with the ``physical`` interference model the jammer term is
    frozen at the anchor, an approximation the acceptance test of each step covers).
    """
    ch = model_channels(scn, q)
    snr = offloading.snr_uav(model_scenario(scn), ch.h_uk, h_ju=ch.h_ju)
    d2 = np.sum((np.asarray(q)[1:, :, None, :] - ue_points(scn)[:, None, :, :]) ** 2, axis=-1)
    return snr, d2


def relay_snr(scn: Scenario, ch: channels.Channels, refl, power) -> np.ndarray:
    """Model SINR at the AP ``gamma_{a,u}[n]`` [N, U] for reflection ``refl`` [N, M] and beam power [N, U]."""
    mscn = model_scenario(scn)
    hbar = ch.effective(refl)
    w = beamforming.transmit_mf(hbar, np.asarray(power, float))
    interf = offloading.interference_power(mscn, ch.h_jr, ch.h_ju, refl, ch.h_ra)
    return offloading.snr_ap(mscn, hbar, w[..., None, :], interf)[..., 0]
