"""Section V from the run store: what the results notebooks (10-16) load and how they reduce it.

The notebooks never train: they call :func:`load` (one tidy table over the runs a paper label needs, from
:func:`reprolib.experiments.load`) and the reductions below, then plot with :mod:`reprolib.plotting` and
assert on the reduced data. Conventions shared by every result:

* **which results**: a notebook run with profile ``smoke`` reads the committed smoke runs (``paper/results/smoke``;
  the test run recomputes the stale ones, as does ``reprolib runs run --profile smoke``); ``quick`` reads the committed quick runs;
  ``paper`` reads the committed paper-profile runs of a label when all of them exist and otherwise the
  committed quick runs (:data:`RESULTS_PROFILES`); the profile actually read is in every caption, manifest
  entry and in ``paper/REPORT.md``;
* **units** as in ``paper/claims.toml``: throughput and data rate in kbit/s (system totals per second of the
  mission, erratum ``metrics-definitions``), energy in kJ per mission, EE in bit/J;
* **uncertainty**: mean over seeds with a Student-t 95 % interval (:func:`mean_ci`);
* **smoothing**: a trailing moving average over :func:`smoothing_window` training records (5 % of a run).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..validation import ConfigError

__all__ = ["RESULTS_PROFILES", "METRIC_COLUMNS", "Loaded", "results_profile", "load", "episode_metrics",
           "smoothing_window", "smooth", "mean_ci", "curve_summary", "episodes_to_90pct", "curve_roughness",
           "convergence_curves", "final_episodes", "checkpoint_table", "CHECKPOINTS", "agent_losses",
           "trajectory_measures", "mean_trajectories", "sweep_summary", "side_by_side",
           "evaluation_metrics", "final_policy_episodes", "solver_episodes", "presets", "ensure_runs",
           "zero_action_returns", "reference_levels"]

#: Results profiles read by a notebook run of each profile, first found first (see the module docstring).
RESULTS_PROFILES = {"smoke": ("smoke",), "quick": ("quick",), "paper": ("paper", "quick")}
#: Table III's row labels: training checkpoints (erratum ``table3-time-slots``: after r training episodes).
CHECKPOINTS = (0, 100, 200, 300, 400, 500)
#: The metrics of Section V and their columns after :func:`episode_metrics` (units of claims.toml).
METRIC_COLUMNS = {"episode_reward": "", "ee": "bit/J", "throughput": "kbit/s", "data_rate": "kbit/s",
                  "energy": "kJ"}
#: Fraction of a learning curve averaged by :func:`smooth`.
SMOOTHING_FRACTION = 0.05


@dataclass
class Loaded:
    """A label's runs as one table, and where they came from."""

    frame: pd.DataFrame
    label: str
    profile: str            # the results profile read
    scenario: str
    unavailable: list = field(default_factory=list)  # method ids the label names that have no runs
    runs: int = 0

    def note(self) -> str:
        """One line for captions: results profile, runs, seeds and methods without runs."""
        seeds = sorted(int(x) for x in self.frame["seed"].unique()) if "seed" in self.frame else []
        na = f"; not available: {', '.join(self.unavailable)}" if self.unavailable else ""
        return f"{self.profile}-profile runs, {self.scenario} preset, {self.runs} runs, seeds {seeds}{na}"


def _implemented(label: str, profile: str, scenario: str, only=None) -> tuple[list[str], list[str]]:
    """``(implemented, not implemented)`` method ids of ``label``'s runs (of the ids ``only``, if given)."""
    from .. import methods
    from ..experiments.grid import specs

    ids = [m for m in dict.fromkeys(s.method for s in specs(label, profile, scenario)) if only is None or m in only]
    have = [m for m in ids if methods.get(m).implemented]
    return have, [m for m in ids if m not in have]


def results_profile(label: str, profile: str, scenario: str, store=None, methods=None) -> str:
    """The results profile a notebook run of ``profile`` reads for ``label`` (:data:`RESULTS_PROFILES`): the
    first with every (implemented) run of the label, or of its ``methods`` only.

    Raises
    ------
    MissingRunsError
        No candidate profile has every (implemented) run of the label; the message names the command.
    """
    from ..experiments import MissingRunsError, RunStore
    from ..experiments.grid import specs
    from ..experiments.results import command_for

    if profile not in RESULTS_PROFILES:
        raise ConfigError(f"profile = {profile!r} is invalid: must be one of {', '.join(RESULTS_PROFILES)}")
    st = store if isinstance(store, RunStore) else RunStore(store)
    for rp in RESULTS_PROFILES[profile]:
        have, _ = _implemented(label, rp, scenario, methods)
        todo = [s for s in specs(label, rp, scenario) if s.method in have]
        if all(st.state(s) in ("done", "stale") for s in todo):
            return rp
    cmds = " or ".join(command_for(label, rp, scenario) for rp in RESULTS_PROFILES[profile])
    which = f" of {', '.join(methods)}" if methods else ""
    raise MissingRunsError(f"no complete set of runs{which} for {label} ({scenario}) among the profiles "
                           f"{', '.join(RESULTS_PROFILES[profile])}; compute them with {cmds}")


def load(label: str, table: str, profile: str, scenario: str, store=None, stale: str = "warn",
         methods=None) -> Loaded:
    """Every implemented run of ``label`` (of its ``methods`` only, if given) from the results profile of
    ``profile`` (:func:`results_profile`)."""
    from ..experiments import load as _load

    rp = results_profile(label, profile, scenario, store, methods)
    have, missing = _implemented(label, rp, scenario, methods)
    df = _load(label, table, profile=rp, scenario=scenario, methods=have, store=store, stale=stale)
    return Loaded(df, label, rp, scenario, missing, int(df["run"].nunique()) if len(df) else 0)


# ------------------------------------------------------------------------------------------- metrics
def _horizon(scenario: str) -> float:
    from ..scenario import Scenario

    return Scenario.preset(scenario).horizon


def episode_metrics(df: pd.DataFrame) -> pd.DataFrame:
    """Add the Section V metrics (:data:`METRIC_COLUMNS`) to learner or solver episode records.

    Learner rows carry episode sums (``throughput_bits``, ``offloaded_bits``, ``energy_total_j``) and
    ``ee_bits_per_j``; solver traces carry rates (``throughput_bps``, ``data_rate_bps``), ``energy_j`` and
    ``ee``. Rates are system totals per second of the mission T = N delta_t of the row's preset.
    """
    out = df.copy()
    T = out["scenario"].map(lambda s: _horizon(s)) if "scenario" in out else 100.0

    def col(*names):
        for n in names:
            if n in out:
                return pd.to_numeric(out[n], errors="coerce")
        return pd.Series(np.nan, index=out.index)

    learner = col("throughput_bits").notna()
    out["episode_reward"] = col("return")
    out["ee"] = col("ee_bits_per_j").where(learner, col("ee"))
    out["throughput"] = (col("throughput_bits") / T).where(learner, col("throughput_bps")) / 1e3
    out["data_rate"] = (col("offloaded_bits") / T).where(learner, col("data_rate_bps")) / 1e3
    out["energy"] = col("energy_total_j").where(learner, col("energy_j")) / 1e3
    return out


def smoothing_window(n: int) -> int:
    """Records averaged by :func:`smooth` for a curve of ``n`` records: 5 % of it, at least 1."""
    return max(1, int(round(SMOOTHING_FRACTION * n)))


def smooth(y, window: int) -> np.ndarray:
    """Trailing moving average (the first ``window - 1`` points average what exists so far)."""
    s = pd.Series(np.asarray(y, dtype=float))
    return s.rolling(window, min_periods=1).mean().to_numpy()


def mean_ci(values, level: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t ``level`` interval of ``values`` (NaN dropped; one value: the interval is NaN)."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return (np.nan, np.nan, np.nan)
    m = float(x.mean())
    if len(x) < 2:
        return (m, np.nan, np.nan)
    h = float(stats.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return (m, m - h, m + h)


def episodes_to_90pct(episodes, curve) -> float:
    """First episode at which the (smoothed) curve has covered 90 % of the way from its first to its last value.

    The ``episodes_to_90pct`` measure of claims.toml; NaN for a flat curve (no way to cover).
    """
    y = np.asarray(curve, dtype=float)
    e = np.asarray(episodes, dtype=float)
    span = y[-1] - y[0]
    if len(y) < 2 or not np.isfinite(span) or span == 0:
        return np.nan
    hit = np.nonzero(np.sign(span) * (y - (y[0] + 0.9 * span)) >= 0)[0]
    return float(e[hit[0]])


def curve_roughness(curve) -> float:
    """Standard deviation of the first differences divided by the curve's range (claims.toml's ``curve_roughness``)."""
    y = np.asarray(curve, dtype=float)
    rng = np.nanmax(y) - np.nanmin(y) if len(y) else np.nan
    if len(y) < 3 or not rng > 0:
        return np.nan
    return float(np.std(np.diff(y), ddof=1) / rng)


def curve_summary(ep: pd.DataFrame, metric: str = "episode_reward") -> pd.DataFrame:
    """Per (method, seed): final smoothed value, episodes to 90 %, roughness of the raw curve, window."""
    rows = []
    for (m, s), g in ep.sort_values("episode", kind="stable").groupby(["method", "seed"]):  # rows by method, seed
        y = g[metric].to_numpy(float)
        w = smoothing_window(len(y))
        sm = smooth(y, w)
        rows.append({"method": m, "seed": s, "final": sm[-1], "episodes_to_90pct": episodes_to_90pct(g["episode"], sm),
                     "curve_roughness": curve_roughness(y), "window": w, "records": len(y)})
    return pd.DataFrame(rows)


def convergence_curves(ep: pd.DataFrame, metric: str = "episode_reward") -> pd.DataFrame:
    """Smoothed learning curves: per (method, episode) the mean over seeds and its 95 % interval."""
    parts = []
    for (m, s), g in ep.sort_values("episode").groupby(["method", "seed"], sort=False):
        w = smoothing_window(len(g))
        parts.append(pd.DataFrame({"method": m, "seed": s, "episode": g["episode"].to_numpy(),
                                   "value": smooth(g[metric], w), "window": w}))
    cur = pd.concat(parts, ignore_index=True)
    rows = []
    for (m, e), g in cur.groupby(["method", "episode"], sort=False):
        mean, lo, hi = mean_ci(g["value"])
        rows.append({"method": m, "episode": e, "mean": mean, "ci_low": lo, "ci_high": hi, "seeds": len(g),
                     "window": int(g["window"].iloc[0])})
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- final policies (Fig. 6)
def final_episodes(slots: pd.DataFrame) -> pd.DataFrame:
    """Per-episode metrics of the final policy's (or plan's) evaluation episodes, one row per (method, seed, episode).

    ``slots``: per-(episode, slot, agent) evaluation records with ``throughput_bits``, ``data_rate_bps``,
    ``energy_total_j`` (learners; the last evaluation of each run is kept) or a solver's ``evaluations`` table.
    """
    df = slots
    if "episode" in df:
        last = df.groupby("run")["episode"].transform("max")
        df = df[df["episode"] == last]
    rows = []
    for (m, s, e, sc), g in df.groupby(["method", "seed", "episode", "scenario"], sort=False):
        T = _horizon(sc)
        bits = g["throughput_bits"].sum()
        energy = g["energy_total_j"].sum()
        rows.append({"method": m, "seed": s, "episode": e, "scenario": sc, "throughput": bits / T / 1e3,
                     "data_rate": g["data_rate_bps"].sum() / len(g["slot"].unique()) / 1e3 if "slot" in g else np.nan,
                     "energy": energy / 1e3, "ee": bits / energy if energy > 0 else np.nan})
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------ checkpoints (Table III)
def checkpoint_table(ep: pd.DataFrame, agents: pd.DataFrame, checkpoints=CHECKPOINTS,
                     solver_episodes: pd.DataFrame | None = None) -> pd.DataFrame:
    """Metrics at training checkpoints (erratum ``table3-time-slots``), per (method, seed, checkpoint).

    Checkpoint ``r`` averages the training records of the :func:`smoothing_window` records up to ``r``
    training episodes (``r = 0``: the first window); a checkpoint beyond a run's training is left out
    (``reached`` False). Losses are means over UAVs of ``agents``. A solver is not trained: its final plan is
    reported at every checkpoint (``trained`` False): the mean over ``solver_episodes`` (its held-out evaluation
    episodes, :func:`evaluation_metrics`) when given, else the last row of its iteration trace (model channels).
    """
    rows = []
    for (m, s), g in ep.sort_values("episode").groupby(["method", "seed"], sort=False):
        a = agents[(agents["method"] == m) & (agents["seed"] == s)]
        loss = a.groupby("episode")[["policy_loss", "total_loss"]].mean()
        trained = g["episode_reward"].notna().any()
        w = smoothing_window(len(g))
        done = g["episode"].to_numpy() + 1  # training episodes completed by each record
        for r in checkpoints:
            row = {"method": m, "seed": s, "checkpoint": r, "trained": bool(trained)}
            if not trained:
                held = None if solver_episodes is None else \
                    solver_episodes[(solver_episodes["method"] == m) & (solver_episodes["seed"] == s)]
                sel = held if held is not None and len(held) else g.iloc[[-1]]
                ls = pd.DataFrame({"policy_loss": [np.nan], "total_loss": [np.nan]})
                row["reached"] = True
            else:
                k = int(np.searchsorted(done, max(r, 1), side="left"))
                row["reached"] = bool(k < len(g) and done[k] >= r) and (r <= done[-1])
                if not row["reached"]:
                    rows.append(row)
                    continue
                lo = max(0, k - w + 1) if r > 0 else 0
                hi = k + 1 if r > 0 else w
                sel = g.iloc[lo:hi]
                ls = loss.reindex(sel["episode"])
            for c in ("policy_loss", "total_loss"):
                row[c] = float(ls[c].mean()) if len(ls) else np.nan
            for c in ("ee", "throughput", "data_rate", "energy"):
                row[c] = float(sel[c].mean())
            rows.append(row)
    return pd.DataFrame(rows)


def side_by_side(ours: pd.DataFrame, paper: pd.DataFrame, index, metrics, digits: int = 3) -> pd.DataFrame:
    """Cells ``"paper | mean ± half-CI"`` per (index..., metric) from per-seed ``ours`` and the paper's values.

    ``ours``: per-seed rows with ``index`` columns and metric columns; ``paper``: claims.toml values with
    ``index`` columns, ``metric`` and ``value``. A method without runs shows ``n/a``.
    """
    out = []
    keys = ours[index].drop_duplicates() if len(ours) else pd.DataFrame(columns=index)
    allkeys = pd.concat([keys, paper[index]]).drop_duplicates()
    for _, k in allkeys.iterrows():
        sel = ours
        psel = paper
        for c in index:
            sel = sel[sel[c] == k[c]] if len(sel) else sel
            psel = psel[psel[c] == k[c]]
        row = {c: k[c] for c in index}
        for met in metrics:
            pv = psel[psel["metric"] == met]["value"]
            p = f"{pv.iloc[0]:g}" if len(pv) else "-"
            vals = sel[met] if (len(sel) and met in sel) else pd.Series([], dtype=float)
            mean, lo, hi = mean_ci(vals)
            if not np.isfinite(mean):
                r = "n/a"
            elif np.isfinite(hi):
                r = f"{mean:.{digits}g} ± {(hi - lo) / 2:.2g}"
            else:
                r = f"{mean:.{digits}g}"
            row[met] = f"{p} | {r}"
            row[f"{met}_paper"] = float(pv.iloc[0]) if len(pv) else np.nan
            row[f"{met}_mean"], row[f"{met}_ci_low"], row[f"{met}_ci_high"] = mean, lo, hi
        out.append(row)
    return pd.DataFrame(out)


# ------------------------------------------------------------------------------------- losses (Fig. 7)
def agent_losses(agents: pd.DataFrame, uavs=(1, 5, 10)) -> pd.DataFrame:
    """Policy and total loss of the paper's UAVs (1-based ids ``uavs``) per (method, seed, episode)."""
    a = agents[agents["agent"].isin([u - 1 for u in uavs])].copy()
    a["uav"] = a["agent"] + 1
    return a[["method", "seed", "episode", "uav", "policy_loss", "total_loss"]]


# -------------------------------------------------------------------------------- trajectories (Fig. 8)
def _final_slots(slots: pd.DataFrame) -> pd.DataFrame:
    last = slots.groupby("run")["episode"].transform("max")
    return slots[slots["episode"] == last].sort_values(["run", "agent", "slot"])


def trajectory_measures(slots: pd.DataFrame) -> pd.DataFrame:
    """Per (method, seed, UAV): ``mean_turn_angle`` [rad] and ``excess_path_length`` of the evaluated trajectory.

    The zigzag measures of claims.toml: the mean angle between consecutive horizontal displacements (moves
    shorter than 1 mm are skipped: they have no direction) and the flown horizontal path length over the
    straight-line distance from the first to the last position, minus one.
    """
    rows = []
    for (m, s, u), g in _final_slots(slots).groupby(["method", "seed", "agent"], sort=False):
        xy = g[["position_x", "position_y"]].to_numpy(float)
        d = np.diff(xy, axis=0)
        step = np.hypot(d[:, 0], d[:, 1])
        moving = d[step > 1e-3]
        if len(moving) >= 2:
            a, b = moving[:-1], moving[1:]
            cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
            turn = float(np.mean(np.arctan2(np.abs(cross), (a * b).sum(1))))  # exact near 0 (unlike arccos)
        else:
            turn = np.nan
        straight = float(np.hypot(*(xy[-1] - xy[0])))
        excess = float(step.sum() / straight - 1) if straight > 1e-6 else np.nan
        rows.append({"method": m, "seed": s, "uav": int(u) + 1, "mean_turn_angle": turn,
                     "excess_path_length": excess, "path_length_m": float(step.sum())})
    return pd.DataFrame(rows)


def mean_trajectories(slots: pd.DataFrame) -> pd.DataFrame:
    """Per (method, slot): the mean position of the UAVs, averaged over seeds, with the seeds' min-max band."""
    fs = _final_slots(slots)
    per_seed = fs.groupby(["method", "seed", "slot"], sort=False)[["position_x", "position_y"]].mean().reset_index()
    g = per_seed.groupby(["method", "slot"], sort=False)
    out = g[["position_x", "position_y"]].mean()
    for c in ("position_x", "position_y"):
        out[f"{c}_min"] = g[c].min()
        out[f"{c}_max"] = g[c].max()
    out["seeds"] = g.size()
    return out.reset_index()


# ------------------------------------------------------------------------------------ sweeps (Fig. 9)
def sweep_summary(ep: pd.DataFrame, by, metrics=("ee", "throughput")) -> pd.DataFrame:
    """Final smoothed ``metrics`` per run, then mean and 95 % interval over seeds per value of ``by``.

    Also the ``curve_roughness`` of each run's return curve (claim ``param-kappa-oscillation``).
    """
    by = [by] if isinstance(by, str) else list(by)
    per = []
    for run, g in ep.sort_values("episode").groupby("run", sort=False):
        w = smoothing_window(len(g))
        row = {c: g[c].iloc[0] for c in by} | {"seed": g["seed"].iloc[0], "run": run}
        for met in metrics:
            row[met] = smooth(g[met], w)[-1]
        row["curve_roughness"] = curve_roughness(g["episode_reward"])
        per.append(row)
    per = pd.DataFrame(per)
    rows = []
    for key, g in per.groupby(by, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        row = dict(zip(by, key)) | {"seeds": len(g)}
        for met in (*metrics, "curve_roughness"):
            row[met], row[f"{met}_ci_low"], row[f"{met}_ci_high"] = mean_ci(g[met])
        rows.append(row)
    return pd.DataFrame(rows), per


# ------------------------------------------------------------------------------------- run sets
def presets(profile: str) -> tuple[str, ...]:
    """Scenario presets a results notebook shows: both (``paper``, ``coupled``); the smoke profile (CI) only
    ``paper`` (the code path is the same loop; the smoke run set stays small)."""
    from ..experiments.grid import SCENARIOS

    return ("paper",) if profile == "smoke" else tuple(SCENARIOS)


def ensure_runs(profile: str = "smoke", scenarios=None, store=None, jobs: int = 2, timeout: float = 3600.0) -> list:
    """Compute the missing, interrupted or stale runs of every Section V label (the CI smoke run set).

    Several processes may call it at once (pytest-xdist workers): one computes under a lock in the store
    root, the others wait and then find the runs done. Returns the summaries of :func:`run_specs`.
    """
    from ..experiments import RunStore, run_hash
    from ..experiments.execute import run_specs
    from ..experiments.grid import make_grid
    from ..provenance import file_lock

    scenarios = presets(profile) if scenarios is None else tuple(scenarios)
    st = store if isinstance(store, RunStore) else RunStore(store)
    every = [s for v in make_grid(profile, scenarios).values() for s in v]
    distinct = list({run_hash(s): s for s in every}.values())
    root = st.base(distinct[0])
    root.mkdir(parents=True, exist_ok=True)
    with file_lock(root / ".ensure.lock", timeout=timeout):
        todo = [s for s in distinct if st.state(s) in ("missing", "partial", "stale")]
        return run_specs(todo, st, jobs=jobs, progress=False) if todo else []


# ------------------------------------------------------------------- held-out evaluations (schema 2)
def evaluation_metrics(ev: pd.DataFrame, final_only: bool = True, action: str | None = "mode") -> pd.DataFrame:
    """Per-episode Section V metrics of the run store's ``evaluations`` table (one row per held-out episode).

    Learner rows (episode sums ``throughput_bits``, ``offloaded_bits``, ``energy_total_j``; ``policy_episode``
    = the training episode the evaluated policy followed) and solver rows (the final plan's rates
    ``throughput_bps``, ``data_rate_bps``) get ``throughput``, ``data_rate`` [kbit/s], ``energy`` [kJ] and ``ee``
    [bit/J]. ``final_only``: keep each run's last policy (a solver has one plan). ``action``: keep the
    ``"mode"`` (deterministic; the Section V default) or ``"sampled"`` evaluations (learners; solvers and
    off-policy actors only have ``"mode"``), None: both (schema >= 3; earlier tables are all mode).
    """
    df = ev.copy()
    if action is not None and "action" in df:
        df = df[df["action"] == action]
    if final_only and "policy_episode" in df:
        pe = df["policy_episode"].fillna(-1)
        df = df[pe == pe.groupby(df["run"]).transform("max")]
    T = df["scenario"].map(_horizon)

    def col(name):
        return pd.to_numeric(df[name], errors="coerce") if name in df else pd.Series(np.nan, index=df.index)

    learner = col("throughput_bits").notna()
    df["throughput"] = (col("throughput_bits") / T).where(learner, col("throughput_bps")) / 1e3
    df["data_rate"] = (col("offloaded_bits") / T).where(learner, col("data_rate_bps")) / 1e3
    df["energy"] = col("energy_total_j") / 1e3
    df["ee"] = col("ee_bits_per_j")
    return df.reset_index(drop=True)


def final_policy_episodes(label: str, profile: str, scenario: str, store=None, methods=None):
    """``(per-episode metrics of the final policies or plans, Loaded)`` for ``label``: the held-out
    ``evaluations`` when the store records them (schema >= 2), else the last in-training evaluation episode
    of each run (``slots``; one episode per run)."""
    from ..experiments.store import TABLES

    if "evaluations" in TABLES:
        L = load(label, "evaluations", profile, scenario, store, methods=methods)
        df = evaluation_metrics(L.frame)
    else:
        L = load(label, "slots", profile, scenario, store, methods=methods)
        df = final_episodes(L.frame)
    return df[["method", "seed", "episode", "scenario", "throughput", "data_rate", "energy", "ee"]], L


def solver_episodes(label: str, profile: str, scenario: str, store=None) -> pd.DataFrame | None:
    """The solvers' final plans on the held-out episodes (:func:`final_policy_episodes`), or None before schema 2."""
    from .. import methods
    from ..experiments.store import TABLES

    if "evaluations" not in TABLES:
        return None
    df, _ = final_policy_episodes(label, profile, scenario, store)
    return df[df["method"].map(lambda m: not methods.get(m).learned)]


def zero_action_returns(scenario: str, env_seeds, env_options=None) -> np.ndarray:
    """Returns of the constant zero action on the episodes of ``env_seeds`` (one batch of the UAV core).

    The zero action is what an untrained Gaussian policy's mode (its mean) starts at: every UAV hovers,
    every RIS element takes the phase in the middle of its range and the offloading shares sit at their
    midpoint (``paper/investigations/coupled-vs-random.md``). Episodes, seeding and the return (Eq. (49),
    summed over UAVs and slots) are those of the random and straight-line references that every run stores
    (:func:`reprolib.learners.policy.reference_table`), so the three levels are comparable episode by episode.
    """
    from ..learners.policy import _copy_seeds, _episode_returns  # the references' own episode loop and seeding
    from ..learners.train import make_uav_core
    from ..scenario import Scenario

    seeds = [int(x) for x in env_seeds]
    if not seeds:
        raise ConfigError("env_seeds = [] is invalid: need at least one environment seed")
    core = make_uav_core(len(seeds), 0, Scenario.preset(scenario), **dict(env_options or {}))
    zero = np.zeros((core.batch, core.num_agents, core.act_dim), np.float32)
    return _episode_returns(core, lambda _obs: zero, _copy_seeds(seeds))


def reference_levels(ev: pd.DataFrame, scenario: str, profile: str) -> dict[str, float]:
    """Mean return of the reference policies over the held-out episodes of an ``evaluations`` table.

    ``random`` and ``straight line`` are the stored ``random_return`` / ``straight_line_return`` (each env
    seed counted once); ``zero action`` is :func:`zero_action_returns` on the same env seeds under the env
    options of the results ``profile``. Used as horizontal reference lines of Fig. 5 and in notebook 11.
    """
    from ..profiles import get_profile

    one = ev.drop_duplicates("env_seed").sort_values("env_seed")
    zero = zero_action_returns(scenario, one["env_seed"], get_profile(profile).env_options)
    return {"random": float(one["random_return"].mean()),
            "straight line": float(one["straight_line_return"].mean()),
            "zero action": float(np.mean(zero))}
