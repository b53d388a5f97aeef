"""docs/decisions.md stays true to the code: every name in a table's "Code" column
is an object of the package (a module, class, function or attribute), so a rename
or a removal that leaves the decision pointing at nothing fails here."""
from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

DECISIONS = Path(__file__).resolve().parents[1] / "docs" / "decisions.md"
# where a short name starts: the STT policy package, the env, the baselines, the top
ROOTS = ("policies.stt", "stt_env", "policies.baselines", "policies", "")


def code_names() -> list[tuple[str, str, str | None]]:
    """(row label, name, the previous dotted name of the cell) for each backticked
    name in the Code column of every table whose last header is "Code"."""
    names, in_code_table = [], False
    for line in DECISIONS.read_text().splitlines():
        if not line.startswith("|"):
            in_code_table = False
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[-1] == "Code":
            in_code_table = True
            continue
        if not in_code_table or set(cells[0]) <= set("-: "):
            continue
        previous = None
        for name in re.findall(r"`([^`]+)`", cells[-1]):
            names.append((cells[0], name, previous))
            if "." in name:
                previous = name
    return names


def _resolve_dotted(root: str, dotted: str):
    """Module by module while the path names one (a package may rebind a submodule's
    name to a function, as policies.stt does with feasibility), then attributes."""
    obj = importlib.import_module(root) if root else None
    path, in_modules = root, True
    for part in dotted.split("."):
        path = f"{path}.{part}" if path else part
        if in_modules:
            try:
                obj = importlib.import_module(path)
                continue
            except ImportError:
                if obj is None:
                    raise
                in_modules = False
        obj = getattr(obj, part)
    return obj


def resolve(name: str, previous: str | None):
    """The object ``name`` names; a bare name is an attribute (or keyword) of the
    class or function named just before it in the same cell."""
    if "." not in name and previous is not None:
        owner = resolve(previous, None)
        if not isinstance(owner, type):           # a method: its class
            owner = resolve(previous.rsplit(".", 1)[0], None)
        if hasattr(owner, name):
            return getattr(owner, name)
        if name in inspect.signature(owner).parameters:
            return name
        raise LookupError(f"{name!r} is neither an attribute nor a keyword of {owner!r}")
    for root in ROOTS:
        try:
            return _resolve_dotted(root, name)
        except (ImportError, AttributeError):
            continue
    raise LookupError(f"{name!r} names nothing under {ROOTS}")


def test_the_code_column_is_parsed():
    names = code_names()
    assert len({row for row, _, _ in names}) >= 15          # the STT rows and the baselines'
    assert ("13", "policies.stt.budget.detour", "policies.stt.budget.min_prescribed_time") in names


@pytest.mark.parametrize("row,name,previous", code_names(), ids=lambda x: str(x))
def test_every_code_entry_of_docs_decisions_names_an_object(row, name, previous):
    assert resolve(name, previous) is not None


def test_a_missing_name_is_reported():
    with pytest.raises(LookupError):
        resolve("kernels.limit_displacement", None)
    with pytest.raises(LookupError):
        resolve("no_such_keyword", "orca.ORCAPolicy.resolve_velocity")
