"""Checks behind errata that concern the paper's text or tables rather than one module.

Each test is named in the ``test`` key of its erratum (paper/errata/<slug>.toml). Tests that read the
paper's LaTeX source skip when it is not available (set ``REPROLIB_PAPER`` to its path).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from reprolib import Scenario
from reprolib.methods import METHODS
from reprolib.paper.claims import table_values
from reprolib.profiles import get_profile
from reprolib.system.objective import evaluate_plan, reference_plan
from reprolib.validation import ConfigError
from paper_source import paper_tex as _paper_tex

ROOT = Path(__file__).resolve().parents[1]


_MATH_ENV = re.compile(r"\\begin\{(equation\*?|align\*?)\}(.*?)\\end\{\1\}", re.S)


def numbered_equations(tex: str) -> list[str]:
    """The bodies of the paper's numbered equations, in source order (index 0 is Eq. (1)).

    ``equation`` gives one number, ``align`` one per row not marked ``\\nonumber``; starred
    environments and ``$$ ... $$`` displays are unnumbered (how LaTeX numbers them; the paper
    has no ``\\tag``).
    """
    out = []
    for m in _MATH_ENV.finditer(tex.split(r"\end{document}")[0]):
        env, body = m.groups()
        if env.endswith("*"):
            continue
        rows = [body] if env == "equation" else [r for r in body.split("\\\\") if r.strip()]
        out += [r for r in rows if "\\nonumber" not in r and "\\notag" not in r]
    return out


def _figure(tex: str, label: str) -> str:
    i = tex.index(f"\\label{{{label}}}")
    return tex[tex.rindex("\\begin{figure", 0, i):tex.index("\\end{figure", i)]


# ------------------------------------------------------------------ equation numbering (1)-(70)
def test_paper_has_seventy_numbered_equations_and_eq66_is_the_branched_bound():
    eqs = numbered_equations(_paper_tex())
    assert len(eqs) == 70
    labels = {n + 1: re.findall(r"\\label\{([^}]*)\}", b) for n, b in enumerate(eqs)}
    assert labels[1] == ["eq1_multi"] and labels[49] == ["eq:reward"]
    assert labels[51] == ["eq:i3cnet"] and labels[52] == ["eq:ours"] and labels[59] == ["eq:model"]
    assert labels[65] == ["eq:vanilla-bound"] and labels[66] == ["eq:branch-bound"] and labels[67] == ["eq:xi-bound"]
    assert "arg" in eqs[63] and "\\max" in eqs[63]        # Eq. (64): the joint policy/model update


# Library text that cites the paper's equations: by printed number only, "Eq. (12)", "Eqs. (16), (17)",
# "Eqs. (1)-(4)" (the convention of the notebooks and errata), never by a LaTeX label or an ad hoc name.
_CITING = ("reprolib/system", "reprolib/env", "reprolib/theory", "reprolib/scenario.py", "reprolib/sensitivity.py",
           "reprolib/figures.py", "reprolib/plotting.py", "reprolib/methods.py", "paper/symbols.toml",
           "reprolib/learners", "reprolib/competitors")
_EQ_WORD = re.compile(r"\bEqs?\.")
_EQ_NUMBERS = re.compile(r"\s*\((\d+)\)(?:(?:, | and | or | / |-|--)\((\d+)\))*")
_LABEL_NAME = re.compile(r"\beq(?::|\d+_)[\w:-]*|\((?:vanilla|branch|xi)-bound\)")


def bad_equation_citations(text: str) -> list[str]:
    """Citations in ``text`` that do not name one of the paper's equations (1)-(70) by its number."""
    bad = []
    for m in _EQ_WORD.finditer(text):
        nums = _EQ_NUMBERS.match(text, m.end())
        span = text[m.start():m.end() + 30].split("\n")[0]
        if nums is None:
            bad.append(span)
        else:
            bad += [span for n in re.findall(r"\d+", nums.group(0)) if not 1 <= int(n) <= 70]
    return bad + [m.group(0) for m in _LABEL_NAME.finditer(text)]


def test_equation_citation_check_flags_names_and_out_of_range_numbers():
    assert bad_equation_citations("Eq. (12), Eqs. (16), (17) and Eqs. (1)-(4); Eq. (49) [bit/J]") == []
    for text in ("Eq. (gamma_uk)", "Eq. (eq:reward)", "Eqs. eq1_multi-eq4_multi", "Eqs. (12), (71)",
                 "Eq. (0)", "Eqs. (60)-(75)", "the reward (eq:reward)", "see (branch-bound)"):
        assert bad_equation_citations(text), text


def test_library_cites_equations_by_their_numbers_1_to_70():
    files = [p for c in _CITING for p in (sorted((ROOT / c).rglob("*.py")) if (ROOT / c).is_dir() else [ROOT / c])]
    assert len(files) > 30
    bad = {str(p.relative_to(ROOT)): b for p in files if (b := bad_equation_citations(p.read_text()))}
    assert bad == {}


def test_library_equation_label_names_are_the_papers():
    # the label-name pattern above must cover every label the paper puts on a numbered equation
    labels = [lab for b in numbered_equations(_paper_tex()) for lab in re.findall(r"\\label\{([^}]*)\}", b)]
    assert len(labels) >= 15
    for lab in labels:
        assert bad_equation_citations(f"Eq. ({lab})") and _LABEL_NAME.search(lab), lab

def test_appendix_cross_references_name_appendices_that_do_not_exist():
    tex = _paper_tex()
    heads = re.findall(r"\\section\*\{Appendix ([A-Z]+)\b", tex)
    assert heads == ["A", "B", "C"]
    assert "Appendix I)" in tex and "Appendix II" in tex        # cited, but never defined
    assert "(Eq. (66))" in tex                                   # a hard-coded number, = eq:branch-bound


# ------------------------------------------------------------------ Fig. 4 (fig:triangular)
def test_fig4_has_panels_a_to_c_and_the_text_cites_a_panel_d():
    tex = _paper_tex()
    figs = re.findall(r"\\begin\{figure\*?\}.*?\\label\{([^}]*)\}", tex, re.S)
    assert figs.index("fig:triangular") == 3                     # the fourth figure: Fig. 4
    caption = _figure(tex, "fig:triangular")
    panels = re.findall(r"\(([a-h])\)", caption.split("\\caption", 1)[1])     # (i)-(iii) are kernels
    assert panels == ["a", "b", "c"]
    assert "(d)" not in caption
    assert "Fig.~\\ref{fig:triangular}(d)" in tex and "Fig.\\ref{fig:triangular}(c)" in tex


def test_fig4_is_one_schematic_not_a_results_plot():
    tex = _paper_tex()
    fig = _figure(tex, "fig:triangular")
    assert fig.count("\\includegraphics") == 1 and "subfigure" not in fig
    cite = tex[tex.index("Fig.~\\ref{fig:triangular}(d)") - 250:tex.index("Fig.~\\ref{fig:triangular}(d)")]
    assert "empirically observed monotonic improvement" in cite
    assert "ensures a monotonic policy improvement" in fig     # the caption states it as a consequence


# ------------------------------------------------------------------ sub-slots
def test_subslots_do_not_enter_the_model():
    toy = Scenario.paper().replace(num_uavs=1, num_ues=2, num_slots=4, kappa=0, v_max=500.0, a_max=1e3)
    plan = reference_plan(toy)
    res = {s: evaluate_plan(toy.replace(num_subslots=s), plan, np.random.default_rng(0)) for s in (2, 6, 12)}
    for s in (6, 12):
        assert float(res[s].ee) == float(res[2].ee)
        assert np.array_equal(res[s].l_o, res[2].l_o) and np.array_equal(res[s].l_r, res[2].l_r)
    # C10 is the only time constraint: the plan may use more than S/2 sub-slots for offloading
    assert plan.tau_o[1].sum() <= toy.slot_duration and plan.tau_r[0].sum() == 0
    with pytest.raises(ConfigError, match="num_subslots"):
        Scenario.paper().replace(num_subslots=5)


# ------------------------------------------------------------------ Table III
def test_table3_magnitudes_do_not_fit_the_load_or_the_model_energy():
    scn = Scenario.paper()
    sota = table_values(table="tab:sota")
    wide = sota[sota.metric.isin(["ee", "throughput"])].pivot_table(index=["row", "method"], columns="metric",
                                                                      values="value")
    T = scn.num_slots * scn.slot_duration
    load_bps = scn.num_ues * scn.task_bits / T
    implied_j = wide["throughput"] * 1e3 * T / wide["ee"]            # kbit/s x s / (bit/J)
    model_j = float(evaluate_plan(scn, reference_plan(scn), np.random.default_rng(0)).total_energy)
    assert (wide["throughput"] * 1e3 / load_bps).min() > 400        # far above the task load
    assert implied_j.min() > 10 * model_j                            # an order of magnitude above the model


def test_table3_rows_are_not_slots_of_an_episode():
    rows = table_values(table="tab:sota")["slot"].astype(int)
    scn = Scenario.paper()
    assert rows.max() > scn.num_slots                                # "time slot 500" cannot be a slot
    assert rows.max() <= get_profile("paper").episodes               # but fits the training episodes
    assert sorted(rows.unique()) == list(range(0, 501, 100))


def test_sota_losses_are_reported_for_methods_without_networks():
    sota = table_values(table="tab:sota")
    with_loss = set(sota[sota.metric.isin(["policy_loss", "total_loss"])].method)
    solvers = {m for m in with_loss if METHODS[m].setting == "solver"}
    assert solvers == {"dinkelbach-bcd", "sca"}
    assert not any(METHODS[m].learned for m in solvers)              # no policy, so no policy loss


def test_sota_trend_claims_leave_out_the_untrained_solvers():
    """A solver's Table III row is its one plan at every checkpoint (checkpoint_table, trained = False), so a trend
    claim naming it could not hold; the trend claims name only trained methods, and every learned method of
    Table III (erratum sota-untrained-trend)."""
    import pandas as pd

    from reprolib.paper import section5 as s5
    from reprolib.paper.claims import load_claims

    sota = set(table_values(table="tab:sota").method)
    trends = [c for c in load_claims()["claims"] if c["source"] == "tab:sota" and c["check"]["kind"] == "trend"]
    assert len(trends) == 2
    for c in trends:
        assert set(c["check"]["methods"]) == {m for m in sota if METHODS[m].setting != "solver"}, c["id"]
    # a solver's rows (no training rewards) are constant over the checkpoints
    ep = pd.DataFrame({"method": "sca", "seed": 0, "episode": [0, 1], "episode_reward": np.nan,
                       "ee": [3.0, 5.0], "throughput": 1.0, "data_rate": 1.0, "energy": 1.0})
    ag = pd.DataFrame({"method": "sca", "seed": 0, "episode": [0, 1], "policy_loss": np.nan, "total_loss": np.nan})
    ct = s5.checkpoint_table(ep, ag)
    assert not ct.trained.any() and ct.ee.nunique() == 1
