"""The plotting code of the notebooks (derivations 01-07, Section V 10-17): one function per figure.

Re-exported as ``reprolib.figures.plots``. Each function takes the tidy data a notebook computed
(and asserted on) and returns a matplotlib Figure; the notebook then saves it with
:func:`reprolib.figures.save_figure`. Conventions shared by every figure:

- sizes from the IEEE two-column layout: :data:`COLUMN` (3.5 in) or :data:`PAGE` (7.16 in) wide;
- symbols in mathtext (``$\\varphi_{ur}$``, ``$\\|\\bar{\\mathbf{h}}\\|^2$``), units in square brackets;
- legends outside the axes (above or beside them), never on the data;
- no numerical floors drawn as data: values a log axis cannot show (zeros) are left out and the
  caption says so.

Call :func:`reprolib.figures.style` once before plotting (the notebooks do).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

__all__ = [
    "COLUMN",
    "PAGE",
    "angle_figure",
    "CDF_PANELS",
    "cdf_figure",
    "convergence_figure",
    "kernels_figure",
    "loss_figure",
    "sweep_figure",
    "table_figure",
    "trajectory_figure",
    "workflow_figure",
    "channel_budget_figure",
    "guarded_trajectories_figure",
    "mdp_reward_terms_figure",
    "mdp_trajectory_figure",
    "positive",
    "propulsion_figure",
    "reference_plan_figure",
    "ris_element_offsets",
    "scene_figure",
    "THEORY_FLOOR",
    "theory_kappa_figure",
    "theory_T_gamma_figure",
    "theory_xi_figure",
]

COLUMN = 3.5   # in, one IEEE column
PAGE = 7.16    # in, the text width (figure*)

# the nodes of the scene, one marker and colour each, in every figure that shows them
_NODE = {"AP": ("^", "C2"), "jammer": ("X", "C3"), "RIS": ("s", "C1"), "UAV": ("o", "C0"), "UE": (".", "C4"),
         "controller": ("D", "C7")}


def _plt():
    import matplotlib.pyplot as plt  # imported late: matplotlib is only needed when plotting

    return plt


def positive(x, floor: float = 0.0) -> np.ndarray:
    """``x`` as float with the values a log axis cannot show (<= ``floor``) replaced by NaN (not drawn).

    ``floor`` is the resolution of the computation behind ``x`` (e.g. the rounding of an exact evaluation):
    a value at or below it is a zero, not a measurement.
    """
    x = np.asarray(x, dtype=float).copy()
    x[~(x > floor)] = np.nan
    return x


#: Values of the theory figures at or below this are rounding of the exact evaluation (the checks'
#: absolute tolerance is 1e-12 r_max / (1 - gamma)^2) and are not drawn.
THEORY_FLOOR = 1e-11

_SHORT = {"thm1_vanilla": "Thm 1", "thm2_branched": "Thm 2", "cor1_xi": "Cor. 1",
          "thm3_value_concentration": "value conc.", "thm4_policy_gradient": "policy grad."}


def _short(name: str) -> str:
    base = name.removesuffix("_corrected")
    return _SHORT.get(base, base) + (", corrected" if name.endswith("_corrected") else ", as written")


def _legend_above(fig, ax_or_handles=None, ncol: int = 3, **kw):
    handles, labels = [], []
    axes = fig.axes if ax_or_handles is None else ax_or_handles
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels and not lab.startswith("_"):
                handles.append(h)
                labels.append(lab)
    return fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=ncol,
                      frameon=False, **kw)


def ris_element_offsets(rows: int, cols: int, pitch: float) -> pd.DataFrame:
    """Element centres of the RIS relative to p_r on the axes the model's URA response uses.

    Eq. (10) as implemented (erratum ``ris-element-axes``) puts element ``m = i M_z + j`` at
    ``i d_y`` along **y** and ``j d_z`` along **z**; the panel is centred on p_r.

    Returns
    -------
    DataFrame
        ``m, i, j, dy, dz`` [m].
    """
    i, j = np.divmod(np.arange(rows * cols), cols)
    return pd.DataFrame({"m": np.arange(rows * cols), "i": i, "j": j,
                         "dy": (i - (rows - 1) / 2) * pitch, "dz": (j - (cols - 1) / 2) * pitch})


def scene_figure(nodes: Mapping[str, Sequence[float]], uavs: np.ndarray, ues: np.ndarray, ue_paths: np.ndarray,
                 reference: np.ndarray, ris_elements: pd.DataFrame, *, serving: int, area, z_max: float,
                 ris_scale: float, controller: Sequence[float]):
    """Fig. 1: the scene with its links (3-D).

    Parameters
    ----------
    nodes : mapping
        ``"AP"``, ``"jammer"``, ``"RIS"`` -> position [m].
    uavs : array [U, 3]
        UAV positions in the drawn slot.
    ues : array [K, 2], ue_paths : array [N+1, K, 2]
        UE positions in the drawn slot and over the mission (ground, z = 0).
    reference : array [N+1, 3]
        The reference trajectory (shared by all UAVs).
    ris_elements : DataFrame
        :func:`ris_element_offsets` (true scale); drawn enlarged by ``ris_scale``.
    serving : int
        The UAV whose links are drawn (UE-UAV, UAV-RIS-AP, UAV-AP, jammer-UAV).
    area : ((x0, x1), (y0, y1))
    z_max : float
    ris_scale : float
        Enlargement of the RIS panel (its true width is centimetres).
    controller : sequence of 3 floats
        Where the RIS controller is drawn (next to the RIS; the paper gives no position).
    """
    plt = _plt()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(PAGE, 4.6))
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    (x0, x1), (y0, y1) = area
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], [0] * 5, color="0.7", lw=0.6)
    p_a, p_j, p_r = (np.asarray(nodes[k], float) for k in ("AP", "jammer", "RIS"))
    q = uavs[serving]

    def link(a, b, **kw):
        ax.plot(*np.c_[a, b], **kw)

    for kk, w in enumerate(ues):
        link(np.r_[w, 0.0], q, color="C4", lw=0.6, alpha=0.6, label="UE–UAV links" if kk == 0 else None)
    for kk in range(ue_paths.shape[1]):
        ax.plot(ue_paths[:, kk, 0], ue_paths[:, kk, 1], 0 * ue_paths[:, kk, 0], color="C4", lw=0.9, alpha=0.5, ls="--",
                label="UE paths, $n = 0..N$" if kk == 0 else None)
    link(q, p_r, color="C1", lw=1.3, label="UAV–RIS–AP (reflected)")
    link(p_r, p_a, color="C1", lw=1.3)
    link(q, p_a, color="C2", lw=1.3, ls="--", label="UAV–AP (direct)")
    link(p_j, q, color="C3", lw=1.0, ls=":", label="jammer–UAV, jammer–RIS")
    link(p_j, p_r, color="C3", lw=1.0, ls=":")
    c = np.asarray(controller, float)
    for u, qu in enumerate(uavs):
        link(qu, c, color="C7", lw=0.5, ls=(0, (1, 3)), label=r"phase proposals $\Theta_u$" if u == 0 else None)
    link(c, p_r, color="C7", lw=1.2, label=r"controller $\to$ RIS: $\Theta$")
    ax.plot(*reference.T, color="k", lw=1.2, label="reference trajectory")
    # the RIS panel on the axes of the model (y and z), enlarged
    e = 0.42 * ris_scale * float(np.diff(np.unique(ris_elements["dy"]))[0])
    cells = []
    for dy, dz in zip(ris_elements["dy"] * ris_scale, ris_elements["dz"] * ris_scale):
        y, z = p_r[1] + dy, p_r[2] + dz
        cells.append([(p_r[0], y - e, z - e), (p_r[0], y + e, z - e), (p_r[0], y + e, z + e), (p_r[0], y - e, z + e)])
    ax.add_collection3d(Poly3DCollection(cells, facecolor="C1", edgecolor="k", linewidths=0.2))
    for name, p in (("AP", p_a), ("jammer", p_j), ("controller", c)):
        m, col = _NODE[name]
        ax.scatter(*p, marker=m, s=55, color=col, depthshade=False,
                   label={"AP": "AP (MEC server)", "jammer": "jammer", "controller": "RIS controller"}[name])
    ax.scatter([], [], [], marker="s", color="C1", label=f"RIS (drawn ×{ris_scale:.0f}, elements along $y$, $z$)")
    ax.scatter(*uavs.T, marker="o", s=22, color="C0", depthshade=False, label="UAVs (slot shown)")
    ax.scatter(*q, marker="o", s=60, facecolor="none", edgecolor="k", depthshade=False, label="UAV $u$ (links drawn)")
    ax.scatter(ues[:, 0], ues[:, 1], 0 * ues[:, 0], marker=".", s=18, color="C4", depthshade=False, label="UEs")
    ax.set(xlabel="$x$ [m]", ylabel="$y$ [m]", xlim=(x0, x1), ylim=(y0, y1), zlim=(0, z_max))
    ax.set_zlabel("$z$ [m]", labelpad=2)
    ax.view_init(elev=26, azim=-62)
    ax.legend(loc="center left", bbox_to_anchor=(1.12, 0.5), frameon=False, fontsize=7)
    fig.subplots_adjust(left=0.0, right=0.62, bottom=0.02, top=0.98)
    return fig


def guarded_trajectories_figure(reference: np.ndarray, examples: Mapping[str, np.ndarray], start, end, area,
                                z_limits):
    """Notebook figure: trajectories of hostile policies after the reachability guard, top view and altitude.

    ``reference`` [N+1, 3], ``examples`` policy -> [N+1, 3] (one UAV each).
    """
    plt = _plt()
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(PAGE, 2.8), gridspec_kw=dict(width_ratios=[1, 1.5]))
    n = np.arange(reference.shape[0])
    a0.plot(reference[:, 0], reference[:, 1], color="k", lw=1.4, label="reference trajectory")
    a1.plot(n, reference[:, 2], color="k", lw=1.4)
    for i, (kind, p) in enumerate(examples.items()):
        col = f"C{i % 10}"
        a0.plot(p[:, 0], p[:, 1], color=col, lw=0.8, label=f"guarded '{kind}'")
        a1.plot(n, p[:, 2], color=col, lw=0.8)
    for ax in (a0,):
        ax.plot(*start[:2], "o", color="k", ms=5, label=r"start $\mathbf{q}_{u,0}$")
        ax.plot(*end[:2], "*", color="k", ms=9, label=r"end $\mathbf{q}_{u,F}$")
    a0.set(xlabel="$x$ [m]", ylabel="$y$ [m]", xlim=area[0], ylim=area[1], aspect="equal")
    a1.axhline(z_limits[0], color="0.5", ls="--", lw=0.8)
    a1.axhline(z_limits[1], color="0.5", ls="--", lw=0.8)
    a1.set(xlabel="slot $n$", ylabel="altitude $z$ [m]", ylim=(0, z_limits[1] * 1.05))
    _legend_above(fig, [a0], ncol=4, fontsize=7)
    fig.tight_layout()
    return fig


def angle_figure(q_u, p_r, p_a, angles: Mapping[str, float], phases: np.ndarray):
    """Fig. 2: the angles of the UAV-RIS link and the RIS phases theta_m that align it with the AP.

    Parameters
    ----------
    q_u, p_r, p_a : sequence of 3 floats
        UAV, RIS centre and AP positions [m].
    angles : mapping
        ``theta_deg`` (elevation theta_ur) and ``phi_deg`` (azimuth phi_ur, from +y toward +x).
    phases : array [M_y, M_z]
        The aligned phase theta_m of each element [rad], element (i, j) along (y, z).
    """
    plt = _plt()
    q_u, p_r, p_a = (np.asarray(p, float) for p in (q_u, p_r, p_a))
    theta, phi = np.radians(angles["theta_deg"]), np.radians(angles["phi_deg"])
    rho = float(np.hypot(*(p_r[:2] - q_u[:2])))
    fig, (a0, a1, a2) = plt.subplots(1, 3, figsize=(PAGE, 2.5), gridspec_kw=dict(width_ratios=[1, 1.25, 0.9]))
    # (a) top view: azimuth phi_ur between +y and the ground projection UAV -> RIS
    a0.plot(*np.c_[q_u[:2], p_r[:2]], color="C0", lw=1.4, label=r"UAV$\to$RIS, ground projection ($\rho$)")
    a0.plot(*np.c_[p_r[:2], p_a[:2]], color="C2", lw=1.0, ls="--", label=r"RIS$\to$AP")
    a0.plot([q_u[0], q_u[0]], [q_u[1], q_u[1] + 0.5 * rho], color="0.4", lw=0.8, ls=":", label=r"$+y$ ($\varphi = 0$)")
    arc = np.linspace(0.0, phi, 50)
    r_arc = 0.22 * rho
    a0.plot(q_u[0] + r_arc * np.sin(arc), q_u[1] + r_arc * np.cos(arc), color="C3", lw=1.0)
    a0.annotate(rf"$\varphi_{{ur}} = {angles['phi_deg']:.1f}^\circ$", (q_u[0] + 1.15 * r_arc * np.sin(phi / 2),
                q_u[1] + 1.15 * r_arc * np.cos(phi / 2)), color="C3", fontsize=8)
    for name, p in (("UAV", q_u), ("RIS", p_r), ("AP", p_a)):
        m, col = _NODE[name]
        a0.plot(*p[:2], m, color=col, ms=6, label=name)
    a0.set(xlabel="$x$ [m]", ylabel="$y$ [m]", aspect="equal", title="(a) top view")
    # (b) vertical plane through UAV and RIS: elevation theta_ur (negative when the UAV is above the RIS)
    a1.plot([0, rho], [q_u[2], p_r[2]], color="C0", lw=1.4, label=r"UAV$\to$RIS ($d$)")
    a1.plot([0, rho], [q_u[2], q_u[2]], color="0.4", lw=0.8, ls=":", label=r"horizontal ($\theta = 0$)")
    arc = np.linspace(0.0, theta, 50)
    r_arc = 0.25 * rho
    a1.plot(r_arc * np.cos(arc), q_u[2] + r_arc * np.sin(arc), color="C3", lw=1.0)
    a1.annotate(rf"$\theta_{{ur}} = {angles['theta_deg']:.1f}^\circ$", (1.1 * r_arc, q_u[2] + 0.6 * r_arc * np.sin(theta)),
                color="C3", fontsize=8, va="top")
    a1.plot(0, q_u[2], "o", color="C0", ms=6)
    a1.plot(rho, p_r[2], "s", color="C1", ms=6)
    a1.set(xlabel="ground distance toward the RIS [m]", ylabel="$z$ [m]", ylim=(0, 1.15 * max(q_u[2], p_r[2])),
           title="(b) vertical plane")
    # (c) the phases theta_m that align the reflected paths toward the AP
    im = a2.imshow(phases, cmap="twilight", vmin=0, vmax=2 * np.pi, origin="lower")
    a2.grid(False)
    a2.set(xlabel="element $j$ (along $z$)", ylabel="element $i$ (along $y$)", title=r"(c) RIS phases $\theta_m$")
    cb = fig.colorbar(im, ax=a2, fraction=0.046, pad=0.04, ticks=[0, np.pi, 2 * np.pi])
    cb.ax.set_yticklabels(["0", r"$\pi$", r"$2\pi$"])
    cb.set_label(r"$\theta_m$ [rad]")
    _legend_above(fig, [a0, a1], ncol=4, fontsize=7)
    fig.tight_layout()
    return fig


def channel_budget_figure(table: pd.DataFrame, rules: Sequence[str]):
    """Notebook figure: direct link vs. coherent RIS path, and the RIS gain of each aggregation rule.

    ``table`` is indexed by variant with columns ``"direct only"``, ``"coherent RIS path"`` and one
    per rule in ``rules`` (mean ``||hbar||^2`` [dB]).
    """
    plt = _plt()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(PAGE, 2.6), sharey=True, gridspec_kw=dict(width_ratios=[1, 1.2]))
    names = list(table.index)
    ypos = np.arange(len(names))
    for quantity, marker, lab in (("direct only", "o", r"direct $\|\mathbf{h}_{ua}\|^2$"),
                                  ("coherent RIS path", "s", r"coherent RIS path $L(A\sum_m|h_{ra,m}|)^2$")):
        ax0.plot(table[quantity], ypos, marker, label=lab)
    ax0.set_yticks(ypos, names, fontsize=7)
    ax0.invert_yaxis()
    ax0.set(xlabel="mean gain [dB]", title="(a) direct link vs. best RIS path")
    ax0.legend(loc="upper left", bbox_to_anchor=(0.0, -0.3), frameon=False, fontsize=7)
    width = 0.8 / len(rules)
    for i, rule in enumerate(rules):
        ax1.barh(ypos + (i - (len(rules) - 1) / 2) * width, table[rule] - table["direct only"], height=width, label=rule)
    ax1.set(xlabel=r"$\|\bar{\mathbf{h}}_{ua}\|^2$ over the direct link [dB]", title="(b) what the RIS adds")
    ax1.legend(loc="upper left", bbox_to_anchor=(0.0, -0.3), ncol=2, frameon=False, fontsize=7)
    fig.tight_layout()
    return fig


def propulsion_figure(curves: pd.DataFrame, optima: pd.DataFrame, v_max: float, ylim=(0, 800)):
    """Notebook figure: propulsion power against speed per model, with each model's minimum."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(COLUMN, 2.6))
    for i, (m, c) in enumerate(curves.groupby("model", sort=False)):
        line, = ax.plot(c.speed_m_s, c.power_w, label=m)
        o = optima[optima.model == m]
        ax.plot(o.speed_m_s, o.power_w, "o", color=line.get_color(), ms=4)
    ax.axvline(v_max, color="0.5", ls="--", lw=0.8)
    ax.text(v_max + 0.4, 0.04 * ylim[1], r"$V_{\max}$", color="0.4", fontsize=8)
    ax.set(xlabel=r"speed $\|\mathbf{V}\|$ [m/s]", ylabel="propulsion power [W]", ylim=ylim,
           xlim=(0, float(curves.speed_m_s.max())))
    ax.legend(title="model (dot: minimum)", loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=3, frameon=False,
              fontsize=7, title_fontsize=7)
    fig.tight_layout()
    return fig


def reference_plan_figure(per_slot: pd.DataFrame):
    """Notebook figure: the reference plan's bits per slot, and its flight energy and speed per slot."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(PAGE, 2.6))
    for col, lab in (("offloaded_kbit", "offloaded $l^o$"), ("computed_on_uav_kbit", r"computed on UAVs $l^{\mathrm{comp}}$"),
                     ("relayed_kbit", "relayed $l^R$")):
        ax1.plot(per_slot.slot, per_slot[col] / 1e3, label=lab)
    ax1.set(xlabel="slot $n$", ylabel="bits per slot, network [Mbit]")
    ax1.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=3, frameon=False, fontsize=7)
    ax2.semilogy(per_slot.slot, per_slot.fly_energy_kj, color="C3", label=r"$E^{\mathrm{fly}}$, free arrival")
    ax2.semilogy(per_slot.slot, per_slot.fly_energy_kj_zero, color="C3", ls=":", label=r"$E^{\mathrm{fly}}$, stop at $\mathbf{q}_F$")
    ax2.set(xlabel="slot $n$", ylabel="flight energy per slot [kJ]")
    ax3 = ax2.twinx()
    ax3.plot(per_slot.slot, per_slot.speed_m_s, color="0.5", ls="--", lw=0.9, label=r"$\|\mathbf{V}\|$, free arrival")
    ax3.plot(per_slot.slot, per_slot.speed_m_s_zero, color="0.5", ls="-.", lw=0.9, label=r"$\|\mathbf{V}\|$, stop")
    ax3.set_ylabel(r"speed $\|\mathbf{V}\|$ [m/s]", color="0.4")
    ax3.grid(False)
    h2, l2 = ax2.get_legend_handles_labels()
    h3, l3 = ax3.get_legend_handles_labels()
    ax2.legend(h2 + h3, l2 + l3, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False, fontsize=7)
    fig.tight_layout()
    return fig


def mdp_trajectory_figure(traj: pd.DataFrame, ue_paths: np.ndarray, nodes: Mapping[str, Sequence[float]], area,
                          v_max: float):
    """Notebook figure: one episode's UAV path with UE tracks and nodes (top view), and the speed per slot."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(PAGE, 2.9), gridspec_kw=dict(width_ratios=[1, 1.4]))
    one = traj[traj.uav == traj.uav.min()]
    ax[0].plot(one.x_m, one.y_m, "-", lw=1.6, color="C0", label="UAVs (one shared path)")
    for k in range(ue_paths.shape[1]):
        ax[0].plot(ue_paths[:, k, 0], ue_paths[:, k, 1], color="C4", lw=0.8, label="UE tracks" if k == 0 else None)
    for name, p in nodes.items():
        m, col = _NODE[name]
        ax[0].plot(p[0], p[1], m, ms=7, color=col, label=name)
    ax[0].set(xlabel="$x$ [m]", ylabel="$y$ [m]", xlim=area[0], ylim=area[1], aspect="equal")
    ax[1].plot(one.slot, one.speed_mps, color="C0")
    ax[1].axhline(v_max, ls="--", color="0.5", lw=0.8)
    ax[1].text(1, v_max, r"$V_{\max}$", va="bottom", fontsize=8, color="0.4")
    ax[1].set(xlabel="slot $n$", ylabel=r"speed $\|\mathbf{V}_u\|$ [m/s]", ylim=(0, 1.1 * v_max))
    ax[0].legend(loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False, fontsize=7)
    fig.tight_layout()
    return fig


def mdp_reward_terms_figure(mean: pd.DataFrame, terms: Mapping[str, str]):
    """Notebook figure: the reward's terms per slot (log scale; zeros not drawn) and r_u per slot.

    ``mean`` is indexed by slot; ``terms`` maps its columns to legend labels.
    """
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(PAGE, 2.6))
    for col, lab in terms.items():
        ax[0].semilogy(mean.index, positive(mean[col]), label=lab)
    ax[0].set(xlabel="slot $n$", title="terms per UAV (mean over UAVs)")
    ax[0].legend(loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False, fontsize=7)
    ax[1].plot(mean.index, mean["r_u [bit/J]"], color="k")
    ax[1].set(xlabel="slot $n$", ylabel="$r_u$ [bit/J]", title="reward per UAV, Eq. (49)")
    fig.tight_layout()
    return fig


def _bound_vs_gap(ax, summary, names, gap_name, gap_label, xlabel):
    for name in names:
        s = summary[summary.result == name]
        ax.plot(s.value, positive(s.median_bound, THEORY_FLOOR), "-" if name.endswith("corrected") else "--",
                marker="o", ms=3, label=f"bound: {_short(name)}")
    s = summary[summary.result == gap_name]
    ax.plot(s.value, positive(s.median_gap, THEORY_FLOOR), "k-", marker="s", ms=3, label=gap_label)
    ax.set(yscale="log", xlabel=xlabel, ylabel="median over instances")


def _worst_ratio(ax, summary, names, xlabel):
    for name in names:
        s = summary[summary.result == name]
        ax.plot(s.value, positive(s.worst_ratio, THEORY_FLOOR), "-" if name.endswith("corrected") else "--",
                marker="o", ms=3, label=_short(name))
    ax.axhline(1, color="k", lw=0.8)
    ax.set(xlabel=xlabel, ylabel="worst gap / bound")


def theory_T_gamma_figure(sT: pd.DataFrame, sg: pd.DataFrame):
    """Notebook figure: Theorems 1-2 against the true gap as the rollout length T and gamma vary."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(PAGE, 5.2), sharex="col")
    _bound_vs_gap(axes[0, 0], sT, ("thm2_branched", "thm2_branched_corrected"), "thm2_branched",
                  r"true gap $|\eta - \eta^{\mathrm{branch}}|$", "")
    axes[0, 0].set_title(r"Theorem 2 vs $T$ ($\gamma = 0.8$, 4-ring)")
    ax = axes[0, 1]
    _bound_vs_gap(ax, sg, ("thm1_vanilla", "thm1_vanilla_corrected", "thm2_branched_corrected"), "thm1_vanilla",
                  "true gap (vanilla)", "")
    s = sg[sg.result == "thm2_branched"]
    ax.plot(s.value, positive(s.median_gap, THEORY_FLOOR), "k-", marker="^", ms=3, label="true gap (branched)")
    ax.set_title(r"Theorems 1–2 vs $\gamma$ ($T = 2$)")
    _worst_ratio(axes[1, 0], sT, ("thm2_branched", "thm2_branched_corrected"), "rollout length $T$")
    _worst_ratio(axes[1, 1], sg, ("thm1_vanilla", "thm1_vanilla_corrected", "thm2_branched",
                                  "thm2_branched_corrected"), r"discount $\gamma$")
    for ax in axes.flat:
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False, fontsize=6)
    fig.tight_layout()
    return fig


def theory_xi_figure(sx: pd.DataFrame):
    """Notebook figure: Corollary 1 (as written and corrected) against the true gap as the coupling grows."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(COLUMN, 2.6))
    _bound_vs_gap(ax, sx, ("cor1_xi", "cor1_xi_corrected"), "cor1_xi", "true gap",
                  r"coupling scale $s$ ($c_i = s c_i^0$, shock $s/2$)")
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False, fontsize=7)
    fig.tight_layout()
    return fig


def theory_kappa_figure(sk: pd.DataFrame):
    """Notebook figure: value-concentration and policy-gradient errors against kappa.

    Colour: bound (as written / corrected); black: the true error; dashed: as written, solid: corrected.
    Values at or below :data:`THEORY_FLOOR` are not drawn.
    """
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(PAGE, 4.6), sharex=True)
    for col, pair, title in ((0, ("thm3_value_concentration", "thm3_value_concentration_corrected"), "value concentration"),
                             (1, ("thm4_policy_gradient", "thm4_policy_gradient_corrected"), "policy gradient")):
        ax = axes[0, col]
        for name, style, c in zip(pair, ("--", "-"), ("C0", "C1")):
            s = sk[sk.result == name]
            which = "corrected" if name.endswith("corrected") else "as written"
            ax.plot(s.value, positive(s.median_bound, THEORY_FLOOR), style, color=c, marker="o", ms=3,
                    label=f"bound, {which}")
            ax.plot(s.value, positive(s.median_gap, THEORY_FLOOR), "k" + style, marker="s", ms=3,
                    label=f"true error, {which}")
        ax.set(yscale="log", title=rf"{title} vs $\kappa$ (5-path, $\gamma = 0.8$)")
        ax.set_ylabel("median over instances" if col == 0 else "")
        ax = axes[1, col]
        for name, style, c in zip(pair, ("--", "-"), ("C0", "C1")):
            s = sk[sk.result == name]
            ax.plot(s.value, positive(s.worst_ratio, THEORY_FLOOR), style, color=c, marker="o", ms=3)
        ax.axhline(1, color="k", lw=0.8)
        ax.set(yscale="log", xlabel=r"$\kappa$", ylabel="worst error / bound" if col == 0 else "")
    _legend_above(fig, [axes[0, 0]], ncol=4, fontsize=7)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------ Section V (notebooks 10-17)
def _method_style(m: str):
    from . import methods

    meth = methods.get(m)
    return {"color": meth.color, "label": meth.label}


def _band(ax, x, mean, lo, hi, m, **kw):
    st = _method_style(m)
    ax.plot(x, mean, color=st["color"], label=st["label"], **kw)
    ok = np.isfinite(np.asarray(lo, float)) & np.isfinite(np.asarray(hi, float))
    if ok.any():
        ax.fill_between(np.asarray(x)[ok], np.asarray(lo)[ok], np.asarray(hi)[ok], color=st["color"], alpha=0.2, lw=0)


#: Line styles of the reference policies' levels (:func:`reprolib.paper.section5.reference_levels`).
REFERENCE_STYLES = {"straight line": (0, (5, 2)), "random": (0, (1, 1.5)), "zero action": (0, (3, 1, 1, 1))}


def convergence_figure(curves: Mapping[str, pd.DataFrame], panels: Mapping[str, Sequence[str]], window_note: str,
                       references: Mapping[str, Mapping[str, float]] | None = None):
    """Fig. 5: smoothed episode return vs training episode, one panel per setting, mean and 95 % CI over seeds.

    ``curves``: preset -> :func:`reprolib.paper.section5.convergence_curves` frame; ``panels``: panel title ->
    method ids. One row of panels per preset. ``references``: preset -> reference policy -> mean return,
    drawn as grey horizontal lines (:data:`REFERENCE_STYLES`).
    """
    plt = _plt()
    presets = list(curves)
    fig, axes = plt.subplots(len(presets), len(panels), figsize=(PAGE, 2.3 * len(presets)), squeeze=False)
    for i, sc in enumerate(presets):
        for j, (title, ms) in enumerate(panels.items()):
            ax = axes[i, j]
            c = curves[sc]
            for m in ms:
                g = c[c.method == m]
                if len(g):
                    _band(ax, g.episode, g["mean"], g.ci_low, g.ci_high, m)
            for name, level in (references or {}).get(sc, {}).items():
                ax.axhline(level, color="0.45", lw=0.8, ls=REFERENCE_STYLES.get(name, "--"), label=name)
            ax.set(title=f"{title}, {sc} preset", xlabel="training episode", ylabel="episode return (Eq. (49))")
            # the methods in the panel (its upper left is free: the curves start low), the references once below
            hl = [(h, lab) for h, lab in zip(*ax.get_legend_handles_labels()) if lab not in REFERENCE_STYLES]
            if hl:
                ax.legend(*zip(*hl), loc="upper left", fontsize=6, frameon=False, ncol=2)
    refs = [(h, lab) for h, lab in zip(*axes[0, 0].get_legend_handles_labels()) if lab in REFERENCE_STYLES]
    fig.tight_layout(rect=(0, 0.04 if refs else 0, 1, 1))
    if refs:
        fig.legend(*zip(*refs), loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=len(refs), fontsize=7,
                   frameon=False)
    fig.text(0.5, -0.02, window_note, ha="center", fontsize=7, color="0.4")
    return fig


#: Fig. 6's panels: metric column -> axis label.
CDF_PANELS = {"throughput": "throughput [kbit/s]", "energy": "energy per mission [kJ]",
              "data_rate": "data rate [kbit/s]", "ee": "energy efficiency [bit/J]"}


def cdf_figure(final: Mapping[str, pd.DataFrame], methods_order: Sequence[str]):
    """Fig. 6 (a)-(d): empirical CDFs of the final policies' evaluation episodes pooled over seeds (thick)
    and per seed (thin), one row per preset."""
    plt = _plt()
    presets = list(final)
    fig, axes = plt.subplots(len(presets), 4, figsize=(PAGE, 2.1 * len(presets)), squeeze=False)
    for i, sc in enumerate(presets):
        df = final[sc]
        for j, (col, lab) in enumerate(CDF_PANELS.items()):
            ax = axes[i, j]
            for m in methods_order:
                g = df[df.method == m]
                if not len(g):
                    continue
                st = _method_style(m)
                x = np.sort(g[col].to_numpy(float))
                ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", color=st["color"], label=st["label"])
                for _, gs in g.groupby("seed"):
                    xs = np.sort(gs[col].to_numpy(float))
                    ax.step(xs, np.arange(1, len(xs) + 1) / len(xs), where="post", color=st["color"], lw=0.5, alpha=0.5)
            ax.set(xlabel=lab, ylabel="CDF" if j == 0 else "", title=f"({'abcd'[j]}) {sc}", ylim=(0, 1.02))
            ax.tick_params(axis="x", labelsize=6)
    _legend_above(fig, [axes[0, 0]], ncol=len(methods_order), fontsize=7)
    fig.tight_layout()
    return fig


def loss_figure(losses: pd.DataFrame, methods_order: Sequence[str], uavs=(1, 5, 10)):
    """Fig. 7: policy (top) and total loss (bottom) of UAVs 1, 5, 10 vs training episode (2 x 3 panels),
    smoothed mean over seeds with the seeds' min-max band."""
    from .paper.section5 import smooth, smoothing_window

    plt = _plt()
    fig, axes = plt.subplots(2, len(uavs), figsize=(PAGE, 4.2), sharex=True, squeeze=False)
    for r, col in enumerate(("policy_loss", "total_loss")):
        for c, u in enumerate(uavs):
            ax = axes[r, c]
            for m in methods_order:
                g = losses[(losses.method == m) & (losses.uav == u)]
                if not len(g):
                    continue
                per = g.pivot_table(index="episode", columns="seed", values=col)
                sm = per.apply(lambda s: pd.Series(smooth(s, smoothing_window(len(s))), index=s.index))
                _band(ax, sm.index, sm.mean(1), sm.min(1), sm.max(1), m)
            ax.set(title=f"UAV {u}", ylabel=("policy loss (Eq. (60))" if r == 0 else "total loss (Eqs. (60)+(61))")
                   if c == 0 else "", xlabel="training episode" if r == 1 else "")
    _legend_above(fig, [axes[0, 0]], ncol=len(methods_order), fontsize=7)
    fig.tight_layout()
    return fig


def trajectory_figure(traj: Mapping[str, pd.DataFrame], nodes: Mapping[str, Mapping[str, Sequence[float]]],
                      areas: Mapping[str, Sequence], methods_order: Sequence[str]):
    """Fig. 8: the mean trajectory of the UAVs per method over the scene (top view), the seeds' min-max band
    as a thin envelope, one panel per preset."""
    plt = _plt()
    presets = list(traj)
    fig, axes = plt.subplots(1, len(presets), figsize=(PAGE, 3.2), squeeze=False)
    for ax, sc in zip(axes[0], presets):
        (x0, x1), (y0, y1) = areas[sc]
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="C4", lw=0.8,
                                   label="area (C2b)"))
        t = traj[sc]
        for m in methods_order:
            g = t[t.method == m]
            if not len(g):
                continue
            st = _method_style(m)
            ax.plot(g.position_x, g.position_y, color=st["color"], label=st["label"])
            ax.fill_between(g.position_x, g.position_y_min, g.position_y_max, color=st["color"], alpha=0.12, lw=0)
            ax.plot(g.position_x.iloc[0], g.position_y.iloc[0], "o", color=st["color"], ms=3)
        for name, p in nodes[sc].items():
            mk, col = _NODE[name]
            ax.plot(p[0], p[1], mk, ms=7, color=col, label=name)
        ax.set(xlabel="$x$ [m]", ylabel="$y$ [m]", title=f"{sc} preset", aspect="equal")
    _legend_above(fig, [axes[0, 0]], ncol=5, fontsize=7)
    fig.tight_layout()
    return fig


def sweep_figure(kappa: Mapping[str, pd.DataFrame], grid: Mapping[str, pd.DataFrame]):
    """Fig. 9: (a) EE and throughput vs kappa (mean, 95 % CI over seeds); (b) EE over branches x rollout length T
    (one line per T). One row per preset."""
    plt = _plt()
    presets = list(kappa)
    fig, axes = plt.subplots(len(presets), 3, figsize=(PAGE, 2.3 * len(presets)), squeeze=False)
    for i, sc in enumerate(presets):
        k = kappa[sc]
        for j, (col, lab) in enumerate((("ee", "EE [bit/J]"), ("throughput", "throughput [kbit/s]"))):
            ax = axes[i, j]
            ax.errorbar(k.kappa, k[col], yerr=[k[col] - k[f"{col}_ci_low"], k[f"{col}_ci_high"] - k[col]],
                        marker="o", ms=3, capsize=2, color="C0")
            ax.set(xlabel=r"neighbourhood size $\kappa$", ylabel=lab, title=f"(a) {sc}")
        ax = axes[i, 2]
        g = grid[sc]
        for n, (T, gt) in enumerate(g.groupby("T")):
            ax.errorbar(gt.branches, gt.ee, yerr=[gt.ee - gt.ee_ci_low, gt.ee_ci_high - gt.ee], marker="o", ms=3,
                        capsize=2, color=f"C{n}", label=f"$T = {int(T)}$")
        ax.set(xscale="log", xlabel="branches per anchor", ylabel="EE [bit/J]", title=f"(b) {sc}")
        ax.set_xticks(sorted(g.branches.unique()), [str(int(b)) for b in sorted(g.branches.unique())])
        ax.legend(fontsize=6, frameon=False)
    fig.tight_layout()
    return fig


def workflow_figure(stages: Sequence[Mapping[str, str]], stores: Sequence[Mapping[str, str]]):
    """Fig. 3 as a schematic: one box per step of an iteration (``stages``: ``step``, ``name``, ``does``) in a
    loop, and the buffers/model they read and write (``stores``: ``name``, ``what``, ``between``)."""
    import textwrap

    plt = _plt()
    fig, ax = plt.subplots(figsize=(PAGE, 3.0))
    ax.set_axis_off()
    n = len(stages)
    xs = np.linspace(0.1, 0.9, n)
    for x, st in zip(xs, stages):
        does = textwrap.fill(st["does"], 26)
        ax.text(x, 0.66, f"{st['step']}. {st['name']}\n{does}", ha="center", va="center", fontsize=6.5,
                bbox=dict(boxstyle="round,pad=0.4", fc="#e8f0fb", ec="C0"), transform=ax.transAxes)
    for a, b in zip(xs[:-1], xs[1:]):
        ax.annotate("", xy=(b - 0.1, 0.66), xytext=(a + 0.1, 0.66), xycoords="axes fraction",
                    arrowprops=dict(arrowstyle="->", color="0.3"))
    ax.annotate("", xy=(xs[0], 0.9), xytext=(xs[-1], 0.9), xycoords="axes fraction",
                arrowprops=dict(arrowstyle="->", color="0.3", connectionstyle="arc3,rad=0.15"))
    ax.text(0.5, 0.98, "next iteration", ha="center", fontsize=7, color="0.3", transform=ax.transAxes)
    sx = np.linspace(0.2, 0.8, len(stores))
    for x, s in zip(sx, stores):
        ax.text(x, 0.15, f"{s['name']}\n{s['what']}\n({s['between']})", ha="center", va="center", fontsize=6.5,
                bbox=dict(boxstyle="square,pad=0.4", fc="#fdf0e0", ec="C1"), transform=ax.transAxes)
    return fig


def kernels_figure(dist: pd.DataFrame, sweep: pd.DataFrame):
    """Fig. 4 (a): the three kernels p, p_bar, p_hat as a triangle with their distances (median over instances),
    and the distances against the coupling scale of the true dynamics."""
    plt = _plt()
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(PAGE, 2.8), gridspec_kw=dict(width_ratios=[1, 1.3]))
    pts = {"p": (0.5, 0.9), "pbar": (0.1, 0.15), "phat": (0.9, 0.15)}
    names = {"p": r"$p$ (true)", "pbar": r"$\bar{p}$ (networked, $\kappa$-hop)", "phat": r"$\hat{p}$ (learned)"}
    med = dist.median(numeric_only=True)
    for (a, b), col in ((("p", "pbar"), "tv_p_pbar"), (("p", "phat"), "tv_p_phat"), (("pbar", "phat"), "tv_pbar_phat")):
        (x0, y0), (x1, y1) = pts[a], pts[b]
        a0.plot([x0, x1], [y0, y1], color="0.4")
        a0.text((x0 + x1) / 2, (y0 + y1) / 2 + 0.04, f"{med[col]:.3f}", ha="center", fontsize=8)
    for k, (x, y) in pts.items():
        a0.plot(x, y, "o", ms=9, color="C0")
        a0.text(x, y - 0.1 if y < 0.5 else y + 0.06, names[k], ha="center", fontsize=7)
    a0.set(xlim=(-0.1, 1.1), ylim=(-0.05, 1.05), title="mean TV distance (median over instances)")
    a0.set_axis_off()
    for col, lab in (("tv_p_pbar", r"$D(p\|\bar{p})$ dependency bias"), ("tv_p_phat", r"$D(p\|\hat{p})$ model error"),
                     ("tv_pbar_phat", r"$D(\bar{p}\|\hat{p})$")):
        g = sweep.groupby("coupling")[col].median()
        a1.plot(g.index, g.to_numpy(), marker="o", ms=3, label=lab)
    a1.set(xlabel="coupling scale of the true dynamics", ylabel="mean TV distance")
    a1.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    return fig


def table_figure(df: pd.DataFrame, title: str = ""):
    """A table rendered as a figure (one page wide; cells as the DataFrame's strings)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(PAGE, 0.25 * (len(df) + 2)))
    ax.set_axis_off()
    t = ax.table(cellText=df.astype(str).to_numpy(), colLabels=[str(c) for c in df.columns], loc="center",
                 cellLoc="center")
    t.auto_set_font_size(False)
    t.set_fontsize(6)
    t.scale(1, 1.2)
    if title:
        ax.set_title(title, fontsize=8)
    return fig
