"""reprolib.experiments without training: the grid as data, run keys, store states, staleness, the loader, the CLI."""
import ast
import gzip
import hashlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reprolib import methods
from reprolib.cli import main
from reprolib.experiments import LABELS, MissingRunsError, RunSpec, RunStore, load, make_grid, run_hash, specs
from reprolib.experiments import grid as grid_mod
from reprolib.experiments import store as store_mod
from reprolib.experiments.results import StaleRunsWarning, sweep_values
from reprolib.profiles import get_profile
from reprolib.validation import ConfigError


def _publish(store: RunStore, spec: RunSpec, seed: int = 0) -> None:
    """A run with synthetic records (the store's mechanics, not the learners, are under test here)."""
    rng = np.random.default_rng(seed)
    frames = {"episodes": pd.DataFrame({"episode": [1, 2], "return": rng.normal(size=2)}),
              "agents": pd.DataFrame({"episode": [1, 1], "agent": [0, 1], "policy_loss": rng.normal(size=2)}),
              "slots": pd.DataFrame({"slot": [0, 1], "agent": [0, 0], "position_x": rng.normal(size=2)}),
              "evaluations": pd.DataFrame({"policy_episode": [1, 1], "episode": [0, 1], "return": rng.normal(size=2)})}
    store.publish(spec, frames, {"timing": {"seconds": 2.0}})


def test_every_label_of_section_v_is_declared_with_registry_methods():
    assert set(LABELS) == {"fig:convergence", "fig:comparison", "tab:sota", "tab:ablation", "fig:q_loss",
                           "fig:traj", "fig:ablation"}
    for lab in LABELS:
        for s in specs(lab, "paper", "paper"):
            methods.get(s.method)  # raises for an id the registry does not know


def test_seed_counts_follow_the_profile_table():
    p = get_profile("paper")
    assert p.seeds >= 5 and p.sweep_seeds >= 3
    for lab in ("fig:convergence", "tab:sota", "tab:ablation"):
        per_method = pd.Series([s.method for s in specs(lab, "paper", "paper")]).value_counts()
        assert (per_method == p.seeds).all(), lab
    sweep = specs("fig:ablation", "paper", "paper")
    assert {s.seed for s in sweep} == set(range(p.sweep_seeds))


def test_labels_hold_the_paper_methods():
    conv = {s.method for s in specs("fig:convergence", "quick", "paper")}
    assert conv == set(grid_mod.MODEL_FREE + grid_mod.MODEL_BASED)
    assert {s.method for s in specs("tab:ablation", "quick", "paper")} == {"ours-mb", "no-br", "no-lm", "no-kh"}
    sota = {s.method for s in specs("tab:sota", "quick", "paper")}
    assert set(grid_mod.COMPETITORS) <= sota and "ours-mb" in sota
    assert all(methods.get(m).role == "sota" for m in grid_mod.COMPETITORS)


def test_full_run_is_shared_between_labels():
    full = RunSpec.make("ours-mb", 0, profile="paper")
    for lab in ("fig:convergence", "fig:comparison", "tab:sota", "tab:ablation", "fig:ablation"):
        assert full in specs(lab, "paper", "paper"), lab
    g = make_grid("paper", ("paper",))
    every = [s for v in g.values() for s in v]
    assert len({run_hash(s) for s in every}) < len(set(every))  # shared by content too (no-lm = ic3net-mb)


def test_sweep_covers_kappa_and_branches_by_rollout_length():
    vals = [sweep_values(s) for s in specs("fig:ablation", "quick", "paper")]
    assert {v["kappa"] for v in vals} == set(grid_mod.KAPPAS)
    cells = {(v["branches"], v["T"]) for v in vals if v["kappa"] == 1}
    assert cells == {(b, t) for b in grid_mod.BRANCHES for t in grid_mod.ROLLOUT_LENGTHS}
    assert len(grid_mod.ROLLOUT_LENGTHS) >= 3


def test_run_hash_is_the_content_of_the_run():
    a = RunSpec.make("ours-mb", 0, profile="quick")
    assert run_hash(a) == run_hash(RunSpec.make("ours-mb", 0, profile="quick", method_overrides={"T": 10}))
    no_lm, ic3net_mb = (RunSpec.make(m, 0, profile="quick") for m in ("no-lm", "ic3net-mb"))
    assert run_hash(no_lm) == run_hash(ic3net_mb)
    others = [RunSpec.make("ours-mb", 1, profile="quick"), RunSpec.make("ours-mb", 0, profile="paper"),
              RunSpec.make("ours-mb", 0, profile="quick", method_overrides={"T": 5}),
              RunSpec.make("ours-mf", 0, profile="quick"),
              RunSpec.make("ours-mb", 0, profile="quick", profile_overrides={"episodes": 3})]
    assert len({run_hash(s) for s in [a, *others]}) == 6
    assert RunSpec.from_dict(json.loads(json.dumps(others[-1].to_dict()))) == others[-1]


def test_bad_specs_are_config_errors():
    with pytest.raises(ConfigError, match="scenario"):
        run_hash(RunSpec.make("ours-mb", 0, scenario="nope"))
    with pytest.raises(ConfigError, match="method"):
        run_hash(RunSpec.make("nope", 0))
    with pytest.raises(ConfigError, match="profile_overrides"):
        run_hash(RunSpec.make("ours-mb", 0, profile_overrides={"bogus": 1}))
    with pytest.raises(ConfigError, match="label"):
        specs("fig:nope", "quick", "paper")
    assert RunStore("/nonexistent").state(RunSpec.make("nope", 0)) == "unavailable"  # not in the registry


def _copy_package(tmp_path) -> Path:
    copy = tmp_path / "reprolib"
    shutil.copytree(Path(store_mod.__file__).resolve().parents[1], copy,
                    ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def test_code_version_ignores_docstrings_but_not_code(tmp_path):
    copy = _copy_package(tmp_path)
    base = {k: store_mod.code_version(k, copy) for k in store_mod.KIND_EXCLUDE}
    assert base["learner"] != base["other"]
    f = copy / "learners" / "ppo.py"
    src = f.read_text()
    f.write_text(src.replace('"""', '"""Edited docs. ', 1))
    assert {k: store_mod.code_version(k, copy) for k in base} == base
    for name in ("figures.py", "plotting.py"):  # not modules a run depends on
        (copy / name).write_text("X = 1\n")
    assert {k: store_mod.code_version(k, copy) for k in base} == base
    f.write_text(src + "\nEXTRA = 1\n")
    assert all(store_mod.code_version(k, copy) != v for k, v in base.items())
    with pytest.raises(ConfigError, match="kind"):
        store_mod.code_version("solver", copy)


def test_learner_runs_stay_current_when_only_the_competitors_change(tmp_path):
    copy = _copy_package(tmp_path)
    base = {k: store_mod.code_version(k, copy) for k in store_mod.KIND_EXCLUDE}
    f = copy / "competitors" / "sca.py"
    f.write_text(f.read_text() + "\nEXTRA = 1\n")
    assert store_mod.code_version("learner", copy) == base["learner"]
    assert store_mod.code_version("other", copy) != base["other"]
    assert {m: store_mod.code_kind(m) for m in ("ours-mb", "cppo", "no-kh", "sca", "dinkelbach-bcd")} == \
        {"ours-mb": "learner", "cppo": "learner", "no-kh": "learner", "sca": "other", "dinkelbach-bcd": "other"}


def test_matd3_runs_stay_current_when_only_the_solvers_change(tmp_path):
    copy = _copy_package(tmp_path)
    base = {k: store_mod.code_version(k, copy) for k in store_mod.KIND_EXCLUDE}
    assert len(set(base.values())) == 3
    for rel in store_mod.SOLVER_MODULES:  # every module left out exists (a rename would silently hash nothing less)
        assert (copy / rel).is_file(), rel
    f = copy / "competitors" / "model.py"
    f.write_text(f.read_text() + "\nEXTRA = 1\n")
    assert store_mod.code_version("off-policy", copy) == base["off-policy"]
    assert store_mod.code_version("other", copy) != base["other"]
    f = copy / "competitors" / "td3.py"
    f.write_text(f.read_text() + "\nEXTRA = 1\n")
    assert store_mod.code_version("off-policy", copy) != base["off-policy"]
    assert store_mod.code_version("learner", copy) == base["learner"]
    # learners/model.py shares a file name with competitors/model.py: it stays hashed for MATD3
    assert copy / "learners" / "model.py" in store_mod.hashed_modules(copy, "off-policy")
    assert {m: store_mod.code_kind(m) for m in ("matd3", "drl-sca")} == {"matd3": "off-policy", "drl-sca": "other"}


def _imports(path: Path, pkg: Path) -> set[str]:
    """Dotted names of the reprolib modules ``path`` imports (absolute and relative, at any depth)."""
    here = ("reprolib", *path.relative_to(pkg).with_suffix("").parts)[:-1]  # the importing package
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = list(here[:len(here) - node.level + 1]) if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out |= {mod} | {f"{mod}.{a.name}" for a in node.names}
    return {m for m in out if m == "reprolib" or m.startswith("reprolib.")}


def test_no_hashed_module_imports_what_its_kind_leaves_out():
    """An excluded module is safe to leave out only while nothing a run executes imports it."""
    pkg = Path(store_mod.__file__).resolve().parents[1]
    assert "reprolib.learners.train" in _imports(pkg / "competitors" / "runner.py", pkg)  # the parser sees imports
    for kind, extra in store_mod.KIND_EXCLUDE.items():
        left_out = [f"reprolib.{m.removesuffix('.py').replace('/', '.')}" for m in ("plotting.py", *extra)]
        for path in store_mod.hashed_modules(pkg, kind):
            bad = [m for m in _imports(path, pkg) for x in left_out if m == x or m.startswith(x + ".")]
            assert not bad, f"{path.relative_to(pkg)} (hashed for {kind} runs) imports {bad}"


def test_publish_state_and_staleness(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    spec = RunSpec.make("dppo", 0, profile="smoke")
    assert store.state(spec) == "missing"
    with store.claim(spec):
        assert store.state(spec) == "running"
    assert store.state(spec) == "partial"  # an interrupted attempt left its work directory
    _publish(store, spec)
    assert store.state(spec) == "done"
    assert sorted(p.name for p in store.path(spec).iterdir()) == ["agents.csv.gz", "episodes.csv.gz",
                                                                  "evaluations.csv.gz", "run.json", "slots.csv.gz"]
    meta = store.meta(spec)
    assert meta["spec"] == spec.to_dict() and meta["code_version"] == store_mod.code_version("learner")
    for name, digest in meta["files"].items():
        assert hashlib.sha256((store.path(spec) / name).read_bytes()).hexdigest() == digest
    monkeypatch.setattr(store_mod, "code_version", lambda *a, **k: "0" * 16)
    assert store.state(spec) == "stale"


def test_records_are_gzip_without_timestamp_at_float32_precision():
    df = pd.DataFrame({"a": [0.1, 1 / 3, 123456.789], "b": [1, 2, 3]})
    data = store_mod.records_bytes(df)
    assert data[:2] == b"\x1f\x8b" and data[4:8] == b"\0\0\0\0"  # gzip magic, mtime 0 (RFC 1952)
    back = pd.read_csv(io.BytesIO(gzip.decompress(data)))
    np.testing.assert_allclose(back["a"], df["a"], rtol=5e-7)
    assert back["a"].iloc[2] != df["a"].iloc[2] and (back["b"] == df["b"]).all()


def test_load_names_missing_runs_and_the_command(tmp_path):
    store = RunStore(tmp_path)
    todo = specs("tab:ablation", "smoke", "paper")
    for s in todo[:-1]:
        _publish(store, s, s.seed)
    with pytest.raises(MissingRunsError) as e:
        load("tab:ablation", profile="smoke", store=store)
    msg = str(e.value)
    assert todo[-1].name() in msg and "reprolib runs run --profile smoke --scenario paper --only tab:ablation" in msg
    _publish(store, todo[-1])
    df = load("tab:ablation", "agents", profile="smoke", store=store)
    assert set(df["method"]) == {"ours-mb", "no-br", "no-lm", "no-kh"}
    assert set(df.loc[df.method == "no-kh", "kappa"]) == {0} and set(df.loc[df.method == "ours-mb", "kappa"]) == {1}
    assert len(df) == 2 * len(todo)


def test_load_refuses_or_warns_on_stale_runs(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    for s in specs("fig:traj", "smoke", "paper"):
        _publish(store, s)
    monkeypatch.setattr(store_mod, "code_version", lambda *a, **k: "f" * 16)
    with pytest.warns(StaleRunsWarning):
        load("fig:traj", profile="smoke", store=store)
    with pytest.raises(MissingRunsError, match="other code"):
        load("fig:traj", profile="smoke", store=store, stale="error")


def test_cli_status_json_and_plan(tmp_path, capsys):
    store = RunStore(tmp_path)
    done = specs("fig:traj", "smoke", "paper")[0]
    _publish(store, done)
    assert main(["runs", "status", "--profile", "smoke", "--scenario", "paper", "--store", str(tmp_path),
                 "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert set(st) == set(LABELS)
    assert st["fig:traj"]["done"] == 1 and st["fig:traj"]["missing"] == len(specs("fig:traj", "smoke", "paper")) - 1
    pending = [m for m in grid_mod.COMPETITORS if not methods.get(m).implemented]
    assert st["tab:sota"]["unavailable"] == len(pending) * get_profile("smoke").seeds
    assert main(["runs", "plan", "--profile", "smoke", "--scenario", "paper", "--only", "fig:traj",
                 "--store", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "distinct runs to compute" in out and done.name() not in out.split("\n", 1)[1]


def test_prune_removes_only_the_runs_no_label_names(tmp_path, capsys):
    store = RunStore(tmp_path)
    kept = specs("fig:traj", "smoke", "paper")[0]
    lost = RunSpec.make("dppo", 7, profile="smoke")  # the smoke grid has seeds 0 and 1 only
    assert get_profile("smoke").seeds < 7
    for s in (kept, lost):
        _publish(store, s)
    assert main(["runs", "status", "--profile", "smoke", "--store", str(tmp_path)]) == 0
    assert "1 published runs in the store belong to no run of the grid" in capsys.readouterr().out
    assert main(["runs", "prune", "--profile", "smoke", "--store", str(tmp_path), "--dry-run"]) == 0
    assert f"would remove {store.path(lost)}" in capsys.readouterr().out and store.path(lost).is_dir()
    assert main(["runs", "prune", "--profile", "smoke", "--scenario", "coupled", "--store", str(tmp_path)]) == 0
    assert store.path(lost).is_dir()  # another preset's directory is not touched
    assert main(["runs", "prune", "--profile", "smoke", "--store", str(tmp_path)]) == 0
    assert "1 orphaned runs removed" in capsys.readouterr().out
    assert not store.path(lost).exists() and store.state(kept) == "done"
    assert main(["runs", "prune", "--profile", "smoke", "--only", "fig:traj", "--store", str(tmp_path)]) == 2


def test_cli_method_filter_selects_one_method_of_the_labels(tmp_path, capsys):
    store = RunStore(tmp_path)
    dppo = [s for s in specs("fig:traj", "smoke", "paper") if s.method == "dppo"]
    _publish(store, dppo[0])
    assert main(["runs", "status", "--profile", "smoke", "--scenario", "paper", "--method", "dppo",
                 "--store", str(tmp_path), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert set(st) == {lab for lab in LABELS if any(s.method == "dppo" for s in specs(lab, "smoke", "paper"))}
    assert "tab:ablation" not in st and st["fig:traj"]["total"] == len(dppo) and st["fig:traj"]["done"] == 1
    assert main(["runs", "plan", "--profile", "smoke", "--scenario", "paper", "--only", "fig:traj",
                 "--method", "dppo", "--method", "cppo", "--store", str(tmp_path)]) == 0
    listed = [line.strip() for line in capsys.readouterr().out.splitlines() if line.startswith("  ")]
    assert listed and {n.split("/")[0] for n in listed} == {"dppo", "cppo"} and dppo[0].name() not in listed
    assert main(["runs", "status", "--profile", "smoke", "--only", "fig:traj", "--method", "matd3",
                 "--store", str(tmp_path)]) == 2  # not a method of fig:traj
    assert "--method matd3 is invalid here" in capsys.readouterr().err
    assert main(["runs", "prune", "--profile", "smoke", "--method", "dppo", "--store", str(tmp_path)]) == 2


def test_cli_status_says_how_far_an_interrupted_run_got(tmp_path, capsys):
    store = RunStore(tmp_path)
    a, b = specs("fig:traj", "smoke", "paper")[:2]
    store.work(a).mkdir(parents=True)
    (store.work(a) / "episodes.csv").write_text("episode,iteration,return\n0,0,1.5\n1,1,2.5\n")
    store.work(b).mkdir(parents=True)  # interrupted before its first checkpoint
    assert main(["runs", "status", "--profile", "smoke", "--scenario", "paper", "--only", "fig:traj",
                 "--store", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    total = get_profile("smoke").episodes
    assert f"partial: {a.name()} - 2 of {total} episodes at its last checkpoint" in out
    assert f"partial: {b.name()} - no checkpoint yet" in out


def test_measured_rates_count_the_held_out_evaluation_and_give_stale_runs_the_current_one(tmp_path, monkeypatch):
    from reprolib.experiments.command import measured_rates

    store = RunStore(tmp_path)
    runs = [s for s in specs("fig:traj", "smoke", "paper") if s.method == "ours-mb"]
    old, new = runs[:2]
    eps = get_profile("smoke").episodes
    frames = {t: pd.DataFrame({"episode": [0], "return": [1.0]}) for t in store_mod.TABLES}
    monkeypatch.setattr(store_mod, "code_version", lambda *a, **k: "a" * 16)
    store.publish(old, frames, {"timing": {"seconds": 6.0, "evaluation_seconds": 30.0}})  # old code's evaluation
    monkeypatch.setattr(store_mod, "code_version", lambda *a, **k: "b" * 16)
    store.publish(new, frames, {"timing": {"seconds": 3.0, "evaluation_seconds": 3.0}})
    assert (store.state(old), store.state(new)) == ("stale", "done")
    rates = measured_rates({"fig:traj": [old, new]}, store)
    # the done run: training + evaluation; the stale one: its training + the current code's evaluation
    assert rates[("ours-mb", "smoke")] == pytest.approx(((3.0 + 3.0) / eps + (6.0 + 3.0) / eps) / 2)


def test_rates_are_taken_at_the_finest_level_the_store_has(tmp_path, capsys):
    from reprolib.experiments.command import measured_rates
    from reprolib.experiments.execute import estimate_seconds, rate_level

    store = RunStore(tmp_path)
    eps = get_profile("smoke").episodes
    on_paper, on_coupled = (RunSpec.make("ours-mb", 0, scenario=sc, profile="smoke") for sc in ("paper", "coupled"))
    for spec, secs in ((on_paper, 10.0), (on_coupled, 30.0)):
        _publish(store, spec)
        meta = json.loads((store.path(spec) / "run.json").read_text())
        meta["timing"] = {"seconds": secs, "evaluation_seconds": 0.0}
        (store.path(spec) / "run.json").write_text(json.dumps(meta))
    rates = measured_rates({"fig:traj": [on_paper, on_coupled]}, store)
    other_seed = RunSpec.make("ours-mb", 1, scenario="coupled", profile="smoke")
    sweep_cell = RunSpec.make("ours-mb", 0, scenario="coupled", profile="smoke", method_overrides={"branches": 8})
    dppo = RunSpec.make("dppo", 0, scenario="coupled", profile="smoke")
    # each preset its own rate, not the median of both (20 s)
    assert estimate_seconds(other_seed, rates) == pytest.approx(30.0)
    assert estimate_seconds(RunSpec.make("ours-mb", 1, profile="smoke"), rates) == pytest.approx(10.0)
    assert rate_level(other_seed, rates) == "configuration and preset"
    assert rate_level(sweep_cell, rates) == "method and preset" and estimate_seconds(sweep_cell, rates) == \
        pytest.approx(30.0)
    assert rate_level(dppo, rates) is None  # ours-mb is model-based, dppo model-free: no rate at any level
    unmeasured_mb = RunSpec.make("cppo-mb", 0, scenario="coupled", profile="smoke")
    assert rate_level(unmeasured_mb, rates) == "setting" and estimate_seconds(unmeasured_mb, rates) == \
        pytest.approx(20.0)
    assert rates[("ours-mb", "smoke")] == pytest.approx(20.0 / eps)


def test_status_sums_the_core_time_the_runs_took(tmp_path, capsys):
    from reprolib.experiments.command import spent_seconds

    store = RunStore(tmp_path)
    learner, solver, missing = (RunSpec.make(m, 0, profile="smoke") for m in ("ours-mb", "sca", "dppo"))
    for spec, timing in ((learner, {"seconds": 100.0, "call_seconds": 90.0, "evaluation_seconds": 20.0}),
                         (solver, {"call_seconds": 30.0, "solver_seconds": 29.0, "evaluation_seconds": 10.0})):
        _publish(store, spec)
        meta = json.loads((store.path(spec) / "run.json").read_text())
        meta["timing"] = timing
        (store.path(spec) / "run.json").write_text(json.dumps(meta))
    # the learner's training over its calls plus evaluation; the solver's call (its plan inside) plus evaluation
    assert spent_seconds({"x": [learner, solver, missing]}, store) == (2, pytest.approx(160.0))
    assert main(["runs", "status", "--profile", "smoke", "--scenario", "paper", "--store", str(tmp_path)]) == 0
    assert "the 2 done and stale runs took 0.04 h of one core" in capsys.readouterr().out


def test_plan_counts_a_shared_solver_plan_once(tmp_path, capsys):
    from reprolib.experiments.command import plan_estimates

    store = RunStore(tmp_path)
    labels = {"tab:sota": specs("tab:sota", "smoke", "paper")}
    d0, d1, s0, s1 = (RunSpec.make(m, k, profile="smoke") for m in ("dinkelbach-bcd", "sca") for k in (0, 1))
    _publish(store, d0)
    meta = json.loads((store.path(d0) / "run.json").read_text())  # as if d0 had computed its plan in 600 s
    meta.update(timing={"solver_seconds": 600.0}, plan={"computed": True})
    (store.path(d0) / "run.json").write_text(json.dumps(meta))
    est, n = plan_estimates([d1, s0, s1], store, labels)
    assert est == {d1: 600.0, s0: None, s1: 0.0} and n == 2  # d1 computes its plan, s1 reuses s0's
    store.plan_path(d0).mkdir(parents=True)  # d0's plan is in the store: d1 only scores it
    est, n = plan_estimates([d1, s0, s1], store, labels)
    assert est == {d1: 0.0, s0: None, s1: 0.0} and n == 1
    assert main(["runs", "plan", "--profile", "smoke", "--scenario", "paper", "--only", "tab:sota",
                 "--store", str(tmp_path)]) == 0
    assert "solver runs share 1 plan(s) to compute" in capsys.readouterr().out
    assert main(["runs", "status", "--profile", "smoke", "--scenario", "paper", "--only", "tab:sota",
                 "--store", str(tmp_path)]) == 0
    assert "solver plans (shared by a solver's runs of all seeds): 1 of 2 in the store" in capsys.readouterr().out


def test_plan_uses_a_benched_evaluation_phase_for_stale_learner_runs(tmp_path, monkeypatch, capsys):
    from reprolib.experiments import command
    from reprolib.learners import bench

    store = RunStore(tmp_path)
    spec = [s for s in specs("fig:traj", "smoke", "paper") if s.method == "ours-mb"][0]
    frames = {t: pd.DataFrame({"episode": [0], "return": [1.0]}) for t in store_mod.TABLES}
    monkeypatch.setattr(store_mod, "code_version", lambda *a, **k: "a" * 16)
    store.publish(spec, frames, {"timing": {"seconds": 6.0, "evaluation_seconds": 60.0}})
    monkeypatch.setattr(store_mod, "code_version", lambda *a, **k: "b" * 16)
    calls = []
    monkeypatch.setattr(bench, "held_out_evaluation",
                        lambda m, p, one_at_a_time=True: calls.append(p) or {"batched_s": 4.0})
    assert command.bench_evaluation("smoke", store, measure=False) == {}
    assert command.bench_evaluation("smoke", store, measure=True) == {"smoke": 4.0} and calls == ["smoke"]
    assert command.bench_evaluation("smoke", store, measure=False) == {"smoke": 4.0}  # cached
    eps = get_profile("smoke").episodes
    rates = command.measured_rates({"fig:traj": [spec]}, store, {"smoke": 4.0})
    assert rates[("ours-mb", "smoke")] == pytest.approx((6.0 + 4.0) / eps)  # not the old code's 60 s
    assert command.measured_rates({"fig:traj": [spec]}, store)[("ours-mb", "smoke")] == pytest.approx(6.0 / eps)
