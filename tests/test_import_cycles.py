"""No module of the package imports one that imports it back, and no folder imports a folder
that imports it back (imports inside functions count: a lazy import is still a dependency)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "mimictouch_drake"


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package's modules that `name` imports (a `from X import y` counts X.y when it is a
    module, else X)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{alias.name}" for alias in node.names] + [base]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            # A module importing its own package's __init__ is how Python loads it, not a cycle.
            if target and target != name and not name.startswith(target + "."):
                found.add(target)
    return found


def _graph(collapse) -> dict[str, set[str]]:
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        node = collapse(name)
        graph.setdefault(node, set()).update(
            collapse(t) for t in _imports(name, path, modules) if collapse(t) != node)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan, iterative)."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    return components


def _folder(name: str) -> str:
    """mimictouch_drake.policies.knn.system -> mimictouch_drake.policies (root modules stay)."""
    return ".".join(name.split(".")[:2])


@pytest.mark.parametrize("level, collapse", [("module", lambda name: name),
                                             ("folder", _folder)])
def test_no_import_cycles(level, collapse):
    cycles = _cycles(_graph(collapse))
    assert not cycles, f"import cycles between {level}s: " + "; ".join(
        " <-> ".join(c) for c in cycles)


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_walker_sees_lazy_and_relative_imports(tmp_path):
    modules = {"pkg": tmp_path / "__init__.py", "pkg.a": tmp_path / "a.py",
               "pkg.b": tmp_path / "b.py", "pkg.sub": tmp_path / "sub" / "__init__.py",
               "pkg.sub.c": tmp_path / "sub" / "c.py"}
    (tmp_path / "sub").mkdir()
    for path in modules.values():
        path.write_text("")
    modules["pkg.a"].write_text("def f():\n    from pkg.b import g\n")
    modules["pkg.sub.c"].write_text("from ..a import f\nfrom . import c\n")
    assert _imports("pkg.a", modules["pkg.a"], modules) == {"pkg.b"}
    assert _imports("pkg.sub.c", modules["pkg.sub.c"], modules) == {"pkg.a"}


def test_policies_and_sensors_sit_below_the_diagrams():
    """The layers: sensors, systems and policies never import the station, the
    controller, the closed loop, demos, eval or the CLI."""
    graph = _graph(_folder)
    above = {f"mimictouch_drake.{n}" for n in
             ("station", "controller", "simulation", "demos", "eval", "cli", "bench")}
    for low in ("sensors", "systems", "policies", "learning", "data"):
        reached, todo = set(), [f"mimictouch_drake.{low}"]
        while todo:
            for t in graph.get(todo.pop(), ()):
                if t not in reached:
                    reached.add(t)
                    todo.append(t)
        assert not reached & above, f"{low} reaches {sorted(reached & above)}"
