"""robot/ sits below control/: no robot backend imports the controller's code."""

from __future__ import annotations

import ast
from pathlib import Path

import nao_lab.robot


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_robot_imports_nothing_from_control_or_trial():
    package = Path(nao_lab.robot.__file__).parent
    offenders = {
        path.name: sorted(m for m in _imported_modules(path) if m.startswith(("nao_lab.control", "nao_lab.trial")))
        for path in package.glob("*.py")
    }
    assert {name: modules for name, modules in offenders.items() if modules} == {}
