"""The three blocks of the solvers: time shares (exact convex), RIS phases (MM) and trajectory (SCA).

Every block maximises the Dinkelbach function ``F_lam(z) = R(z) - lam E(z)`` of Eq. (43)
(``R`` = processed bits, ``E`` = mission energy) over its own variables with the others fixed, on the
solver's deterministic channel model (:mod:`reprolib.competitors.model`). A block's result is accepted
only if the one scorer (:func:`reprolib.competitors.model.score_model`) confirms that ``F_lam`` did not
decrease and C1-C16 hold (:func:`reprolib.competitors.model.feasible`); otherwise the trajectory block
halves its trust region and the others keep the incumbent. That acceptance test is what makes the
iterations monotone even where a block's model is only an approximation (relay capacity in the
trajectory block, the RIS surrogate).

Blocks
------
``time_shares``
    Given trajectory, RIS and beam power, ``l^o = tau^o r^o`` and the relay capacity ``tau^R r^R`` are
    linear in the shares: C8-C10, C12-C15 are linear constraints (bits forwarded ``l^R`` and computed
    ``l^comp`` as auxiliary variables), the energy is linear plus the convex DVFS cubes, the numerator is
    linear up to the local-computing piece (:func:`~reprolib.competitors.bounds.numerator_minorizer`).
    Solved over the whole horizon at once (C13 couples consecutive slots), with cvxpy.
``ris``
    One reflection per slot shared by all UAVs (C6, C7 exact: unit modulus). ``||hbar_u||^2 =
    ||a_u||^2 |g_u^T v + t_u|^2 + const`` (rank-one ``h_ur``) is a convex quadratic in ``v``; its tangent
    minorises it, and the weighted sum of tangents is maximised on the unit circle in closed form
    (minorise-maximise). Weights: the relay-rate derivatives of the UAVs that relay in the slot (equal
    weights where none relays).
``trajectory``
    SCA in ``(q, V, A)`` with C1-C5 and ``|A| <= a_max`` as exact convex constraints, the rate lower bound
    in the objective (capped at what slot n+1 can process: bits beyond it are removed by the C13
    repair, which scales ``tau^o`` down), the ``1/|V|`` slack in the energy
    (:mod:`reprolib.competitors.bounds`) and a box trust region.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..scenario import Scenario
from ..system import energy, objective
from . import bounds, model

__all__ = ["Problem", "State", "solve", "start", "time_shares", "ris", "ris_minorise", "trajectory", "next_radius",
           "SOLVERS"]

#: cvxpy solvers tried in order: Clarabel, then SCS / ECOS with a warning.
SOLVERS = ("CLARABEL", "SCS", "ECOS")
#: Iteration cap of the SCS fall-back (uncapped, SCS needs many minutes on the paper-scale trajectory
#: problem); a capped run that does not converge counts as a failed (rejected) step.
SCS_MAX_ITERS = 2000
_MBIT = 1e-6  # objective and bit variables in Mbit: keeps the conic problems well scaled


def solve(prob: cp.Problem, solver: str = "CLARABEL") -> bool:
    """Solve ``prob`` with ``solver``; fall back to the other :data:`SOLVERS` (with a warning). True on success."""
    order = [solver] + [s for s in SOLVERS if s != solver]
    for i, name in enumerate(order):
        if name not in cp.installed_solvers():
            continue
        if i:
            warnings.warn(f"cvxpy solver {order[0]} failed on a competitor subproblem; falling back to {name}",
                          RuntimeWarning, stacklevel=2)
        try:
            prob.solve(solver=name, **({"max_iters": SCS_MAX_ITERS} if name == "SCS" else {}))
        except cp.error.SolverError:
            continue
        if prob.status in ("optimal", "optimal_inaccurate"):
            return True
    return False


@dataclass(frozen=True)
class Problem:
    """The static data of one instance: scenario, model constants, UE track."""

    scn: Scenario
    power: float  # relay beam power ||w||^2 [W] of the solver's plans (C11 at P_max; C12 via tau^R)

    @classmethod
    def of(cls, scn: Scenario) -> "Problem":
        return cls(scn=scn, power=scn.uav_power_max)

    @property
    def ue(self) -> np.ndarray:
        return model.ue_points(self.scn)


@dataclass(frozen=True, eq=False)
class State:
    """An iterate: the plan, its model score and ``R``, ``E``."""

    plan: objective.Plan
    result: objective.PlanResult

    @classmethod
    def of(cls, scn: Scenario, plan: objective.Plan) -> "State":
        return cls(plan, model.score_model(scn, plan))

    @property
    def bits(self) -> float:
        """The numerator of Eq. (43) as the scorer counts it (``Scenario.ee_bits``)."""
        return float(self.result.ee * self.result.total_energy)

    @property
    def energy(self) -> float:
        return float(self.result.total_energy)

    @property
    def ee(self) -> float:
        return float(self.result.ee)

    def value(self, lam: float) -> float:
        """``F_lam = R - lam E`` [bit]."""
        return self.bits - lam * self.energy

    def metrics(self) -> dict:
        """The trace columns of this iterate: EE, bits, energy, throughput and data rate (model channels)."""
        t = self.result.summary()
        return {"ee": self.ee, "bits": self.bits, "energy_j": self.energy, "throughput_bps": t["throughput_bps"],
                "data_rate_bps": t["data_rate_bps"], "energy_fly_j": t["energy_fly_j"]}


def _better(scn: Scenario, old: State, new: State, lam: float) -> bool:
    return model.feasible(scn, new.plan, new.result) and new.value(lam) >= old.value(lam) - 1e-9 * abs(old.bits)


def _cube_coef(scn: Scenario, mu: float, cycles: float) -> float:
    """``E = coef * bits^3`` of Eqs. (37), (38) (cubic in the bits; ``dvfs_cycles`` aware)."""
    return float(energy.dvfs_energy(scn, 1.0, mu, cycles))


def _local_terms(scn: Scenario, offloaded_mbit, offloaded_r, lam: float):
    """Numerator piece and local-computing energy of Eq. (43), in Mbit.

    ``even``: the minorizer of ``max(L_k, O_k)`` and the exact DVFS cube of the even split. ``none`` and
    ``causal``: the offloaded bits only (for ``causal`` a lower bound of the numerator that ignores the
    early local bits and their DVFS energy, which is negligible next to flight; the scorer's acceptance
    test sees both).
    """
    L = scn.task_bits * _MBIT
    if scn.local_rule in ("none", "causal"):
        return cp.sum(offloaded_mbit), 0.0
    piece = bounds.numerator_minorizer(np.zeros_like(offloaded_r), offloaded_r, scn.task_bits) * _MBIT
    active = offloaded_r >= scn.task_bits  # UE k's numerator is its offloaded bits, else the constant L_k
    num = cp.sum(cp.multiply(active.astype(float), offloaded_mbit)) + float(np.sum(piece[~active]))
    coef = _cube_coef(scn, scn.mu_ue, scn.cycles_per_bit_ue) * scn.num_slots / _MBIT ** 3 * _MBIT
    e_loc = 0.0
    if lam * coef > 1e-12:  # below that the DVFS cube is numerically nil (its exact value is still scored)
        e_loc = lam * coef * cp.sum(cp.power(cp.pos(L - offloaded_mbit) / scn.num_slots, 3))
    return num, e_loc


# ----------------------------------------------------------------------------- time shares
def time_shares(prob_: Problem, state: State, lam: float, solver: str = "CLARABEL") -> State:
    """Exact time-share block (see the module docstring); returns the accepted state."""
    scn = prob_.scn
    plan = state.plan
    n, u, k = scn.num_slots, scn.num_uavs, scn.num_ues
    dt = scn.slot_duration
    snr_o, _ = model.offload_gains(scn, plan.q)
    r_o = (scn.bandwidth * np.log2(1.0 + snr_o) * _MBIT).reshape(n, u * k)  # Mbit/s
    ch = model.model_channels(scn, plan.q)
    refl = plan.refl if plan.refl is not None else state.result.refl
    power = np.full((n, u), prob_.power)
    r_r = scn.bandwidth * np.log2(1.0 + model.relay_snr(scn, ch, refl, power)) * _MBIT  # [N, U]
    r_r = np.repeat(r_r, k, axis=1)
    to, tr = cp.Variable((n, u * k), nonneg=True), cp.Variable((n, u * k), nonneg=True)
    lc, lr = cp.Variable((n, u * k), nonneg=True), cp.Variable((n, u * k), nonneg=True)
    S = np.kron(np.eye(u), np.ones((k, 1)))  # (U K, U): sum over UEs per UAV
    Kmat = np.kron(np.ones((u, 1)), np.eye(k))  # (U K, K): sum over UAVs per UE
    lo = cp.multiply(to, r_o)
    cons = [to[n - 1] == 0, tr[0] == 0, tr[n - 1] == 0,
            cp.sum(to + tr, axis=1) <= dt,                                                   # C10
            lr <= cp.multiply(tr, r_r),                                                      # l^R capacity
            cp.sum(lr, axis=1) * scn.cycles_per_bit_ap <= scn.cpu_ap * dt * _MBIT,           # C15
            lc @ S * scn.cycles_per_bit_uav <= scn.cpu_uav * dt * _MBIT,                     # C14
            lo[:-1] <= lr[1:] + lc[1:],                                                      # C13
            cp.sum(tr, axis=0) @ S * prob_.power <= scn.uav_power_avg * n * dt]              # C12
    if scn.admission != "none":  # the environment's admission rule (model.admission_caps), on the model rates
        cap = scn.cpu_uav * dt / scn.cycles_per_bit_uav * _MBIT
        if scn.admission == "cap-relay":
            cap = cap + cp.multiply(tr, r_r)[:-1] @ S
        cons.append(lo[:-1] @ S <= cap)
    o_k = cp.sum(lo, axis=0) @ Kmat
    o_r = state.result.l_o.sum(axis=(0, 1))
    num, e_loc = _local_terms(scn, o_k, o_r, lam)
    e_fly = float(np.sum(state.result.energy["fly"])) * _MBIT
    e_tx = scn.ue_power * cp.sum(to) * _MBIT
    if scn.relay_energy:  # Scenario.relay_energy: the relay transmit energy tau^R ||w||^2 is part of E[n]
        e_tx = e_tx + prob_.power * cp.sum(tr) * _MBIT
    coef_u = _cube_coef(scn, scn.mu_uav, scn.cycles_per_bit_uav) / _MBIT ** 3 * _MBIT
    e_comp = lam * coef_u * cp.sum(cp.power(lc, 3)) if lam * coef_u > 1e-12 else 0.0
    obj = cp.Maximize(num - lam * (e_fly + e_tx) - e_comp - e_loc)
    if not solve(cp.Problem(obj, cons), solver):
        return state
    shape = (n, u, k)
    new_plan = plan.replace(tau_o=np.maximum(to.value, 0).reshape(shape), tau_r=np.maximum(tr.value, 0).reshape(shape),
                            power=np.full(shape, prob_.power), refl=refl, phases=None)
    # round-off of the conic solver: restore C10 exactly by scaling the shares of a slot down
    total = new_plan.tau_o.sum(axis=(1, 2)) + new_plan.tau_r.sum(axis=(1, 2))
    fix = np.where(total > dt, dt / np.where(total > 0, total, 1.0), 1.0)[:, None, None]
    new_plan = new_plan.replace(tau_o=new_plan.tau_o * fix, tau_r=new_plan.tau_r * fix)
    new = State.of(scn, _shrink_to_causal(scn, new_plan))
    return new if _better(scn, state, new, lam) else state


def _shrink_to_causal(scn: Scenario, plan: objective.Plan, rounds: int = 3) -> objective.Plan:
    """Scale ``tau^o`` down where the solver's round-off left bits that cannot be processed (C13)."""
    for _ in range(rounds):
        res = model.score_model(scn, plan)
        held = np.concatenate([np.zeros_like(res.l_o[:1]), res.l_o[:-1]])
        drop = res.dropped[:-1]
        if not np.any(drop > 0.5 * model.TOLERANCES["C13"]):
            return plan
        with np.errstate(divide="ignore", invalid="ignore"):
            ok = np.where(held[1:] > 0, 1.0 - 1.0001 * drop / np.where(res.l_o[:-1] > 0, res.l_o[:-1], 1.0), 1.0)
        tau_o = plan.tau_o.copy()
        tau_o[:-1] *= np.clip(ok, 0.0, 1.0)
        plan = plan.replace(tau_o=tau_o)
    return plan


# ----------------------------------------------------------------------------- RIS
def ris(prob_: Problem, state: State, lam: float, iters: int = 20) -> State:
    """RIS block by minorise-maximise (module docstring); C6/C7 hold exactly (unit modulus)."""
    scn = prob_.scn
    plan = state.plan
    ch = model.model_channels(scn, plan.q)
    v = plan.refl if plan.refl is not None else state.result.refl
    snr = state.result.snr_ap[..., 0]
    tau_r = plan.tau_r.sum(axis=-1)
    w = tau_r / (1.0 + snr)  # d/d gain of sum tau^R log2(1 + gain * const), up to a per-slot constant
    w = np.where(w.sum(axis=1, keepdims=True) > 0, w, 1.0)
    v = ris_minorise(ch, v, w, iters)
    new = State.of(scn, plan.replace(refl=v, phases=None))
    return new if _better(scn, state, new, lam) else state


def ris_minorise(ch, v, w, iters: int) -> np.ndarray:
    """Minorise-maximise ascent of ``sum_u w_u ||hbar_u||^2`` over unit-modulus reflections ``v`` [..., M].

    ``ch``: model channels with batch dims ``[...]`` (slots, or copies of the env); ``w`` [..., U] >= 0
    the UAVs' weights. Each step maximises the weighted tangent of the convex quadratic on the unit
    circle in closed form (module docstring), so the weighted sum never decreases.
    """
    ur = ch.ur
    g = ur.amplitude[..., None] * np.asarray(ch.h_ra)[..., None, :] * ur.ris  # [..., U, M]
    a2 = np.sum(np.abs(ur.uav) ** 2, axis=-1)  # [..., U]
    t = np.sum(np.conj(ur.uav) * ch.h_ua, axis=-1) / a2  # direct part along a_u
    w = np.asarray(w, float) * a2
    v = np.exp(1j * np.angle(v))
    for _ in range(iters):
        s = np.sum(g * v[..., None, :], axis=-1) + t  # [..., U]
        c = np.sum(w[..., None] * np.conj(s)[..., None] * g, axis=-2)  # [..., M]
        v = np.exp(-1j * np.angle(c))
    return v


# ----------------------------------------------------------------------------- trajectory
def trajectory(prob_: Problem, state: State, lam: float, radius: float, solver: str = "CLARABEL",
               halvings: int = 4) -> tuple[State, float]:
    """One SCA step of the trajectory block with a box trust region of ``radius`` metres.

    Returns the accepted state and the radius that was accepted (0 if every halving was rejected).
    """
    for _ in range(halvings + 1):
        cand = _trajectory_step(prob_, state, lam, radius, solver)
        if cand is not None and _better(prob_.scn, state, cand, lam):
            return cand, radius
        radius /= 2.0
    return state, 0.0


def next_radius(cfg, radius: float, used: float) -> float:
    """Trust radius of the next trajectory step: twice the accepted one (at most ``cfg.trust_radius``), or,
    after a rejected step, the last tried one (never below ``cfg.trust_radius / 4**cfg.halvings``)."""
    nxt = min(2.0 * used, cfg.trust_radius) if used else radius / 2 ** cfg.halvings
    return max(nxt, cfg.trust_radius / 4 ** cfg.halvings)


def _trajectory_step(prob_: Problem, state: State, lam: float, radius: float, solver: str):
    scn = prob_.scn
    plan = state.plan
    n, u, k = scn.num_slots, scn.num_uavs, scn.num_ues
    dt = scn.slot_duration
    a_exp = scn.alpha_ue_uav / 2.0
    q_r, v_r = plan.q, plan.v
    snr_r, d2_r = model.offload_gains(scn, q_r)
    gain = snr_r * d2_r ** a_exp  # [N, U, K]
    ue = prob_.ue  # [N, K, 3]
    B = scn.bandwidth * _MBIT
    tau = plan.tau_o  # [N, U, K]
    slope = bounds.rate_slope(d2_r, gain, a_exp)  # [N, U, K] (< 0)
    f_r = bounds.rate(d2_r, gain, a_exp)

    flat = lambda x: np.asarray(x).reshape(-1, 3)  # noqa: E731
    # scaled variables (O(1) entries): q = q_r + radius x_q, v = v_max x_v, a = a_max x_a, and the rate bound
    # expanded around the anchor; in metres (and with 1e30 caps) Clarabel stalled on the paper-scale problem
    # ("insufficient progress" at a 2e-3 gap) and the step fell back to SCS
    xq, xv, xa = cp.Variable(((n + 1) * u, 3)), cp.Variable(((n + 1) * u, 3)), cp.Variable((n * u, 3))
    q = flat(q_r) + radius * xq
    v = scn.v_max * xv
    a = scn.a_max * xa
    q0 = np.broadcast_to(np.asarray(scn.uav_start, float), (u, 3))
    qf = np.broadcast_to(np.asarray(scn.uav_end, float), (u, 3))
    lo = np.array([scn.area_x[0], scn.area_y[0], scn.z_min])
    hi = np.array([scn.area_x[1], scn.area_y[1], scn.z_max])
    remaining = np.repeat((n - np.arange(n + 1)) * scn.v_max * dt, u)
    cons = [q[:u] == q0, q[n * u:] == qf, v[:u] == flat(v_r[0]),
            q[u:] == q[:-u] + v[:-u] * dt + 0.5 * a * dt ** 2,                       # C1
            v[u:] == v[:-u] + a * dt,                                                # C3
            cp.norm(v, 2, axis=1) <= scn.v_max,                                      # C5
            cp.norm(a, 2, axis=1) <= scn.a_max,                                      # |A| <= a_max
            cp.norm(q[2 * u:] - q[u:-u], 2, axis=1) <= scn.v_max * dt,               # C4a
            cp.norm(q - np.tile(qf, (n + 1, 1)), 2, axis=1) <= remaining,            # C4b
            q >= lo, q <= hi,                                                        # C2b
            cp.abs(xq) <= 1.0]                                                       # trust region
    if scn.uav_terminal_velocity == "zero":
        cons.append(v[n * u:] == 0)
    e_fly = dt * cp.sum(_propulsion_upper(scn, v[u:], flat(v_r[1:]), cons)) * _MBIT
    # offloaded bits, lower bound: sum tau B [f_r + f'_r (|q - p|^2 - D_r)]
    # slots 1..N, row n*U + u: q = q_r + radius x, expanded so that the cones see O(1) entries
    xs, qs_r = xq[u:], flat(q_r[1:])
    c = (tau * B * slope).reshape(n * u, k)  # <= 0
    pts = np.broadcast_to(ue[:, None, :, :], (n, u, k, 3)).reshape(n * u, k, 3)
    const_rows = np.sum(tau * B * (f_r - slope * d2_r), axis=-1).reshape(n * u)
    d = qs_r[:, None, :] - pts                                   # [rows, K, 3] anchor minus UE
    # sum_k c_k |d_k + radius x|^2 = sum_k c_k |d_k|^2 + 2 radius (sum_k c_k d_k)^T x + radius^2 (sum_k c_k) |x|^2
    bits_lb_rows = (const_rows + np.einsum("rk,rk->r", c, np.sum(d ** 2, -1))
                    + 2 * radius * cp.sum(cp.multiply(np.einsum("rk,rkj->rj", c, d), xs), axis=1)
                    + radius ** 2 * cp.multiply(c.sum(axis=1), cp.sum(cp.square(xs), axis=1)))
    # bits beyond what slot n+1 can process are cut by the C13 repair: count min(lower bound, capacity)
    cap = _capacity_rows(scn, state.result)
    fin = np.flatnonzero(np.isfinite(cap))  # rows without a next slot (slot N) are not capped: no 1e30 constants
    inf = np.flatnonzero(~np.isfinite(cap))
    total_lb = cp.sum(cp.minimum(bits_lb_rows[fin], cap[fin])) + (cp.sum(bits_lb_rows[inf]) if len(inf) else 0.0)
    # per-UE offloaded bits are needed only for the local-computing piece
    o_r = state.result.l_o.sum(axis=(0, 1))
    if scn.local_rule in ("none", "causal") or np.all(o_r >= scn.task_bits):
        num, e_loc = total_lb, 0.0
    else:  # UEs below L_k contribute a constant; their bits enter through the piece of _local_terms
        per_ue = _per_ue_bits(tau, B, f_r, slope, d2_r, qs_r, xs, radius, pts, n, u, k)
        num, e_loc = _local_terms(scn, per_ue, o_r, lam)
    e_tx = scn.ue_power * float(tau.sum()) * _MBIT
    obj = cp.Maximize(num - lam * (e_fly + e_tx) - e_loc)
    if not solve(cp.Problem(obj, cons), solver):
        return None
    qn = np.asarray(q.value).reshape(n + 1, u, 3)
    vn = np.asarray(v.value).reshape(n + 1, u, 3)
    an = np.asarray(a.value).reshape(n, u, 3)
    qn, vn, an = _exact_kinematics(scn, qn, vn, an)
    if qn is None:
        return None
    # the relay capacity of slot n+1 was held at the anchor's: repair C13 where it moved (tau^o scaled down)
    return State.of(scn, _shrink_to_causal(scn, plan.replace(q=qn, v=vn, a=an)))


def _propulsion_upper(scn: Scenario, v, v_r, cons: list):
    """Convex upper bound of the propulsion power ``P(|V|)`` of Eq. (39) per row, tight at ``v_r``.

    ``theta_2 / |V|`` (paper-linear, Zeng fixed-wing): slack ``s <= v_r^T V / |v_r|``
    (:func:`~reprolib.competitors.bounds.inv_speed_upper_bound`). Rotary wing (Zeng, Xu & Zhang 2019):
    the induced term ``P_i y`` with ``y >= (sqrt(1 + v^4/(4 v0^4)) - v^2/(2 v0^2))^(1/2)``, equivalent to
    ``1/y^2 <= y^2 + |V|^2 / v0^2``, whose right side is replaced by its tangent at ``(y_r, v_r)`` (a
    restriction); blade and parasite terms are convex as they stand.
    """
    speed = cp.norm(v, 2, axis=1)
    if scn.propulsion in ("paper-linear", "zeng-fixed-wing"):
        s = cp.Variable(v.shape[0])
        vr_norm = np.maximum(np.linalg.norm(v_r, axis=1), 1e-9)
        cons += [s <= cp.sum(cp.multiply(v_r / vr_norm[:, None], v), axis=1), s >= scn.speed_floor]
        lin = scn.theta1 * speed if scn.propulsion == "paper-linear" else 1e-4 * scn.theta1 * cp.power(speed, 3)
        return lin + scn.theta2 * cp.inv_pos(s)
    v0 = scn.rotor_v0
    sp_r = np.linalg.norm(v_r, axis=1)
    r = sp_r ** 2 / (2.0 * v0 ** 2)
    y_r = np.sqrt(1.0 / (np.sqrt(1.0 + r ** 2) + r))
    y = cp.Variable(v.shape[0], nonneg=True)
    tangent = y_r ** 2 + 2 * cp.multiply(y_r, y - y_r) + (sp_r ** 2 + 2 * cp.sum(cp.multiply(v_r, v - v_r), axis=1)) / v0 ** 2
    cons += [cp.power(y, -2) <= tangent]
    blade = scn.rotor_p0 * (1.0 + 3.0 * cp.square(speed) / scn.rotor_tip_speed ** 2)
    parasite = 0.5 * scn.rotor_d0 * scn.air_density * scn.rotor_solidity * scn.rotor_disc_area * cp.power(speed, 3)
    return blade + scn.rotor_pi * y + parasite


def _sq_dist(q_r, p, radius: float, x):
    """``|q_r + radius x - p|^2`` per row, expanded (``|d|^2 + 2 radius d^T x + radius^2 |x|^2``, ``d = q_r - p``)."""
    d = q_r - p
    return np.sum(d ** 2, axis=1) + 2 * radius * cp.sum(cp.multiply(d, x), axis=1) + radius ** 2 * cp.sum(cp.square(x), axis=1)


def _per_ue_bits(tau, B, f_r, slope, d2_r, qs_r, xs, radius, pts, n, u, k):
    """Lower bound of each UE's offloaded bits ``O_k`` (a length-K cvxpy expression)."""
    out = []
    for j in range(k):
        c = (tau[..., j] * B * slope[..., j]).reshape(n * u)
        d2 = _sq_dist(qs_r, pts[:, j, :], radius, xs)
        out.append(cp.sum(cp.multiply(c, d2)) + float(np.sum(tau[..., j] * B * (f_r[..., j] - slope[..., j] * d2_r[..., j]))))
    return cp.hstack(out)


def _capacity_rows(scn: Scenario, res: objective.PlanResult) -> np.ndarray:
    """Bits UAV u can have offloaded in slot n [Mbit] per row ``n U + u`` (slots 1..N): what slot n+1 can
    process, on-board CPU (C14) plus the anchor's forwarded bits (held fixed; the repair and the acceptance
    test see the real relay), and at most what the environment admits in slot n
    (:func:`~reprolib.competitors.model.admission_caps`, at the anchor's relay capacity); ``inf`` in slot N,
    which has no next slot."""
    n, u = scn.num_slots, scn.num_uavs
    cap = np.full((n, u), np.inf)
    cap[:-1] = scn.cpu_uav * scn.slot_duration / scn.cycles_per_bit_uav + res.l_r[1:].sum(axis=-1)
    env = model.admission_caps(scn, res.l_r_capacity)
    if env is not None:
        cap[:-1] = np.minimum(cap[:-1], env[:-1, :, 0])
    return cap.reshape(n * u) * _MBIT


def _exact_kinematics(scn: Scenario, q, v, a):
    """Re-integrate C1/C3 from the solver's accelerations (exact in floating point), clip |A| round-off.

    The end point then misses ``q_F`` by the solver's tolerance; the last acceleration is corrected to hit
    it exactly when that stays within the bounds (otherwise the candidate is rejected by the caller).
    """
    from ..system import kinematics

    dt = scn.slot_duration
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    a = np.where(norm > scn.a_max, a * scn.a_max / np.maximum(norm, 1e-300), a)
    q_int, v_int = kinematics.rollout(q[0], v[0], a, dt)
    miss = np.asarray(scn.uav_end) - q_int[-1]
    a = a.copy()
    a[-1] = a[-1] + 2.0 * miss / dt ** 2  # q[N] = q[N-1] + V[N-1] dt + A dt^2 / 2
    q_int, v_int = kinematics.rollout(q[0], v[0], a, dt)
    return q_int, v_int, a


def start(prob_: Problem) -> State:
    """The solvers' starting point: :func:`reprolib.system.objective.reference_plan` (straight line, equal
    shares, reference power) with its RIS reflection fixed to the unit-modulus projection of the aligned
    aggregate on the model channels (C7 exact) and, where the equal shares deliver more bits than the UAV
    can process in the next slot (C13), ``tau^o`` scaled down until they fit."""
    scn = prob_.scn
    plan = objective.reference_plan(scn)
    refl = model.score_model(scn, plan).refl
    plan = plan.replace(refl=np.exp(1j * np.angle(refl)))
    return State.of(scn, _shrink_to_causal(scn, plan, rounds=20))
