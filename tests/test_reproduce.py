"""reprolib.reproduce: the notebook runner (on throwaway notebooks) and paper/claims.toml."""
import copy
import json
import os
import re
import time
from pathlib import Path

import nbformat
import pandas as pd
import pytest

from reprolib import reproduce
from reprolib import paper
from reprolib.paper import check_claim, check_claims_file, load_claims

from paper_source import paper_tex as _paper_tex

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- throwaway notebooks
def _nb(path, cells):
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = cells
    nbformat.write(nb, str(path))


def _params(src='profile = "smoke"'):
    c = nbformat.v4.new_code_cell(src)
    c.metadata["tags"] = ["parameters"]
    return c


_OK_BODY = """\
import json, os
import pandas as pd
from reprolib.figures import save_table
save_table(pd.DataFrame({"n": [n]}), label="nb:runner-test", name="runner_test")
env = {k: os.environ.get(k) for k in ("REPROLIB_NOTEBOOK", "REPROLIB_PROFILE", "REPROLIB_START", "REPROLIB_FIGURES")}
json.dump({"profile": profile, "cwd": os.getcwd(), **env}, open("seen.json", "w"))
"""


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("proj")
    nbs = root / "notebooks"
    nbs.mkdir()
    md = nbformat.v4.new_markdown_cell
    code = nbformat.v4.new_code_cell
    _nb(nbs / "01_ok.ipynb", [md("# passes"), _params('profile = "smoke"\nn = 3'), code(_OK_BODY)])
    _nb(nbs / "02_fail.ipynb", [_params(), code("x = 1"), code("# divide\ny = x / 0"), code("z = 2")])
    _nb(nbs / "03_noparams.ipynb", [code('profile = "smoke"'), code("pass")])
    _nb(nbs / "04_slow.ipynb", [_params(), code("import time\ntime.sleep(120)")])
    (nbs / "scratch.ipynb").write_text((nbs / "01_ok.ipynb").read_text())  # not numbered: ignored
    return root


@pytest.fixture(scope="module")
def full_run(project):
    t0 = time.time()
    # 15 s per cell: imports in 01_ok must fit on a loaded machine (4 s timed out at load 12); 04_slow sleeps 120 s
    records = reproduce.run("quick", root=project, keep_going=True, timeout=15, progress=False, html=True)
    return records, time.time() - t0


def test_run_records_every_outcome(project, full_run):
    records, _ = full_run
    by = {r["notebook"]: r for r in records}
    assert list(by) == ["01_ok.ipynb", "02_fail.ipynb", "03_noparams.ipynb", "04_slow.ipynb"]
    assert [r["status"] for r in records] == ["ok", "failed", "invalid", "failed"]

    fail = by["02_fail.ipynb"]["error"]
    # cell numbering of the committed notebook: the injected-parameters cell is not counted
    assert fail["cell_index"] == 2 and fail["first_line"] == "y = x / 0"
    assert fail["ename"] == "ZeroDivisionError" and "division by zero" in fail["evalue"]
    assert "parameters" in by["03_noparams.ipynb"]["error"]["evalue"]
    assert by["03_noparams.ipynb"]["output"] is None
    slow = by["04_slow.ipynb"]["error"]
    assert slow["ename"] == "CellTimeoutError" and slow["cell_index"] == 1 and slow["first_line"] == "import time"
    assert by["04_slow.ipynb"]["seconds"] < 100  # stopped by the timeout, not by the end of the sleep


def test_run_passes_profile_and_environment(project, full_run):
    seen = json.loads((project / "notebooks" / "seen.json").read_text())
    assert seen["profile"] == "quick" and seen["REPROLIB_PROFILE"] == "quick"
    assert seen["REPROLIB_NOTEBOOK"] == "01_ok.ipynb"
    assert Path(seen["cwd"]) == (project / "notebooks").resolve()
    # a non-paper profile writes beside the build, never into the committed figures/
    assert Path(seen["REPROLIB_FIGURES"]) == (project / "build" / "figures-quick").resolve()
    assert not (project / "figures").exists()
    assert abs(float(seen["REPROLIB_START"]) - time.time()) < 600
    entry = json.loads((project / "build" / "figures-quick" / "MANIFEST.json").read_text())["entries"]["nb:runner-test"]
    assert entry["notebook"] == "01_ok.ipynb" and entry["profile"] == "quick"
    assert entry["wall_time_s"] is not None and entry["wall_time_s"] >= 0
    # the environment of the calling process is restored
    assert os.environ.get("REPROLIB_NOTEBOOK") != "01_ok.ipynb"


def test_run_writes_executed_copies_html_and_summary(project, full_run):
    executed = nbformat.read(str(project / "build" / "notebooks" / "01_ok.ipynb"), as_version=4)
    injected = [c for c in executed.cells if "injected-parameters" in c.metadata.get("tags", [])]
    assert len(injected) == 1 and 'profile = "quick"' in injected[0].source
    assert (project / "build" / "html" / "01_ok.html").read_text().lstrip().lower().startswith("<!doctype html")
    summary = json.loads((project / "build" / "reproduce.json").read_text())
    assert summary["profile"] == "quick"
    assert [(r["notebook"], r["status"]) for r in summary["notebooks"]] == \
        [(r["notebook"], r["status"]) for r in full_run[0]]
    assert all(r["seconds"] >= 0 for r in summary["notebooks"])
    # the committed source notebooks are untouched
    src = nbformat.read(str(project / "notebooks" / "01_ok.ipynb"), as_version=4)
    assert all(c.get("outputs", []) == [] for c in src.cells if c.cell_type == "code")


def test_run_stops_at_first_failure_and_can_raise(project):
    records = reproduce.run("smoke", only="02,03", root=project, build_dir="build2", progress=False)
    assert [r["status"] for r in records] == ["failed", "not-run"]
    with pytest.raises(reproduce.ReproduceError, match=r"03_noparams\.ipynb cannot be run") as err:
        reproduce.run("smoke", only="03", root=project, build_dir="build2", progress=False, raise_on_failure=True)
    assert err.value.results[0]["status"] == "invalid"


@pytest.mark.parametrize("kwargs, match", [
    ({"profile": "full"}, "profile = 'full' is invalid.*smoke, quick, paper"),
    ({"only": "99_nothing"}, "matches no notebook.*01_ok.ipynb"),
    ({"only": "*.py"}, "matches no notebook"),
    ({"timeout": -1}, "timeout"),
    ({"notebooks_dir": "missing"}, "does not exist"),
])
def test_run_bad_arguments(project, kwargs, match):
    with pytest.raises(ValueError, match=match):
        reproduce.run(root=project, progress=False, **{"profile": "smoke", **kwargs})


def test_select_notebooks_glob_and_substring():
    nbs = [Path(n) for n in ("01_scenario.ipynb", "02_channels.ipynb", "10_results_sota.ipynb")]
    assert reproduce.select_notebooks(nbs, None) == nbs
    assert reproduce.select_notebooks(nbs, "chan") == [nbs[1]]
    assert reproduce.select_notebooks(nbs, "0[12]_*") == nbs[:2]
    assert reproduce.select_notebooks(nbs, "10_results_sota") == [nbs[2]]  # glob on the stem
    assert reproduce.select_notebooks(nbs, "sota, 01") == [nbs[0], nbs[2]]  # order of the run kept


def test_inspect_notebook(tmp_path):
    p = tmp_path / "n.ipynb"
    _nb(p, [nbformat.v4.new_markdown_cell("x"), _params('profile = "smoke"\nseeds = [0, 1]\nk = 2 * 3')])
    chk = reproduce.inspect_notebook(p)
    assert chk.parameters_index == 1 and not chk.problems
    assert chk.parameters["seeds"] == [0, 1]
    assert any("'k' is not a literal" in w for w in chk.warnings)
    _nb(p, [_params("n = 1")])
    assert any("does not define ['profile']" in m for m in reproduce.inspect_notebook(p).problems)
    _nb(p, [_params(), _params()])
    assert any("exactly one" in m for m in reproduce.inspect_notebook(p).problems)
    c = nbformat.v4.new_code_cell("x = 1")
    c.metadata["tags"] = ["injected-parameters"]
    _nb(p, [_params(), c])
    assert any("stripped" in m for m in reproduce.inspect_notebook(p).problems)


# --------------------------------------------------------------------------- claims.toml
METRICS_T3 = {"Policy loss": "policy_loss", "Total  loss": "total_loss", "Total loss": "total_loss",
              "Energy efficiency (bits/J)": "ee", "Throughput (Kbps)": "throughput"}


def _cells(row: str) -> list[str]:
    row = re.sub(r"\\(hline|cline\{[^}]*\})", "", row)
    row = re.sub(r"\\multirow\{[^}]*\}\{[^}]*\}\{[^}]*\}", "", row)
    row = re.sub(r"\\cite\{[^}]*\}", "", row)
    return [c.replace("{", "").replace("}", "").strip() for c in row.split("&")]


def _tabular(tex: str, label: str) -> str:
    end = tex.index(f"\\label{{{label}}}")
    start = tex.rindex("\\begin{tabular}", 0, end)
    return tex[start:tex.index("\\end{tabular}", start)]


# the paper's row/column names -> reprolib.methods ids (the paper's "Ours"/"Full" is MB-DRL = ours-mb)
PAPER_IDS = {"ours": "ours-mb", "full": "ours-mb", "wu": "matd3", "qin": "dinkelbach-bcd", "yang": "drl-sca",
             "song": "sca"}


def _parse_table3(tex):
    out, methods, metrics = {}, None, None
    group = "baselines"
    for row in _tabular(tex, "tab:sota").split("\\\\"):
        cells = _cells(row)
        if metrics is None and any("Policy loss" in c for c in cells):
            metrics = [METRICS_T3[re.sub(r"\\multicolumn4c\|?", "", c).strip()] for c in cells[2:]]
        elif len(cells) == 18 and cells[2] and not re.match(r"^[\d.]+$", cells[2]):
            if methods is not None:
                group = "sota"
            methods = [PAPER_IDS.get(c.lower(), c.lower()) for c in cells[2:6]]
        elif len(cells) == 18 and re.match(r"^\d+$", cells[1]):
            nums = [float(c) for c in cells[2:]]
            for j, metric in enumerate(metrics):
                for i, m in enumerate(methods):
                    out[(group, cells[1], m, metric)] = nums[4 * j + i]
    return out


def _parse_table4(tex):
    out = {}
    names = ["policy_loss", "total_loss", "ee", "throughput"]
    for row in _tabular(tex, "tab:ablation").split("\\\\"):
        cells = _cells(row)
        if len(cells) == 5 and re.match(r"^[\d.]+$", cells[1]):
            for metric, v in zip(names, cells[1:]):
                mid = PAPER_IDS.get(cells[0].lower(), cells[0].lower())
                out[mid] = out.get(mid, {}) | {metric: float(v)}
    return out


@pytest.fixture(scope="module")
def claims():
    return load_claims()


def test_claims_schema(claims):
    assert check_claims_file(claims) == []
    values = pd.DataFrame(claims["values"])
    assert len(values[values.table == "tab:sota"]) == 2 * 6 * 4 * 4
    assert len(values[values.table == "tab:ablation"]) == 4 * 4
    # every figure and table of Section V has at least one claim
    sources = {c["source"] for c in claims["claims"]}
    assert {"fig:convergence", "fig:comparison", "tab:sota", "tab:ablation", "fig:q_loss", "fig:traj",
            "fig:ablation"} <= sources
    assert paper.claims_frame(claims)["id"].is_unique
    assert list(paper.table_values(claims, "tab:ablation")["method"].unique()) == ["no-kh", "no-br", "no-lm", "ours-mb"]


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.pop("claims"), "'claims' missing"),
    (lambda d: d["values"][0].update(method="ppo"), "not a declared method"),
    (lambda d: d["values"][0].update(unit="Mbit/s"), "differs from metric"),
    (lambda d: d["values"][0].update(value="0.42"), "value='0.42'"),
    (lambda d: d["values"].append(dict(d["values"][0])), "duplicates cell"),
    (lambda d: d["claims"][0]["check"].update(kind="dominates"), "check.kind='dominates'"),
    (lambda d: d["claims"][0]["check"].pop("among"), "check.among missing"),
    (lambda d: d["claims"][0]["check"].update(stat="max"), "stat='max'"),
    (lambda d: d["claims"][0].update(source="convergence"), "must be a paper label"),
    (lambda d: d["claims"][1].update(id=d["claims"][0]["id"]), "duplicated"),
    (lambda d: d["metrics"][0].update(better="up"), "better='up'"),
])
def test_claims_schema_rejects(claims, mutate, match):
    bad = copy.deepcopy(claims)
    mutate(bad)
    problems = check_claims_file(bad)
    assert any(re.search(match, p) for p in problems), problems


def test_table_values_match_the_paper_source(claims):
    tex = _paper_tex()
    t3, t4 = _parse_table3(tex), _parse_table4(tex)
    assert len(t3) == 192 and len(t4) == 4
    ours = {}
    for v in claims["values"]:
        if v["table"] == "tab:sota":
            ours[(v["group"], v["row"], v["method"], v["metric"])] = v["value"]
        else:
            assert t4[v["method"]][v["metric"]] == v["value"], v
    assert ours == t3


def test_table1_features_match_the_paper_source(claims):
    tex = _paper_tex()
    marks = []
    for row in _tabular(tex, "tab:com").split("\\\\")[1:]:
        cells = _cells(row)
        if len(cells) != 5:
            continue
        for c in cells[1:]:
            n = c.count("\\cmark")
            marks.append("++" if n == 2 else "+" if n == 1 else "~" if "\\dmark" in c else "-")
    assert marks == [f["mark"] for f in claims["features"]]


def _brute_holds(check, vals, better):
    """Independent evaluation of a table claim with plain loops (no pandas reshaping)."""
    m = check["metric"]
    up = better[m] == "higher"
    rows = []
    for v in vals:
        if v["metric"] == m and v["row"] not in rows:
            rows.append(v["row"])
    get = {(v["row"], v["method"]): v["value"] for v in vals if v["metric"] == m}

    def beats(a, b):
        return a > b if up else a < b

    if check["kind"] == "trend":
        inc = check["direction"] == "increasing"
        return all((get[(r2, k)] > get[(r1, k)]) == inc and get[(r2, k)] != get[(r1, k)]
                   for k in check["methods"] for r1, r2 in zip(rows, rows[1:]))
    if check["kind"] == "faster":
        gain = {k: get[(rows[-1], k)] - get[(rows[0], k)] for k in [check["method"], *check["than"]]}
        return all(beats(gain[check["method"]], gain[k]) for k in check["than"])
    for r in rows:
        x = {k: get[(r, k)] for (rr, k) in get if rr == r}
        if check["kind"] == "order":
            ok = all(beats(x[a], x[b]) for a, b in zip(check["order"], check["order"][1:]))
        elif check["kind"] == "best":
            ok = all(beats(x[check["method"]], x[k]) for k in check["among"] if k != check["method"])
        elif check["kind"] == "rank":
            ok = 1 + sum(beats(x[k], x[check["method"]]) for k in check["among"]) == check["rank"]
        elif check["kind"] == "better":
            ok = all(beats(x[a], x[b]) for a in check["methods"] for b in check["than"])
        else:
            raise AssertionError(check)
        if not ok:
            return False
    return True


def test_table_claims_hold_in_paper_flags(claims):
    better = {m["id"]: m["better"] for m in claims["metrics"]}
    n = 0
    for c in claims["claims"]:
        if not c["source"].startswith("tab:"):
            assert "holds_in_paper" not in c, c["id"]
            continue
        vals = [v for v in claims["values"] if v["table"] == c["source"]]
        expected = _brute_holds(c["check"], vals, better)
        assert c["holds_in_paper"] is expected, c["id"]
        got = check_claim(c["check"], pd.DataFrame(vals), better)
        assert got.holds is expected, (c["id"], got)
        if not expected:
            assert (ROOT / "paper" / "errata" / f"{c['erratum']}.toml").is_file(), c["id"]
        n += 1
    assert n >= 20


def test_check_claim_on_synthetic_curves():
    better = {"r": "higher", "loss": "lower"}
    rows = []
    for setting, scale in (("model-free", 1.0), ("model-based", 2.0)):
        for ep in range(4):
            rows += [{"row": ep, "setting": setting, "metric": "r", "method": m, "value": scale * v * (ep + 1)}
                     for m, v in (("cppo", 3.0), ("ours", 2.9), ("dppo", 1.0))]
    df = pd.DataFrame(rows)
    mb = {"setting": "model-based"}
    assert check_claim({"kind": "best", "metric": "r", "method": "cppo", "among": ["cppo", "ours", "dppo"],
                        "stat": "final", "where": mb}, df, better).holds is True
    assert check_claim({"kind": "close", "metric": "r", "method": "ours", "reference": "cppo", "rel_tol": 0.05,
                        "stat": "final"}, df, better).holds is True
    assert check_claim({"kind": "close", "metric": "r", "method": "dppo", "reference": "cppo", "rel_tol": 0.05,
                        "stat": "final"}, df, better).holds is False
    # the same method in two settings: model-based (x2) beats model-free at every episode
    assert check_claim({"kind": "better", "metric": "r", "methods": ["ours"], "than": ["ours"], "where": mb,
                        "than_where": {"setting": "model-free"}}, df, better).holds is True
    # a spread is better when smaller, for any metric direction: dppo's curve varies least
    assert check_claim({"kind": "rank", "metric": "r", "method": "dppo", "rank": 1, "among": ["cppo", "dppo"],
                        "stat": "std"}, df, better).holds is True
    assert check_claim({"kind": "qualitative", "reason": "x"}, df, better).holds is None
    assert check_claim({"kind": "best", "metric": "r", "method": "ic3net", "among": ["ic3net", "ours"]},
                       df, better).holds is None
    assert check_claim({"kind": "better", "metric": "r", "methods": ["ours"], "than": ["dppo"],
                        "where": {"uav": [1]}}, df, better).holds is None


def test_sections_map_modules_exist_and_readme_is_generated(tmp_path):
    import importlib

    for s in paper.SECTIONS:
        for m in s["modules"]:
            importlib.import_module(m)
    readme = (ROOT / "paper" / "README.md").read_text()
    assert f"{paper.index.SECTIONS_BEGIN}\n{paper.sections_markdown()}\n{paper.index.SECTIONS_END}" in readme, \
        "paper/README.md's sections table is stale: run `python -m reprolib.paper`"
    # the generator replaces only the marked block
    copy = tmp_path / "README.md"
    copy.write_text(readme.replace(paper.sections_markdown(), "| stale |"))
    assert paper.update_readme(copy) and copy.read_text() == readme and not paper.update_readme(copy)
    (tmp_path / "01_scenario.ipynb").write_text("{}")
    (tmp_path / "10_results.ipynb").write_text("{}")
    t = paper.sections_table(tmp_path).set_index("section")["notebook"]
    assert t["II-A, II-B"] == "01_scenario.ipynb" and t["V-B-1"] == "10_results.ipynb" and t["III"] == "(planned)"
    assert t["V-A"] == "(planned)"  # one notebook number per row: 10_results is not 09's


def test_errata_table_reads_every_file():
    t = paper.errata_table()
    assert sorted(t["slug"]) == sorted(p.stem for p in (ROOT / "paper" / "errata").glob("*.toml"))
    assert {"sota-total-loss-ranking", "ablation-vs-sota-scale"} <= set(t["slug"])
