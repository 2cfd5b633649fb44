"""The codebase's own rules: the stages' layering, no import circle, no private names across packages, short
functions, the registries as the only place that names a method, one style."""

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

#: The stages from the bottom up.  A module may import modules of its own stage and of those below it, never
#: one above; a command stage none of the other command stages (each stands on the pipeline alone), and the
#: batch, which runs validations, the commands.  Every module of the package belongs to one stage.
STAGES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("base", ("epslog.errors", "epslog.version", "epslog.runtime", "epslog.numerics", "epslog.quantities", "epslog.units",
              "epslog.log", "epslog.model", "epslog.params", "epslog.files")),
    ("align", ("epslog.align",)),
    ("io", ("epslog.io",)),
    ("testing", ("epslog.testing",)),
    ("observers", ("epslog.observers",)),
    ("references", ("epslog.references",)),
    ("metrics", ("epslog.metrics",)),
    ("outputs", ("epslog.outputs",)),
    ("commands", ("epslog.estimation", "epslog.sim", "epslog.identify", "epslog.validation", "epslog.tune")),
    ("batch", ("epslog.batch",)),
    ("faces", ("epslog", "epslog.api", "epslog.cli", "epslog.__main__", "epslog._build")),
)  # fmt: skip
#: The stages whose packages may not import each other.
SIBLINGS = {"commands"}


def modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        out[name] = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return out


def is_package(module: str) -> bool:
    return (ROOT / module.replace(".", "/") / "__init__.py").exists()


def package_of(module: str) -> str:
    """The folder a module lives in: ``epslog`` for the top-level modules, ``epslog.io`` for the readers ..."""
    return module if is_package(module) else module.rpartition(".")[0]


def is_module(name: str) -> bool:
    path = ROOT / name.replace(".", "/")
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def imports(module: str, tree: ast.Module):
    """``(imported module, names)`` of every import: module level, under ``TYPE_CHECKING``, inside functions."""
    pkg = package_of(module)
    for node in ast.walk(tree):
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
                if is_module(sub):
                    yield sub, ()
                else:
                    yield target, (alias.name,)


def handed_on(trees: dict[str, ast.Module]) -> dict[str, dict[str, str]]:
    """For each package ``__init__``: the names it takes from its modules, and which module each comes from.

    Both an eager ``from .run import estimate`` and the lazy exports table
    (``_EXPORTS = {"estimate": "run"}`` with :func:`epslog.runtime.lazy.exports`) hand a name on.
    """
    out: dict[str, dict[str, str]] = {}
    for module, tree in trees.items():
        if not is_package(module):
            continue
        names: dict[str, str] = {}
        for target, taken in imports(module, tree):
            for name in taken:
                names[name] = target
        for node in tree.body:
            if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in node.targets):
                table = _literal_exports(node.value)
                for name, source in table.items():
                    names[name] = source if source.startswith("epslog") else f"{module}.{source.lstrip('.')}"
        out[module] = names
    return out


def _literal_exports(node: ast.expr) -> dict[str, str]:
    """The name -> module pairs of an ``_EXPORTS`` dict literal (``**{name: "mod" for name in (...)}`` too)."""
    out: dict[str, str] = {}
    if not isinstance(node, ast.Dict):
        return out
    for key, value in zip(node.keys, node.values):
        if key is None and isinstance(value, ast.DictComp):
            gen = value.generators[0]
            if isinstance(value.value, ast.Constant) and isinstance(gen.iter, (ast.Tuple, ast.List)):
                for elt in gen.iter.elts:
                    out[elt.value] = value.value.value
        elif isinstance(key, ast.Constant) and isinstance(value, ast.Constant):
            out[key.value] = value.value
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the epslog modules it imports, every import counted, re-exports followed to their source."""
    trees = modules()
    relay = handed_on(trees)
    graph: dict[str, set[str]] = {m: set() for m in trees}
    for module, tree in trees.items():
        for target, names in imports(module, tree):
            if not target.startswith("epslog"):
                continue
            dests = {relay.get(target, {}).get(n, target) for n in names} or {target}
            graph[module] |= {d for d in dests if d != module}
    return graph


def stage_of(module: str) -> tuple[int, str, str]:
    """``(rank, stage, the package or module of the stage it is in)``."""
    best = None
    for rank, (stage, roots) in enumerate(STAGES):
        for root in roots:
            if (module == root or module.startswith(root + ".")) and (best is None or len(root) > len(best[2])):
                best = (rank, stage, root)
    if best is None:
        raise AssertionError(f"{module} belongs to no stage of STAGES")
    return best


def test_no_import_circle_between_modules():
    cycles = _cycles(import_graph())
    assert not cycles, "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_no_import_runs_back_up_the_stages():
    bad = []
    for module, targets in import_graph().items():
        rank, stage, root = stage_of(module)
        for target in sorted(targets):
            t_rank, t_stage, t_root = stage_of(target)
            if t_rank > rank:
                bad.append(f"{module} ({stage}) imports {target} ({t_stage})")
            elif t_rank == rank and stage in SIBLINGS and t_root != root:
                bad.append(f"{module} imports {target}: two command stages")
    assert not bad, "\n".join(bad)


def test_every_module_has_a_stage():
    for module in modules():
        stage_of(module)


def test_the_layering_checks_count_every_kind_of_import():
    tree = ast.parse(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from ..validation.result import ValidationResult\n"
        "def f():\n    from ..batch import run_batch\n"
    )
    found = {t for t, _ in imports("epslog.references.build", tree)}
    assert {"epslog.validation.result", "epslog.batch"} <= found
    relay = handed_on({"epslog.observers": ast.parse('_EXPORTS = {"Estimates": "run", **{n: "gains" for n in ("Gains",)}}')})
    assert relay["epslog.observers"] == {"Estimates": "epslog.observers.run", "Gains": "epslog.observers.gains"}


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

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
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


def test_no_method_named_outside_the_observers():
    """What depends on a method reads its registry entry; the ``[kalman]`` table of the parameter file aside."""
    from epslog.observers.methods import METHODS

    bad = []
    for module, tree in modules().items():
        if module.startswith("epslog.observers"):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and node.value in METHODS:
                if module == "epslog.params" and node.value == "kalman":
                    continue  # the parameter file's [kalman] table
                bad.append(f"{module}:{node.lineno}: '{node.value}'")
    assert not bad, "\n".join(bad)


def test_no_test_writer_in_the_runtime():
    """The readers never depend on the writers they are tested against: nothing imports epslog.testing."""
    bad = [f"{m} imports {t}" for m, targets in import_graph().items() for t in targets
           if t.startswith("epslog.testing") and not m.startswith("epslog.testing")]  # fmt: skip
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


def test_every_package_export_resolves():
    import importlib

    for module in modules():
        if not is_package(module):
            continue
        pkg = importlib.import_module(module)
        for name in getattr(pkg, "__all__", ()):
            assert getattr(pkg, name) is not None, f"{module}.{name}"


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
