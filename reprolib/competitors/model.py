"""What the solver competitors know about the channels, and how their plans are scored.

The solvers (Qin's Dinkelbach-BCD, Song's SCA and the SCA half of Yang's DRL-SCA) optimise against the
*true channel model* of Section II-D, made deterministic (erratum ``sota-channel-knowledge``):

* the relay links (UAV-AP, UAV-RIS-AP, jammer-RIS) at their LoS limit (``K -> infinity``), which keeps
  each link's mean power ``beta_0 d^-alpha`` (the Rician law has the same mean power for any K);
* the offloading links (UE-UAV and jammer-UAV, the two that enter the UAV's receive combiner) by a sample
  average over :data:`MODEL_DRAWS` fixed fading draws (seed :data:`MODEL_SEED`, the same draws for every
  plan, so the model is a smooth deterministic function of the plan). At the LoS limit an MMSE combiner
  cannot null a jammer whose array response is close to the UE's, while on fading it nulls the jammer's
  random direction: the LoS-limit SINR was ~33 dB below the environment's on the coupled preset
  (paper/investigations/solvers-on-coupled.md). ``MODEL_DRAWS = 0`` restores the LoS limit everywhere.

This is more than the learners get (they see fading samples through observations only) and is said next
to every comparison.

Every plan is scored by the one scorer, :func:`reprolib.system.objective.evaluate_plan`:

* :func:`score_model` - on the solver's model (what the iterations ascend and what the C1-C16 check of
  the final plan uses): the mean over the model's draws, each with the bits that the environment's
  admission rule or C13 would not let through not sent;
* :func:`score_env` - on the environment's own stochastic channels: the fading an evaluation episode of
  :class:`reprolib.env.core.UavMecCore` draws for the same evaluation seed the learners use
  (``reprolib.learners.train``), replayed through :func:`reprolib.env.record.replay_generator`, under the
  environment's admission rule (:func:`admitted`), so that a plan is scored as the learners' actions are.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..scenario import Scenario
from ..system import beamforming, channels, geometry, objective, offloading

__all__ = ["LOS_K_DB", "MODEL_DRAWS", "MODEL_SEED", "model_scenario", "offload_snr", "mean_result",
           "admission_caps", "score", "score_model", "score_env", "env_fading", "admitted", "offload_gains",
           "model_channels", "relay_snr", "ue_points", "feasible", "violations"]

#: K-factor [dB] standing for "pure LoS" in :func:`model_scenario` (NLoS weight ~ 1e-15 of the LoS one).
LOS_K_DB = 300.0

#: Fading draws of the offloading links in the solvers' model (module docstring; 0: LoS limit everywhere).
#: 8 draws: the sample-average rate of a link is then within ~3 % of its expectation at the K-factors of
#: the presets (10 dB UE-UAV), and a model score costs 16 vectorised evaluations (two passes of 8).
MODEL_DRAWS = 8
#: Seed of the model's draws; fixed, and drawn apart from every evaluation episode's generator.
MODEL_SEED = 20261217

_K_FIELDS = ("k_ue_uav_db", "k_uav_ris_db", "k_ris_ap_db", "k_uav_ap_db", "k_jammer_ris_db",
             "k_jammer_uav_min_db", "k_jammer_uav_max_db")
_OFFLOAD_K = ("k_ue_uav_db", "k_jammer_uav_min_db", "k_jammer_uav_max_db")


def model_scenario(scn: Scenario, draws: int = 0) -> Scenario:
    """``scn`` with the Rician K-factors at :data:`LOS_K_DB`: every link's (``draws = 0``) or, with
    ``draws > 0``, the relay links' only (the offloading links keep their fading, averaged over draws)."""
    keep = _OFFLOAD_K if draws else ()
    return scn.replace(**{f: LOS_K_DB for f in _K_FIELDS if f not in keep})


def _tile(x, draws: int):
    return None if x is None else np.repeat(np.asarray(x)[None], draws, axis=0)


def mean_result(res: objective.PlanResult) -> objective.PlanResult:
    """The mean over the leading (draw) axis of a batch of results: the sample-average model's result.

    Bits, energies, rates and SNRs are averaged (C13-C16 are linear in the bits, so a mean of results that
    satisfy them satisfies them); EE is the ratio of the mean counted bits to the mean energy (the
    Dinkelbach form ``R - lam E`` of the averages); complex fields (reflection, beams, proposals), which
    depend on the relay links only and are the same in every draw, are the first draw's.
    """
    out = {}
    for f in dataclasses.fields(res):
        x = getattr(res, f.name)
        if x is None:
            out[f.name] = None
        elif isinstance(x, dict):
            out[f.name] = {k: np.mean(v, axis=0) for k, v in x.items()}
        elif np.iscomplexobj(x):
            out[f.name] = x[0]
        else:
            out[f.name] = np.mean(x, axis=0)
    out["ee"] = np.mean(res.ee * res.total_energy, axis=0) / out["total_energy"]
    out["eei"] = 1e3 / out["total_energy"]
    return objective.PlanResult(**out)


def score(scn: Scenario, plan: objective.Plan, rng) -> objective.PlanResult:
    """The one scorer (:func:`reprolib.system.objective.evaluate_plan`); the single call site of this package."""
    return objective.evaluate_plan(scn, plan, rng)


def score_model(scn: Scenario, plan: objective.Plan, draws: int | None = None) -> objective.PlanResult:
    """Score ``plan`` on the solver's deterministic model (module docstring).

    ``draws`` (default :data:`MODEL_DRAWS`): with 0, one evaluation on the LoS-limit model
    (:func:`model_scenario`), as scored; otherwise ``plan`` is scored on each of the model's fading draws
    of the offloading links, where a draw's offloading is cut to what the environment admits and C13 lets
    the next slot process (:func:`_recourse`), and the results are averaged (:func:`mean_result`).
    """
    draws = MODEL_DRAWS if draws is None else draws
    if not draws:
        return score(model_scenario(scn), plan, np.random.default_rng(0))
    mscn = model_scenario(scn, draws)
    batch = objective.Plan(**{f.name: _tile(getattr(plan, f.name), draws) for f in dataclasses.fields(plan)})
    batch = _recourse(scn, batch, score(mscn, batch, np.random.default_rng(MODEL_SEED)))
    return mean_result(score(mscn, batch, np.random.default_rng(MODEL_SEED)))


def _recourse(scn: Scenario, plan: objective.Plan, result: objective.PlanResult) -> objective.Plan:
    """``plan`` (tiled over the model's draws, the leading axis) as the model lets it offload: ``tau^o`` of a
    UAV and slot n scaled down to (i) the environment's admission rule (:func:`admission_caps`, as
    :func:`score_env` applies it: a solver plans for the rule its plan is scored under), evaluated at the
    mean rate over the draws, the deterministic form the LPs use; then, per draw and link, (ii) to the bits
    the scorer served of it in slot n+1 (forwarded within the relay capacity and C15, or computed within C14;
    nothing in slot N, C9), so that C13 holds. Serving is monotone in the arrivals, so the rescored draw
    drops nothing. Admission per draw instead would reward offloading above the cap, which the LPs cannot
    see (a plan at the cap loses the draws below it), and reject their steps."""
    l_o = result.l_o
    keep = np.where(l_o > 0, (l_o - result.dropped) / np.where(l_o > 0, l_o, 1.0), 1.0)
    cap = admission_caps(scn, result.l_r_capacity.mean(axis=0))
    if cap is not None:
        tot = l_o.mean(axis=0).sum(axis=-1, keepdims=True)
        keep = np.minimum(keep, np.minimum(1.0, cap / np.where(tot > 0, tot, 1.0)))
    return plan.replace(tau_o=plan.tau_o * np.clip(keep, 0.0, 1.0))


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


def admission_caps(scn: Scenario, l_r_capacity) -> np.ndarray | None:
    """Per UAV and slot the most bits the environment admits (``Scenario.admission``), ``[..., N, U, 1]``; None
    with ``none``.

    As :class:`reprolib.env.core.UavMecCore` does in every slot: what its CPU computes in one slot,
    ``F_u delta_t / c_u`` (``cap``), plus with ``cap-relay`` the slot's relay capacity ``l_r_capacity``
    ``[..., N, U, K]`` as the estimate of the next slot's (none in the last slot, C9).
    """
    if scn.admission == "none":
        return None
    l_r_capacity = np.asarray(l_r_capacity, float)
    cap = np.full(l_r_capacity.shape[:-1] + (1,), scn.cpu_uav * scn.slot_duration / scn.cycles_per_bit_uav)
    if scn.admission == "cap-relay":
        relay = l_r_capacity.sum(axis=-1, keepdims=True)
        relay[..., -1, :, :] = 0.0
        cap = cap + relay
    return cap


def admitted(scn: Scenario, plan: objective.Plan, result: objective.PlanResult) -> objective.Plan:
    """``plan`` with the environment's admission rule (:func:`admission_caps`) applied on ``result``'s channels.

    A UAV's offloading durations of slot n are scaled down so that it receives at most its cap
    (:func:`reprolib.env.mapping.admission_cap`, the env's own function). The caps do not depend on
    ``tau^o``, so one pass gives the env's rule exactly. Without it, bits that C13 cannot serve are dropped
    and, with ``Scenario.ee_bits = "offloaded"``, still counted in the EE
    (paper/investigations/solvers-on-coupled.md).
    """
    from ..env.mapping import admission_cap

    cap = admission_caps(scn, result.l_r_capacity)
    if cap is None:
        return plan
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


def offload_snr(scn: Scenario, q_slot, w_ue, draws: int | None = None) -> np.ndarray:
    """Model SINR ``gamma_{u,k}`` after the receive combiner (Eq. (25)) at UAV positions ``q_slot``
    [..., U, 3] and UE positions ``w_ue`` [..., K, 2]: shape [..., U, K].

    With ``draws`` (default :data:`MODEL_DRAWS`) > 0 the *effective* SINR of the sample-average rate,
    ``2^(mean_s log2(1 + gamma_s)) - 1`` over the model's draws: ``B log2(1 + gamma)`` is then the mean
    rate :func:`score_model` gives a link (the same draws: same seed, same shapes as in
    :func:`reprolib.system.objective.evaluate_plan`). With 0, the LoS-limit SNR.
    """
    draws = MODEL_DRAWS if draws is None else draws
    mscn = model_scenario(scn, draws)
    q_slot = np.asarray(q_slot, float)
    if not draws:
        ch = channels.sample_channels(mscn, q_slot, w_ue, np.random.default_rng(0))
        return offloading.snr_uav(mscn, ch.h_uk, h_ju=ch.h_ju)
    ch = channels.sample_channels(mscn, _tile(q_slot, draws), w_ue, np.random.default_rng(MODEL_SEED))
    rate = np.mean(np.log2(1.0 + offloading.snr_uav(mscn, ch.h_uk, h_ju=ch.h_ju)), axis=0)
    return np.exp2(rate) - 1.0


def offload_gains(scn: Scenario, q, draws: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Model SINR ``gamma_{u,k}[n]`` (:func:`offload_snr`) and squared distances ``D`` [N, U, K] at ``q``.

    The bounds of :mod:`reprolib.competitors.bounds` take ``gamma = g D^(-alpha_ue_uav / 2)`` and recover
    ``g = gamma D^a`` per link at the anchor. That form is exact on the LoS-limit model with MRC; with
    fading draws, the angles in the array responses and the jammer seen through an MMSE combiner make it an
    approximation, which the acceptance test of each step covers.
    """
    w = geometry.ue_positions(scn, np.arange(1, scn.num_slots + 1))
    snr = offload_snr(scn, np.asarray(q)[1:], w, draws)
    d2 = np.sum((np.asarray(q)[1:, :, None, :] - ue_points(scn)[:, None, :, :]) ** 2, axis=-1)
    return snr, d2


def relay_snr(scn: Scenario, ch: channels.Channels, refl, power) -> np.ndarray:
    """Model SINR at the AP ``gamma_{a,u}[n]`` [N, U] for reflection ``refl`` [N, M] and beam power [N, U]."""
    mscn = model_scenario(scn)
    hbar = ch.effective(refl)
    w = beamforming.transmit_mf(hbar, np.asarray(power, float))
    interf = offloading.interference_power(mscn, ch.h_jr, ch.h_ju, refl, ch.h_ra)
    return offloading.snr_ap(mscn, hbar, w[..., None, :], interf)[..., 0]
