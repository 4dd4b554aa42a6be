"""The layout rules of docs/ARCHITECTURE.md: imports point one way, trainers/ top level is entry points."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {  # package -> project packages it must not import
    "expertad": {"envs", "policies", "trainers"},
    "policies": {"envs", "trainers"},
    "envs": {"policies", "trainers"},
}
ENTRY_POINTS = {"__init__.py", "bc.py", "ppo_finetune.py", "pipeline.py", "evaluate.py", "experiments.py"}


def _imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found


def test_dependencies_point_one_way():
    bad = []
    for package, forbidden in FORBIDDEN.items():
        for path in sorted((ROOT / package).rglob("*.py")):
            for name in _imported_packages(path) & forbidden:
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, bad


def test_trainers_top_level_holds_entry_points_only():
    modules = {p.name for p in (ROOT / "trainers").glob("*.py")}
    assert modules <= ENTRY_POINTS, sorted(modules - ENTRY_POINTS)


def test_no_module_over_500_lines():
    long = [f"{p.relative_to(ROOT)}: {n}" for package in ("expertad", "policies", "envs", "trainers")
            for p in (ROOT / package).rglob("*.py") if (n := len(p.read_text().splitlines())) > 500]
    assert not long, long
