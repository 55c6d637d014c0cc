"""The tools' import graphs (services/cli, services/synth) have no cycle, every module imports in a fresh
interpreter, and services/cli declares every project package it imports."""
from __future__ import annotations

import ast
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"bikvil_cli": ROOT / "services/cli/bikvil_cli", "bikvil_synth": ROOT / "services/synth/bikvil_synth"}


def _modules(pkg: str) -> dict[str, Path]:
    return {f"{pkg}.{p.stem}" if p.stem != "__init__" else pkg: p for p in sorted(PACKAGES[pkg].glob("*.py"))}


def _imports(mod: str, path: Path) -> set[str]:
    """Every module ``mod`` imports, at module level or inside functions (absolute names)."""
    pkg = mod if path.stem == "__init__" else mod.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    colour: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        colour[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if colour.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in colour and (c := visit(m)):
                return c
        colour[n] = 2
        stack.pop()
        return None

    for n in sorted(graph):
        if n not in colour and (c := visit(n)):
            return c
    return None


@pytest.mark.parametrize("pkg", sorted(PACKAGES))
def test_no_import_cycle(pkg):
    mods = _modules(pkg)
    graph = {m: {i for i in _imports(m, p) if i in mods and i != m} for m, p in mods.items()}
    assert _cycle(graph) is None, f"import cycle in {pkg}: {' -> '.join(_cycle(graph))}"


def test_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.parametrize("pkg", sorted(PACKAGES))
def test_each_module_imports_alone(pkg):
    """Each module in its own fresh interpreter (a cycle or a missing import shows as an ImportError)."""
    bad = []
    for m in _modules(pkg):
        if m.endswith(".__main__"):     # runs the command line when imported
            continue
        r = subprocess.run([sys.executable, "-c", f"import {m}"], capture_output=True, text=True)
        if r.returncode:
            bad.append(f"{m}: {(r.stderr.strip().splitlines() or ['exit %d' % r.returncode])[-1]}")
    assert not bad, "\n".join(bad)


def test_cli_declares_the_project_packages_it_imports():
    meta = tomllib.loads((ROOT / "services/cli/pyproject.toml").read_text())["project"]
    declared = {re.split(r"[\[<>=~ ]", d, maxsplit=1)[0].replace("-", "_") for d in meta["dependencies"]}
    used = {i.split(".")[0] for m, p in _modules("bikvil_cli").items() for i in _imports(m, p)}
    used = {u for u in used if u.startswith("bikvil_") and u != "bikvil_cli"}
    assert used - declared == set(), f"services/cli imports but does not declare: {sorted(used - declared)}"
