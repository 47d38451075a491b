"""The package's import graph, built from the source (every import statement, including those
inside functions and under ``TYPE_CHECKING``): no module imports itself through others, and
imports inside functions are kept for optional heavy dependencies (plotting, py_trees,
TensorBoard) and the command line's lazy subcommands."""

from __future__ import annotations

import ast
import os
import subprocess
import sys

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
PACKAGE = "ebt_jax"
# what a module may import inside a function: optional heavy dependencies, imported only where
# they are used, and the command line (each subcommand imports its modules when it runs, so that
# `ebt-jax --help` starts quickly)
DEFERRED_OK = ("matplotlib", "py_trees", "tensorboardX")
DEFERRED_MODULES = ("ebt_jax.cli",)


def modules(root: str = ROOT, package: str = PACKAGE) -> dict[str, str]:
    """Dotted module name -> source path, for every module of ``package``."""
    out = {}
    for d, _, files in os.walk(os.path.join(root, package)):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(d, f)
                name = os.path.relpath(path, root)[:-3].replace(os.sep, ".")
                out[name.removesuffix(".__init__")] = path
    return out


def _targets(node: ast.AST, module: str, is_package: bool, known: set[str]) -> list[str]:
    """The package modules an import statement loads (``from pkg import sub``: the submodule
    ``pkg.sub`` where there is one, else ``pkg``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name in known]
    base = node.module or ""
    if node.level:
        parts = module.split(".")
        keep = len(parts) - node.level + (1 if is_package else 0)
        base = ".".join(parts[:keep] + ([base] if base else []))
    subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in known]
    plain = len(subs) < len(node.names)
    return subs + ([base] if plain and base in known else [])


def import_graph(mods: dict[str, str]) -> tuple[dict[str, set[str]], list[tuple[str, int, str]]]:
    """(module -> package modules it imports, [(module, line, statement) inside functions])."""
    known, edges, deferred = set(mods), {}, []
    for name, path in mods.items():
        with open(path) as f:
            tree = ast.parse(f.read(), path)
        is_package = path.endswith("__init__.py")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for t in _targets(node, name, is_package, known):
                    if t != name:
                        edges.setdefault(name, set()).add(t)
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                for sub in ast.walk(node):
                    if isinstance(sub, ast.Import | ast.ImportFrom):
                        deferred.append((name, sub.lineno, ast.unparse(sub)))
    return edges, deferred


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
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

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_package_has_no_import_cycle():
    edges, _ = import_graph(modules())
    assert cycles(edges) == []


def test_imports_inside_functions_are_optional_heavy_dependencies():
    _, deferred = import_graph(modules())
    bad = [
        f"{m}:{line}: {stmt}"
        for m, line, stmt in deferred
        if m not in DEFERRED_MODULES and not any(d in stmt.split()[1] for d in DEFERRED_OK)
    ]
    assert bad == []


@pytest.mark.parametrize(
    "sources, cycle",
    [
        ({"a": "import p.b", "b": "from p import a"}, ["p.a", "p.b"]),
        ({"a": "def f():\n    from p.b import x", "b": "from p.a import y"}, ["p.a", "p.b"]),
        ({"a": "import p.b", "b": "import os"}, None),
    ],
)
def test_the_cycle_check_sees_imports_inside_functions(tmp_path, sources, cycle):
    pkg = tmp_path / "p"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name, text in sources.items():
        (pkg / f"{name}.py").write_text(text + "\n")
    edges, _ = import_graph(modules(str(tmp_path), "p"))
    assert cycles(edges) == ([cycle] if cycle else [])


# Imports every module named in argv while a trace is active, then lists the tracers left in the
# modules' globals (one per line) and exits 1 if there are any.
_IMPORT_UNDER_TRACE = """
import importlib, sys, jax

def load(x):
    for name in sys.argv[1:]:
        importlib.import_module(name)
    return x

jax.make_jaxpr(load)(1.0)
bad = [f"{n}.{k}" for n in sys.argv[1:] for k, v in vars(sys.modules[n]).items()
       if isinstance(v, jax.core.Tracer)]
print("\\n".join(bad))
sys.exit(1 if bad else 0)
"""


def test_no_module_keeps_an_array_made_while_it_was_imported():
    """A module imported inside a trace (the joint program builds its agents, and so imports
    their modules, inside its trace) holds no tracer afterwards: a module-level array made at
    import would be that trace's tracer, captured by every later program (the training EBT's
    leaf status once was, and the standalone EBT traced after a joint program failed)."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    names = sorted(modules())
    out = subprocess.run(
        [sys.executable, "-c", _IMPORT_UNDER_TRACE, *names],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, f"module-level tracers:\n{out.stdout}\n{out.stderr[-2000:]}"


def test_the_trace_check_finds_a_module_level_array(tmp_path):
    """The check above fails on a module that makes an array at import."""
    (tmp_path / "leaky.py").write_text("import jax.numpy as jnp\nONE = jnp.int8(1)\n")
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", _IMPORT_UNDER_TRACE, "leaky"],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert out.returncode == 1 and "leaky.ONE" in out.stdout, out.stdout + out.stderr[-2000:]
