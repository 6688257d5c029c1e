"""Fault injection (issue 14): kills, Ctrl-C, bad paths and files, bad actions; what a new user runs into.

Each test provokes one fault the way it happens in practice (SIGKILL at every rename of a figure save, SIGKILL
inside a checkpoint write, SIGINT to a running ``reprolib reproduce``, a file or unwritable folder as ``--out``,
a folder or a non-UTF-8 file as ``--config``) and checks the behaviour promised in the README.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import pytest

from reprolib import cli, figures, provenance, reproduce

ROOT = Path(__file__).resolve().parents[1]


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _child(code: str, *args: str, env: dict | None = None, **kw) -> subprocess.Popen:
    """A fresh Python process running ``code`` (SIGINT at its default handler, its own session).

    The handler is set explicitly: a process started in the background by a shell without job control
    (``nohup pytest ... &``) inherits SIGINT as ignored, and Python then keeps it ignored.
    """
    code = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n" + textwrap.dedent(code)
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=ROOT,
                            env={**os.environ, "MPLBACKEND": "Agg", **(env or {})},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, **kw)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by its parent) is dead for our purpose
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


# --------------------------------------------------------------------------- 2. a figure and its entry are one unit
_SAVE = """
import os, signal, sys
import matplotlib.pyplot as plt, pandas as pd
from reprolib import figures
version, kill_at, directory = sys.argv[1], int(sys.argv[2]), sys.argv[3]
fig, ax = plt.subplots(figsize=(2, 1.5))
ax.plot([0, 1], [0, 1] if version == "A" else [1, 0])
real_replace, calls = os.replace, [0]

def replace(src, dst):  # SIGKILL just before the kill_at-th rename of this save
    calls[0] += 1
    if calls[0] == kill_at:
        os.kill(os.getpid(), signal.SIGKILL)
    return real_replace(src, dst)

if kill_at == 0:  # SIGKILL in the middle of writing the PNG
    real_savefig = fig.savefig
    def savefig(fh, **kw):
        fh.write(b"half a PNG"); fh.flush(); os.kill(os.getpid(), signal.SIGKILL)
    fig.savefig = savefig
os.replace = replace
figures.save_figure(fig, label="fig:unit", name="unit", data=pd.DataFrame({"version": [version]}),
                    directory=directory)
"""


@pytest.mark.parametrize("kill_at", [0, 1, 2, 3, 4, 5, 99])
def test_kill9_during_a_figure_save_leaves_old_or_new_never_a_mix(tmp_path, kill_at):
    import matplotlib.pyplot as plt

    d = tmp_path / "figs"
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [0, 1])
    figures.save_figure(fig, label="fig:unit", name="unit", data=pd.DataFrame({"version": ["A"]}), directory=d)
    plt.close(fig)
    old = {p.name: _sha(p) for p in d.iterdir() if not p.name.startswith(".")}
    rc = _child(_SAVE, "B", str(kill_at), str(d)).wait(60)
    assert rc == (0 if kill_at == 99 else -signal.SIGKILL)
    # what the next run does first: finish or discard the killed save, then check every file against the manifest
    report = figures.repair(d)
    assert report["problems"] == []
    assert not list(d.glob(".*.tmp")) and not list(d.glob(".*.journal.json"))
    entry = figures.load_manifest(d)["entries"]["fig:unit"]
    version = pd.read_csv(d / "unit.csv")["version"][0]
    # renames: 1 = the journal (not yet written -> old version), 2.. = publishing (journal replayed -> new)
    assert version == ("A" if kill_at in (0, 1) else "B")
    if version == "A":
        assert {p.name: _sha(p) for p in d.iterdir() if not p.name.startswith(".")} == old
    for f in entry["files"]:
        assert _sha(d / f) == next(r["sha256"] for r in entry["parts"]["unit"]["files"] if r["path"] == f)


def test_stale_temporaries_are_removed_and_ignored_by_git(tmp_path):
    d = tmp_path / "figs"
    d.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = [d / f".a.png.p{dead.pid}.x1y2z3ab.tmp", d / ".a.pdf.abcdefgh.tmp"]  # a killed writer's; pre-pid name
    live = d / f".b.png.p{os.getpid()}.k2k2k2k2.tmp"  # being written right now by this process
    for p in [*stale, live]:
        p.write_bytes(b"partial")
    report = figures.repair(d)
    assert sorted(report["removed"]) == sorted(p.name for p in stale)
    assert live.exists() and not any(p.exists() for p in stale)
    names = ["figures/.fig01.png.p123.abcdefgh.tmp", "figures/.123-7f.journal.json",
             "runs/x/.checkpoint.pt.p9.abcdefgh.tmp"]
    ignored = subprocess.run(["git", "check-ignore", "--no-index", *names], cwd=ROOT, capture_output=True, text=True)
    assert ignored.stdout.split() == names


def test_verify_manifest_names_a_file_from_another_run(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    monkeypatch.setenv("REPROLIB_FIGURES", str(tmp_path))
    fig, ax = plt.subplots()
    figures.save_figure(fig, label="fig:x", name="x", data=pd.DataFrame({"a": [1]}))
    plt.close(fig)
    assert figures.verify_manifest(tmp_path) == []
    (tmp_path / "x.csv").write_text("a\n2\n")  # e.g. left by a run of another profile before this fix
    (tmp_path / "x.pdf").unlink()
    problems = figures.verify_manifest(tmp_path)
    assert any("x.csv differs from its manifest entry" in p for p in problems)
    assert any("x.pdf is missing" in p for p in problems)


# --------------------------------------------------------------------------- kill -9 during a checkpoint write
_TRAIN = """
import os, signal, sys, torch
from reprolib.learners.toy import SwarmEnv
from reprolib.learners.train import train
out, kill_at = sys.argv[1], int(sys.argv[2])
real_save, calls = torch.save, [0]

def save(obj, fh, *a, **kw):  # the kill_at-th checkpoint dies half-written
    calls[0] += 1
    if calls[0] == kill_at:
        fh.write(b"half a checkpoint"); fh.flush(); os.kill(os.getpid(), signal.SIGKILL)
    return real_save(obj, fh, *a, **kw)

torch.save = save
torch.set_num_threads(1)
train("dppo", lambda: SwarmEnv(num_agents=3, kappa=2, horizon=8), profile="smoke", seed=2, episodes=3, out=out,
      profile_overrides={"checkpoint_every": 1})
"""


def test_kill9_during_a_checkpoint_write_resumes_to_identical_records(tmp_path):
    from reprolib.learners.toy import SwarmEnv
    from reprolib.learners.train import train

    full, cut = tmp_path / "full", tmp_path / "cut"
    train("dppo", lambda: SwarmEnv(num_agents=3, kappa=2, horizon=8), profile="smoke", seed=2, episodes=3,
          out=full, profile_overrides={"checkpoint_every": 1})
    assert _child(_TRAIN, str(cut), "2").wait(300) == -signal.SIGKILL
    assert list(cut.glob(".checkpoint.pt.p*.tmp")), "the kill should leave a half-written temporary"
    assert _child(_TRAIN, str(cut), "-1").wait(300) == 0  # the same command again resumes
    assert not list(cut.glob(".*.tmp"))
    for f in ("episodes.csv", "agents.csv", "slots.csv"):
        assert (full / f).read_bytes() == (cut / f).read_bytes(), f


# --------------------------------------------------------------------------- 4. bad paths and files: rc 2, one line
def _main(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


def _unwritable_dir(tmp_path) -> Path:
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o555)
        return d
    for d in (Path("/sys"), Path("/proc")):  # root ignores permission bits; these refuse new files even to root
        try:
            open(d / "reprolib-probe", "xb").close()
            (d / "reprolib-probe").unlink()
        except OSError:
            return d
    pytest.skip("no folder that this (root) user cannot write")


@pytest.mark.parametrize("command", [["train", "dppo", "--out"], ["theory", "check", "--out"],
                                     ["reproduce", "--figures"]])
def test_out_that_is_a_file_under_a_file_or_unwritable(tmp_path, capsys, command):
    f = tmp_path / "afile"
    f.write_text("x")
    flag = command[-1]
    for value, says in [(f, "it is a file"), (f / "sub", f"{str(f)!r} is a file"),
                        (_unwritable_dir(tmp_path) / "new", "is not writable")]:
        rc, _, err = _main(capsys, *command, str(value))
        assert rc == 2
        assert err.startswith(f"reprolib: error: {flag} = {str(value)!r} is invalid: ") and says in err
        assert len(err.strip().splitlines()) == 1
    assert f.read_text() == "x"


def test_out_holding_another_configuration(tmp_path, capsys):
    (tmp_path / "config.json").write_text(json.dumps({"method": "cppo", "seed": 7}))
    rc, _, err = _main(capsys, "train", "dppo", "--episodes", "1", "--no-progress", "--out", str(tmp_path))
    assert rc == 2
    assert "holds a run with a different configuration (differs in" in err and "method" in err and "seed" in err
    assert json.loads((tmp_path / "config.json").read_text()) == {"method": "cppo", "seed": 7}


@pytest.mark.parametrize("content, says", [
    (None, "is a folder"),
    (b"\xff\xfe num_uavs = 3", "is not UTF-8"),
    (b"num_uavs = = 3", "is not valid TOML"),
    (b"num_uavs = -3", "num_uavs = -3 is invalid"),
    (b"no_such_key = 1", "unknown scenario key"),
])
def test_bad_config_files(tmp_path, capsys, content, says):
    path = tmp_path / "c.toml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    rc, _, err = _main(capsys, "scenario", "show", "--config", str(path))
    assert rc == 2 and err.startswith("reprolib: error: ") and says in err, err


def test_train_without_out_says_nothing_is_kept(capsys, monkeypatch):
    from reprolib import methods

    class Record:
        episodes, out = pd.DataFrame({"episode": [0]}), None

    monkeypatch.setattr(methods, "run", lambda *a, **k: Record())
    rc, out, err = _main(capsys, "train", "dppo", "--episodes", "1")
    assert rc == 0 and "no --out given, so nothing is kept" in err and json.loads(out)["out"] is None


@pytest.mark.parametrize("out", [True, False])
def test_ctrl_c_in_train_is_one_line(tmp_path, capsys, monkeypatch, out):
    from reprolib import methods

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(methods, "run", interrupted)
    argv = ["train", "dppo", *(["--out", str(tmp_path / "run")] if out else [])]
    rc, _, err = _main(capsys, *argv)
    lines = [ln for ln in err.splitlines() if "interrupted" in ln]
    assert rc == cli.EXIT_INTERRUPTED and len(lines) == 1
    assert ("run the same command again to resume" in lines[0]) == out


# --------------------------------------------------------------------------- the runner: profiles, Ctrl-C, timeouts
def _notebook(path: Path, body: str) -> None:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    params = nbformat.v4.new_code_cell('profile = "smoke"')
    params.metadata["tags"] = ["parameters"]
    nb.cells = [params, nbformat.v4.new_code_cell(body)]
    nbformat.write(nb, str(path))


_TABLE = """\
import pandas as pd
from reprolib.figures import save_table
save_table(pd.DataFrame({"x": [1]}), label="nb:one", name="one")
save_table(pd.DataFrame({"x": [2]}), label="nb:two", name="two")
"""
_SLEEP = """\
import os, time
open(os.path.join(os.environ["PIDDIR"], "kernel.pid"), "w").write(str(os.getpid()))
time.sleep(float(os.environ.get("SLEEP", "60")))
"""


@pytest.fixture
def project(tmp_path):
    (tmp_path / "notebooks").mkdir()
    _notebook(tmp_path / "notebooks" / "01_table.ipynb", _TABLE)
    _notebook(tmp_path / "notebooks" / "02_sleep.ipynb", _SLEEP)
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "committed.csv").write_text("paper profile\n")
    return tmp_path


def test_smoke_profile_leaves_committed_figures_alone(project, monkeypatch):
    monkeypatch.setenv("SLEEP", "0")
    monkeypatch.setenv("PIDDIR", str(project))
    before = {p.name: _sha(p) for p in (project / "figures").iterdir()}
    records = reproduce.run("smoke", root=project, progress=False)
    assert [r["status"] for r in records] == ["ok", "ok"]
    assert {p.name: _sha(p) for p in (project / "figures").iterdir()} == before
    out = project / "build" / "figures-smoke"
    assert set(figures.load_manifest(out)["entries"]) == {"nb:one", "nb:two"}
    summary = json.loads((project / "build" / "reproduce.json").read_text())
    note = reproduce.format_summary(summary)
    assert f"{out}/ (5 files" in note and "2 of 2 notebooks ok" in note and "were not touched" in note
    assert summary["stale_figures"] == [] and "stale:" not in note  # these notebooks read no runs
    assert "\n  stale: fig:x was made" in reproduce.format_summary({**summary, "stale_figures": ["fig:x was made"]})
    # 8: kernels talk over IPC, so the kernel logs hold no TCP warning (they would with the default transport)
    logs = [Path(r["kernel_log"]) for r in records]
    assert all(p.is_file() for p in logs) and not any("over TCP" in p.read_text() for p in logs)
    # explicitly asked: the committed folder is written
    reproduce.run("smoke", only="01", root=project, progress=False, figures_dir="figures")
    assert (project / "figures" / "MANIFEST.json").is_file() and (project / "figures" / "committed.csv").is_file()


def test_git_state_is_taken_once_before_the_run(project, monkeypatch):
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(project.parent))
    git = ["git", "-C", str(project), "-c", "user.name=t", "-c", "user.email=t@example.org"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "x"], check=True)
    reproduce.run("paper", only="01", root=project, progress=False)  # the paper profile writes figures/
    subprocess.run([*git, "add", "figures"], check=True)
    subprocess.run([*git, "commit", "-qm", "figures"], check=True)
    head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    reproduce.run("paper", only="01", root=project, progress=False)  # the first save dirties the tree
    assert subprocess.run([*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                          text=True).stdout.strip(), "the run rewrote tracked files"
    entries = figures.load_manifest(project / "figures")["entries"]
    assert [e["git"] for e in entries.values()] == [{"commit": head, "dirty": False}] * 2


def test_timeout_accepts_a_float_and_names_notebook_and_cell(project, monkeypatch, capsys):
    monkeypatch.setenv("PIDDIR", str(project))
    records = reproduce.run("smoke", only="02", root=project, progress=False, timeout=2.5)
    err = capsys.readouterr().err
    assert records[0]["status"] == "failed" and records[0]["error"]["ename"] == "CellTimeoutError"
    assert "notebook 02_sleep.ipynb timed out in cell 1 `import os, time`" in err and "--timeout" in err
    assert records[0]["seconds"] < 30
    assert not _alive(int((project / "kernel.pid").read_text()))


_CLI_IN = """
import sys
from pathlib import Path
from reprolib import cli, provenance, reproduce
root = Path(sys.argv[1])
provenance.repo_root = reproduce.repo_root = lambda: root  # the CLI on a throwaway project
sys.exit(cli.main(sys.argv[2:]))
"""


def test_ctrl_c_in_reproduce_one_line_no_orphan_kernel_resumable(project):
    env = {"PIDDIR": str(project), "SLEEP": "900"}  # the cell outlasts any startup delay; SIGINT ends it
    p = _child(_CLI_IN, str(project), "reproduce", "--profile", "smoke", "--no-progress", env=env)
    pid_file = project / "kernel.pid"
    deadline = time.time() + 600  # generous: a loaded 2-core machine starts kernels slowly
    def started():
        return pid_file.exists() and pid_file.read_text().strip() != ""  # written, not only created

    while not started() and time.time() < deadline and p.poll() is None:
        time.sleep(0.2)
    assert started(), f"the kernel did not start (runner rc {p.poll()})"
    kernel = int(pid_file.read_text())
    os.kill(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == cli.EXIT_INTERRUPTED
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted in 02_sleep.ipynb in cell 1" in err
    time.sleep(1)
    assert not _alive(kernel), "the kernel outlived the runner"
    summary = json.loads((project / "build" / "reproduce.json").read_text())
    assert [r["status"] for r in summary["notebooks"]] == ["ok", "interrupted"]
    assert (project / "build" / "figures-smoke" / "one.csv").is_file()
    # the printed command continues the run
    resume = re.search(r"continue with: reprolib (.*)$", err.strip()).group(1).split()
    p = _child(_CLI_IN, str(project), *resume, "--no-progress", env={**env, "SLEEP": "0"})
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    assert "02_sleep.ipynb" in out and "1 of 1 notebooks ok" in out


# --------------------------------------------------------------------------- 6. env input
def test_env_refuses_string_complex_and_names_the_agent():
    from reprolib.env.pz import parallel_env

    env = parallel_env()
    env.reset(seed=0)
    d = env.core.act_dim
    good = {a: np.zeros(d) for a in env.agents}
    for bad, says in [("0.1", "str"), (np.full(d, "0.1"), "dtype <U3"), (np.zeros(d) + 0.5j, "complex"),
                      (np.zeros(d, bool), "bool"), ([None] * d, "object")]:
        with pytest.raises(ValueError, match=f"action of uav_2 is invalid .*{re.escape(says)}.*real numbers"):
            env.step({**good, "uav_2": bad})
    nan = np.zeros(d)
    nan[4] = np.nan
    with pytest.raises(ValueError, match=r"action of uav_2\[4\] = nan: actions must be finite"):
        env.step({**good, "uav_2": nan})
    core = env.core
    x = np.zeros((core.batch, core.num_agents, d))
    with pytest.raises(ValueError, match="action is invalid .*complex"):
        core.step(x + 1j)
    x[0, 1, 3] = np.inf
    with pytest.raises(ValueError, match=r"action\[0, 1, 3\] = inf \(env 0, agent 1, component 3\)"):
        core.step(x)


# --------------------------------------------------------------------------- 7. theory check verdicts
def test_theory_verdict_never_says_holds_on_a_refuted_statement(capsys):
    from reprolib.theory.check import format_report, run_checks, verdict

    res = run_checks(instances=1, seed=0, adversarial_steps=0, progress=True,
                     names=["thm1_vanilla", "thm1_vanilla_corrected"])
    assert "random instances" in capsys.readouterr().err  # the progress bar
    assert res["results"]["thm1_vanilla"]["violations"] == 0  # one random instance does not find it ...
    assert verdict("thm1_vanilla", res).startswith("VIOLATED (known counterexample thm1_two_agents")  # ... this does
    assert verdict("thm1_vanilla_corrected", res) == "no violation in 1 instances"
    assert not re.search(r"\bholds\s*$", format_report(res), re.M)


# --------------------------------------------------------------------------- 9, 10: the test command, the CLI texts
def test_readme_test_command_has_its_own_temp_root_and_ci_extracts_it():
    ci = (ROOT / ".ci" / "run").read_text()
    awk = re.search(r"cmd=\$\(awk '([^']*)' README.md\)", ci).group(1)
    cmd = subprocess.run(["awk", awk, "README.md"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert "pytest" in cmd and re.search(r"--basetemp[= ]build/", cmd) and "-p no:cacheprovider" in cmd


def test_hypothesis_is_derandomised():
    from hypothesis import settings

    if os.environ.get("HYPOTHESIS_PROFILE", "reprolib") == "reprolib":
        assert settings.default.derandomize and settings.default.database is None


def _parsers(parser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def test_version_and_help_texts(capsys):
    with pytest.raises(SystemExit) as ex:
        cli.main(["--version"])
    assert ex.value.code == 0
    assert capsys.readouterr().out.strip() == f"reprolib {provenance.package_versions(['reprolib'])['reprolib']}"
    n = 0
    for parser in _parsers(cli.build_parser()):
        text = parser.format_help()
        assert not re.search(r"``|:(func|class|mod|meth|data):`", text), parser.prog
        for action in parser._actions:
            if action.option_strings and action.nargs != 0 \
                    and not any(action.default is v for v in (None, False, argparse.SUPPRESS)):
                assert "(default: " in (parser._get_formatter()._get_help_string(action) or ""), \
                    (parser.prog, action.dest)
                n += 1
    assert n >= 5


def test_train_scenario_option_reaches_the_runner(tmp_path, capsys, monkeypatch):
    from reprolib import Scenario, methods

    seen = {}

    class Record:
        episodes, out = pd.DataFrame({"episode": [0]}), None

    monkeypatch.setattr(methods, "run", lambda mid, **kw: seen.update(kw) or Record())
    assert _main(capsys, "train", "dppo", "--scenario", "coupled")[0] == 0 and seen["scenario"] == "coupled"
    toml = tmp_path / "s.toml"
    toml.write_text("num_uavs = 3\n")
    assert _main(capsys, "train", "dppo", "--scenario", str(toml))[0] == 0
    assert seen["scenario"] == Scenario.paper().replace(num_uavs=3)
    rc, _, err = _main(capsys, "train", "dppo", "--scenario", "nope")
    assert rc == 2 and "scenario = 'nope' is invalid" in err
