"""``reprolib runs revalidate``: stale runs are accepted only when a recomputed sample matches byte for byte."""
import json

import pytest

from reprolib.cli import main
from reprolib.experiments import RunSpec, RunStore
from reprolib.experiments.execute import execute
from reprolib.experiments.revalidate import compare, revalidate
from reprolib.experiments.store import EQUIVALENCE_FILE, equivalent, spec_code_version


def _set_meta(store, spec, **changes):
    path = store.path(spec) / "run.json"
    meta = json.loads(path.read_text())
    for k, v in changes.items():
        if k == "files":
            meta["files"].update(v)
        else:
            meta[k] = v
    path.write_text(json.dumps(meta))


def test_a_matching_sample_is_accepted_per_method_and_profile_and_a_mismatch_is_not(tmp_path, capsys):
    store = RunStore(tmp_path)
    s0, s1 = (RunSpec.make("sca", s, profile="smoke") for s in (0, 1))   # the cheapest real runs
    for s in (s0, s1):
        assert execute(s.to_dict(), str(tmp_path))["status"] == "computed"
    cur = spec_code_version(s0)
    # s0 as if computed by code "a..." (same records); s1 by code "b...", with a record that differs
    _set_meta(store, s0, code_version="a" * 16)
    _set_meta(store, s1, code_version="b" * 16, files={"evaluations.csv.gz": "0" * 64})
    assert store.state(s0) == store.state(s1) == "stale"
    args = ["runs", "revalidate", "--profile", "smoke", "--scenario", "paper", "--only", "tab:sota", "--store",
            str(tmp_path)]
    assert main([*args, "--dry-run"]) == 0   # lists both groups, computes and writes nothing
    out = capsys.readouterr().out
    assert f"1 stale runs of code {'a' * 16}; would recompute {s0.name()} at {cur}" in out and "b" * 16 in out
    assert not (tmp_path / EQUIVALENCE_FILE).exists() and store.state(s0) == "stale"

    rc = main(["runs", "revalidate", "--profile", "smoke", "--scenario", "paper", "--only", "tab:sota",
               "--store", str(tmp_path), "--jobs", "2", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 1, out
    assert f"smoke/sca: 1 stale runs of code {'a' * 16}; 1 recomputed at {cur}: every record file identical" in out
    assert f"code {'b' * 16}" in out and "DIFFERENT" in out and "evaluations.csv.gz" in out

    entries = json.loads((tmp_path / EQUIVALENCE_FILE).read_text())["entries"]
    assert [(e["profile"], e["method"], e["old"], e["new"], e["runs"]) for e in entries] == \
        [("smoke", "sca", "a" * 16, cur, 1)]
    assert entries[0]["sample"][0]["hash"] == store.path(s0).name
    assert store.state(s0) == "done" and store.state(s1) == "stale"
    # scoped: another method, or another profile, of the same old code is not accepted
    assert not store.is_current(RunSpec.make("dppo", 0, profile="smoke"), {"code_version": "a" * 16})
    assert equivalent(tmp_path, "quick", "sca", "a" * 16, cur) is None
    # the scratch store is gone and status counts the accepted run
    assert not [p for p in (tmp_path / ".work").glob("revalidate-*")]
    assert main(["runs", "status", "--profile", "smoke", "--scenario", "paper", "--only", "tab:sota",
                 "--store", str(tmp_path), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)["tab:sota"]
    assert (st["done"], st["stale"], st["revalidated"]) == (1, 1, 1)


def test_an_acceptance_holds_for_every_method_that_shares_the_run(tmp_path):
    """``no-lm`` resolves to ``ic3net-mb``'s configuration (one run, one directory): an equivalence recorded for
    the method that computed the run makes it current for both, and one for an unrelated method for neither."""
    store = RunStore(tmp_path)
    mine, shared = RunSpec.make("ic3net-mb", 0, profile="smoke"), RunSpec.make("no-lm", 0, profile="smoke")
    assert store.path(mine) == store.path(shared)
    cur = spec_code_version(mine)
    meta = {"code_version": "a" * 16, "spec": {"method": "ic3net-mb"}}
    for method, current in (("dppo", False), ("ic3net-mb", True)):
        (tmp_path / EQUIVALENCE_FILE).write_text(json.dumps({"entries": [
            {"profile": "smoke", "method": method, "old": "a" * 16, "new": cur}]}))
        assert store.is_current(mine, meta) == store.is_current(shared, meta) == current, method


def test_nothing_stale_means_nothing_recomputed_and_bad_arguments_name_the_field(tmp_path):
    spec = RunSpec.make("sca", 0, profile="smoke")
    assert revalidate([spec], RunStore(tmp_path)) == []   # missing, not stale
    assert not (tmp_path / EQUIVALENCE_FILE).exists()
    with pytest.raises(Exception, match="sample"):
        revalidate([spec], RunStore(tmp_path), sample=0)


def test_compare_names_the_differing_files_and_refuses_a_recomputation_by_other_code():
    files = {"episodes.csv.gz": "1" * 64, "slots.csv.gz": "2" * 64}
    stored = {"code_version": "a" * 16, "files": files}
    assert compare(stored, {"code_version": "c" * 16, "files": dict(files)}, "c" * 16) == []
    assert compare(stored, {"code_version": "c" * 16, "files": {**files, "slots.csv.gz": "3" * 64}},
                   "c" * 16) == ["slots.csv.gz"]
    assert compare(stored, {"code_version": "c" * 16, "files": {"episodes.csv.gz": "1" * 64}},
                   "c" * 16) == ["slots.csv.gz"]   # a file missing on one side differs
    # identical files from a worker that ran other code prove nothing
    assert compare(stored, {"code_version": "a" * 16, "files": dict(files)}, "c" * 16) == \
        [f"recomputed by code {'a' * 16}, not {'c' * 16}"]


def test_a_checkpoint_of_accepted_code_is_resumed_and_one_of_other_code_is_not(tmp_path):
    from reprolib.experiments.execute import _fresh_work

    store = RunStore(tmp_path)
    spec = RunSpec.make("dppo", 0, profile="smoke")
    cur = spec_code_version(spec)
    (tmp_path / EQUIVALENCE_FILE).write_text(json.dumps({"entries": [
        {"profile": "smoke", "method": "dppo", "old": "a" * 16, "new": cur}]}))
    for old, kept in (("a" * 16, True), ("b" * 16, False), (cur, True)):
        work = store.work(spec)
        work.mkdir(parents=True, exist_ok=True)
        (work / "code_version").write_text(old)
        (work / "checkpoint.pt").write_bytes(b"state")
        _fresh_work(work, cur, store, spec)
        assert (work / "checkpoint.pt").exists() == kept, old
        assert (work / "code_version").read_text() == (old if kept else cur)
    # the acceptance is per method: another method's checkpoint of code "a..." starts afresh
    other = RunSpec.make("cppo", 0, profile="smoke")
    store.work(other).mkdir(parents=True)
    (store.work(other) / "code_version").write_text("a" * 16)
    (store.work(other) / "checkpoint.pt").write_bytes(b"state")
    _fresh_work(store.work(other), spec_code_version(other), store, other)
    assert not (store.work(other) / "checkpoint.pt").exists()
