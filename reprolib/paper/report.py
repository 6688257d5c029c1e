"""``paper/REPORT.md``: the reproduction report, generated from the claim verdicts and the run store.

:func:`write` is called by the claims notebook (18): with the paper profile it writes ``paper/REPORT.md``,
with the others ``<figures dir>/REPORT.md`` (the committed report only ever comes from the committed results).
Every number in the report names the notebook that computes it and the run directories it comes from.
"""
from __future__ import annotations

import os
import platform
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd

from ..provenance import atomic_write_text, repo_root
from .claims import load_claims, table_values
from .index import SECTIONS

__all__ = ["write", "render", "runs_summary", "label_notebook", "finished_runs"]


def label_notebook(label: str) -> str:
    """The notebook (``NN_*``) that regenerates a paper label, from :data:`reprolib.paper.index.SECTIONS`."""
    from ..reproduce import discover_notebooks

    for s in SECTIONS:
        if label in s["labels"]:
            have = [p.name for p in discover_notebooks(repo_root() / "notebooks") if p.name.startswith(s["notebook"] + "_")]
            return have[0] if have else f"{s['notebook']}_*"
    return "?"


def _count(v) -> str:
    """A count for the report (a column holding blanks comes back from pandas as float: 5.0 -> "5")."""
    return str(int(v)) if isinstance(v, float) and v.is_integer() else str(v)


def runs_summary(vt: pd.DataFrame, store=None, profile: str = "paper") -> tuple[pd.DataFrame, dict]:
    """Per (label, preset): results profile, runs, seeds, training seconds and run directories (for a label without
    a complete set: how many runs of each results profile of ``profile`` are done); and the code versions."""
    from ..experiments import RunStore
    from ..experiments.grid import specs
    from ..experiments.store import EQUIVALENCE_FILE, spec_code_version
    from . import section5 as s5

    st = store if isinstance(store, RunStore) else RunStore(store)
    rows, versions, seen = [], defaultdict(int), set()
    for (label, sc), g in vt.groupby(["source", "scenario"]):
        rp = g["results_profile"].replace("", np.nan).dropna()
        if not len(rp):  # no complete set in any results profile: say how far each one is
            done = {p: (sum(st.state(s) == "done" for s in specs(label, p, sc)), len(specs(label, p, sc)))
                    for p in s5.RESULTS_PROFILES[profile]}
            rows.append({"label": label, "scenario": sc, "profile": "none complete", "runs": 0,
                         "progress": ", ".join(f"{p} {d} of {n} done" for p, (d, n) in done.items())})
            continue
        rp = rp.iloc[0]
        have, na = s5._implemented(label, rp, sc)
        sp = [s for s in specs(label, rp, sc) if s.method in have]
        metas = [st.meta(s) for s in sp]
        secs = sum((m or {}).get("timing", {}).get("seconds") or (m or {}).get("timing", {}).get("call_seconds") or 0
                   for m in metas)
        for s, m in zip(sp, metas):
            if m and st.path(s) not in seen:
                seen.add(st.path(s))
                cv = m["code_version"]
                versions[cv if cv == spec_code_version(s) else
                         f"{cv} (earlier code of {s.method}, accepted by `reprolib runs revalidate`: "
                         f"{EQUIVALENCE_FILE} in the store root)" if st.is_current(s, m) else f"{cv} (stale)"] += 1
        base = st.base(sp[0]) if sp else Path()
        rel = os.path.relpath(base, repo_root()) if sp else ""
        rows.append({"label": label, "scenario": sc, "profile": rp, "runs": len({st.path(s) for s in sp}),
                     "seeds": len({s.seed for s in sp}), "train_seconds": round(secs, 1),
                     "not_available": ", ".join(na), "directory": f"{rel}/{rp}/{sc}/<hash>",
                     "hashes": " ".join(sorted({st.path(s).name[:8] for s in sp}))})
    return pd.DataFrame(rows), dict(versions)


def finished_runs(profile: str = "paper", store=None) -> pd.DataFrame:
    """Every finished (current-code) run of ``profile`` in the store, also of labels not yet complete.

    One row per run directory: method, preset, seed, training seconds, and the mean held-out return of the
    final policy's mode and sampled actions next to the random and straight-line references of the same
    episodes (the run's ``evaluations`` table). What the report shows of a profile before its grid is complete.
    """
    from ..experiments import RunStore
    from ..experiments.grid import make_grid
    from ..experiments.store import run_hash

    st = store if isinstance(store, RunStore) else RunStore(store)
    rows, seen = [], set()
    for spec_list in make_grid(profile).values():
        for s in spec_list:
            h = run_hash(s)
            if h in seen or st.state(s) != "done":
                continue
            seen.add(h)
            ev = st.read(s, "evaluations")
            if len(ev) and "policy_episode" in ev:  # a learner's final policy (a solver has one plan)
                ev = ev[ev["policy_episode"].fillna(-1) == ev["policy_episode"].fillna(-1).max()]
            act = ev["action"] if "action" in ev else pd.Series("mode", index=ev.index)
            # a solver's plan has no return (it is not scored by the env's reward), only the plan's metrics
            ret = ev.groupby(act)["return"].mean() if "return" in ev else pd.Series(dtype=float)
            timing = (st.meta(s) or {}).get("timing", {})
            rows.append({"method": s.method, "scenario": s.scenario, "seed": s.seed,
                         "overrides": ", ".join(f"{k}={v}" for k, v in s.method_overrides + s.profile_overrides),
                         "train_seconds": timing.get("seconds", timing.get("solver_seconds")),
                         "mode": ret.get("mode", np.nan), "sampled": ret.get("sampled", np.nan),
                         "ee": ev.loc[act == "mode", "ee_bits_per_j"].mean() if "ee_bits_per_j" in ev else np.nan,
                         "random": ev["random_return"].mean() if "random_return" in ev else np.nan,
                         "straight_line": ev["straight_line_return"].mean() if "straight_line_return" in ev else np.nan,
                         "directory": os.path.relpath(st.path(s), repo_root())})
    cols = ["method", "scenario", "seed", "overrides", "train_seconds", "mode", "sampled", "random", "straight_line",
            "ee", "directory"]
    return pd.DataFrame(rows, columns=cols).sort_values(["scenario", "method", "seed"], ignore_index=True)


def _finished_section(profile: str, store=None) -> list[str]:
    fr = finished_runs(profile, store)
    out = ["", f"### Finished `{profile}`-profile runs so far", "",
           f"{len(fr)} runs (`reprolib runs status --profile {profile}` lists what remains). Mean held-out return of "
           "each final policy (mode and sampled action) and of the reference policies on the same episodes, and the "
           "EE of the mode action or of a solver's plan (a plan has no return; training s is its solve time) "
           "(`reprolib.paper.report.finished_runs`):", ""]
    if not len(fr):
        return out + ["none yet", ""]
    out += ["| method | preset | seed | overrides | training s | mode | sampled | random | straight line | EE [bit/J] "
            "| directory |",
            "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in fr.to_dict("records"):
        out.append(f"| {r['method']} | {r['scenario']} | {r['seed']} | {r['overrides']} | {_fmt(r['train_seconds'])} | "
                   f"{_fmt(r['mode'])} | {_fmt(r['sampled'])} | {_fmt(r['random'])} | {_fmt(r['straight_line'])} | "
                   f"{_fmt(r['ee'])} | `{r['directory']}` |")
    return out + [""]


def _compute_lines(store, profile: str) -> list[str]:
    """Per results profile of ``profile``: how many of the grid's runs are in the store and the core hours they took
    (:func:`reprolib.experiments.command.spent_seconds`)."""
    from ..experiments import RunStore
    from ..experiments.command import _distinct, spent_seconds
    from ..experiments.grid import SCENARIOS, make_grid
    from . import section5 as s5

    st = store if isinstance(store, RunStore) else RunStore(store)
    out = []
    for p in s5.RESULTS_PROFILES[profile]:
        grid = make_grid(p, SCENARIOS, None)
        total = len(_distinct(grid))
        n, secs = spent_seconds(grid, st)
        out.append(f"Compute, `{p}` profile: {n} of the grid's {total} distinct runs are in the store (done or stale); "
                   f"they took {secs / 3600:.1f} core-hours by their own timing (training or solving, and the held-out "
                   f"evaluation). `reprolib runs plan --profile {p}` estimates the rest.")
    return out + [""]


def _fmt(x) -> str:
    return "" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.4g}"


def _magnitudes(vt: pd.DataFrame) -> list[str]:
    """Table III's magnitudes against the model's: the energy the paper's columns imply (erratum table3-magnitudes)."""
    p = table_values(table="tab:sota")
    ours = p[(p["method"] == "ours-mb") & (p["slot"] == 0)].set_index("metric")["value"]
    T = 100.0
    implied = ours["throughput"] * 1e3 * T / ours["ee"]
    return [f"- Paper, Table III, Ours at checkpoint 0: throughput {ours['throughput']:g} kbit/s and EE {ours['ee']:g} bit/J "
            f"imply {implied / 1e6:.1f} MJ per {T:g} s mission (throughput x T / EE); 10 UAVs at the linear propulsion "
            "model's minimum (288.7 W) use 0.29 MJ. The reproduced values of `tab03_sota_*.csv` come from the model as "
            "written (erratum `table3-magnitudes`): compare rankings and shapes, not magnitudes."]


def render(vt: pd.DataFrame, profile: str, store=None) -> str:
    """The report's Markdown."""
    claims = {c["id"]: c for c in load_claims()["claims"]}
    runs, versions = runs_summary(vt, store, profile)
    counts = vt.groupby(["scenario", "verdict"]).size().unstack(fill_value=0)
    out = ["# Reproduction report", "",
           f"Generated by notebook `18_claims.ipynb` (`reprolib reproduce`, profile `{profile}`); "
           "do not edit: every number below is recomputed from the committed run store by the notebooks named next to it.",
           "", "## Scope", "",
           "Section V of Wu, Du, Qu (MB-DRL for multi-UAV RIS-assisted MEC): Figs. 5-9, Tables III-IV, and every claim of "
           "`paper/claims.toml`, for the scenario preset `paper` (Section V as printed) and `coupled` "
           "(paper/errata/coupled-preset.toml). The paper's numbers are in `paper/claims.toml`; the reproduced ones in "
           "`figures/` (CSV next to each figure). Methods that are not implemented are `n/a`, never estimated.", "",
           "## What was run", "",
           f"Results profile(s): {', '.join(sorted(set(runs['profile']) - {'', 'none complete'})) or 'none'}; code versions of the runs "
           f"(`reprolib.experiments.code_version`): {', '.join(f'{k} ({v} runs)' for k, v in versions.items()) or 'none'}. "
           f"Report machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}. "
           "Training seconds are the runs' own `timing.seconds` (single-threaded workers).", "",
           "| label | preset | profile | runs | seeds | training s | not available | run directories (hash prefixes) |",
           "|---|---|---|---:|---:|---:|---|---|"]
    for r in runs.fillna("").to_dict("records"):
        out.append(f"| `{r['label']}` ({label_notebook(r['label'])}) | {r['scenario']} | {r['profile']} | {r['runs']} | "
                   f"{_count(r.get('seeds', ''))} | {r.get('train_seconds', '')} | {r.get('not_available', '')} | "
                   + (f"{r['progress']} (`reprolib runs status`) |" if r.get("progress") else
                      f"`{r.get('directory', '')}`: {r.get('hashes', '')} |"))
    out += ["", *_compute_lines(store, profile)]
    if profile == "paper":
        out += _finished_section("paper", store)
    out += ["", "## Verdicts", "", "Counts per preset:", "", "| preset | " + " | ".join(counts.columns) + " |",
            "|---|" + "---:|" * len(counts.columns)]
    for sc, r in counts.iterrows():
        out.append(f"| {sc} | " + " | ".join(str(v) for v in r) + " |")
    out += ["", "Rule (`reprolib.paper.verdicts`): the statistic is the claim's signed margin (> 0: the comparison "
            "holds; metric units, relative for `close`), the interval a 95 % bootstrap over seeds. holds = margin > 0 "
            "and interval above 0; holds only qualitatively = margin > 0, interval reaching 0; does not hold = "
            "margin <= 0; not checkable = qualitative, or a method or metric without data.", ""]
    for cid, g in vt.groupby("claim", sort=False):
        c = claims[cid]
        nb = label_notebook(c["source"])
        out.append(f"### `{cid}` ({c['source']}, {nb})")
        out.append("")
        out.append(c["text"])
        out.append("")
        for r in g.to_dict("records"):
            ci = f" [{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}]" if np.isfinite(r["ci_low"]) else ""
            tol = f", tolerance {r['tolerance']:g}" if r["tolerance"] else ""
            out.append(f"- **{r['scenario']}**: {r['verdict']} - statistic {_fmt(r['statistic'])}{ci}{tol}, "
                       f"{r['seeds']} seeds, {r['results_profile'] or 'no'} runs; {r['detail']}")
        if c.get("erratum"):
            out.append(f"- in the paper itself: holds_in_paper = {c.get('holds_in_paper')} (erratum `{c['erratum']}`)")
        out.append("")
    out += ["## Divergences explained", "", *_magnitudes(vt),
            "- Table III rows are training checkpoints (erratum `table3-time-slots`): rows beyond a profile's training "
            "are not reached and left out of the `each`-row checks.",
            "- Solvers have no policy or total loss (erratum `sota-policy-loss`): claims on those metrics that name them "
            "are not checkable.",
            "- Table IV is read as its own experiment (erratum `ablation-vs-sota-scale`).",
            "- The four competitors are reprolib's re-implementations of Qin, Song, Wu and Yang (notebook 09). The two "
            "solvers optimise on the true channel law (erratum `sota-channel-knowledge`), which the learners never see, "
            "and are not trained: their final plan fills every Table III row.", "",
            "## What remains uncertain", "",
            "- Few seeds and short training (see the profile above): a `holds only qualitatively` verdict is a direction, "
            "not evidence; a `does not hold` at these budgets may change with the paper profile's 2000 episodes.",
            "- Tolerances marked `threshold_source = \"choice\"` in claims.toml (the `close` claims) are reprolib's.",
            "- The measures `episodes_to_90pct`, `curve_roughness`, `mean_turn_angle`, `excess_path_length` are "
            "reprolib's readings of qualitative words (claims.toml metrics with `source = \"choice\"`).",
            "- A solver's plan is deterministic and meets each held-out episode's own fading: where it fills the relay "
            "and CPU capacity its model predicts, an episode can drop offloaded bits (C13; `feasible` and "
            "`violation_C13` in its evaluation records, `paper/investigations/solvers-on-coupled.md`).", ""]
    return "\n".join(out)


def write(vt: pd.DataFrame, profile: str, store=None) -> Path:
    """Write the report: ``paper/REPORT.md`` for the paper profile, else ``<figures dir>/REPORT.md``."""
    from ..figures import figures_dir

    path = repo_root() / "paper" / "REPORT.md" if profile == "paper" else figures_dir() / "REPORT.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, render(vt, profile, store) + "\n")
    return path
