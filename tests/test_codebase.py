"""The codebase's own rules: the package layering, no private names across packages, short functions, one style."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import epslog

PACKAGE = Path(epslog.__file__).parent
ROOT = PACKAGE.parent
#: Longest function allowed, in lines, outside the compiled loops (where one long loop is the point).
MAX_FUNCTION_LINES = 80


def modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        out[name] = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return out


def package_of(module: str) -> str:
    """The folder a module lives in: ``epslog`` for the top-level modules, ``epslog.io`` for the readers ..."""
    is_package = (PACKAGE.parent / module.replace(".", "/") / "__init__.py").exists()
    return module if is_package else module.rpartition(".")[0]


def _type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports(module: str, tree: ast.Module):
    """``(imported module, names)`` of every import that runs (function-local ones too; not TYPE_CHECKING)."""
    pkg = package_of(module)

    def visit(node):
        if isinstance(node, ast.If) and _type_checking(node):
            for child in node.orelse:
                yield from visit(child)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if (PACKAGE.parent / sub.replace(".", "/")).with_suffix(".py").exists() or \
                        (PACKAGE.parent / sub.replace(".", "/") / "__init__.py").exists():
                    yield sub, ()
                else:
                    yield target, (alias.name,)
        for child in ast.iter_child_nodes(node):
            yield from visit(child)

    yield from visit(tree)


def test_no_cycle_between_packages():
    # Nodes: each subpackage (epslog.io, epslog.outputs, ...) and each top-level module.
    def node(module: str) -> str:
        pkg = package_of(module)
        return module if pkg == "epslog" else ".".join(module.split(".")[:2])

    graph: dict[str, set[str]] = {}
    for module, tree in modules().items():
        if module == "epslog":
            continue  # the lazy re-exports of the top level
        for target, _ in imports(module, tree):
            if target.startswith("epslog.") and node(target) != node(module):
                graph.setdefault(node(module), set()).add(node(target))
    cycles = _cycles(graph)
    assert not cycles, "package cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in list(graph):
        if v not in index:
            strong(v)
    return out


def test_the_cycle_check_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_private_name_imported_from_another_package():
    bad = []
    for module, tree in modules().items():
        for target, names in imports(module, tree):
            if not target.startswith("epslog"):
                continue
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            module_private = [p for p in target.split(".") if p.startswith("_") and not p.startswith("__")]
            if package_of(module) != package_of(target) and (private or module_private):
                bad.append(f"{module} imports {', '.join(private) or target} from {target}")
    assert not bad, "\n".join(bad)


def _compiled(node: ast.FunctionDef) -> bool:
    for dec in node.decorator_list:
        target = dec.func if isinstance(dec, ast.Call) else dec
        if isinstance(target, ast.Attribute) and target.attr in ("njit", "jit"):
            return True
    return False


def test_no_long_function_outside_the_compiled_loops():
    long = []
    for module, tree in modules().items():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not _compiled(node):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{module}.{node.name}: {lines} lines")
    assert not long, "\n".join(long)


def test_the_top_level_exports_resolve_and_import_is_cheap():
    for name in epslog.__all__:
        assert getattr(epslog, name) is not None, name
    code = "import sys, epslog; print(sorted(m for m in ('numpy', 'pyarrow', 'pandas', 'numba', 'rerun') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def test_the_cli_builds_its_options_without_numpy():
    code = "import sys, epslog.cli; print('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"


@pytest.mark.skipif(shutil.which("ruff") is None and subprocess.run(
    [sys.executable, "-m", "ruff", "--version"], capture_output=True).returncode != 0, reason="ruff not installed")
def test_ruff_check():
    res = subprocess.run([sys.executable, "-m", "ruff", "check", "epslog", "tests", "benchmarks"], cwd=ROOT,
                         capture_output=True, text=True)  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
