"""Every command line of the repository is tyro's: no Python file imports argparse."""

from __future__ import annotations

import ast
import os

ROOT = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", ".."))
SKIPPED_DIRS = {".git", "__pycache__", ".venv", "build", "dist", "node_modules"}


def argparse_imports(source: str) -> list[int]:
    """Lines of ``source`` that import argparse (anywhere, functions included)."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import) and any(
            a.name.split(".")[0] == "argparse" for a in node.names
        ):
            lines.append(node.lineno)
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "argparse":
            lines.append(node.lineno)
    return lines


def test_no_python_file_imports_argparse():
    found = []
    for d, dirs, files in os.walk(ROOT):
        dirs[:] = [x for x in dirs if x not in SKIPPED_DIRS and not x.startswith(".")]
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(d, f)
                with open(path, encoding="utf-8") as fh:
                    found += [
                        f"{os.path.relpath(path, ROOT)}:{n}" for n in argparse_imports(fh.read())
                    ]
    assert found == []


def test_the_check_finds_argparse_inside_a_function():
    assert argparse_imports("def main():\n    import argparse\n") == [2]
    assert argparse_imports("from argparse import ArgumentParser\n") == [1]
    assert argparse_imports("import tyro\n") == []
