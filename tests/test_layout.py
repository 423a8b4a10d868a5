"""The code layout the README promises: the dependency direction between the stage packages."""

from __future__ import annotations

import ast
import re

from conftest import REPO


def _stage_order() -> list[str]:
    """The packages in the order of the README's layout diagram (``hitme`` first)."""
    readme = (REPO / "README.md").read_text()
    block = readme.split("## Code layout and dependency direction", 1)[1].split("```")[1]
    names = re.findall(r"^(?:hitme|\s*[├└]── (\w+))", block, flags=re.MULTILINE)
    return ["hitme", *[n for n in names if n]]


def _imports(path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_the_readme_names_every_stage_package():
    order = _stage_order()
    assert order[0] == "hitme" and len(order) == len(set(order))
    on_disk = {p.parent.name for p in REPO.glob("*/__init__.py")}
    assert on_disk <= set(order), f"packages missing from the README's layout: {on_disk - set(order)}"


def test_packages_import_only_from_hitme_and_packages_above_them():
    order = _stage_order()
    rank = {name: i for i, name in enumerate(order)}
    bad = []
    for pkg in order:
        for path in sorted((REPO / pkg).rglob("*.py")):
            for mod in _imports(path) & rank.keys():
                if rank[mod] > rank[pkg]:
                    bad.append(f"{path.relative_to(REPO)} imports {mod}")
    assert not bad, bad


def _library_files():
    for pkg in _stage_order():
        yield from sorted((REPO / pkg).rglob("*.py"))


def test_no_function_over_60_lines_outside_the_cli_edge():
    long = []
    for path in _library_files():
        if path.name == "cli.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > 60:
                    long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, long


def test_no_module_far_over_500_lines():
    # "About 500": the largest, grid/survey.py (538), holds the survey's fit and its report;
    # nothing may grow past 550.
    big = [f"{p.relative_to(REPO)} ({n})" for p in _library_files()
           if (n := len(p.read_text().splitlines())) > 550]
    assert not big, big
