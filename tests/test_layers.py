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


def _tuning_names() -> set[str]:
    """What the STT tube design defines at module level: its tuning constants and
    the functions built on them (policies/stt/budget.py)."""
    tree = ast.parse((ROOT / "policies" / "stt" / "budget.py").read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, ast.Assign):
            names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        elif isinstance(node, ast.FunctionDef):
            names.add(node.name)
    return names


def _mentions(path: Path, names: set[str]) -> set[str]:
    """The names of ``names`` that ``path`` imports, reads as attributes, defines or
    reads as a constant (upper case), or calls (a local variable that happens to
    share a function's name, like a reward term ``detour``, is not one)."""
    found = set()
    tree = ast.parse(path.read_text(), str(path))
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in names and (node.id.isupper() or node.id in called):
            found.add(node.id)
        elif isinstance(node, ast.FunctionDef) and node.name in names:
            found.add(node.name)
        elif isinstance(node, ast.Attribute) and node.attr in names:
            found.add(node.attr)
        elif isinstance(node, ast.alias) and node.name in names:
            found.add(node.name)
    return found


def test_the_env_reads_no_controller_tuning():
    """The env poses the task from physical facts alone: no module of stt_env uses
    a name of the STT tube design's budget, nor a copy of one (the same name
    defined again)."""
    tuning = _tuning_names() - {"authority"}
    assert {"TUBE_SHARE", "DETOUR", "min_prescribed_time", "tube_limits"} <= tuning
    bad = {str(p.relative_to(ROOT)): sorted(_mentions(p, tuning))
           for p in (ROOT / "stt_env").rglob("*.py") if _mentions(p, tuning)}
    assert not bad, bad


def test_the_tuning_checker_sees_a_copied_constant(tmp_path):
    src = tmp_path / "mod.py"
    src.write_text("TUBE_SHARE = 0.5\n\ndef f(x):\n    detour = 2 * x\n    return detour * TUBE_SHARE\n")
    assert _mentions(src, _tuning_names()) == {"TUBE_SHARE"}
    src.write_text("def min_prescribed_time(L):\n    return L\n")
    assert _mentions(src, _tuning_names()) == {"min_prescribed_time"}
