"""Figure and table output: one shared style, and saving with the data and provenance behind each.

Every figure or table of the paper that reprolib regenerates goes through :func:`save_figure`
or :func:`save_table`.  They write into the figures directory (env var ``REPROLIB_FIGURES``;
default ``<repo>/figures`` for the paper profile, ``<repo>/build/figures-<profile>`` otherwise):

- ``<name>.png`` (150 dpi) and ``<name>.pdf`` for a figure, ``<name>.csv`` + ``<name>.md``
  for a table;
- the tidy data behind a figure as ``<name>.csv`` (one DataFrame) or ``<name>__<key>.csv``
  (a dict of DataFrames);
- an entry in ``MANIFEST.json`` keyed by the paper's label (``fig:convergence``,
  ``tab:sota``, or ``nb:<name>`` for figures that only exist in a notebook).

A label may collect several outputs (sub-figures): each ``name`` is one *part* of the entry,
and the entry's top-level ``files`` is the union over its parts.  A save's files and its
manifest entry are one unit (:class:`reprolib.provenance.FileSet`): published together, so a
process killed mid-save leaves the previous version of the figure and its entry, or the new one,
never a mix.  The manifest's read-modify-write runs under a file lock, so two notebooks executed
at the same time cannot lose each other's entries; the lock holder first finishes what a killed
writer left (:func:`repair`).  :func:`verify_manifest` lists files that do not match their entry.

A save made after the notebook read runs from the run store (:func:`reprolib.experiments.load`) records them
in its part as ``runs``: ``{"<profile>/<scenario>": {run directory: records digest}}``, every run read so far
by the process (what the output can depend on).  :func:`verify_runs` lists the entries made from runs that are
no longer in the store or whose records changed since (e.g. after ``reprolib runs prune`` or a recomputation).
"""
from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.figure
import pandas as pd

from . import methods as _registry
from .provenance import (
    FileSet,
    file_lock,
    git_state,
    package_versions,
    recover,
    repo_root,
    run_context,
    sha256_file,
    utc_now,
)

__all__ = [
    "DPI",
    "plot_decision_sensitivity",
    "plot_energy_terms",
    "MANIFEST_NAME",
    "METHOD_COLORS",
    "METHOD_LABELS",
    "default_figures_dir",
    "figures_dir",
    "load_manifest",
    "method_palette",
    "plots",
    "repair",
    "save_figure",
    "save_table",
    "style",
    "to_markdown",
    "verify_manifest",
    "verify_runs",
]

DPI = 150
MANIFEST_NAME = "MANIFEST.json"
MANIFEST_SCHEMA = 1

_LABEL_RE = re.compile(r"^(fig|tab|nb):[A-Za-z0-9][A-Za-z0-9_.\-]*$")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")

# Labels and colours come from the one method registry, so a method looks the same in every figure.
METHOD_LABELS = {m.id: m.label for m in _registry.METHODS.values()}
METHOD_COLORS = {m.id: m.color for m in _registry.METHODS.values()}
_CB = _registry._CB


def style(context: str = "paper", font_scale: float = 1.1) -> None:
    """Apply reprolib's single plotting style (seaborn theme, palette, rc settings).

    Call once at the top of every notebook so all regenerated figures look alike.

    Parameters
    ----------
    context : str
        Seaborn context ("paper", "notebook", "talk", "poster").
    font_scale : float
        Seaborn font scale.
    """
    import seaborn as sns  # imported here: seaborn is slow to import and only needed for plotting

    sns.set_theme(
        context=context,
        style="whitegrid",
        palette=sns.color_palette(_CB),
        font_scale=font_scale,
        rc={
            "figure.figsize": (4.8, 3.4),
            "figure.dpi": 100,
            "savefig.dpi": DPI,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "legend.frameon": False,
            "lines.linewidth": 1.6,
            "pdf.fonttype": 42,  # embed TrueType: text stays text in the PDF
            "svg.fonttype": "none",
        },
    )


def method_palette(methods: Sequence[str] | None = None) -> dict[str, str]:
    """Colour per method id (see :data:`METHOD_COLORS`), for seaborn's ``palette=`` argument.

    Unknown ids get the colours of the shared cycle not used by the known ones, in order of
    appearance (cycling when there are more unknown ids than free colours).
    """
    methods = list(METHOD_COLORS) if methods is None else list(methods)
    out = {m: METHOD_COLORS[str(m).lower()] for m in methods if str(m).lower() in METHOD_COLORS}
    free = [c for c in _CB if c not in out.values()] or list(_CB)
    unknown = [m for m in methods if m not in out]
    for i, m in enumerate(unknown):
        out[m] = free[i % len(free)]
    return {m: out[m] for m in methods}


def default_figures_dir(profile: str, root: str | os.PathLike | None = None,
                        build_dir: str | os.PathLike = "build") -> Path:
    """Where a run of ``profile`` writes unless told otherwise.

    Only the ``paper`` profile writes the committed ``<root>/figures``; every other profile (and an
    interactive session) writes ``<root>/<build_dir>/figures-<profile>``, so a quick look never
    replaces the committed paper-profile files.

    Parameters
    ----------
    profile : str
        Profile name (``"interactive"`` outside the runner).
    root : path-like, optional
        Project root; default :func:`reprolib.provenance.repo_root`.
    build_dir : path-like
        Build folder, relative to ``root`` unless absolute.
    """
    root = Path(root) if root is not None else repo_root()
    return root / "figures" if profile == "paper" else root / build_dir / f"figures-{profile}"


def figures_dir(path: str | os.PathLike | None = None) -> Path:
    """The output directory: ``path``, else ``$REPROLIB_FIGURES``, else :func:`default_figures_dir`
    of the current profile (``$REPROLIB_PROFILE``, ``"interactive"`` outside the runner)."""
    if path is None:
        path = os.environ.get("REPROLIB_FIGURES") or default_figures_dir(run_context()["profile"])
    return Path(path)


# --------------------------------------------------------------------------- validation helpers
def _check_label(label: str) -> str:
    if not isinstance(label, str) or not _LABEL_RE.match(label):
        raise ValueError(
            f"label={label!r} is not allowed; use the paper's label 'fig:<id>' / 'tab:<id>' "
            "or 'nb:<id>' for a notebook-only figure (letters, digits, '_', '-', '.')")
    return label


def _check_name(name: str, what: str = "name") -> str:
    if not isinstance(name, str) or not _NAME_RE.match(name) or "__" in name:
        raise ValueError(
            f"{what}={name!r} is not allowed; use letters, digits, '_', '-', '.' "
            "(no path separators, no '__', not starting with '.')")
    return name


def _as_frames(data: Any) -> dict[str | None, pd.DataFrame]:
    """Normalise ``data`` to ``{None: df}`` or ``{key: df, ...}``."""
    if data is None:
        return {}
    if isinstance(data, pd.Series):
        return {None: data.to_frame()}
    if isinstance(data, pd.DataFrame):
        return {None: data}
    if isinstance(data, Mapping):
        out: dict[str | None, pd.DataFrame] = {}
        for k, v in data.items():
            _check_name(str(k), "data key")
            if isinstance(v, pd.Series):
                v = v.to_frame()
            if not isinstance(v, pd.DataFrame):
                raise TypeError(f"data[{k!r}] must be a pandas DataFrame, got {type(v).__name__}")
            out[str(k)] = v
        if not out:
            raise ValueError("data is an empty dict; pass None when a figure has no data")
        return out
    raise TypeError(f"data must be a pandas DataFrame, a dict of DataFrames or None, got {type(data).__name__}")


def _keep_index(df: pd.DataFrame) -> bool:
    # A default RangeIndex carries no information; any other index is data.
    return not (isinstance(df.index, pd.RangeIndex) and df.index.name is None)


def _write_csv(files: FileSet, df: pd.DataFrame, name: str, index: bool | None = None) -> None:
    with files.open(name, "w") as fh:
        df.to_csv(fh, index=_keep_index(df) if index is None else index, lineterminator="\n")


def _scenario_hash(scenario: Any) -> str | None:
    if scenario is None or isinstance(scenario, str):
        return scenario
    h = getattr(scenario, "content_hash", None)
    if callable(h):
        return h()
    raise TypeError(f"scenario must be a Scenario, its content hash (str) or None, got {type(scenario).__name__}")


def _plain(x: Any) -> Any:
    """JSON-safe copy of seeds and similar small values (numpy scalars/arrays become lists)."""
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    if hasattr(x, "tolist"):
        return x.tolist()
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, set, range)):
        return [_plain(v) for v in x]
    return str(x)


def _figure_of(fig: Any) -> matplotlib.figure.Figure:
    if isinstance(fig, matplotlib.figure.Figure):
        return fig
    for attr in ("figure", "fig"):  # seaborn grids, Axes
        f = getattr(fig, attr, None)
        if isinstance(f, matplotlib.figure.Figure):
            return f
    raise TypeError(f"fig must be a matplotlib Figure (or an object with .figure), got {type(fig).__name__}")


# --------------------------------------------------------------------------- manifest
def load_manifest(directory: str | os.PathLike | None = None) -> dict:
    """Read ``MANIFEST.json`` of the figures directory (empty manifest if absent).

    Returns
    -------
    dict
        ``{"schema": 1, "entries": {label: entry}}``.
    """
    path = figures_dir(directory) / MANIFEST_NAME
    if not path.exists():
        return {"schema": MANIFEST_SCHEMA, "entries": {}}
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def _lock(directory: Path):
    return file_lock(directory / f".{MANIFEST_NAME}.lock")


def _read_manifest(path: Path) -> tuple[dict, str | None]:
    """The manifest and, if it was unreadable, the name it is moved aside to (not moved yet)."""
    try:
        manifest = load_manifest(path.parent)
        if not isinstance(manifest.get("entries"), dict):
            raise ValueError("no 'entries' object")
        return manifest, None
    except (json.JSONDecodeError, ValueError) as exc:
        # A broken manifest must not block regenerating figures: keep it aside and restart.
        backup = f"{MANIFEST_NAME}.corrupt-{utc_now().replace(':', '')}"
        warnings.warn(f"{path} was unreadable ({exc}); moved to {backup} and started a new manifest")
        return {"schema": MANIFEST_SCHEMA, "entries": {}}, backup


def _commit(files: FileSet, label: str, name: str, prov: dict) -> dict:
    """Publish the staged files of one save together with its manifest entry (under the lock)."""
    directory = files.directory
    written = {final.name for final, _ in files.staged}
    for p in [directory / f"{name}.csv", *directory.glob(f"{name}__*.csv")]:
        if p.name not in written:  # data of an earlier save under the same name that this one does not rewrite
            files.remove(p)
    records = [{"path": final.name, "bytes": tmp.stat().st_size, "sha256": sha256_file(tmp)}
               for final, tmp in files.staged]
    part = {**prov, "files": records}
    common = {k: v for k, v in prov.items() if k != "caption"}
    path = directory / MANIFEST_NAME
    with _lock(directory):
        recover(directory)
        manifest, backup = _read_manifest(path)
        if backup is not None:
            os.replace(path, directory / backup)
        old = manifest["entries"].get(label, {})
        parts = dict(old.get("parts", {}))
        parts[name] = part
        names = sorted({f["path"] for p in parts.values() for f in p["files"]})
        manifest["schema"] = MANIFEST_SCHEMA
        manifest["entries"][label] = {"label": label, **common, "names": sorted(parts), "files": names,
                                      "parts": parts}
        manifest["entries"] = dict(sorted(manifest["entries"].items()))
        files.write_text(path, json.dumps(manifest, indent=1, sort_keys=False) + "\n")
        files.commit()
    return part


def repair(directory: str | os.PathLike | None = None) -> dict:
    """Finish interrupted saves in the figures directory and report what still does not match.

    Replays the journal of a save killed while publishing, deletes temporaries of killed writers
    (:func:`reprolib.provenance.recover`), then runs :func:`verify_manifest`.

    Returns
    -------
    dict
        ``{"replayed": [...], "removed": [...], "problems": [...]}``.
    """
    out = figures_dir(directory)
    if not out.is_dir():
        return {"replayed": [], "removed": [], "problems": []}
    with _lock(out):
        done = recover(out)
    return {**done, "problems": verify_manifest(out)}


def verify_manifest(directory: str | os.PathLike | None = None) -> list[str]:
    """Files of the manifest that are missing or whose SHA-256 differs from their entry.

    Returns
    -------
    list of str
        One sentence per problem (empty = every listed file matches).
    """
    out = figures_dir(directory)
    try:
        manifest = load_manifest(out)
        entries = manifest["entries"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return [f"{out / MANIFEST_NAME} is unreadable: {exc}"]
    problems = []
    for label, entry in entries.items():
        for pname, part in entry.get("parts", {}).items():
            for f in part.get("files", []):
                p = out / f["path"]
                if not p.is_file():
                    problems.append(f"{label} ({pname}): {f['path']} is missing")
                elif sha256_file(p) != f.get("sha256"):
                    problems.append(f"{label} ({pname}): {f['path']} differs from its manifest entry "
                                    f"(profile {part.get('profile')!r}); rerun its notebook "
                                    f"{part.get('notebook')!r}")
    return problems


def verify_runs(directory: str | os.PathLike | None = None, store: str | os.PathLike | None = None) -> list[str]:
    """Manifest entries made from runs that the run store no longer holds as they were read.

    Parameters
    ----------
    directory : path-like, optional
        The figures directory (default :func:`figures_dir`).
    store : path-like, optional
        The run store root (default: each profile's default store, as :class:`reprolib.experiments.RunStore`).

    Returns
    -------
    list of str
        One sentence per entry that has a run which is not published any more or whose records' digest differs
        from the one recorded at the save, naming the entry, counts, a few runs and the notebook to rerun
        (empty = every recorded run is in the store unchanged; entries without ``runs`` are not checked).
    """
    from .experiments import RunStore
    from .experiments.results import records_digest

    st = RunStore(store)
    try:
        entries = load_manifest(directory)["entries"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return [f"{figures_dir(directory) / MANIFEST_NAME} is unreadable: {exc}"]
    problems = []
    for label, entry in entries.items():
        used: dict[str, str] = {}
        for part in entry.get("parts", {}).values():
            for group, runs in part.get("runs", {}).items():
                used.update({f"{group}/{h}": d for h, d in runs.items()})
        gone, changed = [], []
        for rel, digest in sorted(used.items()):
            profile = rel.split("/", 1)[0]
            meta = st.profile_root(profile) / rel / "run.json"
            if not meta.is_file():
                gone.append(rel)
            elif records_digest(json.loads(meta.read_text())) != digest:
                changed.append(rel)
        if gone or changed:
            nb = entry.get("notebook") or "?"
            what = "; ".join(f"{len(v)} {w} (e.g. {', '.join(v[:2])})" for v, w in
                             ((gone, "no longer in the store"), (changed, "recomputed since")) if v)
            problems.append(f"{label} was made from {len(used)} runs, {what}: rerun its notebook {nb} "
                            f"(reprolib reproduce --only {nb[:2]})")
    return problems


def _provenance(kind: str, caption: str, scenario: Any, seeds: Any, extra: Mapping | None) -> dict:
    ctx = run_context()
    rec = {
        "kind": kind,
        "caption": caption,
        "notebook": ctx["notebook"],
        "profile": ctx["profile"],
        "scenario": _scenario_hash(scenario),
        "seeds": _plain(seeds),
        "git": ctx["git"] if ctx["git"] is not None else git_state(),
        "versions": package_versions(),
        "wall_time_s": ctx["wall_time_s"],
        "saved_at": utc_now(),
    }
    if extra:
        rec["extra"] = _plain(dict(extra))
    from .experiments.results import runs_read

    runs = runs_read()
    if runs:
        rec["runs"] = runs
    return rec


def save_figure(
    fig: Any,
    *,
    label: str,
    name: str,
    data: pd.DataFrame | Mapping[str, pd.DataFrame] | None = None,
    caption: str = "",
    scenario: Any = None,
    seeds: Any = None,
    extra: Mapping | None = None,
    directory: str | os.PathLike | None = None,
    formats: Sequence[str] = ("png", "pdf"),
) -> dict:
    """Save a figure as PNG + PDF with its data as CSV and record it in ``MANIFEST.json``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure or object with ``.figure``
        The figure (a seaborn grid or an Axes also works).
    label : str
        The paper's label (``"fig:convergence"``) or ``"nb:<id>"`` for a notebook-only figure.
        Several ``name``s may share one label (sub-figures).
    name : str
        File stem in the figures directory (letters, digits, ``_ - .``; no ``__``).
    data : DataFrame or dict of DataFrames, optional
        The tidy data plotted. A DataFrame goes to ``<name>.csv``; a dict to
        ``<name>__<key>.csv`` per key. A non-default index is written as columns.
    caption : str
        One-sentence caption (what is shown, in which units).
    scenario : Scenario or str, optional
        The scenario (its ``content_hash()`` is recorded) or the hash itself.
    seeds : int or sequence of int, optional
        Seeds behind the data.
    extra : mapping, optional
        Small JSON-able metadata stored under ``"extra"`` (e.g. number of episodes).
    directory : path-like, optional
        Output directory; default :func:`figures_dir`.
    formats : sequence of str
        Image formats to write (default PNG and PDF).

    Returns
    -------
    dict
        This save's manifest part: provenance fields plus ``files`` (path relative to the
        directory, bytes, sha256), and ``label`` / ``name``.
    """
    _check_label(label)
    _check_name(name)
    figure = _figure_of(fig)
    frames = _as_frames(data)
    out = figures_dir(directory)
    out.mkdir(parents=True, exist_ok=True)
    prov = _provenance("figure", caption, scenario, seeds, extra)

    for fmt in formats:
        if fmt not in ("png", "pdf", "svg"):
            raise ValueError(f"formats contains {fmt!r}; allowed: 'png', 'pdf', 'svg'")
    with FileSet(out) as files:
        for fmt in formats:
            # Drop creation dates so identical figures give identical bytes.
            meta = {"CreationDate": None} if fmt == "pdf" else ({"Date": None} if fmt == "svg" else None)
            with files.open(f"{name}.{fmt}", "wb") as fh:
                figure.savefig(fh, format=fmt, dpi=DPI, bbox_inches="tight", metadata=meta)
        for key, df in frames.items():
            _write_csv(files, df, f"{name}.csv" if key is None else f"{name}__{key}.csv")
        part = _commit(files, label, name, prov)
    return {"label": label, "name": name, **part}


def to_markdown(df: pd.DataFrame, index: bool | None = None, float_format: str = "{:.4g}") -> str:
    """Render a DataFrame as a GitHub-flavoured Markdown pipe table (no extra dependency).

    Parameters
    ----------
    df : DataFrame
    index : bool, optional
        Include the index as leading column(s); default: only if it is not a plain RangeIndex.
    float_format : str
        ``str.format`` pattern for floats; NaN renders as an empty cell.
    """
    if index is None:
        index = _keep_index(df)
    frame = df.reset_index() if index else df

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "" if v != v else float_format.format(v)
        return str(v).replace("|", "\\|").replace("\n", " ")

    cols = [str(c).replace("|", "\\|") for c in frame.columns]
    numeric = [pd.api.types.is_numeric_dtype(frame[c]) for c in frame.columns]
    lines = ["| " + " | ".join(cols) + " |",
             "|" + "|".join("---:" if n else ":---" for n in numeric) + "|"]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(lines) + "\n"


def save_table(
    df: pd.DataFrame,
    *,
    label: str,
    name: str,
    caption: str = "",
    scenario: Any = None,
    seeds: Any = None,
    extra: Mapping | None = None,
    index: bool | None = None,
    float_format: str = "{:.4g}",
    directory: str | os.PathLike | None = None,
) -> dict:
    """Save a table as ``<name>.csv`` (full precision) and ``<name>.md``, and record it in the manifest.

    Parameters
    ----------
    df : DataFrame
        The table, tidy or wide as it should be shown.
    label, name, caption, scenario, seeds, extra, directory
        As in :func:`save_figure`.
    index : bool, optional
        Write the index; default only if it is not a plain RangeIndex.
    float_format : str
        Formatting of floats in the Markdown file only (the CSV keeps full precision).

    Returns
    -------
    dict
        This save's manifest part (see :func:`save_figure`).
    """
    _check_label(label)
    _check_name(name)
    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"df must be a pandas DataFrame, got {type(df).__name__}")
    out = figures_dir(directory)
    out.mkdir(parents=True, exist_ok=True)
    prov = _provenance("table", caption, scenario, seeds, extra)

    md = to_markdown(df, index=index, float_format=float_format)
    head = f"**{label}** {caption}".rstrip() + "\n\n"
    with FileSet(out) as files:
        _write_csv(files, df, f"{name}.csv", index=index)
        files.write_text(f"{name}.md", head + md)
        part = _commit(files, label, name, prov)
    return {"label": label, "name": name, **part}


# ----------------------------------------------------------------------------- plots
def plot_decision_sensitivity(df: pd.DataFrame):
    """Bars of ``ee_rel_change`` per decision, one panel per base plan, one bar colour per scenario preset.

    Parameters
    ----------
    df : DataFrame
        Tidy rows with columns ``scenario``, ``base`` (``reference`` / ``rollout``), ``decision``,
        ``ee_rel_change`` (several seeds per row key are averaged, their range drawn as error bars).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    bases = list(dict.fromkeys(df["base"]))
    fig, axes = plt.subplots(1, len(bases), figsize=(5.0 * len(bases), 3.4), sharey=True, squeeze=False)
    presets = list(dict.fromkeys(df["scenario"]))
    decisions = list(dict.fromkeys(df["decision"]))
    width = 0.8 / len(presets)
    for ax, base in zip(axes[0], bases):
        sub = df[df["base"] == base]
        for i, name in enumerate(presets):
            g = sub[sub["scenario"] == name].groupby("decision", sort=False)["ee_rel_change"]
            mean, lo, hi = (g.mean().reindex(decisions), g.min().reindex(decisions), g.max().reindex(decisions))
            x = [j + (i - (len(presets) - 1) / 2) * width for j in range(len(decisions))]
            ax.bar(x, 100 * mean, width, label=name, yerr=[100 * (mean - lo), 100 * (hi - mean)], capsize=3)
        ax.set_xticks(range(len(decisions)), decisions)
        ax.set_title(f"{base} plan")
        ax.set_xlabel("decision")
    axes[0][0].set_ylabel("EE change (best - worst) / best [%]")
    axes[0][0].legend(title="scenario")
    return fig


def plot_energy_terms(df: pd.DataFrame):
    """Mission energy of each term of E[n] per scenario preset, on a log axis.

    Parameters
    ----------
    df : DataFrame
        Columns ``scenario``, ``term``, ``energy_j`` (a term of exactly 0 J has no bar: a log axis has no 0).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    wide = df.pivot(index="term", columns="scenario", values="energy_j")
    wide = wide.reindex(index=list(dict.fromkeys(df["term"])), columns=list(dict.fromkeys(df["scenario"])))
    fig, ax = plt.subplots(figsize=(6.0, 3.4))
    wide.where(wide > 0).plot.barh(ax=ax, logx=True)
    ax.set_xlabel("mission energy [J] (log)")
    ax.set_ylabel("")
    ax.legend(title="scenario")
    return fig


# --------------------------------------------------------------------------- the notebooks' figures
# One function per figure of the derivation notebooks, in reprolib/plotting.py: figures.plots.scene_figure(...)
from . import plotting as plots  # noqa: E402
