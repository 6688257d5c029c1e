"""A verdict for every claim of ``paper/claims.toml``, computed from the runs (never asserted).

For each claim and scenario preset, :func:`evidence` builds the claim's numbers per seed from the run store
(through :mod:`reprolib.paper.section5`), :func:`margin` turns its ``check`` into one signed number (> 0: the
claim's comparison holds on these numbers; in the metric's unit, or relative for ``close``), and
:func:`verdict` bootstraps that margin over seeds (each method's seeds resampled independently, a fixed
generator) for a 95 % interval:

* **holds** - margin > 0 and the interval's lower end > 0;
* **holds only qualitatively** - margin > 0 but the interval reaches 0 or below (or there is one seed);
* **does not hold** - margin <= 0;
* **not checkable** - a qualitative claim, a method without runs (not implemented) or a metric a method
  does not have (a solver's policy loss).

Reductions: a per-seed value first (``stat`` ``final``: the last row; ``mean``/``median``/``std``: over the
rows of that seed; ``each``: every row kept), then the mean over seeds per method (and row).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import section5 as s5
from .claims import load_claims

__all__ = ["VERDICTS", "Verdict", "margin", "evidence", "verdict", "verdict_table", "BOOTSTRAP"]

VERDICTS = ("holds", "holds only qualitatively", "does not hold", "not checkable")
#: Bootstrap resamples and the generator seed (same data -> same interval).
BOOTSTRAP = (2000, 20261216)
_X = {"slot": "row", "kappa": "kappa", "branches": "branches", "rollout_length": "T"}


@dataclass(frozen=True)
class Verdict:
    claim: str
    scenario: str
    verdict: str
    statistic: float
    ci_low: float
    ci_high: float
    tolerance: float
    seeds: int
    results_profile: str
    detail: str

    def row(self) -> dict:
        return dict(self.__dict__)


# ------------------------------------------------------------------------------------------ margins
def _per_seed(values: pd.DataFrame, stat: str) -> tuple[dict, np.ndarray]:
    """``values`` (method, seed, order, value) -> ``({method: [seeds, rows] array}, row keys)`` after ``stat``."""
    v = values.dropna(subset=["value"])
    if stat == "final":
        v = v[v["order"] == v.groupby(["method", "seed"])["order"].transform("max")].assign(order=0)
    elif stat in ("mean", "median", "std"):
        v = v.groupby(["method", "seed"])["value"].agg(stat if stat != "std" else (lambda x: x.std(ddof=0)))
        v = v.reset_index().assign(order=0)
    piv = v.pivot_table(index=["method", "seed"], columns="order", values="value", aggfunc="mean").sort_index(axis=1)
    return {m: piv.loc[m].to_numpy(float) for m in piv.index.get_level_values(0).unique()}, piv.columns.to_numpy()


def _stack(s: dict, ms) -> np.ndarray:
    return np.stack([s[m] for m in ms], axis=0)


def margin(check: dict, wide, better: str, x=None):
    """The signed margin of ``check``; > 0: the comparison holds on these numbers.

    ``wide``: a DataFrame (rows x methods of reduced values; its index is the x of ``trend``/``diminishing``)
    or ``{method: array[..., rows]}`` (a leading batch axis, e.g. bootstrap samples, is kept). ``better``:
    ``"higher"`` or ``"lower"`` (a spread, ``stat = std``, is better when lower whatever the metric). Rows are
    compared one by one and the smallest margin is returned (a claim "at every checkpoint").
    """
    if isinstance(wide, pd.DataFrame):
        out = margin(check, {m: wide[m].to_numpy(float) for m in wide.columns}, better, wide.index.to_numpy(float))
        return float(out)
    kind = check["kind"]
    than = [m + "@than" for m in check.get("than", [])] if "than_where" in check else check.get("than", [])
    sign = -1.0 if (better == "lower" or check.get("stat") == "std") else 1.0
    s = {m: sign * np.asarray(v, float) for m, v in wide.items()}
    if kind == "trend":
        step = (1.0 if check["direction"] == "increasing" else -1.0) * sign
        ms = check.get("methods") or list(s)
        d = step * np.diff(_stack(s, ms), axis=-1)
        return d.min(axis=(0, -1)) if d.shape[-1] else np.nan
    if kind == "diminishing":  # mean gain per unit of x up to the knee minus beyond it
        knee, xs = float(check["knee"]), np.asarray(x, float)
        before, after = np.nonzero(xs <= knee)[0], np.nonzero(xs >= knee)[0]
        if len(before) < 2 or len(after) < 2:
            return np.nan
        y = _stack(s, check.get("methods") or list(s))
        g1 = (y[..., before[-1]] - y[..., before[0]]) / (xs[before[-1]] - xs[before[0]])
        g2 = (y[..., after[-1]] - y[..., after[0]]) / (xs[after[-1]] - xs[after[0]])
        return (g1 - g2).min(axis=0)
    if kind == "faster":
        if np.shape(next(iter(s.values())))[-1] < 2:
            return np.nan  # a gain needs two checkpoints
        gain = {m: v[..., -1] - v[..., 0] for m, v in s.items()}
        return _stack(gain, [check["method"]]).min(0) - _stack(gain, than).max(0)
    if kind == "order":
        seq = _stack(s, check["order"])
        per_row = (seq[:-1] - seq[1:]).min(axis=0)
    elif kind == "best":
        per_row = s[check["method"]] - _stack(s, [m for m in check["among"] if m != check["method"]]).max(0)
    elif kind == "rank":
        others = -np.sort(-_stack(s, [m for m in check["among"] if m != check["method"]]), axis=0)  # descending
        k, me = check["rank"], s[check["method"]]
        terms = ([others[k - 2] - me] if k >= 2 else []) + ([me - others[k - 1]] if k - 1 < len(others) else [])
        per_row = np.min(np.stack(terms), axis=0)
    elif kind == "better":
        per_row = _stack(s, check["methods"]).min(0) - _stack(s, than).max(0)
    elif kind == "close":
        ref, val = np.asarray(wide[check["reference"]], float), np.asarray(wide[check["method"]], float)
        with np.errstate(divide="ignore", invalid="ignore"):
            per_row = np.where(ref != 0, check["rel_tol"] - np.abs(val - ref) / np.abs(ref), np.nan)
    else:
        raise ValueError(f"check kind {kind!r} has no margin")
    return per_row.min(axis=-1) if np.ndim(per_row) and np.shape(per_row)[-1] else np.nan


def _needed(check: dict) -> list[str]:
    out = list(check.get("order", [])) + list(check.get("among", [])) + list(check.get("methods", []))
    out += [m + ("@than" if "than_where" in check else "") for m in check.get("than", [])]
    out += [check[k] for k in ("method", "reference") if k in check]
    return list(dict.fromkeys(out))


def _bootstrap(mats: dict, check: dict, better: str, x) -> tuple[float, float]:
    """2.5 and 97.5 percentiles of the margin with each method's seeds resampled (vectorised)."""
    n, seed = BOOTSTRAP
    rng = np.random.default_rng(seed)
    boot = {}
    for m in sorted(mats):
        a = mats[m]
        idx = rng.integers(0, a.shape[0], size=(n, a.shape[0]))
        with np.errstate(all="ignore"):
            boot[m] = np.nanmean(a[idx], axis=1)  # [n, rows]
    stats = np.asarray(margin(check, boot, better, x), float)
    stats = stats[np.isfinite(stats)]
    if not len(stats):
        return (np.nan, np.nan)
    return (float(np.percentile(stats, 2.5)), float(np.percentile(stats, 97.5)))


def verdict(claim: dict, values: pd.DataFrame | None, better: str, *, scenario: str, results_profile: str,
            unavailable=()) -> Verdict:
    """The verdict of one claim on its per-seed ``values`` (columns ``method, seed, order, value``)."""
    check = claim["check"]
    tol = float(check.get("rel_tol", 0.0))

    def out(v, stat=np.nan, lo=np.nan, hi=np.nan, seeds=0, detail=""):
        return Verdict(claim["id"], scenario, v, stat, lo, hi, tol, seeds, results_profile, detail)

    if check["kind"] == "qualitative":
        return out("not checkable", detail=check["reason"])
    need = _needed(check)
    na = sorted({m.removesuffix("@than") for m in need} & set(unavailable))
    if na:
        return out("not checkable", detail=f"no runs of {', '.join(na)} (not implemented)")
    if values is None or values.empty:
        return out("not checkable", detail="no data for this claim's metric")
    stat = check.get("stat", "each")
    stat = "mean" if stat == "cross_uav_std" else stat
    if check["kind"] in ("trend", "diminishing", "faster"):
        stat = "each"
    have = values.dropna(subset=["value"])
    free = check["kind"] in ("trend", "diminishing")
    want = check.get("methods", []) if free else need
    missing = [m for m in want if m not in set(have["method"])]
    if missing:
        return out("not checkable", detail=f"metric {check['metric']!r} has no values for {', '.join(missing)}")
    if not free:
        have = have[have["method"].isin(need)]
    elif check.get("methods"):
        have = have[have["method"].isin(check["methods"])]
    mats, rows = _per_seed(have, stat)
    with np.errstate(all="ignore"):
        means = {m: np.nanmean(a, axis=0) for m, a in mats.items()}
    keep = np.all([np.isfinite(v) for v in means.values()], axis=0)  # rows every method has
    mats = {m: a[:, keep] for m, a in mats.items()}
    means = {m: v[keep] for m, v in means.items()}
    rows = rows[keep]
    seeds = int(min(a.shape[0] for a in mats.values()))
    detail = "; ".join(f"{m}: {', '.join(f'{v:.4g}' for v in means[m])}" for m in means)
    point = float(margin(check, means, better, rows)) if len(rows) else np.nan
    if not np.isfinite(point):
        return out("not checkable", seeds=seeds, detail=f"margin undefined ({detail})")
    lo, hi = _bootstrap(mats, check, better, rows) if seeds >= 2 else (np.nan, np.nan)
    if point <= 0:
        v = "does not hold"
    elif np.isfinite(lo) and lo > 0:
        v = "holds"
    else:
        v = "holds only qualitatively"
    return out(v, point, lo, hi, seeds, detail)


# ----------------------------------------------------------------------------------------- evidence
def _setting(m: str) -> str:
    from .. import methods

    return methods.get(m).setting


def _long(df: pd.DataFrame, metrics, order: str | None, extra=()) -> pd.DataFrame:
    cols = ["method", "seed", *extra] + ([order] if order else [])
    lf = df.melt(id_vars=cols, value_vars=[m for m in metrics if m in df], var_name="metric", value_name="value")
    lf["order"] = lf[order] if order else 0
    return lf


class _Evidence:
    """Per-source per-seed tables for one profile and preset, loaded once."""

    def __init__(self, profile: str, scenario: str, store=None):
        self.profile, self.scenario, self.store = profile, scenario, store
        self._cache: dict = {}

    def _load(self, label, table):
        key = (label, table)
        if key not in self._cache:
            self._cache[key] = s5.load(label, table, self.profile, self.scenario, self.store)
        return self._cache[key]

    def source(self, label: str) -> tuple[pd.DataFrame, str, list]:
        """``(long values: method, seed, order, metric, value [, setting, uav], results profile, unavailable)``."""
        fn = {"fig:convergence": self._convergence, "fig:comparison": self._comparison, "tab:sota": self._sota,
              "tab:ablation": self._ablation, "fig:q_loss": self._qloss, "fig:traj": self._traj,
              "fig:ablation": self._sweeps}[label]
        key = ("source", label)
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    def _convergence(self):
        L = self._load("fig:convergence", "episodes")
        summ = s5.curve_summary(s5.episode_metrics(L.frame)).rename(columns={"final": "episode_reward"})
        summ["setting"] = summ["method"].map(_setting)
        return _long(summ, ["episode_reward", "episodes_to_90pct", "curve_roughness"], None, ["setting"]), \
            L.profile, L.unavailable

    def _comparison(self):
        fe, L = s5.final_policy_episodes("fig:comparison", self.profile, self.scenario, self.store)
        return _long(fe, ["throughput", "energy", "data_rate", "ee"], "episode"), L.profile, L.unavailable

    def _sota(self):
        E, A = self._load("tab:sota", "episodes"), self._load("tab:sota", "agents")
        ct = s5.checkpoint_table(s5.episode_metrics(E.frame), A.frame, solver_episodes=s5.solver_episodes(
            "tab:sota", self.profile, self.scenario, self.store))
        ct = ct[ct["reached"]]
        return _long(ct, ["policy_loss", "total_loss", "ee", "throughput"], "checkpoint"), E.profile, E.unavailable

    def _ablation(self):
        E, A = self._load("tab:ablation", "episodes"), self._load("tab:ablation", "agents")
        ep = s5.episode_metrics(E.frame)
        last = int(ep.groupby("run")["episode"].max().min()) + 1
        ct = s5.checkpoint_table(ep, A.frame, checkpoints=(last,))
        return _long(ct, ["policy_loss", "total_loss", "ee", "throughput"], None), E.profile, E.unavailable

    def _qloss(self):
        A = self._load("fig:q_loss", "agents")
        a = A.frame.copy()
        a["uav"] = a["agent"] + 1
        per = a.groupby(["method", "seed", "episode"])
        disparity = per["total_loss"].std(ddof=0).rename("value").reset_index()
        sel = a[a["uav"].isin([1, 5, 10])]
        lf = _long(sel, ["policy_loss", "total_loss"], "episode", ["uav"])
        mean_curve = sel.groupby(["method", "seed", "episode"])["total_loss"].mean().reset_index()
        speed = []
        for (m, s), g in mean_curve.groupby(["method", "seed"]):
            sm = s5.smooth(g["total_loss"], s5.smoothing_window(len(g)))
            speed.append({"method": m, "seed": s, "value": s5.episodes_to_90pct(g["episode"], sm)})
        sp = pd.DataFrame(speed).assign(metric="episodes_to_90pct", order=0, uav=1)
        dis = disparity.assign(metric="total_loss@cross_uav", order=disparity["episode"])
        return pd.concat([lf, sp, dis], ignore_index=True), A.profile, A.unavailable

    def _traj(self):
        S = self._load("fig:traj", "slots")
        tm = s5.trajectory_measures(S.frame)
        return _long(tm, ["mean_turn_angle", "excess_path_length"], "uav"), S.profile, S.unavailable

    def _sweeps(self):
        from ..experiments.grid import _FULL

        E = self._load("fig:ablation", "episodes")
        ep = s5.episode_metrics(E.frame)
        _, per = s5.sweep_summary(ep, ["kappa", "branches", "T"])
        kappa0 = per[(per["branches"] == _FULL["branches"]) & (per["T"] == _FULL["T"])].assign(x=per["kappa"])
        full_k = int(per["kappa"].mode().iloc[0]) if len(per) else 1
        rest = per[per["kappa"] == full_k]
        parts = [kappa0.assign(axis="kappa"),
                 rest[rest["T"] == _FULL["T"]].assign(axis="branches", x=rest["branches"]),
                 rest[rest["branches"] == _FULL["branches"]].assign(axis="T", x=rest["T"])]
        lf = pd.concat([_long(p.assign(method="ours-mb"), ["ee", "throughput", "curve_roughness"], "x", ["axis"])
                        for p in parts if len(p)], ignore_index=True)
        return lf, E.profile, E.unavailable


def evidence(claim: dict, ev: _Evidence) -> tuple[pd.DataFrame | None, str, list]:
    """The per-seed values of ``claim``'s metric (``where`` / ``than_where`` applied) from the store."""
    check = claim["check"]
    if check["kind"] == "qualitative":
        return None, "", []
    values, rp, na = ev.source(claim["source"])
    metric = check["metric"]
    if check.get("stat") == "cross_uav_std":
        metric = f"{metric}@cross_uav"
    v = values[values["metric"] == metric]
    if claim["source"] == "fig:ablation":
        v = v[v["axis"] == _X[check["x"]]]
    if claim["source"] == "fig:q_loss" and metric != "episodes_to_90pct" and "where" in check and "uav" in v:
        v = v[v["uav"].isin(check["where"]["uav"])]
        v = v.groupby(["method", "seed", "order"], as_index=False)["value"].mean()  # mean over the UAVs per row
    def where(df, w):
        for col, want in (w or {}).items():
            if col in df and col != "uav":
                df = df[df[col].isin(want if isinstance(want, list) else [want])]
        return df
    chosen = where(v, check.get("where"))
    if "than_where" in check:
        other = where(v, check["than_where"])
        other = other[other["method"].isin(check["than"])].assign(method=lambda d: d["method"] + "@than")
        chosen = pd.concat([chosen, other], ignore_index=True)
    return chosen[["method", "seed", "order", "value"]], rp, na


def verdict_table(profile: str, scenarios=("paper", "coupled"), store=None, claims: dict | None = None) -> pd.DataFrame:
    """One verdict per (claim, preset) for every claim of claims.toml (columns of :class:`Verdict` + text)."""
    from ..experiments import MissingRunsError

    claims = load_claims() if claims is None else claims
    better = {m["id"]: m["better"] for m in claims["metrics"]}
    rows = []
    for sc in scenarios:
        ev = _Evidence(profile, sc, store)
        for c in claims["claims"]:
            try:
                values, rp, na = evidence(c, ev)
                v = verdict(c, values, better.get(c["check"].get("metric"), "higher"), scenario=sc,
                            results_profile=rp, unavailable=na)
            except MissingRunsError as e:
                v = Verdict(c["id"], sc, "not checkable", np.nan, np.nan, np.nan,
                            float(c["check"].get("rel_tol", 0.0)), 0, "", f"runs missing: {str(e).splitlines()[0]}")
            rows.append({**v.row(), "source": c["source"], "kind": c["check"]["kind"],
                         "metric": c["check"].get("metric", ""), "holds_in_paper": c.get("holds_in_paper"),
                         "text": c["text"]})
    return pd.DataFrame(rows)
