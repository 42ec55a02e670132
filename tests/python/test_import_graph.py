"""The pliant package's import graph is a tree of layers: no module imports, directly or through
others, a module that imports it back, at module level or inside a function.

Read from the source with ``ast`` (no module is executed), so a cycle that only one code path
would run is found as well.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[2] / "python" / "pliant"


def module_files(package_dir: Path) -> dict[str, Path]:
    """{"pliant.x.y": path} for every .py file of the package (a package is its __init__.py)."""
    out = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = list(path.relative_to(package_dir.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _resolve(importer: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module named by a (possibly relative) ``from X import ...``."""
    if node.level == 0:
        return node.module or ""
    base = importer.split(".")
    # a package's own __init__ is the level-1 base of its relative imports; a module's is its package
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imported_modules(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package's modules that importing or running ``name`` imports (anywhere in its code).

    ``from P import x`` names module P.x when that is a module, else P itself; importing a
    module also runs its enclosing packages, except those that enclose the importer (they are
    already being imported when it runs)."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    targets: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(name, is_package, node)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                targets.add(sub if sub in modules else base)
    own_packages = {".".join(name.split(".")[:k]) for k in range(1, name.count(".") + (2 if is_package else 1))}
    out: set[str] = set()
    for t in targets:
        parts = t.split(".")
        for k in range(1, len(parts) + 1):
            m = ".".join(parts[:k])
            if m in modules and m not in own_packages:
                out.add(m)
    return out


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph as [a, b, ..., a], or None (iterative depth-first search)."""
    state = {n: 0 for n in graph}  # 0 unseen, 1 on the current path, 2 done
    for root in sorted(graph):
        if state[root]:
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state[nxt] == 1:
                return path[path.index(nxt):] + [nxt]
            elif state[nxt] == 0:
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


def package_graph(package_dir: Path = PACKAGE_DIR) -> dict[str, set[str]]:
    modules = module_files(package_dir)
    return {name: imported_modules(name, path, modules) for name, path in modules.items()}


def test_pliant_imports_form_no_cycle():
    graph = package_graph()
    assert len(graph) > 20, f"found only {sorted(graph)} under {PACKAGE_DIR}"
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_stream_package_init_is_a_facade():
    """pliant.stream's __init__ re-exports; the implementation lives in modules of one job each."""
    tree = ast.parse((PACKAGE_DIR / "stream" / "__init__.py").read_text())
    defined = [n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))]
    assert defined == []


def _write_package(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = root / "pkg" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root / "pkg"


@pytest.mark.parametrize("files, cycle", [
    # a lazy import inside a function closes the circle as well as a module-level one
    ({"__init__.py": "", "a.py": "from . import b\n", "b.py": "def f():\n    from .a import g\n"},
     ["pkg.a", "pkg.b", "pkg.a"]),
    # importing a submodule runs its package's __init__, which imports the importer
    ({"__init__.py": "", "a.py": "from .sub.x import y\n", "sub/__init__.py": "from ..a import z\n",
      "sub/x.py": ""}, ["pkg.a", "pkg.sub", "pkg.a"]),
    # absolute imports count too
    ({"__init__.py": "", "a.py": "import pkg.b\n", "b.py": "from pkg import a\n"}, ["pkg.a", "pkg.b", "pkg.a"]),
    # a submodule importing from its own package's facade is no cycle (the facade is running already)
    ({"__init__.py": "from .a import x\n", "a.py": "from . import b\n", "b.py": "from . import c\n", "c.py": ""},
     None),
])
def test_find_cycle_sees_the_cycles_that_python_would_run_into(tmp_path, files, cycle):
    pkg = _write_package(tmp_path, files)
    assert find_cycle(package_graph(pkg)) == cycle
