"""The map from the paper to the package: sections -> notebooks -> modules, the symbol index, the errata.

``SECTIONS`` is the one sections map (``paper/README.md``'s table is generated from it by
:func:`sections_markdown`); ``paper/symbols.toml`` maps Table II's symbols to reprolib names;
``paper/errata/*.toml`` hold one interpretation decision each.
"""
from __future__ import annotations

import importlib
import os
import tomllib
from pathlib import Path
from typing import Any

import pandas as pd

from ..provenance import repo_root
from ..reproduce import discover_notebooks
from .claims import _paper_dir

#: How the paper maps to notebooks and modules (rendered by notebook 00 and paper/README.md).
SECTIONS: tuple[dict, ...] = (
    {"section": "II-A, II-B", "title": "Scenario, positions and UAV kinematics (C1-C5)", "notebook": "01",
     "modules": ("reprolib.scenario", "reprolib.system.geometry", "reprolib.system.kinematics"), "labels": ("fig:scene",)},
    {"section": "II-C, II-D", "title": "RIS phase control, array responses and channels", "notebook": "02",
     "modules": ("reprolib.system.arrays", "reprolib.system.channels", "reprolib.system.ris", "reprolib.system.beamforming"),
     "labels": ("fig:angle",)},
    {"section": "II-E, II-F", "title": "Offloading, relaying, computing and energy", "notebook": "03",
     "modules": ("reprolib.system.offloading", "reprolib.system.energy"), "labels": ()},
    {"section": "III", "title": "Problem formulation: energy efficiency and C1-C16", "notebook": "04",
     "modules": ("reprolib.system.objective",), "labels": ()},
    {"section": "IV-A, IV-B, IV-C", "title": "MDP, reward and localized communication", "notebook": "05",
     "modules": ("reprolib.env", "reprolib.learners.nets", "reprolib.learners.agent"),
     "labels": ()},
    {"section": "IV-D, IV-E", "title": "Policy learning, local models and branched rollouts (Algorithm 1)",
     "notebook": "06", "modules": ("reprolib.learners.ppo", "reprolib.learners.model", "reprolib.learners.rollout",
                                   "reprolib.learners.algorithm"), "labels": ()},
    {"section": "Appendices A-C", "title": "Theory: model-based bound, xi-dependence, Theorems 1-4", "notebook": "07",
     "modules": ("reprolib.theory",), "labels": ()},
    {"section": "II-F, III", "title": "Decision sensitivity of (P): paper vs coupled preset, energy terms",
     "notebook": "08", "modules": ("reprolib.sensitivity", "reprolib.system.scoring", "reprolib.scenario"),
     "labels": ()},
    {"section": "V-A", "title": "SOTA competitors: Song's SCA, Qin's Dinkelbach-BCD, Wu's MATD3, Yang's DRL-SCA", "notebook": "09",
     "modules": ("reprolib.competitors",), "labels": ()},
    {"section": "V-B-1", "title": "Convergence, model-free and model-based (Fig. 5)", "notebook": "10",
     "modules": ("reprolib.experiments", "reprolib.paper.section5"), "labels": ("fig:convergence",)},
    {"section": "V-B-2", "title": "CDFs of throughput, energy, data rate, EE (Fig. 6)", "notebook": "11",
     "modules": ("reprolib.paper.section5",), "labels": ("fig:comparison",)},
    {"section": "V-B-3", "title": "Comparison with the SOTA at training checkpoints (Table III)", "notebook": "12",
     "modules": ("reprolib.paper.section5",), "labels": ("tab:sota",)},
    {"section": "V-B-4", "title": "Ablation: Full, No-BR, No-LM, No-KH (Table IV)", "notebook": "13",
     "modules": ("reprolib.paper.section5",), "labels": ("tab:ablation",)},
    {"section": "V-B-5", "title": "Policy and total loss of UAVs 1, 5, 10 (Fig. 7)", "notebook": "14",
     "modules": ("reprolib.paper.section5",), "labels": ("fig:q_loss",)},
    {"section": "V-B-6", "title": "Trajectories and the zigzag measures (Fig. 8)", "notebook": "15",
     "modules": ("reprolib.paper.section5",), "labels": ("fig:traj",)},
    {"section": "V-B-7", "title": "Parameter analysis: kappa, branches x rollout length (Fig. 9)", "notebook": "16",
     "modules": ("reprolib.paper.section5",), "labels": ("fig:ablation",)},
    {"section": "I, IV", "title": "Table I from claims.toml, Fig. 3 from the code, Fig. 4's kernels", "notebook": "17",
     "modules": ("reprolib.paper.claims", "reprolib.learners.algorithm", "reprolib.theory.mdp"),
     "labels": ("tab:com", "fig:triangular")},
    {"section": "V, VI", "title": "A verdict for every claim, and the reproduction report", "notebook": "18",
     "modules": ("reprolib.paper.verdicts", "reprolib.paper.report"), "labels": ()},
)


def sections_table(notebooks_dir: str | os.PathLike | None = None) -> pd.DataFrame:
    """Paper sections -> notebooks -> modules, with the notebook files that exist now.

    Returns
    -------
    DataFrame
        Columns ``section, title, notebook`` (file names found for that number, or
        ``"(planned)"``), ``modules``, ``labels``.
    """
    nb_dir = Path(notebooks_dir) if notebooks_dir is not None else repo_root() / "notebooks"
    have = discover_notebooks(nb_dir) if nb_dir.is_dir() else []
    rows = []
    for s in SECTIONS:
        num = s["notebook"]
        files = [p.name for p in have if p.name.startswith(f"{num}_")]
        rows.append({"section": s["section"], "title": s["title"], "notebook": ", ".join(files) or "(planned)",
                     "modules": ", ".join(s["modules"]), "labels": ", ".join(s["labels"])})
    return pd.DataFrame(rows)


#: Markers around the generated table in ``paper/README.md``.
SECTIONS_BEGIN = "<!-- sections-table: generated by reprolib.paper.sections_markdown; do not edit -->"
SECTIONS_END = "<!-- /sections-table -->"


def sections_markdown() -> str:
    """``SECTIONS`` as the Markdown table of ``paper/README.md`` (paper | notebook | modules | regenerates)."""
    lines = ["| paper | notebook | modules | regenerates |", "| --- | --- | --- | --- |"]
    for s in SECTIONS:
        nb = f"`{s['notebook']}_*`"
        mods = ", ".join(f"`{m}`" for m in s["modules"])
        labels = ", ".join(f"`{x}`" for x in s["labels"])
        lines.append(f"| {s['section']} {s['title']} | {nb} | {mods} | {labels} |")
    return "\n".join(lines)


def update_readme(path: str | os.PathLike | None = None) -> bool:
    """Rewrite the generated sections table in ``paper/README.md``; return whether the file changed."""
    from ..provenance import atomic_write_text

    path = Path(path) if path is not None else _paper_dir(None) / "README.md"
    text = path.read_text(encoding="utf-8")
    head, sep, rest = text.partition(SECTIONS_BEGIN)
    _, sep2, tail = rest.partition(SECTIONS_END)
    if not sep or not sep2:
        raise ValueError(f"{path}: the markers {SECTIONS_BEGIN!r} ... {SECTIONS_END!r} are missing")
    new = f"{head}{SECTIONS_BEGIN}\n{sections_markdown()}\n{SECTIONS_END}{tail}"
    if new != text:
        atomic_write_text(path, new)
    return new != text


def load_symbols(path: str | os.PathLike | None = None) -> list[dict]:
    """Read ``paper/symbols.toml``: a list of ``{symbol, latex, description, section, names, ...}``."""
    path = Path(path) if path is not None else _paper_dir(None) / "symbols.toml"
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    syms = data.get("symbol")
    if not isinstance(syms, list) or not syms:
        raise ValueError(f"{path}: expected a non-empty [[symbol]] array")
    for i, s in enumerate(syms):
        for k in ("latex", "description", "section"):
            if not isinstance(s.get(k), str) or not s[k]:
                raise ValueError(f"{path}: symbol[{i}].{k} must be a non-empty string")
        if not isinstance(s.get("names"), list):
            raise ValueError(f"{path}: symbol[{i}] ({s.get('latex')}).names must be a list of reprolib names")
    return syms


def resolve_name(name: str) -> Any:
    """Import a dotted reprolib name such as ``reprolib.system.channels.uav_ris_channel`` or ``Scenario.num_uavs``.

    A name not starting with ``reprolib`` is looked up from the top-level package (so
    ``Scenario.num_uavs`` means ``reprolib.Scenario.num_uavs``). Dataclass fields resolve to
    their :class:`dataclasses.Field`.

    Raises
    ------
    LookupError
        If any part of the name does not resolve (the message names the part).
    """
    import dataclasses

    parts = name.split(".")
    if parts[0] != "reprolib":
        parts = ["reprolib", *parts]
    obj: Any = None
    i = 0
    while i < len(parts):  # import module prefixes, shortest first, until a part is not a module
        modname = ".".join(parts[: i + 1])
        try:
            obj = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname or obj is None:
                raise LookupError(f"{name}: importing {modname} failed: {exc}") from exc
            break  # parts[i] is an attribute of the module imported last
        except Exception as exc:  # the module exists but raises on import
            raise LookupError(f"{name}: importing {modname} failed: {type(exc).__name__}: {exc}") from exc
        i += 1
    for j in range(i, len(parts)):
        part = parts[j]
        fields = {f.name: f for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj) else {}
        if part in fields:
            obj = fields[part]
        elif hasattr(obj, part):
            obj = getattr(obj, part)
        else:
            raise LookupError(f"{name}: {'.'.join(parts[:j])} has no attribute {part!r}")
    return obj


def symbol_table(path: str | os.PathLike | None = None, resolve: bool = True) -> pd.DataFrame:
    """Table II (and the other main symbols of Sections II-IV) as a symbol index.

    Parameters
    ----------
    path : path-like, optional
        Default ``<repo>/paper/symbols.toml``.
    resolve : bool
        Add a ``resolves`` column: whether every listed reprolib name imports.

    Returns
    -------
    DataFrame
        Columns ``symbol`` (LaTeX, in ``$...$``), ``description``, ``section``, ``unit``,
        ``reprolib`` (names joined by ", "), ``table2`` (listed in Table II) and ``resolves``.
    """
    rows = []
    for s in load_symbols(path):
        names = s["names"]
        row = {"symbol": f"${s['latex']}$", "description": s["description"], "section": s["section"],
               "unit": s.get("unit", ""), "reprolib": ", ".join(names), "table2": bool(s.get("table2", False))}
        if resolve:
            ok = True
            for n in names:
                try:
                    resolve_name(n)
                except LookupError:
                    ok = False
            row["resolves"] = ok if names else None
        rows.append(row)
    return pd.DataFrame(rows)


def errata_table(directory: str | os.PathLike | None = None) -> pd.DataFrame:
    """The errata files ``paper/errata/*.toml`` as a DataFrame (one row per file, sorted by slug)."""
    directory = Path(directory) if directory is not None else _paper_dir(None) / "errata"
    rows = []
    for p in sorted(directory.glob("*.toml")):
        with open(p, "rb") as fh:
            e = tomllib.load(fh)
        rows.append({"slug": p.stem, "title": e.get("title", ""), "section": e.get("section", ""),
                     "choice": e.get("choice", ""), "switch": e.get("switch", ""),
                     "alternatives": "; ".join(e.get("alternatives", [])), "test": e.get("test", "")})
    return pd.DataFrame(rows, columns=["slug", "title", "section", "choice", "switch", "alternatives", "test"])
