"""Discrete-time reachability for the UAV guard of :func:`reprolib.system.kinematics.project_acceleration`.

One axis is a double integrator with a box: position ``x``, velocity ``v``, ``|a| <= acc``, ``|v| <= vel``,
``x`` in ``[lo, hi]``, to reach ``(x_F, 0)`` (or ``x_F`` with any velocity) after ``m`` slots of length
``dt`` under C1/C3. :func:`axis_feasible` decides this exactly with closed forms (:func:`max_displacement`,
:func:`braking_displacement`) and :func:`axis_backup` returns the first action of a witness plan. Three
axes share the Euclidean bounds through a budget split ``s`` with ``sum s_i^2 <= 1``; together with
brake-then-split plans this defines the recoverable set used by the guard (derivation:
``notebooks/01_scenario_geometry.ipynb``; module docstring of :mod:`reprolib.system.kinematics`).

Internally the guard works axis-major: per-axis arrays are ``[3, P]`` (``P`` UAV states), per-state arrays
``[P]``.
"""
from __future__ import annotations

import math

import numpy as np

from ..scenario import Scenario

__all__ = ["axis_backup", "axis_feasible", "braking_displacement", "guard", "max_displacement", "recoverable"]

_GRID_BITS = 12                      # split budgets live on the grid j / 2**12
_GRID = float(2 ** _GRID_BITS)
_TOL_REL = 1e-13                     # tolerance growth per slot, relative to the scene size
_LAMBDA_ITERS = 5                    # bisection steps of the per-axis clip (1/32 resolution)
_EXACT_SLOTS = 10                    # the per-axis clip also tries the exact test this close to the end
_TABLE_STATES = 32                   # the per-axis clip tests all its bisection points at once up to this many states


def _advance(q, v, a, dt):
    """C1 and C3 for one slot (same as :func:`reprolib.system.kinematics.step`, kept here to avoid a cycle)."""
    return q + v * dt + 0.5 * dt * dt * a, v + a * dt


def _paired(f, first: tuple, second: tuple, *shared):
    """``(f(*first, *shared), f(*second, *shared))`` from one call of ``f`` on the two argument sets side by side.

    ``f`` must be elementwise in its array arguments (no reduction, no transcendental function whose
    vector and scalar loops could round differently: only arithmetic, sqrt, floor/ceil, min/max, where), so
    every output element sees the same operations on the same values and the bits equal two calls'; one
    call halves the per-operation overhead, which dominates on the guard's small arrays. Array arguments
    are broadcast to one shape and joined along the last axis; ``shared`` (scalars) pass through.
    """
    shape = np.broadcast_shapes(*(np.shape(x) for x in first + second))
    if not shape:
        return f(*first, *shared), f(*second, *shared)
    k = shape[-1]
    out = f(*(_join(a, b, shape) for a, b in zip(first, second)), *shared)
    return out[..., :k], out[..., k:]


def _join(a, b, shape):
    """``a`` and ``b`` (broadcastable to ``shape``) side by side along the last axis, broadcasting only where
    needed (np.broadcast_to costs more than the guard's arithmetic): the same scalar stays a scalar, and
    two arrays of one shape ending in the state axis join as they are (numpy broadcasts the result the same)."""
    if a is b and np.ndim(a) == 0:
        return a
    sa = np.shape(a)
    if sa == np.shape(b) and sa[-1:] == shape[-1:]:
        return np.concatenate((a, b), axis=-1)
    return np.concatenate((np.broadcast_to(a, shape), np.broadcast_to(b, shape)), axis=-1)


# ============================================================================ 1-D closed forms
# Per axis: position x, velocity v, per-slot velocity change alpha = acc * dt, speed bound vel, m slots
# left. Displacements are trapezoid sums dt * (v_0/2 + v_1 + ... + v_{m-1} + v_m/2) of velocity profiles.

def _ratio(x, alpha):
    """``x / alpha`` for ``alpha >= 0``; ``alpha = 0`` gives +-huge (or 0 for ``x = 0``), like the limit."""
    return x / np.maximum(alpha, 1e-300)


def _count(x, alpha, upper):
    """Number of integers i >= 0 with i * alpha < x, capped to [0, upper] (alpha may be 0)."""
    return np.clip(np.ceil(_ratio(x, alpha)), 0.0, upper)


def _sum_rise(v, alpha, vel, count):
    """``sum_{i=0}^{count-1} min(vel, v + i alpha)``."""
    c = _count(vel - v, alpha, count)
    return c * v + 0.5 * alpha * c * (c - 1.0) + (count - c) * vel


def _sum_fall(alpha, vel, count):
    """``sum_{j=0}^{count-1} min(vel, j alpha)``."""
    c = _count(vel, alpha, count)
    return 0.5 * alpha * c * (c - 1.0) + (count - c) * vel


def max_displacement(v, m, alpha, vel, dt, zero):
    """Largest 1-D displacement in ``m`` slots under C1/C3 from velocity ``v`` (Eqs. (1), (3)).

    The displacement of a plan is ``dt (v_0/2 + v_1 + ... + v_{m-1} + v_m/2)``. Each ``v_i`` is bounded by
    ``v + i alpha`` (acceleration), ``(m - i) alpha`` (still able to stop at slot ``m``; only if ``zero``)
    and ``vel``; the pointwise minimum of the bounds has increments within ``alpha``, so it is itself a
    plan, and its sum (arithmetic series) is the maximum.

    Parameters
    ----------
    v : array_like
        Initial velocity [m/s], ``|v| <= vel`` (and ``<= m alpha`` if ``zero``).
    m : array_like
        Slots left (non-negative integer values, as floats).
    alpha : array_like
        Largest velocity change per slot ``acc * dt`` [m/s].
    vel : array_like
        Speed bound [m/s].
    dt : float
        Slot length [s].
    zero : bool
        True: end at rest after ``m`` slots; False: any final velocity.

    Returns
    -------
    numpy.ndarray
        Displacement [m], broadcast shape of the inputs; 0 for ``m = 0``.
    """
    if zero:
        p = np.clip(np.floor(0.5 * (m - _ratio(v, alpha))), -1.0, m)          # last i on the rising side
        total = _sum_rise(v, alpha, vel, p + 1.0) + _sum_fall(alpha, vel, m - p)
        ends = np.minimum(np.minimum(vel, v), m * alpha) + np.minimum(np.minimum(vel, v + m * alpha), 0.0)
    else:
        total = _sum_rise(v, alpha, vel, m + 1.0)
        ends = np.minimum(vel, v) + np.minimum(vel, v + m * alpha)
    return np.where(m > 0, dt * (total - 0.5 * ends), 0.0)


def braking_displacement(v, m, alpha, dt):
    """Displacement of full braking, velocities ``max(0, v - i alpha)`` for ``i = 0..m`` (C1/C3).

    Parameters
    ----------
    v : array_like
        Speed ``>= 0`` [m/s].
    m : array_like
        Slots available (braking may be cut short).
    alpha : array_like
        Velocity change per slot [m/s].
    dt : float
        Slot length [s].

    Returns
    -------
    numpy.ndarray
        Distance travelled [m].
    """
    c = _count(v, alpha, m + 1.0)
    total = c * v - 0.5 * alpha * c * (c - 1.0)
    ends = v + np.maximum(0.0, v - m * alpha)
    return np.where(m > 0, dt * (total - 0.5 * ends), 0.0)


def axis_feasible(delta, v, m, room_up, room_down, acc, vel, dt, zero, tol_x, tol_v):
    """Exact test: can one axis reach its target after ``m`` slots without leaving its box (C1-C3, C2b, C5)?

    Necessary and sufficient (proof in ``notebooks/01_scenario_geometry.ipynb``): the speed is within
    ``vel``; with ``zero`` it can still stop in time (``|v| <= m acc dt``); ``delta`` lies between the
    smallest and the largest displacement (:func:`max_displacement`); full braking stays inside the box
    (:func:`braking_displacement`). Sufficiency mixes the braking profile with the extreme profile on the
    target's side; the mixture that lands on the target never leaves the box.

    Parameters
    ----------
    delta : array_like
        ``target - x`` [m].
    v : array_like
        Velocity [m/s].
    m : array_like
        Slots left.
    room_up, room_down : array_like
        ``hi - x`` and ``x - lo`` [m].
    acc, vel : array_like
        Acceleration [m/s^2] and speed [m/s] bounds of the axis.
    dt : float
        Slot length [s].
    zero : bool
        True: arrive at rest; False: any final velocity.
    tol_x, tol_v : array_like
        Tolerances on positions [m] and velocities [m/s].

    Returns
    -------
    numpy.ndarray of bool
    """
    alpha = acc * dt
    speed = np.abs(v)
    ok = (speed <= vel + tol_v) & (room_up >= -tol_x) & (room_down >= -tol_x)
    if zero:
        ok &= speed <= m * alpha + tol_v
    d_up, d_dn = _paired(max_displacement, (v, m, alpha, vel), (-v, m, alpha, vel), dt, zero)
    ok &= delta <= d_up + tol_x
    ok &= delta >= -d_dn - tol_x
    stop = braking_displacement(speed, m, alpha, dt)
    ok &= stop <= np.where(v >= 0.0, room_up, room_down) + tol_x
    return ok


def axis_backup(delta, v, m, acc, vel, dt, zero):
    """Backup action of one axis: the first acceleration of the witness plan of :func:`axis_feasible`.

    The plan blends full braking with the extreme profile on the target's side so that its displacement
    equals ``delta``; its tail is again such a plan, so applying the backup keeps the axis feasible with
    the same bounds (the invariance the guard relies on). For infeasible inputs the blend weight is
    clipped: maximal effort toward the target.

    Parameters
    ----------
    delta, v, m, acc, vel, dt, zero
        As in :func:`axis_feasible` (``m >= 1``).

    Returns
    -------
    numpy.ndarray
        Acceleration [m/s^2] within ``[-acc, acc]``.
    """
    alpha = acc * dt
    s = np.where(v >= 0.0, 1.0, -1.0)
    speed = np.abs(v)
    a1 = s * np.maximum(0.0, speed - alpha)                     # braking profile, 2nd velocity
    d_a = s * braking_displacement(speed, m, alpha, dt)
    up = delta >= d_a
    tail = (m - 1.0) * alpha
    if zero:
        b_up = np.minimum(np.minimum(vel, v + alpha), tail)
        b_dn = np.maximum(np.maximum(-vel, v - alpha), -tail)
    else:
        b_up = np.minimum(vel, v + alpha)
        b_dn = np.maximum(-vel, v - alpha)
    b1 = np.where(up, b_up, b_dn)
    d_up, d_dn = _paired(max_displacement, (v, m, alpha, vel), (-v, m, alpha, vel), dt, zero)
    d_b = np.where(up, d_up, -d_dn)
    den = d_a - d_b
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(np.abs(den) > 0.0, (delta - d_b) / np.where(np.abs(den) > 0.0, den, 1.0), 1.0)
    lam = np.clip(lam, 0.0, 1.0)
    v1 = lam * a1 + (1.0 - lam) * b1
    return np.clip((v1 - v) / dt, -acc, acc)


# ============================================================================ the recoverable set
# Internally the guard works axis-major: per-axis arrays are [3, P] (P = number of UAV states), per-state
# arrays [P] (numpy broadcasts them as [1, P]); contiguous rows keep the elementwise loops long.

class _Geo:
    """Scenario constants for the guard (per-axis columns [3, 1])."""

    def __init__(self, scn: Scenario):
        self.lo = np.array([[scn.area_x[0]], [scn.area_y[0]], [scn.z_min]])
        self.hi = np.array([[scn.area_x[1]], [scn.area_y[1]], [scn.z_max]])
        self.qf = np.asarray(scn.uav_end, dtype=float)[:, None]
        self.dt = scn.slot_duration
        self.amax = scn.a_max
        self.vmax = scn.v_max
        self.N = scn.num_slots
        self.zero = scn.uav_terminal_velocity == "zero"
        self.kink = 0.25 if self.zero else 0.125
        size = max(float(np.max(self.hi - self.lo)), scn.v_max * scn.slot_duration * scn.num_slots, 1.0)
        self.tol_x0 = _TOL_REL * size
        self.tol_v0 = _TOL_REL * max(scn.v_max, scn.a_max * scn.slot_duration)

    def tol(self, n):
        """Tolerances (position [m], velocity [m/s]) for states at slot ``n`` [P]: one unit more per slot."""
        k = np.asarray(n, dtype=float) + 1.0
        return self.tol_x0 * k, self.tol_v0 * k

    def feasible(self, q, v, m, s, tol_x, tol_v):
        """Exact per-axis 1-D test with budgets ``s`` [3, P]."""
        return axis_feasible(self.qf - q, v, m, self.hi - q, q - self.lo, s * self.amax, s * self.vmax,
                            self.dt, self.zero, tol_x, tol_v)


_GEO_CACHE: dict = {}


def _geo(scn: Scenario) -> _Geo:
    """The guard's constants of ``scn``, built once per scenario object (the guard runs every slot)."""
    hit = _GEO_CACHE.get(id(scn))
    if hit is None or hit[0] is not scn:
        if len(_GEO_CACHE) > 64:
            _GEO_CACHE.clear()
        hit = _GEO_CACHE[id(scn)] = (scn, _Geo(scn))
    return hit[1]


def _quad_root(qa, qb, qc):
    """Smallest ``s > 0`` from which ``qa s^2 + qb s + qc >= 0`` (``qc <= 0``; any sign of ``qa``); inf if none.

    With ``qb > 0`` it is ``-2 qc / (qb + sqrt(disc))`` (the positive root for ``qa > 0``, the smaller
    one for ``qa < 0``); with ``qb <= 0`` only ``qa > 0`` has one.
    """
    disc = qb * qb - 4.0 * qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    small = -2.0 * qc / np.maximum(qb + root, 1e-300)          # also the linear case qa = 0
    big = (root - qb) / np.maximum(2.0 * qa, 1e-300)
    quad = np.where(qb > 0.0, small, np.where(qa > 0.0, big, np.where(qc >= 0.0, 0.0, np.inf)))
    return np.where(disc >= 0.0, quad, np.inf)


def _reach_ct(g: _Geo, v, s, t):
    """Continuous-time largest displacement ``D_ct(v; s)`` in time ``t`` with budget ``s`` [m]."""
    sa = np.maximum(s * g.amax, 1e-300)
    w = s * g.vmax
    if g.zero:
        tent = v * t / 2.0 - v * v / (4.0 * sa) + sa * t * t / 4.0
        flat = w * t - ((w - v) ** 2 + w * w) / (2.0 * sa)
        return np.where(v + sa * t <= 2.0 * w, tent, flat)
    ramp = v * t + sa * t * t / 2.0
    flat = w * t - (w - v) ** 2 / (2.0 * sa)
    return np.where(v + sa * t <= w, ramp, flat)


def _reach_root(g: _Geo, v, d, t, kink, s0):
    """Smallest budget ``s >= s0`` with ``D_ct(v; s) - kink * s * a_max dt^2 >= d``; inf if none found.

    ``D_ct`` (:func:`_reach_ct`) is the area under ``min(s V, v + s a t, s a (T - t))`` (zero terminal
    velocity) or ``min(s V, v + s a t)`` (free): the continuous-time optimum. The discrete optimum is its
    trapezoid sum, smaller by at most ``s a dt^2 / 4`` (``/ 8`` free) because the profile is concave with
    kinks of total slope change ``2 s a`` (``s a``). Above ``s0`` (the speed conditions) the bound
    increases with ``s``; in each regime (speed cap reached or not) ``s * (bound - d)`` is a quadratic
    in ``s``, and the root consistent with its regime is used.
    """
    a, vm, dt = g.amax, g.vmax, g.dt
    e = kink * a * dt * dt
    done = _reach_ct(g, v, s0, t) - e * s0 >= d
    vv = v * v / (2.0 * a)
    if g.zero:
        r_u = _quad_root(a * t * t / 4.0 - e, v * t / 2.0 - d, -0.5 * vv)
        r_c = _quad_root(vm * t - vm * vm / a - e, vm * v / a - d, -vv)
        cap_u = v + r_u * a * t > 2.0 * r_u * vm
        cap_c = v + r_c * a * t > 2.0 * r_c * vm
    else:
        r_u = _quad_root(a * t * t / 2.0 - e, v * t - d, np.zeros_like(vv))
        r_c = _quad_root(vm * t - vm * vm / (2.0 * a) - e, vm * v / a - d, -vv)
        cap_u = v + r_u * a * t > r_u * vm
        cap_c = v + r_c * a * t > r_c * vm
    r_u = np.where(~cap_u & (r_u >= s0), r_u, np.inf)
    r_c = np.where(cap_c & (r_c >= s0), r_c, np.inf)
    return np.where(done, s0, np.minimum(r_u, r_c))


def _reach_root_at(v, d, t, s0, g: _Geo, kink):
    """:func:`_reach_root` with its array arguments first (for :func:`_paired`)."""
    return _reach_root(g, v, d, t, kink, s0)


def _brake_root(g: _Geo, sp, room, t, kink):
    """Smallest budget with which braking from speed ``sp`` (within time ``t``) stays within ``room`` [m].

    Continuous braking covers ``sp^2 / (2 s a)`` if it ends before ``t`` (with a zero terminal velocity
    it always does, given the stop condition) and ``sp t - s a t^2 / 2`` otherwise; the discrete trapezoid
    sum exceeds it by at most ``s a dt^2 / 8`` (one kink). ``kink = 0``: necessary, ``1/8``: sufficient.
    """
    a = g.amax
    e = kink * a * g.dt * g.dt
    # e s^2 - room s + sp^2 / (2 a) <= 0: the smaller root is the threshold
    disc = room * room - 2.0 * e * sp * sp / a
    full = np.where((room > 0.0) & (disc >= 0.0),
                    sp * sp / (a * np.maximum(room + np.sqrt(np.maximum(disc, 0.0)), 1e-300)), np.inf)
    full = np.where(sp > 0.0, full, 0.0)
    if g.zero:
        return full
    part = np.maximum(0.0, (sp * t - room) / np.maximum(a * (t * t / 2.0 - kink * g.dt * g.dt), 1e-300))
    part = np.where(part * a * t < sp, part, np.inf)
    return np.where(full * a * t >= sp, np.minimum(full, part), part)


def _budget_bounds(g: _Geo, q, v, m, tol_x, tol_v, lower: bool = True):
    """Closed-form bounds ``lo <= sigma <= hi`` [3, P] on each axis's smallest feasible budget.

    ``lo`` uses necessary conditions (continuous-time displacement and braking distance, which the
    discrete plans cannot beat), with the exact test's tolerances; ``hi`` sufficient ones (the same minus
    the trapezoid error bounds) with the tolerances turned into margins, so ``hi`` passes the exact test
    with room to spare. ``hi`` is inf where no bound applies (the last two slots); ``lo`` is None unless
    ``lower``.
    """
    t = m * g.dt
    delta = g.qf - q
    speed = np.abs(v)
    inside = np.all((g.hi - q >= -tol_x) & (q - g.lo >= -tol_x), axis=0)
    room = np.where(v >= 0.0, g.hi - q, q - g.lo)
    # sufficient: speed + tol within budget, displacement and braking with a margin tol
    sp = speed + tol_v
    base = sp / g.vmax
    if g.zero:
        base = np.maximum(base, sp / np.maximum(g.amax * t, 1e-300))
    b0 = np.minimum(base, 1e6)
    # toward +delta and toward -delta in one paired call
    r_up, r_dn = _paired(_reach_root_at, (v, delta + tol_x, t, b0), (-v, tol_x - delta, t, b0), g, g.kink)
    hi = np.maximum(np.maximum(base, _brake_root(g, sp, room - tol_x, t, 0.125)), np.maximum(r_up, r_dn))
    hi = np.where(inside & (m >= 2.0), hi, np.inf)
    if not lower:
        return None, hi
    sp = np.maximum(0.0, speed - tol_v)
    base = sp / g.vmax
    if g.zero:
        base = np.maximum(base, sp / np.maximum(g.amax * t, 1e-300))
    b0 = np.minimum(base, 1e6)
    r_up, r_dn = _paired(_reach_root_at, (v, delta - tol_x, t, b0), (-v, -delta - tol_x, t, b0), g, 0.0)
    lo = np.maximum(np.maximum(base, _brake_root(g, sp, room + tol_x, t, 0.0)), np.maximum(r_up, r_dn))
    lo = np.where(m <= 0.0, np.where(np.abs(delta) <= tol_x, base, np.inf), lo)
    return np.where(inside, lo, np.inf), hi


def _sufficient_at(g: _Geo, q, v, m, s, tol_x, tol_v):
    """Whether budgets ``s`` [3, P] satisfy the sufficient conditions behind ``hi`` (so ``hi <= s``)."""
    t = m * g.dt
    delta = g.qf - q
    sp = np.abs(v) + tol_v
    sa = s * g.amax
    e = g.kink * sa * g.dt * g.dt
    room = np.where(v >= 0.0, g.hi - q, q - g.lo) - tol_x
    ok = (sp <= s * g.vmax) & (m >= 2.0) & (g.hi - q >= -tol_x) & (q - g.lo >= -tol_x)
    stop = sp * sp / (2.0 * np.maximum(sa, 1e-300)) + sa * g.dt * g.dt / 8.0
    if g.zero:
        ok &= sp <= sa * t
    else:
        stop = np.where(sp <= sa * t, stop, sp * t - sa * t * t / 2.0)
    ok &= stop <= room
    ok &= _reach_ct(g, v, s, t) - e >= delta + tol_x
    ok &= _reach_ct(g, -v, s, t) - e >= tol_x - delta
    return ok


def _ceil_grid(x):
    return np.ceil(np.minimum(x, 4.0) * _GRID) / _GRID


def _exact_budget(g: _Geo, q, v, m, tol_x, tol_v, lo, hi, cap: float):
    """Smallest grid budget in ``[0, cap]`` per axis passing the exact 1-D test (bisection); inf if none.

    ``lo`` / ``hi`` [3, P] bracket it (``hi`` is checked; if it fails the bracket top is ``cap``).
    """
    icap = int(round(cap * _GRID))
    ilo = np.floor(np.clip(np.nan_to_num(lo, posinf=cap), 0.0, cap) * _GRID).astype(np.int64)
    ihi = np.ceil(np.clip(np.nan_to_num(hi, posinf=cap), 0.0, cap) * _GRID).astype(np.int64)
    ok_hi = g.feasible(q, v, m, ihi / _GRID, tol_x, tol_v)
    top = ok_hi.copy()
    c = np.flatnonzero(~ok_hi.all(axis=0))
    if c.size:
        top[:, c] |= g.feasible(q[:, c], v[:, c], m[c], np.full((3, c.size), cap), tol_x[c], tol_v[c])
    ihi = np.where(ok_hi, ihi, icap)
    ilo = np.minimum(ilo, ihi)
    c = np.flatnonzero((ilo < ihi).any(axis=0))
    if c.size:
        at_lo = g.feasible(q[:, c], v[:, c], m[c], ilo[:, c] / _GRID, tol_x[c], tol_v[c])
        ihi[:, c] = np.where(at_lo, ilo[:, c], ihi[:, c])
    cols = np.flatnonzero((ihi - ilo > 1).any(axis=0))          # states with an open bracket
    while cols.size:
        lo_c, hi_c = ilo[:, cols], ihi[:, cols]
        mid = (lo_c + hi_c) // 2
        ok = g.feasible(q[:, cols], v[:, cols], m[cols], mid / _GRID, tol_x[cols], tol_v[cols])
        wide = hi_c - lo_c > 1
        ihi[:, cols] = np.where(wide & ok, mid, hi_c)
        ilo[:, cols] = np.where(wide & ~ok, mid, lo_c)
        cols = cols[(ihi[:, cols] - ilo[:, cols] > 1).any(axis=0)]
    return np.where(top, ihi / _GRID, np.inf)


def _split_cheap(g: _Geo, q, v, m, tol_x, tol_v):
    """The cheap half of :func:`_split_test`: ``(ok [P], witness [3, P], hi [3, P])``.

    Every state's result depends on its own column only, so the cheap tests of different sets of states
    can run as one call on their concatenation (what :func:`guard` does) with the same bits.
    """
    _, hi = _budget_bounds(g, q, v, m, tol_x, tol_v, lower=False)
    wit = _ceil_grid(hi)
    ok = np.sum(wit * wit, axis=0) <= 1.0
    idx = np.flatnonzero(ok)
    if idx.size:
        ok[idx] = np.all(g.feasible(q[:, idx], v[:, idx], m[idx], wit[:, idx], tol_x[idx], tol_v[idx]), axis=0)
    return ok, wit, hi


def _split_test(g: _Geo, q, v, m, tol_x, tol_v, exact: bool, cheap=None):
    """Split-plan membership [P] and a witness budget [3, P] (grid values, ``sum s^2 <= 1``).

    Cheap test: the sufficient closed-form budgets rounded up to the grid, verified by the exact test
    (:func:`_split_cheap`; ``cheap``: its result for these states, computed before).
    With ``exact``, states that fail it get the smallest grid budgets by bracketed bisection.
    """
    if cheap is None:
        ok, wit, hi = _split_cheap(g, q, v, m, tol_x, tol_v)
    else:
        ok, wit, hi = (c.copy() for c in cheap)
    rest = np.flatnonzero(~ok)
    if exact and rest.size:
        sub = (q[:, rest], v[:, rest], m[rest], tol_x[rest], tol_v[rest])
        lo, _ = _budget_bounds(g, *sub, lower=True)
        # the grid budget is at least ceil(lo): bisect only where that can still pass
        keep = np.sum(_ceil_grid(lo) ** 2, axis=0) <= 1.0
        rest, lo = rest[keep], lo[:, keep]
        if rest.size:
            sig = _exact_budget(g, q[:, rest], v[:, rest], m[rest], tol_x[rest], tol_v[rest],
                                lo, hi[:, rest], 1.0)
            good = np.sum(sig * sig, axis=0) <= 1.0
            ok[rest[good]] = True
            wit[:, rest[good]] = sig[:, good]
    return ok, wit


def _brake_plan(g: _Geo, v, tol_v):
    """Braking along -V at a_max: (slots to rest [P], displacement to the stop point [3, P]).

    The slot count ignores a speed excess below ``tol_v`` (rounding must not add a slot: the count
    decides how many slots remain after the stop).
    """
    speed = np.sqrt(np.sum(v * v, axis=0))
    alpha = g.amax * g.dt
    k = np.ceil(np.maximum(0.0, speed - tol_v) / alpha)
    dist = braking_displacement(speed, k, alpha, g.dt)
    return k, v * (dist / np.maximum(speed, 1e-300))


def _brake_test(g: _Geo, q, v, m, tol_x, tol_v, exact: bool):
    """Brake-then-split membership [P]: within the speed bound, stop inside the box, then a split plan."""
    k, disp = _brake_plan(g, v, tol_v)
    stop = q + disp
    inside = np.all((stop >= g.lo - tol_x) & (stop <= g.hi + tol_x), axis=0)
    ok = (k <= m) & inside & (np.sqrt(np.sum(v * v, axis=0)) <= g.vmax + tol_v)
    idx = np.flatnonzero(ok)
    if idx.size:
        sub, _ = _split_test(g, stop[:, idx], np.zeros((3, idx.size)), m[idx] - k[idx], tol_x[idx], tol_v[idx], exact)
        ok[idx[~sub]] = False
    return ok


def _member(g: _Geo, q, v, n, exact: bool, cheap=None):
    """Recoverable-set membership of states [3, P] at slot(s) ``n`` [P]: (member, split member, witness).

    ``exact = False`` uses the closed-form shortcuts only (a subset of the set: enough to accept a
    proposal); ``exact = True`` decides membership exactly (up to the budget grid). ``cheap``: the
    states' :func:`_split_cheap` result, if computed before.
    """
    m = (g.N - n).astype(float)
    tol_x, tol_v = g.tol(n)
    split, wit = _split_test(g, q, v, m, tol_x, tol_v, exact, cheap)
    member = split.copy()
    rest = np.flatnonzero(~split)
    if rest.size:
        member[rest] = _brake_test(g, q[:, rest], v[:, rest], m[rest], tol_x[rest], tol_v[rest], exact)
    return member, split, wit



# ============================================================================ the guard
def _clip_ball(a, a_max):
    """Scale each vector [P, 3] into ``|a| <= a_max``; infinite components give their sign as direction."""
    a = np.array(a, dtype=float)
    if np.any(np.isnan(a)):
        raise ValueError("a (proposed acceleration) contains NaN: every component must be a number "
                         "(+-inf is accepted and read as a direction)")
    inf = np.isinf(a)
    if np.any(inf):
        rows = np.any(inf, axis=-1, keepdims=True)
        a = np.where(rows, np.where(inf, np.sign(a), 0.0) * 1e300, a)
    big = np.max(np.abs(a), axis=-1, keepdims=True)
    scaled = a / np.where(big > 0.0, big, 1.0)                  # largest component +-1: no overflow
    size = np.linalg.norm(scaled, axis=-1, keepdims=True)
    over = size * big > a_max
    return np.where(over, scaled / np.where(size > 0.0, size, 1.0) * a_max, a)



def guard(scn: Scenario, q, v, a, n):
    """The guard of :func:`reprolib.system.kinematics.project_acceleration` on flattened, axis-major states.

    Parameters
    ----------
    scn : Scenario
    q, v : numpy.ndarray, shape [3, P]
        Positions [m] and velocities [m/s] at slots ``n``.
    a : numpy.ndarray, shape [P, 3]
        Proposed accelerations [m/s^2] (finite or infinite; NaN raises).
    n : numpy.ndarray of int, shape [P]
        Current slot of each state, ``0 <= n <= N - 1``.

    Returns
    -------
    a_out : numpy.ndarray, shape [P, 3]
        Accelerations that keep the state recoverable [m/s^2].
    a_ball : numpy.ndarray, shape [P, 3]
        The proposals scaled into ``|a| <= a_max``.
    recoverable : numpy.ndarray of bool, shape [P]
        Whether the current state was recoverable (False: ``a_out`` is a best effort).
    """
    g = _geo(scn)
    with np.errstate(all="ignore"):
        a_c = _clip_ball(a, g.amax)
        ac = np.ascontiguousarray(a_c.T)
        q1, v1 = _advance(q, v, ac, g.dt)
        # the cheap split tests of the next states and (for a repair) of the current states in one call
        P = len(n)
        nn = np.concatenate((n + 1, n))
        both = _split_cheap(g, np.concatenate((q1, q), axis=1), np.concatenate((v1, v), axis=1),
                            (g.N - nn).astype(float), *g.tol(nn))
        ok, _, _ = _member(g, q1, v1, n + 1, exact=False, cheap=tuple(c[..., :P] for c in both))
        last = np.flatnonzero(~ok & (n + 1 >= g.N - 1))          # no closed-form shortcut there
        if last.size:
            ok[last], _, _ = _member(g, q1[:, last], v1[:, last], n[last] + 1, exact=True)
        out = ac.copy()
        recov = np.ones(len(n), dtype=bool)
        bad = np.flatnonzero(~ok)
        if bad.size:
            out[:, bad], recov[bad] = _repair(g, q[:, bad], v[:, bad], ac[:, bad], n[bad],
                                              cheap=tuple(c[..., P:][..., bad] for c in both))
    return out.T, a_c, recov


def recoverable(scn: Scenario, q, v, n):
    """Exact membership of the recoverable set (up to the budget grid).

    Parameters
    ----------
    scn : Scenario
    q, v : numpy.ndarray, shape [3, P]
        Positions [m] and velocities [m/s].
    n : numpy.ndarray of int, shape [P]
        Slot of each state, ``0 <= n <= N``.

    Returns
    -------
    numpy.ndarray of bool, shape [P]
    """
    with np.errstate(all="ignore"):
        member, _, _ = _member(_Geo(scn), q, v, n, exact=True)
    return member


def _repair(g: _Geo, q, v, a_c, n, cheap=None):
    """Replacement actions [3, P] for proposals whose next state failed the test, and recoverability [P]
    (``cheap``: the current states' :func:`_split_cheap` result, if computed before)."""
    member, split, wit = _member(g, q, v, n, exact=True, cheap=cheap)
    out = np.empty_like(a_c)
    m = (g.N - n).astype(float)
    tol_x, tol_v = g.tol(n + 1)
    i = np.flatnonzero(split)
    if i.size:
        # spend the budget's slack on the axes the proposal pushes hardest, then clip axis by axis
        s = wit[:, i]
        slack = np.maximum(0.0, 1.0 - np.sum(s * s, axis=0))
        w = a_c[:, i] ** 2
        tot = np.sum(w, axis=0)
        w = np.where(tot > 0.0, w / np.where(tot > 0.0, tot, 1.0), 1.0 / 3.0)
        s = np.maximum(s, np.floor(np.sqrt(s * s + slack * w) * _GRID) / _GRID)
        out[:, i] = _axis_clip(g, q[:, i], v[:, i], a_c[:, i], m[i], s, tol_x[i], tol_v[i])
    j = np.flatnonzero(member & ~split)
    if j.size:
        speed = np.sqrt(np.sum(v[:, j] ** 2, axis=0))
        brake = -v[:, j] * (np.minimum(g.amax, speed / g.dt) / np.maximum(speed, 1e-300))
        out[:, j] = _blend(g, q[:, j], v[:, j], brake, a_c[:, j], n[j])
    k = np.flatnonzero(~member)
    if k.size:
        out[:, k] = _best_effort(g, q[:, k], v[:, k], m[k], tol_x[k], tol_v[k])
    return out, member


def _axis_clip(g: _Geo, q, v, a_c, m, s, tol_x, tol_v):
    """Per axis: the point of [backup, proposal] farthest toward the proposal that stays feasible.

    Candidates must pass the closed-form sufficient conditions at budget ``s`` (which imply the exact
    test with a margin and let the next slot's cheap test accept the state) or, in the last
    ``_EXACT_SLOTS`` slots where that margin is relatively large, the exact test; ``lam = 0``, the backup
    action, is feasible by construction.
    """
    acc, vel = s * g.amax, s * g.vmax
    b = axis_backup(g.qf - q, v, m, acc, vel, g.dt, g.zero)
    t = np.clip(a_c, -acc, acc)
    m1 = m - 1.0

    def ok(x, repeat=1):
        """Per-axis feasibility of the candidate actions ``x`` [3, repeat * P] (``repeat`` blocks of the P states)."""
        qr, vr, m1r, sr, accr, velr, txr, tvr = (
            (q, v, m1, s, acc, vel, tol_x, tol_v) if repeat == 1 else
            (np.tile(z, repeat) for z in (q, v, m1, s, acc, vel, tol_x, tol_v)))
        q1, v1 = _advance(qr, vr, x, g.dt)
        good = _sufficient_at(g, q1, v1, m1r, sr, txr, tvr)
        # the exact test where the bound fails, in the last slots (where the bound's margin matters)
        c = np.flatnonzero(~good.all(axis=0) & (m1r <= _EXACT_SLOTS))
        if c.size:
            q1, v1 = q1[:, c], v1[:, c]
            good[:, c] |= axis_feasible(g.qf - q1, v1, m1r[c], g.hi - q1, q1 - g.lo, accr[:, c], velr[:, c], g.dt,
                                       g.zero, txr[c], tvr[c])
        return good

    full = ok(t)
    if q.shape[1] <= _TABLE_STATES:
        lo = _bisect_table(ok, b, t, q.shape[1])
    else:
        lo = np.zeros_like(t)
        hi = np.ones_like(t)
        for _ in range(_LAMBDA_ITERS):
            mid = 0.5 * (lo + hi)
            good = ok(b + mid * (t - b))
            lo = np.where(good, mid, lo)
            hi = np.where(good, hi, mid)
    lam = np.where(full, 1.0, lo)
    return b + lam * (t - b)


def _bisect_table(ok, b, t, p: int):
    """The per-axis bisection of :func:`_axis_clip` with every midpoint it can visit tested in one call.

    The bisection's midpoints are the dyadic fractions ``k / 2**_LAMBDA_ITERS`` (exact in floating point), so
    testing all of them at once (``ok`` is column-wise: each state's test reads only its own column) and then
    replaying the bisection on the table gives the same ``lo`` bit for bit, with one call instead of
    ``_LAMBDA_ITERS``: the guard of one environment copy is dominated by per-call overhead.
    """
    k = 2 ** _LAMBDA_ITERS
    mids = np.arange(1, k) / k                                                    # [k - 1]
    cand = b[:, None, :] + mids[None, :, None] * (t - b)[:, None, :]               # [3, k - 1, P]
    table = ok(cand.reshape(3, -1), repeat=k - 1).reshape(3, k - 1, p)
    lo = np.zeros(t.shape, dtype=np.int64)
    hi = np.full(t.shape, k, dtype=np.int64)
    axis, col = np.indices(t.shape)
    for _ in range(_LAMBDA_ITERS):
        mid = (lo + hi) // 2
        good = table[axis, mid - 1, col]
        lo = np.where(good, mid, lo)
        hi = np.where(good, hi, mid)
    return lo / k


def _blend(g: _Geo, q, v, base, a_c, n):
    """The largest ``base + lam (a_c - base)``, lam in {3/4, 1/2, 1/4}, passing the cheap test; else base."""
    lams = np.array([0.75, 0.5, 0.25])
    p = q.shape[1]
    cand = (base[:, :, None] + lams * (a_c - base)[:, :, None]).reshape(3, -1)     # state-major, like repeat
    q1, v1 = _advance(np.repeat(q, 3, axis=1), np.repeat(v, 3, axis=1), cand, g.dt)
    good, _, _ = _member(g, q1, v1, np.repeat(n + 1, 3), exact=False)
    good = good.reshape(p, 3)
    pick = np.where(good.any(axis=1), lams[np.argmax(good, axis=1)], 0.0)
    return base + pick * (a_c - base)


def _best_effort(g: _Geo, q, v, m, tol_x, tol_v):
    """For unrecoverable states: per-axis plans with the smallest budgets (up to 64) scaled to |s| = 1."""
    lo, hi = _budget_bounds(g, q, v, m, tol_x, tol_v)
    sig = _exact_budget(g, q, v, m, tol_x, tol_v, lo, hi, 64.0)
    sig = np.where(np.isfinite(sig), sig, 64.0)
    norm = np.sqrt(np.sum(sig * sig, axis=0))
    s = np.where(norm > 0.0, sig / np.where(norm > 0.0, norm, 1.0), 1.0 / math.sqrt(3.0))
    return axis_backup(g.qf - q, v, m, s * g.amax, s * g.vmax, g.dt, g.zero)
