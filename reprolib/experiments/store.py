"""The content-addressed run store: one directory per run, named by the hash of what the run computes.

A run's *key* (:func:`run_key`) is its resolved method configuration (names and descriptions left out, so
two registry ids with one configuration share a run), its resolved profile fields, its scenario preset name
and ``Scenario.content_hash()``, its seed and :data:`SCHEMA`, the version of the record layout below. Its
SHA-256 names the directory ``<root>/<profile>/<scenario>/<hash>/``, which holds

* ``episodes.csv.gz``, ``agents.csv.gz`` - per-iteration training records and per-UAV losses;
* ``slots.csv.gz`` - the per-slot evaluation trajectory of the final policy (:data:`SLOT_COLUMNS`; Fig. 8);
* ``evaluations.csv.gz`` - per-episode metrics on :func:`eval_episodes` held-out evaluation episodes
  (:func:`reprolib.learners.policy.evaluate`, environment seeds ``seed_int(seed, EVAL_STREAM, k)``): for a
  learner, of the policy saved at every evaluation point (``policy_episode``; the largest is the final
  policy; Fig. 6's CDFs), for a solver, of its final plan on the same episodes' stochastic channels;
* ``run.json`` - spec, key, :func:`code_version`, timing, provenance (git commit, package versions) and the
  SHA-256 of every record file.

Records are gzipped CSV with :data:`FLOAT_FORMAT` (7 significant digits, float32 precision) and a zero
gzip timestamp, so equal records are equal bytes; at about 100 KB per paper-profile run the committed
quick and paper grids fit the 50 MB budget (Parquet's per-column metadata alone is ~35 KB per table).

A run directory appears only complete: records are written into ``<root>/.work/<hash>/`` (where the
learner's checkpoint makes an interrupted run resumable) and the finished directory is renamed into place.
A published run whose ``code_version`` differs from the current code's is *stale*: listed, never silently
used - unless ``reprolib runs revalidate`` recomputed a sample of that method's stale runs at the current code
and got every record file back byte for byte; the store root's :data:`EQUIVALENCE_FILE` then lists the
(profile, method, old version, new version) and its evidence, and the method's runs of the old version count as
done (:meth:`RunStore.is_current`; :mod:`reprolib.experiments.revalidate`). ``code_version`` hashes the syntax trees, without docstrings, of the modules that determine a run's
numbers (:data:`CODE_EXCLUDE` lists the ones that determine none), so documentation edits keep runs current.
The set depends on the kind of run (:func:`code_kind`, :data:`KIND_EXCLUDE`): a learner run does not hash
``reprolib/competitors/``, so a change there leaves the learner runs current; a MATD3 run does not hash the
solvers' modules (:data:`SOLVER_MODULES`); any other run hashes everything not in :data:`CODE_EXCLUDE`. Tests
check that no hashed module imports an excluded one.

A solver (registry setting ``solver``: deterministic, the seed only picks its evaluation episodes) computes
one plan for all seeds: :func:`plan_key` is the run key without seed and evaluation episodes, plus the code
version, and ``<root>/.plans/<plan hash>/`` (:meth:`RunStore.plan_path`) holds the plan and its seed-free
records, published by atomic rename under the plan's lock (:meth:`RunStore.claim_plan`). A plan of other
code has another hash, so it is never reused; each seed's run still scores the plan on its own episodes.
"""
from __future__ import annotations

import ast
import contextlib
import dataclasses
import fcntl
import hashlib
import io
import json
import os
import shutil
from functools import lru_cache
from pathlib import Path
from typing import Iterator

import pandas as pd

from ..profiles import get_profile
from ..provenance import DEFAULT_PACKAGES, atomic_write_bytes, git_state, package_versions, repo_root, utc_now
from ..validation import ConfigError
from .grid import RunSpec

__all__ = ["SCHEMA", "TABLES", "EVAL_EPISODES", "eval_episodes", "SLOT_COLUMNS", "CODE_EXCLUDE", "KIND_EXCLUDE", "SOLVER_MODULES",
           "OFF_POLICY_RUNNERS",
           "RunStore", "run_key", "run_hash", "plan_key", "plan_hash", "shares_plan", "Busy", "PlanBusy",
           "code_version", "code_kind", "spec_code_version", "hashed_modules", "default_root", "records_bytes",
           "COMMITTED_PROFILES", "FLOAT_FORMAT", "EQUIVALENCE_FILE", "equivalences", "equivalent"]

#: Version of the record layout; part of every key (2: the ``evaluations`` table; 3: its ``action`` column,
#: mode and sampled evaluations of every learner policy).
SCHEMA = 3
#: Record tables of a run (``<name>.csv.gz``).
TABLES = ("episodes", "agents", "slots", "evaluations")
#: Held-out evaluation episodes per evaluated policy or plan, by profile (>= 20 for Fig. 6's CDFs; smoke
#: runs only exercise the path).
EVAL_EPISODES = {"smoke": 2, "quick": 20, "paper": 20}


def eval_episodes(profile: str) -> int:
    """:data:`EVAL_EPISODES` of ``profile`` (20 for a profile not listed)."""
    return EVAL_EPISODES.get(profile, 20)
#: ``printf`` format of floats in the records.
FLOAT_FORMAT = "%.7g"
#: Per-slot columns kept for the final evaluation episode (the learner's full per-slot report has 71
#: columns per evaluation and would make the committed results about 15x larger).
SLOT_COLUMNS = ("episode", "slot", "agent", "reward", "position_x", "position_y", "position_z",
                "throughput_bits", "data_rate_bps", "energy_total_j", "ee_u")
#: Profiles whose results are committed under ``paper/results/``; others go to ``build/runs/``. The smoke runs
#: are committed too (about 1.5 MB): CI then reads them instead of computing them for 7-8 minutes, and computes
#: only the ones a code change made stale (``paper/results/README.md``).
COMMITTED_PROFILES = ("smoke", "quick", "paper")
#: Modules (relative to the package) that do not change any run's numbers.
CODE_EXCLUDE = ("experiments", "paper", "theory", "cli.py", "figures.py", "plotting.py", "reproduce.py",
                "provenance.py", "bench.py", "__main__.py")
#: The solver competitors' own modules (paths relative to the package): a MATD3 run executes none of them.
SOLVER_MODULES = tuple(f"competitors/{m}.py" for m in ("bcd", "blocks", "bounds", "dinkelbach", "drl_sca", "model",
                                                        "runner", "sca"))
#: Kinds of run (:func:`code_kind`) -> further modules (folders, file names or package-relative paths) they do
#: not depend on. ``off-policy`` (MATD3) leaves the solvers out, so a solver fix does not make its runs stale.
KIND_EXCLUDE = {"learner": ("competitors",), "off-policy": SOLVER_MODULES, "other": ()}
#: Registry runners (:attr:`reprolib.methods.Method.runner`) whose runs are of kind ``off-policy``.
OFF_POLICY_RUNNERS = ("reprolib.competitors.matd3:train",)


#: File in a store root listing code versions accepted as equivalent by ``reprolib runs revalidate``.
EQUIVALENCE_FILE = "code-equivalence.json"


def equivalences(root: str | os.PathLike) -> list[dict]:
    """The entries of ``root``'s :data:`EQUIVALENCE_FILE` (empty if there is none)."""
    p = Path(root) / EQUIVALENCE_FILE
    try:
        return _read_equivalences(str(p), p.stat().st_mtime_ns)
    except FileNotFoundError:
        return []


@lru_cache(maxsize=8)
def _read_equivalences(path: str, mtime_ns: int) -> list[dict]:
    return json.loads(Path(path).read_text())["entries"]


def equivalent(root: str | os.PathLike, profile: str, method: str, old: str, new: str) -> dict | None:
    """The entry of :func:`equivalences` that accepts ``method``'s ``profile`` runs of code ``old`` under ``new``."""
    return next((e for e in equivalences(root) if (e["profile"], e["method"], e["old"], e["new"])
                 == (profile, method, old, new)), None)


def default_root(profile: str) -> Path:
    """``$REPROLIB_RUNS``, else ``paper/results`` for :data:`COMMITTED_PROFILES` and ``build/runs`` otherwise."""
    env = os.environ.get("REPROLIB_RUNS")
    if env:
        return Path(env)
    return repo_root() / ("paper/results" if profile in COMMITTED_PROFILES else "build/runs")


def code_kind(method: str) -> str:
    """``"learner"`` for a method trained by the learners' ``train``, ``"off-policy"`` for MATD3
    (:data:`OFF_POLICY_RUNNERS`), ``"other"`` for the rest (solvers, DRL-SCA: its per-slot solver uses the
    solvers' modules)."""
    from .. import methods

    m = methods.get(method)
    if m.learned and m.runner == methods.Method.runner:
        return "learner"
    return "off-policy" if m.runner in OFF_POLICY_RUNNERS else "other"


def code_version(kind: str = "other", package: str | os.PathLike | None = None) -> str:
    """16-hex SHA-256 over the docstring-free syntax trees of the modules that determine a run of ``kind``.

    ``kind``: a key of :data:`KIND_EXCLUDE` (:func:`code_kind` of the run's method; ``"other"`` hashes
    every module not in :data:`CODE_EXCLUDE`). ``package``: the ``reprolib`` source folder to hash
    (default: this one, hashed once per process and kind).
    """
    if kind not in KIND_EXCLUDE:
        raise ConfigError(f"kind = {kind!r} is invalid: must be one of {', '.join(KIND_EXCLUDE)}")
    if package is not None:
        return _code_version(Path(package).resolve(), kind)
    return _this_code_version(kind)


@lru_cache(maxsize=None)
def _this_code_version(kind: str) -> str:
    return _code_version(Path(__file__).resolve().parents[1], kind)


def hashed_modules(pkg: Path, kind: str) -> list[Path]:
    """The ``.py`` files under ``pkg`` that :func:`code_version` hashes for ``kind``, sorted."""
    skip = CODE_EXCLUDE + KIND_EXCLUDE[kind]
    return [p for p in sorted(pkg.rglob("*.py"))
            if not (p.relative_to(pkg).parts[0] in skip or p.name in skip or p.relative_to(pkg).as_posix() in skip)]


def _code_version(pkg: Path, kind: str) -> str:
    h = hashlib.sha256()
    for path in hashed_modules(pkg, kind):
        rel = path.relative_to(pkg)
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            body = getattr(node, "body", None)
            if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                    and isinstance(getattr(body[0], "value", None), ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
        h.update(rel.as_posix().encode() + b"\0" + ast.dump(tree).encode() + b"\0")
    return h.hexdigest()[:16]


def spec_code_version(spec: RunSpec) -> str:
    """:func:`code_version` of the kind of run ``spec`` is."""
    return code_version(code_kind(spec.method))


def resolved_profile(spec: RunSpec):
    """The :class:`~reprolib.profiles.Profile` of ``spec`` with its profile overrides (``env_options`` merged)."""
    prof = get_profile(spec.profile)
    _, po = spec.overrides()
    if "env_options" in po:
        po["env_options"] = {**prof.env_options, **po["env_options"]}
    try:
        return dataclasses.replace(prof, **po)
    except TypeError:
        raise ConfigError(f"profile_overrides = {sorted(po)} is invalid: allowed keys are the fields of "
                          f"Profile ({', '.join(f.name for f in dataclasses.fields(prof))})") from None


def run_key(spec: RunSpec) -> dict:
    """What ``spec`` computes, as plain JSON data (:class:`ConfigError` for an unknown method or preset)."""
    from .. import methods
    from ..scenario import Scenario

    mo, _ = spec.overrides()
    prof = resolved_profile(spec)
    training = prof.training()
    m = methods.get(spec.method)
    if m.learned and m.implemented and m.runner == methods.Method.runner:  # a learner: its resolved config
        cfg = methods.learner_config(spec.method, **{**prof.method_overrides, **mo}).to_dict()
        cfg.pop("name"), cfg.pop("description")
        training.pop("method_overrides")
    else:  # a solver or a method with its own runner: what it is told
        cfg = {"method": spec.method, "runner": m.runner, "overrides": mo}
    scn = Scenario.preset(spec.scenario)
    return {"schema": SCHEMA, "method": cfg, "profile": training,
            "scenario": {"preset": spec.scenario, "hash": scn.content_hash()}, "seed": spec.seed,
            "evaluation_episodes": eval_episodes(spec.profile)}


def run_hash(spec: RunSpec) -> str:
    """20-hex SHA-256 of :func:`run_key` (the run's directory name)."""
    blob = json.dumps(run_key(spec), sort_keys=True, separators=(",", ":"), default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def shares_plan(spec: RunSpec) -> bool:
    """Whether the runs of every seed of ``spec`` share one plan (a method of registry setting ``solver``)."""
    from .. import methods

    return methods.get(spec.method).setting == "solver"


def plan_key(spec: RunSpec) -> dict:
    """What the plan of a :func:`shares_plan` run depends on: :func:`run_key` without ``seed`` and
    ``evaluation_episodes``, with the profile's name and :func:`spec_code_version` (a plan of other code is
    another plan)."""
    if not shares_plan(spec):
        raise ConfigError(f"method = {spec.method!r} is invalid here: only solvers share a plan across seeds")
    key = run_key(spec)
    del key["seed"], key["evaluation_episodes"]
    return {**key, "profile_name": spec.profile, "code_version": spec_code_version(spec)}


def plan_hash(spec: RunSpec) -> str:
    """20-hex SHA-256 of :func:`plan_key` (the plan's directory name)."""
    blob = json.dumps(plan_key(spec), sort_keys=True, separators=(",", ":"), default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def records_bytes(df: pd.DataFrame) -> bytes:
    """``df`` as deterministic gzipped CSV (:data:`FLOAT_FORMAT`, gzip mtime 0, no file name)."""
    buf = io.BytesIO()
    df.to_csv(buf, index=False, float_format=FLOAT_FORMAT, lineterminator="\n",
              compression={"method": "gzip", "mtime": 0, "compresslevel": 9})
    return buf.getvalue()


class Busy(RuntimeError):
    """Another process holds the run (its lock in ``<root>/.work``)."""


class PlanBusy(Busy):
    """Another process is computing the plan a run needs (its lock in ``<root>/.plans/.work``)."""


@contextlib.contextmanager
def _flock(path: Path, wait: bool, busy: type, message: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (released by the kernel if the process dies); ``busy(message)``
    if another process holds it and not ``wait``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            raise busy(message) from None
        yield
    finally:
        os.close(fd)


class RunStore:
    """Run directories under ``root`` (None: :func:`default_root` of each run's profile).

    States (:meth:`state`): ``done``, ``stale`` (published by other code), ``running`` (locked by a live
    process), ``partial`` (interrupted; resumes from its checkpoint), ``missing``, ``unavailable`` (method
    not implemented or preset not defined).
    """

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root) if root is not None else None

    def profile_root(self, profile: str) -> Path:
        """The store root that holds ``profile``'s runs (``root``, else :func:`default_root`)."""
        return self.root if self.root is not None else default_root(profile)

    def base(self, spec: RunSpec) -> Path:
        return self.profile_root(spec.profile)

    def path(self, spec: RunSpec) -> Path:
        """The published directory of ``spec``."""
        return self.base(spec) / spec.profile / spec.scenario / run_hash(spec)

    def work(self, spec: RunSpec) -> Path:
        """Where ``spec`` is trained (checkpoint, learner records) before publication."""
        return self.base(spec) / ".work" / run_hash(spec)

    def meta(self, spec: RunSpec) -> dict | None:
        """``run.json`` of the published run, or None."""
        p = self.path(spec) / "run.json"
        return json.loads(p.read_text()) if p.is_file() else None

    def state(self, spec: RunSpec) -> str:
        from .. import methods

        try:
            m = methods.get(spec.method)
            run_hash(spec)
        except ConfigError:
            return "unavailable"
        if not m.implemented:
            return "unavailable"
        meta = self.meta(spec)
        if meta is not None:
            return "done" if self.is_current(spec, meta) else "stale"
        lock = self.work(spec).with_suffix(".lock")
        if lock.exists():
            try:
                with self.claim(spec, create=False):
                    pass
            except Busy:
                return "running"
        return "partial" if self.work(spec).is_dir() else "missing"

    def is_current(self, spec: RunSpec, meta: dict) -> bool:
        """Whether the published run ``meta`` (its ``run.json``) holds what the current code computes for ``spec``:
        the same code version, or one :func:`equivalent` to it for this profile and for ``spec``'s method or the
        method that computed the run. A run is shared by every method whose resolved configuration hashes to it
        (``no-lm`` is ``ic3net-mb``'s run), so an acceptance recorded under one of them holds for all."""
        cur = spec_code_version(spec)
        if meta["code_version"] == cur:
            return True
        owners = dict.fromkeys((spec.method, meta.get("spec", {}).get("method", spec.method)))
        return any(equivalent(self.base(spec), spec.profile, m, meta["code_version"], cur) is not None for m in owners)

    @contextlib.contextmanager
    def claim(self, spec: RunSpec, create: bool = True) -> Iterator[Path]:
        """Hold the run's lock (released by the kernel if the process dies); yields the work directory."""
        work = self.work(spec)
        with _flock(work.with_suffix(".lock"), False, Busy, f"{spec.name()} is being computed by another process"):
            if create:
                work.mkdir(exist_ok=True)
            yield work

    def plan_path(self, spec: RunSpec) -> Path:
        """The published plan of a :func:`shares_plan` run (``<root>/.plans/<plan hash>``)."""
        return self.base(spec) / ".plans" / plan_hash(spec)

    @contextlib.contextmanager
    def claim_plan(self, spec: RunSpec, wait: bool = True) -> Iterator[Path]:
        """Hold the lock of ``spec``'s plan (waiting for it, or :class:`PlanBusy` without ``wait``); yields the
        plan's work directory (``<root>/.plans/.work/<plan hash>``)."""
        h = plan_hash(spec)
        work = self.base(spec) / ".plans" / ".work" / h
        with _flock(work.with_suffix(".lock"), wait, PlanBusy,
                    f"the plan of {spec.name()} ({h}) is being computed by another process"):
            work.mkdir(exist_ok=True)
            yield work

    def publish(self, spec: RunSpec, frames: dict[str, pd.DataFrame], info: dict) -> Path:
        """Write the records of a finished run and rename them into place (replacing a stale run)."""
        final = self.path(spec)
        tmp = self.work(spec) / "publish"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        files = {}
        for name in TABLES:
            data = records_bytes(frames[name])
            atomic_write_bytes(tmp / f"{name}.csv.gz", data)
            files[f"{name}.csv.gz"] = hashlib.sha256(data).hexdigest()
        meta = {"spec": spec.to_dict(), "name": spec.name(), "hash": run_hash(spec), "key": run_key(spec),
                "code_version": spec_code_version(spec), "code_kind": code_kind(spec.method), "files": files,
                "created": utc_now(), "git": git_state(),
                "packages": package_versions((*DEFAULT_PACKAGES, "distributed")), **info}
        atomic_write_bytes(tmp / "run.json", json.dumps(meta, indent=2, sort_keys=True, default=repr).encode())
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists():  # stale: move it aside first (a reader sees "missing" for an instant, never a mix)
            old = self.work(spec) / "replaced"
            shutil.rmtree(old, ignore_errors=True)
            os.replace(final, old)
        os.replace(tmp, final)
        return final

    def read(self, spec: RunSpec, table: str) -> pd.DataFrame:
        if table not in TABLES:
            raise ConfigError(f"table = {table!r} is invalid: must be one of {', '.join(TABLES)}")
        return pd.read_csv(self.path(spec) / f"{table}.csv.gz")

    def clean(self, spec: RunSpec) -> None:
        """Remove the work directory (checkpoint, learner CSVs) of a published run."""
        shutil.rmtree(self.work(spec), ignore_errors=True)
        with contextlib.suppress(FileNotFoundError):
            self.work(spec).with_suffix(".lock").unlink()
