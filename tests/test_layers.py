"""The layers of docs/architecture.md, read from the source (every import, also the
ones inside functions): stt_env <- policies <- stt_apps, train; no import cycles."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("stt_env", "policies", "stt_apps", "train")
# what each layer may import from the project (besides itself)
ALLOWED = {"stt_env": set(), "policies": {"stt_env"}, "stt_apps": {"stt_env", "policies"},
           "train": {"stt_env", "policies", "stt_apps"}}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules imported anywhere in ``path`` (relative imports resolved)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # `from pkg import mod` imports the module; `from pkg import name`, pkg itself
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base
                       for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:      # `from a.b import f` -> a.b
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    known = set(modules)
    return {name: _imports(name, path, known) for name, path in modules.items()}


def test_each_layer_imports_only_the_layers_below_it():
    bad = sorted(f"{a} imports {b}" for a, deps in _graph().items() for b in deps
                 if b.split(".")[0] != a.split(".")[0]
                 and b.split(".")[0] not in ALLOWED[a.split(".")[0]])
    assert not bad, "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycles():
    assert not _cycles(_graph())


def test_the_checker_sees_a_cycle_through_a_lazy_import(tmp_path):
    (tmp_path / "a.py").write_text("from . import b\n")
    (tmp_path / "b.py").write_text("def f():\n    from .a import g\n    return g\n")
    known = {"pkg", "pkg.a", "pkg.b"}
    graph = {f"pkg.{m}": _imports(f"pkg.{m}", tmp_path / f"{m}.py", known) for m in "ab"}
    assert _cycles(graph) == [["pkg.a", "pkg.b"]]


def test_the_checker_sees_a_lazy_upward_import(tmp_path):
    """The reader is not blind to imports inside functions."""
    src = tmp_path / "mod.py"
    src.write_text("def f():\n    from policies import make_policy\n    return make_policy\n")
    assert _imports("stt_env.mod", src, {"policies", "stt_env"}) == {"policies"}
