"""Agent names live in the registry alone: no string literal in ``ebt_jax/`` or ``benchmarks/``
(docstrings aside) names a registered agent, so every list of agents is derived from
``ebt_jax.agents.registry`` and a new agent is one entry there. The env package is left out:
its ``"higl"`` names HIGL's wall model and goal sampling, not the agent."""

from __future__ import annotations

import ast
import os

from ebt_jax.agents.registry import AGENTS

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
SEARCHED = ("ebt_jax", "benchmarks")
EXEMPT = (os.path.join("ebt_jax", "agents", "registry.py"), os.path.join("ebt_jax", "envs", ""))


def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the docstring nodes of a module, its classes and functions."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def agent_name_literals(source: str, names) -> list[tuple[int, str]]:
    """(line, literal) of every string constant of ``source`` equal to one of ``names``, or an
    f-string part equal to one, docstrings aside."""
    tree = ast.parse(source)
    docs = _docstrings(tree)
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in docs
        and node.value in names
    ]


def test_no_agent_name_literal_outside_the_registry():
    found = []
    for top in SEARCHED:
        for d, _, files in os.walk(os.path.join(ROOT, top)):
            for f in files:
                path = os.path.join(d, f)
                rel = os.path.relpath(path, ROOT)
                if not f.endswith(".py") or rel.startswith(EXEMPT):
                    continue
                with open(path) as fh:
                    hits = agent_name_literals(fh.read(), set(AGENTS))
                found += [f"{rel}:{line}: {value!r}" for line, value in hits]
    assert found == []


def test_the_check_finds_a_literal_and_skips_docstrings():
    src = '"""higl is the module."""\n\ndef f():\n    """higl."""\n    return "higl", "other"\n'
    assert agent_name_literals(src, {"higl"}) == [(5, "higl")]
