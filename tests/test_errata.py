"""paper/errata/*.toml: every entry is complete, its switch names a real configuration field and its test exists."""
import dataclasses
import importlib
import tomllib
from pathlib import Path

import pytest

from reprolib import Scenario

ROOT = Path(__file__).resolve().parents[1]
ERRATA = sorted((ROOT / "paper" / "errata").glob("*.toml"))
REQUIRED = {"title": str, "section": str, "passage": str, "problem": str, "choice": str, "switch": str,
            "alternatives": list, "test": str}


def _resolve_switch(name: str) -> bool:
    """``Scenario.field`` or ``ConfigClass.field`` / ``module.attr`` somewhere in reprolib."""
    owner, _, attr = name.rpartition(".")
    if owner == "Scenario":
        return attr in {f.name for f in dataclasses.fields(Scenario)}
    for mod in ("reprolib", "reprolib.experiments", "reprolib.methods", "reprolib.profiles", "reprolib.env",
                "reprolib.env.core", "reprolib.learners.methods",
                "reprolib.learners.ppo", "reprolib.learners.algorithm", "reprolib.learners.train", "reprolib.theory",
                "reprolib.competitors", "reprolib.competitors.model"):
        try:
            m = importlib.import_module(mod)
        except ImportError:
            continue
        obj = m
        for part in name.split("."):
            obj = getattr(obj, part, None)
            if obj is None:
                break
        if obj is not None:
            return True
        cls = getattr(m, owner, None)
        if cls is not None and dataclasses.is_dataclass(cls) and attr in {f.name for f in dataclasses.fields(cls)}:
            return True
    return False


def test_there_are_errata():
    assert len(ERRATA) >= 5


@pytest.mark.parametrize("path", ERRATA, ids=[p.stem for p in ERRATA])
def test_entry_complete(path):
    entry = tomllib.loads(path.read_text())
    missing = [k for k in REQUIRED if k not in entry]
    assert not missing, f"{path.name} lacks {missing}"
    for k, t in REQUIRED.items():
        assert isinstance(entry[k], t), f"{path.name}: {k} must be {t.__name__}"
    for k in ("title", "section", "passage", "problem", "choice"):
        assert entry[k].strip(), f"{path.name}: {k} is empty"


@pytest.mark.parametrize("path", ERRATA, ids=[p.stem for p in ERRATA])
def test_switch_resolves(path):
    entry = tomllib.loads(path.read_text())
    for name in filter(None, (s.strip() for s in entry["switch"].split(","))):
        assert _resolve_switch(name), f"{path.name}: switch {name!r} does not name a configuration field"


@pytest.mark.parametrize("path", ERRATA, ids=[p.stem for p in ERRATA])
def test_named_test_exists(path):
    entry = tomllib.loads(path.read_text())
    if not entry["test"]:
        return
    for ref in entry["test"].split(","):
        file, _, func = ref.strip().partition("::")
        source = (ROOT / file).read_text()
        assert f"def {func.split('[')[0]}(" in source, f"{path.name}: {ref} not found"
