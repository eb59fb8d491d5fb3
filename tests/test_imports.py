"""The import rules of docs/architecture.md hold in src/arma: read from the page's table, checked on the imports that
``ast`` finds in every module (no module is imported; an import inside a function counts too)."""

from __future__ import annotations

import ast
import re
from collections.abc import Iterable
from functools import cache
from pathlib import Path

import pytest
from helpers import ROOT

SRC = ROOT / "src"
PAGE = ROOT / "docs" / "architecture.md"
EVERYTHING = "everything"
# module -> packages it may import beyond its package's row, each named on the page
EXCEPTIONS = {"arma.data.prepare": {"preprocess"}}
ANYONE = "utils"  # imports nothing else of arma, so every package may import it
RUNS_A_MODEL = ("arma.models", "arma.rollout", "arma.training")  # the networks, the rollouts, the training
RUNS_FOR_DRAWING = (*RUNS_A_MODEL, "arma.evaluation", "arma.preprocess")  # and what builds a model's inputs
TABLE_MODULES = ("arma.experiments.report", "arma.experiments.tables", "arma.experiments.table_specs",
                 "arma.experiments.records", "arma.experiments.bootstrap")
DRAWING_MODULES = ("arma.viz.render", "arma.viz.rollouts", "arma.viz.viewer", "arma.viz.figure_data",
                   "arma.viz.figures")


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def modules() -> dict[str, Path]:
    """Every module of src/arma by its dotted name."""
    return {module_name(p): p for p in sorted((SRC / "arma").rglob("*.py"))}


def resolve(name: str) -> str:
    """The module ``from arma.x import y`` / ``import arma.x.y`` loads: the longest known prefix of ``name``."""
    while name not in modules():
        name = name.rpartition(".")[0]
    return name


@cache
def imports(module: str) -> frozenset[str]:
    """The arma modules ``module`` imports (``from a.b import c`` counts ``a.b.c`` when it is a module)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(modules()[module].read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        found |= {resolve(n) for n in names if n.split(".")[0] == "arma"}
    return frozenset(found - {module})


def closure(module: str) -> set[str]:
    """``module`` and every arma module importing it loads, the packages' ``__init__`` included."""
    seen, todo = set(), [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        parents = [".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)]
        todo += [*imports(name), *(p for p in parents if p in modules())]
    return seen


def package(module: str) -> str:
    """The top-level sub-package of an arma module (``arma.viz.figures`` -> ``viz``)."""
    return module.split(".")[1] if module.count(".") else ""


def page_rules() -> dict[str, set[str] | str]:
    """The page's table "Which package may import which": package -> the packages its row names (or EVERYTHING)."""
    section = PAGE.read_text().split("## Which package may import which", 1)[1].split("\n## ", 1)[0]
    rules: dict[str, set[str] | str] = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 2 or not cells[0].startswith("`"):
            continue
        allowed = EVERYTHING if cells[1] == EVERYTHING else set(re.findall(r"`(\w+)`", cells[1]))
        for name in re.findall(r"`(\w+)`", cells[0]):
            rules[name] = allowed
    return rules


def package_edges(exceptions: bool = True) -> dict[str, set[str]]:
    """package -> the other packages its modules import (without the named EXCEPTIONS when ``exceptions``)."""
    edges: dict[str, set[str]] = {}
    for module in modules():
        if not package(module):
            continue
        targets = {package(t) for t in imports(module)} - {package(module), ""}
        if exceptions:
            targets -= EXCEPTIONS.get(module, set())
        edges.setdefault(package(module), set()).update(targets)
    return edges


def cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph, or None."""
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt] if nxt in path else [*path, node, nxt]
            if nxt not in state and (found := visit(nxt, [*path, nxt])):
                return found
        state[node] = 2
        return None

    for start in sorted(edges):
        if start not in state and (found := visit(start, [start])):
            return found
    return None


def _in(module: str, packages: Iterable[str]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def test_the_page_has_a_row_for_every_package() -> None:
    packages = {package(m) for m in modules()} - {""}
    assert packages == set(page_rules()), "docs/architecture.md: the table's packages differ from src/arma's"


@pytest.mark.parametrize("name", sorted({package(m) for m in modules()} - {""}))
def test_each_package_imports_only_what_its_row_allows(name: str) -> None:
    allowed = page_rules()[name]
    if allowed == EVERYTHING:
        return
    wrong = sorted(f"{m} imports {t}" for m in modules() if package(m) == name for t in imports(m)
                   if package(t) not in {name, "", ANYONE, *allowed, *EXCEPTIONS.get(m, ())})
    assert not wrong, f"docs/architecture.md allows {name} -> {sorted(allowed)}; " + "; ".join(wrong)


def test_exceptions_are_named_on_the_page() -> None:
    text = PAGE.read_text()
    for module in EXCEPTIONS:
        assert module.removeprefix("arma.").replace(".", "/") + ".py" in text, module


def test_no_cycle_between_packages() -> None:
    assert cycle(package_edges()) is None, cycle(package_edges())


@pytest.mark.parametrize("module", DRAWING_MODULES)
def test_drawing_loads_nothing_that_runs_a_model(module: str) -> None:
    """Drawing code takes arrays and scenes: it loads, even through another module, no module of the networks, the
    rollouts, the training, the evaluation or the preprocessing."""
    reached = sorted(m for m in closure(module) if _in(m, RUNS_FOR_DRAWING))
    assert not reached, f"{module} loads {reached}"


@pytest.mark.parametrize("module", TABLE_MODULES)
def test_tables_load_no_model_code(module: str) -> None:
    """The tables read run directories only: no module of the networks, the rollouts or the training."""
    reached = sorted(m for m in closure(module) if _in(m, RUNS_A_MODEL))
    assert not reached, f"{module} loads {reached}"


def test_the_checks_see_a_violation() -> None:
    """The graph helpers find what the rules forbid: the one package cycle the exception hides, and the rollout
    engine reaching the models."""
    assert cycle(package_edges(exceptions=False)) is not None
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert "arma.models.foundation" in closure("arma.rollout.engine")
