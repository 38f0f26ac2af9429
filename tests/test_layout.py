"""The packages import one way: no two import each other, and no host imports the local harness."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from itertools import pairwise
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = (
    "schemas",
    "sim_host",
    "operator_host",
    "avatar_host",
    "px4_bridge",
    "deploy",
    "harness",
    "teleop_bench",
)
HOSTS = ("schemas", "sim_host", "operator_host", "avatar_host", "px4_bridge")  # what runs on the machines
SHIPPED = (*HOSTS, "deploy")


def imported_modules(path: Path) -> Iterator[str]:
    """Every absolute import in the file, at any depth (an import inside a function counts too)."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module


def package_imports() -> dict[str, dict[str, list[str]]]:
    """For each package, the other packages it imports and, for each, the files that do."""
    edges: dict[str, dict[str, list[str]]] = {package: {} for package in PACKAGES}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for module in imported_modules(path):
                top, name = module.split(".")[0], str(path.relative_to(ROOT))
                if top in PACKAGES and top != package and name not in edges[package].get(top, []):
                    edges[package].setdefault(top, []).append(name)
    return edges


def cycles(edges: dict[str, dict[str, list[str]]]) -> list[list[str]]:
    """Each cycle of the package graph once, as the packages along it (depth-first search)."""
    found: list[list[str]] = []

    def visit(path: list[str]) -> None:
        for following in sorted(edges[path[-1]]):
            if following == path[0]:
                if path[0] == min(path):  # each cycle once, from its smallest name
                    found.append([*path, following])
            elif following not in path:
                visit([*path, following])

    for package in edges:
        visit([package])
    return found


def test_the_packages_import_one_way() -> None:
    edges = package_imports()
    found = cycles(edges)
    files = {f"{a} -> {b}": edges[a][b] for cycle in found for a, b in pairwise(cycle)}
    assert found == [], files


def test_no_host_imports_the_harness_or_the_benchmark() -> None:
    edges = package_imports()
    for package in HOSTS:
        assert "harness" not in edges[package], edges[package]["harness"]
        assert "teleop_bench" not in edges[package], edges[package]["teleop_bench"]


def test_what_ships_imports_only_what_ships() -> None:
    edges = package_imports()
    for package in SHIPPED:
        assert set(edges[package]) <= set(SHIPPED), (package, edges[package])


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert cycles({"a": {"b": []}, "b": {"c": []}, "c": {"a": []}}) == [["a", "b", "c", "a"]]


MAX_FUNCTION_LINES = 60  # a function a reader takes in at once (argparse tables included)


def test_no_package_function_is_longer_than_a_screen() -> None:
    long = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.end_lineno is not None:
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines} lines)")
    assert long == [], long
