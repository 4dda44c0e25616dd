"""No import circle among the project's modules (issue #32).

Every .py of the project's Python packages (and of scripts/telerehab_launch) is parsed with
ast, never imported; each import statement, at module level or inside a function or class,
that names a project module is an edge of the module graph. A cycle in that graph fails the
test, named module by module. An import hidden inside a function counts as any other: it
dodges a cycle only at import time, the modules still need each other.
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# the folders holding a top-level package of the project
ROOTS = ("telerehab_common", "telerehab_plant", "telerehab_control", "telerehab_eval",
         "telerehab_channel", "scripts/telerehab_launch")


def project_modules(repo: Path = REPO) -> dict[str, Path]:
    """Dotted module name -> file, for every .py of the project's packages (a package's
    __init__.py is the package's own name)."""
    modules = {}
    for root in ROOTS:
        base = repo / root
        for top in sorted(p for p in base.iterdir() if (p / "__init__.py").is_file()):
            for path in sorted(top.rglob("*.py")):
                parts = list(path.relative_to(base).with_suffix("").parts)
                if parts[-1] == "__init__":
                    parts.pop()
                modules[".".join(parts)] = path
    return modules


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules ``name`` (file ``path``) imports, anywhere in its source."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()

    def add(target: str) -> None:
        # the module itself, or the nearest enclosing one the project has
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target and target != name:
            found.add(target)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package_of(name, path)
                for _ in range(node.level - 1):
                    base = base.rpartition(".")[0]
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module or ""
            for alias in node.names:      # `from pkg import module` imports pkg.module
                full = f"{base}.{alias.name}"
                add(full if full in modules else base)
    return found


def import_graph(repo: Path = REPO) -> dict[str, set[str]]:
    modules = project_modules(repo)
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (its modules in import order, the first repeated at the end) per strongly
    connected component of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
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
                    components.append(component)
    return [_one_cycle(graph, sorted(c)) for c in components]


def _one_cycle(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """A shortest cycle through the component's first module (breadth-first)."""
    inside, first = set(component), component[0]
    came_from = {first: None}
    queue = [first]
    for node in queue:
        for child in sorted(graph[node] & inside):
            if child == first:
                path = [node]
                while came_from[path[-1]] is not None:
                    path.append(came_from[path[-1]])
                return path[::-1] + [first]
            if child not in came_from:
                came_from[child] = node
                queue.append(child)
    raise AssertionError(f"no cycle in component {component}")


def test_the_walk_sees_the_project():
    """The walk finds the packages and their imports (a walk that found nothing would pass
    the cycle test too)."""
    graph = import_graph()
    assert "telerehab_common.ros.graph_guard" in graph
    assert "telerehab_launch.cli" in graph
    assert "telerehab_common.checks" in graph["telerehab_launch.site"]


def test_cycles_are_found_and_named(tmp_path):
    """A circle through an import inside a function is one (as the graph guard's was)."""
    pkg = tmp_path / "telerehab_common" / "telerehab_common"
    (pkg / "ros").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "ros" / "__init__.py").write_text("")
    (pkg / "ros" / "a.py").write_text("from .b import thing\n")
    (pkg / "ros" / "b.py").write_text("def f():\n    from telerehab_common.ros import a\n")
    (pkg / "c.py").write_text("from .ros.a import thing\n")
    for root in ROOTS[1:]:
        (tmp_path / root).mkdir(parents=True)
    found = cycles(import_graph(tmp_path))
    assert found == [["telerehab_common.ros.a", "telerehab_common.ros.b",
                      "telerehab_common.ros.a"]]


def test_no_import_cycle():
    found = cycles(import_graph())
    assert not found, "import cycles: " + "; ".join(" -> ".join(c) for c in found)
