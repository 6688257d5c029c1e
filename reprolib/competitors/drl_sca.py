"""Yang et al. (``drl-sca``): a centralised DRL agent flies the UAVs, a per-slot solver sets the resources.

reprolib's re-implementation of the method family (not the authors' code; erratum ``sota-yang-drl-sca``):

* **outer, DRL**: one centralised TD3 agent (:mod:`reprolib.competitors.td3` with ``A = 1``) reads the
  environment's global state and outputs the joint acceleration of all UAVs (``3 U`` entries in
  [-1, 1], scaled by ``a_max``); its twin critics read the global state and that action; it learns from
  the team reward ``sum_u r_u`` (Eq. (49)). Model-free: it never sees the channel model.
* **inner, per slot** (:class:`SlotSolver`): given the acceleration, the solver predicts the slot's
  positions (the env's own kinematic projection, deterministic), takes the channel model of
  :mod:`reprolib.competitors.model` there (relay links at the LoS limit, offloading rates averaged over
  the model's fixed fading draws), and sets

  - the RIS phases by minorise-maximise of ``sum_u ||hbar_u||^2`` from the last applied reflection
    (:func:`reprolib.competitors.blocks.ris_minorise`, unit modulus: C6, C7), proposed identically by
    every UAV (so the env's aggregation returns them);
  - the time shares by one linear program per slot (cvxpy, Clarabel by default): maximise the bits
    offloaded in the slot plus the backlog served in it, minus ``lam`` times the slot's transmit energy,
    subject to the env's C9, C10 budget, relay capacity, C13 backlog, C14, C15 and admission
    constraints on the model rates, with the beam at ``P_max`` (the relay time is capped at
    ``P_ave delta_t / P_max`` so that the env's average-power rule applies ``P_max``; C11, C12).

  The time shares are handed to the env as demands ``d = tau / T`` (``sum d <= 1``, so the env's C10
  reconciliation returns ``tau`` unchanged); the env then scores the slot on its own stochastic channels.
"""
from __future__ import annotations

import numpy as np
import torch

from ..system import channels, geometry, kinematics
from ..env.layout import encode_action
from ..validation import ConfigError
from . import blocks, model
from .matd3 import OffPolicyConfig

__all__ = ["SlotSolver", "CentralisedAdapter", "train", "MBIT"]

MBIT = 1e-6  # the LP's bit unit: Mbit (keeps the conic problem well scaled)


class SlotSolver:
    """The per-slot resource LP of ``B`` env copies (module docstring), compiled once (cvxpy parameters).

    Parameters
    ----------
    core : reprolib.env.core.UavMecCore
        The env whose options (time sharing, budget, admission, power rule) the LP follows.
    lam : float
        Price of energy [bit/J] (the EE of the reference plan on the model, :func:`reference_lambda`).
    solver : str
        cvxpy solver tried first (fall-backs with a warning, :func:`reprolib.competitors.blocks.solve`).
    ris_iters : int
        Minorise-maximise iterations of the RIS phases per slot.
    """

    def __init__(self, core, lam: float, solver: str = "CLARABEL", ris_iters: int = 5):
        import cvxpy as cp

        scn, opt = core.scn, core.options
        self.scn, self.core, self.solver, self.ris_iters = scn, core, solver, ris_iters
        self.mscn = model.model_scenario(scn)
        b, u, k = core.batch, scn.num_uavs, scn.num_ues
        rows = b * u
        dt = scn.slot_duration
        self.T = dt / u if opt.time_sharing == "share" else dt
        self.halves = opt.time_budget == "halves"
        if opt.power_rule not in ("average", "peak"):
            raise ConfigError(f"power_rule = {opt.power_rule!r} is invalid for drl-sca: must be average or peak")
        self.power = scn.uav_power_max
        self.relay_time = min(self.T, scn.uav_power_avg * dt / scn.uav_power_max) if opt.power_rule == "average" \
            else self.T
        # r_r_next: the relay rate where the next slot may relay (0 before slot N: C9), for cap-relay admission
        self.p = {name: cp.Parameter((rows, k), nonneg=True) for name in ("r_o", "r_r", "r_r_next", "queue")}
        self.p.update(allow_o=cp.Parameter(nonneg=True), allow_r=cp.Parameter(nonneg=True))
        p = self.p
        to, tr = cp.Variable((rows, k), nonneg=True), cp.Variable((rows, k), nonneg=True)
        lr, lc = cp.Variable((rows, k), nonneg=True), cp.Variable((rows, k), nonneg=True)
        lo = cp.multiply(p["r_o"], to)
        per_copy = np.kron(np.eye(b), np.ones((1, u)))  # (B, B U): sum over a copy's UAVs
        cap_uav = scn.cpu_uav * dt / scn.cycles_per_bit_uav * MBIT
        cap_ap = scn.cpu_ap * dt / scn.cycles_per_bit_ap * MBIT
        busy_o, busy_r = cp.sum(to, axis=1), cp.sum(tr, axis=1)
        if opt.time_sharing == "share":
            budget = [busy_o + busy_r <= self.T] if not self.halves else [busy_o <= self.T / 2, busy_r <= self.T / 2]
        else:
            budget = [per_copy @ (busy_o + busy_r) <= self.T] if not self.halves else \
                [per_copy @ busy_o <= self.T / 2, per_copy @ busy_r <= self.T / 2]
        relay_cap = cp.multiply(p["r_r"], tr)
        cons = budget + [
            to <= p["allow_o"] * self.T, tr <= p["allow_r"] * self.T,                       # C9
            busy_r <= self.relay_time,                                                    # beam at P_max (C11, C12)
            lr <= relay_cap, lr + lc <= p["queue"],                                       # relay capacity, C13
            cp.sum(lc, axis=1) <= cap_uav,                                                # C14
            per_copy @ cp.sum(lr, axis=1) <= cap_ap]                                      # C15
        admission = core.admission
        if admission != "none":  # the env's admission rule, on the model rates
            cap = cap_uav + (cp.sum(cp.multiply(p["r_r_next"], tr), axis=1) if admission == "cap-relay" else 0.0)
            cons.append(cp.sum(lo, axis=1) <= cap)
        energy = scn.ue_power * cp.sum(to) + (self.power * cp.sum(tr) if scn.relay_energy else 0.0)
        self.problem = cp.Problem(cp.Maximize(cp.sum(lo) + cp.sum(lr + lc) - lam * MBIT * energy), cons)
        self.vars = (to, tr)

    def plan(self, core, accel: np.ndarray):
        """Proposals of every UAV for the next slot given the accelerations ``accel`` [B, U, 3] (m/s^2).

        Returns the env action ``[B, U, act_dim]`` (acceleration, demands, phases).
        """
        scn = self.scn
        n = core.t + 1
        a = kinematics.project_acceleration(scn, core.q, core.v, accel, core.t)
        q1, _ = kinematics.step(core.q, core.v, a, scn.slot_duration)
        w = np.broadcast_to(geometry.ue_positions(scn, n), (core.batch, scn.num_ues, 2))
        ch = channels.sample_channels(self.mscn, q1, w, np.random.default_rng(0))
        refl = blocks.ris_minorise(ch, core.refl, np.ones(q1.shape[:-1]), self.ris_iters)   # [B, M]
        gamma = model.offload_snr(scn, q1, w)                                               # [B, U, K]
        snr_r = model.relay_snr(scn, ch, refl, np.full(q1.shape[:-1], self.power))          # [B, U]
        bw = scn.bandwidth * MBIT
        u, k = scn.num_uavs, scn.num_ues
        self.p["r_o"].value = (bw * np.log2(1.0 + gamma)).reshape(-1, k)
        self.p["r_r"].value = np.repeat((bw * np.log2(1.0 + snr_r)).reshape(-1, 1), k, axis=1)
        self.p["r_r_next"].value = self.p["r_r"].value * float(n + 1 < core.horizon)
        self.p["queue"].value = np.asarray(core.queue, float).reshape(-1, k) * MBIT
        self.p["allow_o"].value = float(n < core.horizon)
        self.p["allow_r"].value = float(1 < n < core.horizon)
        if blocks.solve(self.problem, self.solver):
            to, tr = (np.clip(np.asarray(v.value).reshape(core.batch, u, k), 0.0, None) for v in self.vars)
            # interior-point residue where C9 forbids a phase: exactly zero
            to, tr = to * self.p["allow_o"].value, tr * self.p["allow_r"].value
        else:  # no solution: nothing is scheduled in the slot (the scorer still serves nothing)
            to = tr = np.zeros((core.batch, u, k))
        span = self.T / 2 if self.halves else self.T
        theta = np.broadcast_to(np.angle(refl)[:, None, :], (core.batch, u, scn.num_ris))
        return encode_action(core.act_layout, scn, accel, np.clip(to / span, 0, 1), np.clip(tr / span, 0, 1), theta)


def reference_lambda(scn) -> float:
    """The energy price of the LP: the EE [bit/J] of the solvers' starting plan on the model."""
    return float(blocks.start(blocks.Problem.of(scn)).ee)


class CentralisedAdapter:
    """DRL-SCA on a UAV core: one agent, global state in, joint acceleration out, team reward."""

    agents = 1

    def __init__(self, core, scn, cfg=None):
        if scn is None:
            raise ConfigError("env_fn is invalid for drl-sca: its inner solver needs the paper's UAV env (env_fn=None)")
        self.U = core.num_agents
        self.x_dim = self.z_dim = int(core.state_dim)
        self.act_dim = 3 * self.U
        self.a_max = scn.a_max
        cfg = cfg or OffPolicyConfig(name="drl-sca")
        self.solver = SlotSolver(core, reference_lambda(scn), cfg.slot_solver, cfg.slot_ris_iters)

    def actor_input(self, obs, state) -> torch.Tensor:
        return torch.from_numpy(np.asarray(state, np.float32)).unsqueeze(0)

    def rewards(self, r) -> np.ndarray:
        return np.asarray(r, np.float32).sum(axis=1, keepdims=True)

    def env_action(self, core, a: torch.Tensor) -> np.ndarray:
        accel = self.a_max * a[0].numpy().astype(float).reshape(core.batch, self.U, 3)
        return self.solver.plan(core, accel).astype(np.float32)

    def agent_of(self, u: int) -> int:
        return 0


def train(method_id: str = "drl-sca", env_fn=None, *, profile: str = "smoke", seed: int = 0, out=None, scenario=None,
          episodes: int | None = None, method_overrides: dict | None = None, profile_overrides: dict | None = None,
          progress: bool = False):
    """Train Yang's DRL-SCA (registry runner; the learners' arguments and records, see
    :mod:`reprolib.competitors.offpolicy`). ``method_overrides``: :class:`~reprolib.competitors.td3.TD3Config` fields."""
    from .offpolicy import train_offpolicy

    if env_fn is not None:
        raise ConfigError("env_fn is invalid for drl-sca: its inner solver needs the paper's UAV env (env_fn=None)")
    cfg = OffPolicyConfig.for_profile(method_id, profile, method_overrides)
    return train_offpolicy(method_id, lambda core, scn: CentralisedAdapter(core, scn, cfg), cfg, env_fn=None, profile=profile, seed=seed, out=out,
                           scenario=scenario, episodes=episodes, method_overrides=method_overrides,
                           profile_overrides=profile_overrides, progress=progress)
