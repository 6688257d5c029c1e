"""`reprolib reproduce`: execute the numbered notebooks headless, and load the paper material.

:func:`run` executes ``notebooks/NN_*.ipynb`` in order with papermill, one kernel at a time,
injecting the profile into each notebook's ``parameters`` cell, and writes

- the executed copies to ``<build>/notebooks/`` (and optionally HTML to ``<build>/html/``),
- a run summary ``<build>/reproduce.json`` and each kernel's own stderr to ``<build>/logs/``,
- figures and tables (written by the notebooks through :mod:`reprolib.figures`) to the
  figures directory, which the kernels receive as ``REPROLIB_FIGURES``: the committed
  ``figures/`` for the paper profile, ``build/figures-<profile>/`` for the others
  (:func:`reprolib.figures.default_figures_dir`), unless a directory is given.

Before the first notebook the runner finishes saves that a killed run left half-published in
the figures directory (:func:`reprolib.figures.repair`) and takes the git state once, so a run's
own writes do not mark its manifest entries dirty. Kernels talk to the runner over local IPC
sockets (no TCP ports); on Ctrl-C the current kernel is stopped and :class:`Interrupted` says
which notebooks remain.

The paper material (claims, symbols, errata, the sections map) is :mod:`reprolib.paper`.
"""
from __future__ import annotations

import ast
import contextlib
import fnmatch
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


from .profiles import PROFILE_NAMES, get_profile
from .provenance import atomic_write_text, git_state, package_versions, repo_root, utc_now

__all__ = [
    "Interrupted",
    "NotebookCheck",
    "ReproduceError",
    "discover_notebooks",
    "format_summary",
    "inspect_notebook",
    "run",
    "select_notebooks",
]


_NOTEBOOK_RE = re.compile(r"^\d{2}_[A-Za-z0-9_\-]+\.ipynb$")
_ANSI_RE = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


class ReproduceError(RuntimeError):
    """A notebook failed; ``str(err)`` names the notebook, the cell and the exception.

    Attributes
    ----------
    results : list of dict
        The per-notebook records of the run (as returned by :func:`run` on success).
    """

    def __init__(self, message: str, results: list[dict]):
        super().__init__(message)
        self.results = results


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run`: the summary is written, the kernel stopped; ``str(err)`` is one line.

    Attributes
    ----------
    results : list of dict
        The per-notebook records (the interrupted notebook has status ``interrupted``).
    remaining : list of str
        Notebooks not completed, for ``--only``.
    """

    def __init__(self, message: str, results: list[dict], remaining: list[str]):
        super().__init__(message)
        self.results = results
        self.remaining = remaining

    def __str__(self) -> str:
        return str(self.args[0])


# --------------------------------------------------------------------------- notebook discovery
def discover_notebooks(directory: str | os.PathLike) -> list[Path]:
    """Numbered notebooks ``NN_name.ipynb`` in ``directory``, sorted by name.

    Parameters
    ----------
    directory : path-like
        The notebooks folder.

    Returns
    -------
    list of pathlib.Path
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"notebooks directory {str(directory)!r} does not exist")
    return sorted(p for p in directory.iterdir() if p.is_file() and _NOTEBOOK_RE.match(p.name))


def select_notebooks(notebooks: Sequence[Path], only: str | None) -> list[Path]:
    """Filter ``notebooks`` by ``only``: comma-separated patterns, each a glob or a substring.

    A pattern with ``*``, ``?`` or ``[`` is matched as a glob against the file name (with and
    without ``.ipynb``); otherwise it selects names that contain it. Order is kept.

    Raises
    ------
    ValueError
        If a pattern matches no notebook (the message lists the available names).
    """
    if only is None or not str(only).strip():
        return list(notebooks)
    patterns = [p.strip() for p in str(only).split(",") if p.strip()]
    chosen: set[Path] = set()
    for pat in patterns:
        if any(c in pat for c in "*?["):
            hit = {nb for nb in notebooks if fnmatch.fnmatch(nb.name, pat) or fnmatch.fnmatch(nb.stem, pat)}
        else:
            hit = {nb for nb in notebooks if pat in nb.name}
        if not hit:
            names = ", ".join(nb.name for nb in notebooks) or "(none)"
            raise ValueError(f"--only pattern {pat!r} matches no notebook; available: {names}")
        chosen |= hit
    return [nb for nb in notebooks if nb in chosen]


@dataclass(frozen=True)
class NotebookCheck:
    """Result of :func:`inspect_notebook`.

    Attributes
    ----------
    parameters_index : int or None
        Index of the cell tagged ``parameters`` (None if absent).
    parameters : dict
        Names assigned in that cell -> literal value (or the source text if not a literal).
    problems : tuple of str
        Reasons the notebook cannot be run as is (empty = fine).
    warnings : tuple of str
        Deviations from the conventions that do not stop the run.
    """

    parameters_index: int | None
    parameters: dict
    problems: tuple[str, ...]
    warnings: tuple[str, ...]


def inspect_notebook(path: str | os.PathLike, required: Iterable[str] = ("profile",)) -> NotebookCheck:
    """Check that a notebook has one ``parameters``-tagged code cell that assigns ``required``.

    papermill only warns about parameters a notebook does not declare, so the runner checks
    first. The parameters cell should hold plain literal assignments only.

    Parameters
    ----------
    path : path-like
        The notebook.
    required : iterable of str
        Parameter names the runner will inject.

    Returns
    -------
    NotebookCheck
    """
    import nbformat

    problems: list[str] = []
    warns: list[str] = []
    try:
        nb = nbformat.read(str(path), as_version=4)
    except Exception as exc:  # any parse failure makes the notebook unusable
        return NotebookCheck(None, {}, (f"cannot read notebook: {exc}",), ())
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.get("metadata", {}).get("tags", [])]
    injected = [i for i, c in enumerate(nb.cells) if "injected-parameters" in c.get("metadata", {}).get("tags", [])]
    if injected:
        problems.append(f"cell {injected[0]} is tagged 'injected-parameters': commit notebooks stripped, "
                        "not executed copies")
    if not tagged:
        problems.append("no cell is tagged 'parameters' (the first code cell must be tagged 'parameters' "
                        "and hold `profile = \"smoke\"`)")
        return NotebookCheck(None, {}, tuple(problems), tuple(warns))
    if len(tagged) > 1:
        problems.append(f"cells {tagged} are all tagged 'parameters'; exactly one is allowed")
    idx = tagged[0]
    cell = nb.cells[idx]
    if cell.cell_type != "code":
        problems.append(f"cell {idx} is tagged 'parameters' but is a {cell.cell_type} cell")
        return NotebookCheck(idx, {}, tuple(problems), tuple(warns))
    first_code = next(i for i, c in enumerate(nb.cells) if c.cell_type == "code")
    if first_code != idx:
        warns.append(f"the parameters cell is cell {idx}, not the first code cell ({first_code})")
    params: dict[str, Any] = {}
    try:
        tree = ast.parse(cell.source)
    except SyntaxError as exc:
        problems.append(f"parameters cell {idx} is not valid Python: {exc}")
        return NotebookCheck(idx, {}, tuple(problems), tuple(warns))
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, ast.AnnAssign) and node.value is not None else None)
        if targets is None or len(targets) != 1 or not isinstance(targets[0], ast.Name):
            warns.append(f"parameters cell line {node.lineno} is not a plain `name = literal` assignment")
            continue
        try:
            params[targets[0].id] = ast.literal_eval(node.value)
        except ValueError:
            params[targets[0].id] = ast.get_source_segment(cell.source, node.value)
            warns.append(f"parameter {targets[0].id!r} is not a literal; derived values belong in later cells")
    missing = [r for r in required if r not in params]
    if missing:
        problems.append(f"parameters cell {idx} does not define {missing}; it defines {sorted(params)}")
    return NotebookCheck(idx, params, tuple(problems), tuple(warns))


# --------------------------------------------------------------------------- execution
@contextlib.contextmanager
def _environ(values: Mapping[str, str]):
    """Set environment variables for the kernel (it inherits them) and restore them afterwards."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _kernel_manager_class(stderr, ipc_prefix: str, started: list):
    """A kernel manager for one notebook: IPC transport, kernel stderr to ``stderr``, process recorded.

    IPC sockets in a private folder instead of TCP ports: nothing listens on the network (and the
    kernel has no reason to warn about unencrypted TCP). The kernel's own stderr (its log, not cell
    output) goes to a log file, so an interrupted kernel's shutdown noise stays off the console.
    ``started`` collects the kernel processes so the runner can make sure none outlives it.
    """
    from jupyter_client.manager import AsyncKernelManager

    class RunnerKernelManager(AsyncKernelManager):
        def __init__(self, **kw):
            kw.setdefault("transport", "ipc")
            kw.setdefault("ip", ipc_prefix)
            super().__init__(**kw)

        async def start_kernel(self, **kw):
            kw.setdefault("stderr", stderr)
            out = await super().start_kernel(**kw)
            proc = getattr(self.provisioner, "process", None)
            if proc is not None:
                started.append(proc)
            return out

    return RunnerKernelManager


def _quiet_after_interrupt() -> None:
    """Mute what nbclient's abandoned tasks log once their kernel is gone (the runner reports in one line).

    Ctrl-C leaves nbclient's execute task pending; when the kernel is stopped it fails with
    DeadKernelError, logged by papermill's logger and, at exit, by asyncio ("Task exception was
    never retrieved"). Both would add a traceback after the runner's own message.
    """
    import logging

    for name in ("papermill", "asyncio", "traitlets"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


@contextlib.contextmanager
def _quiet_interrupts():
    """While running notebooks, Ctrl-C first mutes those loggers, then raises KeyboardInterrupt as usual.

    Muting inside the signal handler, before the exception unwinds through nbclient, matters: its
    cleanup already logs. A handler installed by the caller (not Python's default) is left alone.
    """
    import signal
    import threading

    def handler(signum, frame):
        _quiet_after_interrupt()
        raise KeyboardInterrupt

    own = threading.current_thread() is threading.main_thread() and \
        signal.getsignal(signal.SIGINT) is signal.default_int_handler
    if own:
        signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        if own:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def _stop_kernels(started: list) -> None:
    """Kill kernel processes that nbclient's own cleanup did not stop."""
    for proc in started:
        if proc.poll() is None:
            with contextlib.suppress(OSError):
                proc.kill()
            with contextlib.suppress(Exception):
                proc.wait(timeout=10)
    started.clear()


def _first_line(source: str) -> str:
    """First line of a cell that is code (not blank, not a comment); else its first non-blank line."""
    lines = [ln.strip() for ln in source.splitlines() if ln.strip()]
    code = [ln for ln in lines if not ln.startswith("#")]
    return (code or lines or [""])[0][:120]


def _failed_cell(exc: BaseException, output: Path, params_index: int) -> dict:
    """Locate the failing cell in *source-notebook* numbering (papermill adds one injected cell)."""
    import nbformat

    text = _ANSI_RE.sub("", str(exc)).strip()
    cell_index, source = None, ""
    ename = type(exc).__name__
    evalue = next((ln for ln in text.splitlines() if ln.strip() and set(ln.strip()) != {"-"}), "")
    if hasattr(exc, "cell_index") and hasattr(exc, "ename"):  # PapermillExecutionError
        cell_index, source = exc.cell_index, exc.source
        ename, evalue = exc.ename, _ANSI_RE.sub("", str(exc.evalue))
    elif output.exists():  # timeout, dead kernel: find the interrupted cell in the saved copy
        with contextlib.suppress(Exception):
            nb = nbformat.read(str(output), as_version=4)
            offset = 1 if nb.cells and "papermill-error-cell-tag" in nb.cells[0].metadata.get("tags", []) else 0
            for i, c in enumerate(nb.cells):
                pm = c.get("metadata", {}).get("papermill", {})
                errored = any(o.get("output_type") == "error" for o in c.get("outputs", []))
                if pm.get("status") == "running" or pm.get("exception") or errored:
                    cell_index, source = i - offset, c.source
                    break
    if cell_index is not None and cell_index > params_index:
        cell_index -= 1  # the injected-parameters cell sits right after the parameters cell
    evalue = evalue.strip().splitlines()[-1] if evalue.strip() else ""
    return {"cell_index": cell_index, "first_line": _first_line(source), "ename": ename, "evalue": evalue[:500]}


def _export_html(executed: Path, target: Path) -> None:
    import nbconvert
    import nbformat

    body, _ = nbconvert.HTMLExporter().from_notebook_node(nbformat.read(str(executed), as_version=4))
    atomic_write_text(target, body)


def _describe_failure(rec: dict) -> str:
    err = rec["error"]
    if rec["status"] == "invalid":
        return f"notebook {rec['notebook']} cannot be run: {err['evalue']}"
    where = "cell ?" if err.get("cell_index") is None else f"cell {err['cell_index']}"
    line = f" `{err['first_line']}`" if err.get("first_line") else ""
    if err.get("ename") == "CellTimeoutError":
        return (f"notebook {rec['notebook']} timed out in {where}{line}: {err['evalue']} "
                "(raise the limit with --timeout SECONDS)")
    log = f" (kernel log: {rec['kernel_log']})" if err.get("ename") == "DeadKernelError" and rec.get("kernel_log") \
        else ""
    return f"notebook {rec['notebook']} failed in {where}{line}: {err['ename']}: {err['evalue']}{log}"


def _stale_figures(figs: Path) -> list[str]:
    """:func:`reprolib.figures.verify_runs` of the figures directory (a failure of the check is reported, not raised)."""
    from . import figures

    try:
        return figures.verify_runs(figs)
    except Exception as exc:  # the summary must be written whatever the check meets
        return [f"the check of the figures' runs failed: {exc!r}"]


def format_summary(summary: Mapping) -> str:
    """The closing note of a run: outcome, time, where the outputs are and what to open next.

    Parameters
    ----------
    summary : mapping
        The content of ``reproduce.json`` (as written by :func:`run`).
    """
    recs = summary["notebooks"]
    ok = sum(r["status"] == "ok" for r in recs)
    figs = Path(summary["figures_dir"])
    n_files = sum(1 for p in figs.iterdir() if p.is_file() and not p.name.startswith(".")) if figs.is_dir() else 0
    lines = [f"reprolib reproduce --profile {summary['profile']}: {ok} of {len(recs)} notebooks ok "
             f"in {summary['seconds']:.1f} s",
             f"  figures and tables: {figs}/ ({n_files} files; index: {figs / 'MANIFEST.json'})",
             f"  executed notebooks: {Path(summary['build_dir']) / 'notebooks'}/",
             f"  run summary:        {Path(summary['build_dir']) / 'reproduce.json'}"]
    if summary.get("committed_figures_untouched"):
        lines.append("  the committed figures/ (paper profile) were not touched; "
                     "`--profile paper` regenerates them")
    for w in summary.get("repaired", []):
        lines.append(f"  repaired before the run: {w}")
    for w in summary.get("manifest_problems", []):
        lines.append(f"  warning: {w}")
    for w in summary.get("stale_figures", []):
        lines.append(f"  stale: {w}")
    first_ok = next((r for r in recs if r["status"] == "ok" and r.get("output")), None)
    if ok < len(recs):
        bad = [r["notebook"] for r in recs if r["status"] != "ok"]
        lines.append(f"  not ok: {', '.join(bad)} (the message above names the cell)")
    elif first_ok is not None:
        lines.append(f"  open next: {figs / 'MANIFEST.json'} (what each figure is), "
                     f"or {first_ok['output']} (the executed notebook)")
    return "\n".join(lines)


def run(
    profile: str = "smoke",
    only: str | None = None,
    build_dir: str | os.PathLike = "build",
    figures_dir: str | os.PathLike | None = None,
    timeout: float | None = None,
    progress: bool = True,
    *,
    html: bool = False,
    notebooks_dir: str | os.PathLike = "notebooks",
    root: str | os.PathLike | None = None,
    keep_going: bool = False,
    raise_on_failure: bool = False,
    kernel_name: str = "python3",
) -> list[dict]:
    """Execute the numbered notebooks in order with papermill and record the run.

    Each notebook runs in its own fresh kernel, one at a time, with ``profile`` injected into
    its ``parameters`` cell and these environment variables set for the kernel:
    ``REPROLIB_NOTEBOOK`` (file name), ``REPROLIB_PROFILE``, ``REPROLIB_START`` (POSIX time
    at notebook start), ``REPROLIB_FIGURES`` (absolute figures directory) and ``REPROLIB_GIT``
    (the git state taken once before the run, as JSON).

    Parameters
    ----------
    profile : {"smoke", "quick", "paper"}
        Size of the run, passed to every notebook.
    only : str, optional
        Comma-separated patterns (glob, or substring of the file name) selecting notebooks.
    build_dir, notebooks_dir : path-like
        Relative paths are taken relative to ``root``.
    figures_dir : path-like, optional
        Where the notebooks save figures and tables (relative to ``root``). Default ``figures``
        for the paper profile and ``<build_dir>/figures-<profile>`` for the others, so that only
        a paper-profile run replaces the committed figures unless asked explicitly.
    timeout : float, optional
        Per-cell execution timeout in seconds (rounded up to whole seconds, the resolution of
        nbclient); default the profile's ``cell_timeout`` (:mod:`reprolib.profiles`).
    progress : bool
        Show a tqdm bar over notebooks (on stderr) with the current notebook's name.
    html : bool
        Also export each executed notebook to ``<build>/html/<name>.html``.
    root : path-like, optional
        Base of relative paths; default the repository root.
    keep_going : bool
        Run the remaining notebooks after a failure (default: stop at the first).
    raise_on_failure : bool
        Raise :class:`ReproduceError` if any notebook failed. By default the failures are
        printed to stderr and returned in the records (the CLI exits 1 on any status other
        than ``ok``).
    kernel_name : str
        Jupyter kernel.

    Returns
    -------
    list of dict
        One record per selected notebook: ``notebook``, ``status`` (``ok``, ``failed``,
        ``invalid``, ``interrupted``, ``not-run``), ``seconds``, ``output`` (executed copy),
        ``html``, ``kernel_log``, ``parameters`` (injected), ``warnings`` and ``error``
        (``cell_index`` in the source notebook, ``first_line``, ``ename``, ``evalue``) or None.

    Raises
    ------
    ValueError
        Unknown profile, bad timeout, or a pattern that matches no notebook.
    ReproduceError
        With ``raise_on_failure``: a notebook failed (the message names the notebook, the
        cell and the exception).
    Interrupted
        Ctrl-C (SIGINT): after the summary is written and the kernel is stopped.
    """
    if profile not in PROFILE_NAMES:
        raise ValueError(f"profile = {profile!r} is invalid: must be one of {', '.join(PROFILE_NAMES)}")
    if timeout is None:
        timeout = get_profile(profile).cell_timeout
    if isinstance(timeout, bool) or not (isinstance(timeout, (int, float)) and math.isfinite(timeout)
                                         and timeout > 0):
        raise ValueError(f"timeout = {timeout!r} is invalid: must be a positive number of seconds per cell")
    base = Path(root) if root is not None else repo_root()

    def resolve(p: str | os.PathLike) -> Path:
        p = Path(p)
        return (p if p.is_absolute() else base / p).resolve()

    from . import figures as _figures  # imported here: pandas and matplotlib are slow to import

    nb_dir, build = resolve(notebooks_dir), resolve(build_dir)
    figs = resolve(figures_dir) if figures_dir is not None else _figures.default_figures_dir(profile, base, build)
    selected = select_notebooks(discover_notebooks(nb_dir), only)
    if not selected:
        raise ValueError(f"no notebooks named NN_*.ipynb in {nb_dir}")

    import papermill  # imported late: slow, and not needed for argument errors

    # Taken before anything is written: the run's own outputs must not make its provenance dirty.
    git = git_state(base)
    out_dir, log_dir = build / "notebooks", build / "logs"
    for d in (out_dir, log_dir, figs, *([build / "html"] if html else [])):
        d.mkdir(parents=True, exist_ok=True)
    repaired = _figures.repair(figs)
    repaired_notes = [f"finished an interrupted save ({j})" for j in repaired["replayed"]] + \
        [f"removed the stale temporary {t}" for t in repaired["removed"]]

    records = [{"notebook": nb.name, "status": "not-run", "seconds": 0.0, "output": None, "html": None,
                "kernel_log": None, "parameters": {}, "warnings": [], "error": None} for nb in selected]
    started, t_run = utc_now(), time.perf_counter()
    interrupted = None
    ipc_dir = tempfile.mkdtemp(prefix="reprolib-kernel-")
    kernels: list = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(selected), unit="nb", file=sys.stderr, dynamic_ncols=True)
    try:
        for nb, rec in zip(selected, records):
            if bar is not None:
                bar.set_description(nb.stem)
            output = out_dir / nb.name
            check = inspect_notebook(nb)
            rec["warnings"] = list(check.warnings)
            t0 = time.perf_counter()
            if check.problems:
                output.unlink(missing_ok=True)  # a stale executed copy would look like a result
                rec["status"] = "invalid"
                rec["error"] = {"cell_index": check.parameters_index, "first_line": "",
                                "ename": "InvalidNotebook", "evalue": "; ".join(check.problems)}
            else:
                params = {"profile": profile}
                rec["parameters"] = params
                env = {"REPROLIB_NOTEBOOK": nb.name, "REPROLIB_PROFILE": profile,
                       "REPROLIB_START": repr(time.time()), "REPROLIB_FIGURES": str(figs),
                       "REPROLIB_GIT": json.dumps(git)}
                log = log_dir / f"{nb.stem}.kernel.log"
                rec["kernel_log"] = str(log)
                try:
                    with _environ(env), _quiet_interrupts(), open(log, "wb") as kernel_stderr:
                        papermill.execute_notebook(
                            str(nb), str(output), parameters=params, kernel_name=kernel_name,
                            progress_bar=False, log_output=False, cwd=str(nb_dir),
                            execution_timeout=math.ceil(timeout), report_mode=False,
                            kernel_manager_class=_kernel_manager_class(
                                kernel_stderr, os.path.join(ipc_dir, nb.stem[:3]), kernels))
                    rec["status"] = "ok"
                except KeyboardInterrupt as exc:
                    rec["status"] = "interrupted"
                    rec["error"] = _failed_cell(exc, output, check.parameters_index)
                    rec["error"]["ename"] = "KeyboardInterrupt"
                    interrupted = rec
                except Exception as exc:  # any failure of the notebook is reported, not re-raised
                    rec["status"] = "failed"
                    rec["error"] = _failed_cell(exc, output, check.parameters_index)
                finally:
                    _stop_kernels(kernels)
                rec["output"] = str(output) if output.exists() else None
                if html and output.exists() and interrupted is None:
                    target = build / "html" / f"{nb.stem}.html"
                    try:
                        _export_html(output, target)
                        rec["html"] = str(target)
                    except Exception as exc:  # HTML is a convenience; never fail the run for it
                        rec["warnings"].append(f"HTML export failed: {exc}")
            rec["seconds"] = round(time.perf_counter() - t0, 3)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{nb.stem}: {rec['status']} ({rec['seconds']:.1f} s)")
            if interrupted is not None or (rec["status"] != "ok" and not keep_going):
                break
    except KeyboardInterrupt:  # between notebooks
        interrupted = next((r for r in records if r["status"] == "not-run"), records[-1])
        interrupted["status"] = "interrupted"
    finally:
        _stop_kernels(kernels)
        shutil.rmtree(ipc_dir, ignore_errors=True)
        if bar is not None:
            bar.close()
        summary = {
            "profile": profile,
            "only": only,
            "started": started,
            "finished": utc_now(),
            "seconds": round(time.perf_counter() - t_run, 3),
            "cell_timeout_s": timeout,
            "build_dir": str(build),
            "figures_dir": str(figs),
            "committed_figures_untouched": figs != _figures.default_figures_dir("paper", base).resolve(),
            "repaired": repaired_notes,
            "manifest_problems": repaired["problems"],
            "stale_figures": _stale_figures(figs),
            "git": git,
            "versions": package_versions(),
            "python": sys.version.split()[0],
            "notebooks": records,
        }
        atomic_write_text(build / "reproduce.json", json.dumps(summary, indent=1) + "\n")

    if interrupted is not None:
        remaining = [r["notebook"] for r in records if r["status"] in ("interrupted", "not-run")]
        err = interrupted.get("error") or {}
        where = f" in cell {err['cell_index']}" if err.get("cell_index") is not None else ""
        only_arg = ",".join(Path(n).stem for n in remaining)
        raise Interrupted(
            f"interrupted in {interrupted['notebook']}{where}; finished notebooks and their figures are kept; "
            f"continue with: reprolib reproduce --profile {profile} --only {only_arg}", records, remaining)

    failures = [r for r in records if r["status"] in ("failed", "invalid")]
    if failures:
        msg = "; ".join(_describe_failure(r) for r in failures) + f" (summary in {build / 'reproduce.json'})"
        if raise_on_failure:
            raise ReproduceError(msg, records)
        for r in failures:
            print(f"reprolib reproduce: {_describe_failure(r)}", file=sys.stderr)
        skipped = [r["notebook"] for r in records if r["status"] == "not-run"]
        if skipped:
            print(f"reprolib reproduce: not run after the failure: {', '.join(skipped)}", file=sys.stderr)
    return records

