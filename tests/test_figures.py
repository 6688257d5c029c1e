"""reprolib.figures and reprolib.provenance: files, manifest, provenance, atomicity, concurrency."""
import hashlib
import importlib.metadata
import json
import multiprocessing
import os
import shutil
import subprocess
import time
import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from reprolib import figures, provenance  # noqa: E402
from reprolib.experiments import RunStore, load, specs  # noqa: E402
from reprolib.experiments.results import forget_reads  # noqa: E402


@pytest.fixture
def outdir(tmp_path, monkeypatch):
    d = tmp_path / "figs"
    monkeypatch.setenv("REPROLIB_FIGURES", str(d))
    for k in ("REPROLIB_NOTEBOOK", "REPROLIB_PROFILE", "REPROLIB_START"):
        monkeypatch.delenv(k, raising=False)
    forget_reads()  # runs other tests loaded in this process are not this figure's
    return d


@pytest.fixture
def fig():
    f, ax = plt.subplots(figsize=(2.0, 1.5))
    ax.plot([0, 1, 2], [1, 0, 2])
    yield f
    plt.close(f)


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_save_figure_writes_images_data_and_manifest(outdir, fig, monkeypatch):
    monkeypatch.setenv("REPROLIB_NOTEBOOK", "05_mdp.ipynb")
    monkeypatch.setenv("REPROLIB_PROFILE", "quick")
    monkeypatch.setenv("REPROLIB_START", repr(time.time() - 12.0))
    data = pd.DataFrame({"episode": [0, 1, 2], "reward": [0.5, 1.5, -2.25], "method": ["ours"] * 3})
    part = figures.save_figure(fig, label="fig:convergence", name="convergence_mf", data=data,
                               caption="Reward per episode.", seeds=np.array([0, 1]))
    png, pdf, csv = (outdir / f"convergence_mf.{e}" for e in ("png", "pdf", "csv"))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert pdf.read_bytes()[:5] == b"%PDF-"
    # 2.0 in wide at 150 dpi: about 300 px (bbox_inches="tight" trims or pads a little)
    assert 200 < plt.imread(png).shape[1] < 400
    pd.testing.assert_frame_equal(pd.read_csv(csv), data)

    entry = json.loads((outdir / "MANIFEST.json").read_text())["entries"]["fig:convergence"]
    assert entry["notebook"] == "05_mdp.ipynb" and entry["profile"] == "quick"
    assert 11.0 <= entry["wall_time_s"] < 60.0
    assert entry["parts"]["convergence_mf"]["seeds"] == [0, 1]
    assert entry["parts"]["convergence_mf"]["caption"] == "Reward per episode."
    assert set(entry["files"]) == {"convergence_mf.png", "convergence_mf.pdf", "convergence_mf.csv"}
    for rec in entry["parts"]["convergence_mf"]["files"]:
        p = outdir / rec["path"]
        assert rec["sha256"] == _sha(p) and rec["bytes"] == p.stat().st_size
    for pkg in ("numpy", "pandas", "matplotlib", "seaborn"):
        assert entry["versions"][pkg] == importlib.metadata.version(pkg)
    assert part["label"] == "fig:convergence" and part["notebook"] == "05_mdp.ipynb"


def test_defaults_outside_the_runner(outdir, fig):
    figures.save_figure(fig, label="nb:sketch", name="sketch")
    entry = figures.load_manifest()["entries"]["nb:sketch"]
    assert (entry["notebook"], entry["profile"], entry["wall_time_s"]) == ("interactive", "interactive", None)
    assert entry["scenario"] is None and entry["seeds"] is None


def test_scenario_hash_recorded(outdir, fig):
    from reprolib import Scenario

    scn = Scenario.paper()
    figures.save_figure(fig, label="fig:scene", name="scene", scenario=scn)
    figures.save_figure(fig, label="fig:angle", name="angle", scenario="abc123")
    entries = figures.load_manifest()["entries"]
    assert entries["fig:scene"]["scenario"] == scn.content_hash()
    assert entries["fig:angle"]["scenario"] == "abc123"


def test_dict_data_and_stale_files(outdir, fig):
    a = pd.DataFrame({"x": [1.0, 2.0]})
    b = pd.DataFrame({"y": ["p", "q"]}, index=pd.Index([3, 4], name="uav"))
    figures.save_figure(fig, label="fig:q_loss", name="q_loss", data={"policy": a, "total": b})
    pd.testing.assert_frame_equal(pd.read_csv(outdir / "q_loss__policy.csv"), a)
    # a named index is data: it is written as a column
    pd.testing.assert_frame_equal(pd.read_csv(outdir / "q_loss__total.csv", index_col="uav"), b)
    # saving the same name with a single frame removes the dict's files
    figures.save_figure(fig, label="fig:q_loss", name="q_loss", data=a)
    assert (outdir / "q_loss.csv").exists()
    assert not list(outdir.glob("q_loss__*.csv"))
    assert set(figures.load_manifest()["entries"]["fig:q_loss"]["files"]) == {"q_loss.png", "q_loss.pdf", "q_loss.csv"}


def test_parts_under_one_label_accumulate(outdir, fig):
    figures.save_figure(fig, label="fig:comparison", name="cdf_throughput")
    figures.save_figure(fig, label="fig:comparison", name="cdf_energy")
    figures.save_figure(fig, label="fig:comparison", name="cdf_throughput")  # upsert, not duplicate
    entry = figures.load_manifest()["entries"]["fig:comparison"]
    assert entry["names"] == ["cdf_energy", "cdf_throughput"]
    assert len(entry["files"]) == 4


def test_identical_figures_give_identical_bytes(outdir, fig, tmp_path):
    figures.save_figure(fig, label="nb:a", name="a")
    figures.save_figure(fig, label="nb:b", name="b")
    for ext in ("png", "pdf"):
        assert _sha(outdir / f"a.{ext}") == _sha(outdir / f"b.{ext}")


def test_save_table_csv_and_markdown(outdir):
    df = pd.DataFrame({"method": ["cppo", "a|b"], "ee": [88.0, np.nan], "slots": [0, 100]})
    figures.save_table(df, label="tab:sota", name="sota", caption="Energy efficiency.")
    back = pd.read_csv(outdir / "sota.csv")
    pd.testing.assert_frame_equal(back, df)
    md = (outdir / "sota.md").read_text().splitlines()
    assert md[0] == "**tab:sota** Energy efficiency."
    rows = [ln for ln in md if ln.startswith("|")]
    assert rows[0] == "| method | ee | slots |"
    assert rows[1] == "|:---|---:|---:|"
    # the pipe in a cell is escaped, NaN is blank
    assert rows[3] == "| a\\|b |  | 100 |"
    assert figures.load_manifest()["entries"]["tab:sota"]["kind"] == "table"


@pytest.mark.parametrize("label", ["convergence", "fig:", "fig:a b", "table:x", "fig:../x"])
def test_bad_label_rejected(outdir, fig, label):
    with pytest.raises(ValueError, match="label"):
        figures.save_figure(fig, label=label, name="x")


@pytest.mark.parametrize("name", ["a/b", "..", ".hidden", "a__b", ""])
def test_bad_name_rejected(outdir, fig, name):
    with pytest.raises(ValueError, match="name"):
        figures.save_figure(fig, label="nb:x", name=name)


def test_bad_data_rejected(outdir, fig):
    with pytest.raises(TypeError, match="data"):
        figures.save_figure(fig, label="nb:x", name="x", data=[1, 2])
    with pytest.raises(TypeError, match="data\\['k'\\]"):
        figures.save_figure(fig, label="nb:x", name="x", data={"k": np.zeros(2)})
    with pytest.raises(TypeError, match="fig"):
        figures.save_figure("not a figure", label="nb:x", name="x")
    assert not (outdir / "x.png").exists()


def test_corrupt_manifest_is_set_aside(outdir, fig):
    outdir.mkdir(parents=True)
    (outdir / "MANIFEST.json").write_text("{not json")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        figures.save_figure(fig, label="nb:x", name="x")
    assert any("unreadable" in str(x.message) for x in w)
    assert list(outdir.glob("MANIFEST.json.corrupt-*"))
    assert "nb:x" in figures.load_manifest()["entries"]


def _writer(directory, worker, n):
    os.environ["REPROLIB_FIGURES"] = directory
    for i in range(n):
        figures.save_table(pd.DataFrame({"v": [worker, i]}), label=f"tab:w{worker}-{i}", name=f"w{worker}-{i}")


def test_concurrent_writers_lose_no_entry(outdir):
    outdir.mkdir(parents=True)
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(str(outdir), w, 6)) for w in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert all(p.exitcode == 0 for p in procs)
    labels = set(figures.load_manifest()["entries"])
    assert labels == {f"tab:w{w}-{i}" for w in range(4) for i in range(6)}
    assert not list(outdir.glob(".*.tmp"))


def test_atomic_write_keeps_old_file_on_error(tmp_path):
    target = tmp_path / "out.txt"
    provenance.atomic_write_text(target, "old\n")
    with pytest.raises(RuntimeError):
        with provenance.atomic_open(target, "w") as fh:
            fh.write("half-written")
            raise RuntimeError("boom")
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
    provenance.atomic_write_bytes(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert oct(target.stat().st_mode & 0o777) != oct(0o600)  # not mkstemp's private mode
    with pytest.raises(TypeError):
        provenance.atomic_write_text(target, b"bytes")
    with pytest.raises(ValueError, match="mode"):
        with provenance.atomic_open(target, "a"):
            pass


def test_file_lock_excludes_and_times_out(tmp_path):
    lock = tmp_path / ".lock"
    ctx = multiprocessing.get_context("fork")
    ready, release = ctx.Event(), ctx.Event()

    def hold():
        with provenance.file_lock(lock):
            ready.set()
            release.wait(20)

    p = ctx.Process(target=hold)
    p.start()
    assert ready.wait(20)
    with pytest.raises(TimeoutError):
        with provenance.file_lock(lock, timeout=0.3):
            pass
    release.set()
    p.join(20)
    with provenance.file_lock(lock, timeout=5):
        pass


def test_git_state_matches_git(tmp_path, monkeypatch):
    # tmp_path may lie inside this clone (--basetemp=build/pytest): git must not look above it
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@example.org"]
    subprocess.run([*git, "init", "-q"], check=True)
    (repo / "a.txt").write_text("1")
    subprocess.run([*git, "add", "a.txt"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "x"], check=True)
    head = subprocess.run([*git, "rev-parse", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()
    assert provenance.git_state(repo) == {"commit": head, "dirty": False}
    (repo / "a.txt").write_text("2")
    assert provenance.git_state(repo) == {"commit": head, "dirty": True}
    assert provenance.git_state(tmp_path) == {"commit": None, "dirty": None}


def test_package_versions_and_run_context(monkeypatch):
    v = provenance.package_versions(("numpy", "surely-not-installed-pkg"))
    assert v == {"numpy": np.__version__, "surely-not-installed-pkg": None}
    monkeypatch.setenv("REPROLIB_START", "not-a-number")
    assert provenance.run_context()["wall_time_s"] is None


def test_style_and_palette():
    figures.style()
    assert matplotlib.rcParams["savefig.dpi"] == figures.DPI
    pal = figures.method_palette(["ours-mb", "cppo", "ic3net", "dppo", "unknown-method"])
    assert len(set(pal.values())) == 5
    assert pal["ours-mb"] == figures.METHOD_COLORS["ours-mb"]


def _publish_run(store, spec, value):
    frames = {t: pd.DataFrame({"episode": [0, 1], "value": [value, value + 1.0]})
              for t in ("episodes", "agents", "slots", "evaluations")}
    store.publish(spec, frames, {"timing": {"seconds": 1.0}})


def test_saves_record_the_runs_read_and_verify_runs_finds_removed_and_recomputed_ones(outdir, fig, tmp_path,
                                                                                        monkeypatch):
    monkeypatch.setenv("REPROLIB_NOTEBOOK", "15_trajectories.ipynb")
    store = RunStore(tmp_path / "runs")
    todo = specs("fig:traj", "smoke", "paper")
    for i, s in enumerate(todo):
        _publish_run(store, s, float(i))
    figures.save_figure(fig, label="nb:before", name="before")  # nothing read yet: no runs recorded
    load("fig:traj", "episodes", profile="smoke", scenario="paper", store=store)
    figures.save_figure(fig, label="fig:traj", name="traj")
    entries = figures.load_manifest(outdir)["entries"]
    assert "runs" not in entries["nb:before"]["parts"]["before"]

    def digest(run_dir):  # independently: the SHA-256 of each record file on disk
        files = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(run_dir.glob("*.csv.gz"))}
        return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()[:12]

    want = {store.path(s).name: digest(store.path(s)) for s in todo}
    assert entries["fig:traj"]["parts"]["traj"]["runs"] == {"smoke/paper": dict(sorted(want.items()))}
    assert figures.verify_runs(outdir, store.root) == []

    _publish_run(store, todo[0], 99.0)  # recomputed with other records
    shutil.rmtree(store.path(todo[1]))   # pruned
    problems = figures.verify_runs(outdir, store.root)
    assert len(problems) == 1 and problems[0].startswith("fig:traj ")
    assert f"1 no longer in the store (e.g. smoke/paper/{store.path(todo[1]).name})" in problems[0]
    assert f"1 recomputed since (e.g. smoke/paper/{store.path(todo[0]).name})" in problems[0]
    assert "reprolib reproduce --only 15" in problems[0]
