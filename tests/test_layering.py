"""The layering of the package, as import-linter contracts ([tool.importlinter] in pyproject.toml)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import nao_lab

try:
    import tomllib
except ImportError:  # Python 3.10: import-linter brings tomli
    import tomli as tomllib

REPO_ROOT = Path(nao_lab.__file__).resolve().parent.parent
PYPROJECT = REPO_ROOT / "pyproject.toml"

pytest.importorskip("importlinter", reason="import-linter is in the test extra: pip install -e '.[test]'")

# `lint-imports` from this interpreter, whatever the PATH holds
_LINT_IMPORTS = "import sys; from importlinter.cli import lint_imports_command; sys.argv[0] = 'lint-imports'; lint_imports_command()"


def _lint_imports(root: Path, config: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}  # the nao_lab under root, not the installed one
    return subprocess.run(
        [sys.executable, "-c", _LINT_IMPORTS, "--config", str(config), "--no-cache"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _contracts() -> list[dict]:
    return tomllib.loads(PYPROJECT.read_text())["tool"]["importlinter"]["contracts"]


def _broken(report: str) -> set[str]:
    """Names of the contracts the report lists as BROKEN (names may wrap over lines)."""
    flat = " ".join(report.split())
    return {c["name"] for c in _contracts() if f"{' '.join(c['name'].split())} BROKEN" in flat}


def test_the_package_keeps_its_layering():
    result = _lint_imports(REPO_ROOT, PYPROJECT)
    assert result.returncode == 0, f"import contracts broken:\n{result.stdout}\n{result.stderr}"
    assert f"Contracts: {len(_contracts())} kept, 0 broken." in result.stdout


# One upward import per contract (some break more than their own: layers holds them all).
VIOLATIONS = {
    "layers": ("model/joints.py", "import nao_lab.gait.bezier"),  # model below gait
    "perception": ("vision/camera.py", "import nao_lab.robot.robot"),  # vision beside robot
    "robot": ("robot/robot.py", "import nao_lab.trial.metrics"),  # robot below trial
    "sim": ("sim/hybrid.py", "import nao_lab.control.outputs"),  # the old cycle
    "emulator": ("naoqi/services.py", "import nao_lab.naoqi.emulator"),  # the emulator's old cycle
    "naoqi-backend": ("naoqi/session.py", "import nao_lab.naoqi.backend"),  # the session below the backend
}


def test_each_contract_catches_an_upward_import(tmp_path):
    ids = {c["id"] for c in _contracts()}
    assert set(VIOLATIONS) == ids, "every contract needs a violation here"
    scratch = tmp_path / "scratch"
    shutil.copytree(REPO_ROOT / "nao_lab", scratch / "nao_lab", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(PYPROJECT, scratch / "pyproject.toml")
    for path, statement in VIOLATIONS.values():
        module = scratch / "nao_lab" / path
        module.write_text(module.read_text() + f"\n{statement}  # layering test: an upward import\n")
    result = _lint_imports(scratch, scratch / "pyproject.toml")
    assert result.returncode != 0, result.stdout
    assert _broken(result.stdout) == {c["name"] for c in _contracts()}, result.stdout
    for contract in _contracts():
        path, statement = VIOLATIONS[contract["id"]]
        importer = "nao_lab." + path.removesuffix(".py").replace("/", ".")
        imported = statement.split()[-1]
        assert f"{importer} -> {imported}" in result.stdout, (contract["name"], result.stdout)


def test_every_module_of_the_package_belongs_to_a_layer():
    layers = next(c for c in _contracts() if c["id"] == "layers")["layers"]
    named = {name.strip() for layer in layers for name in layer.split("|")}
    package = REPO_ROOT / "nao_lab"
    top = {f"nao_lab.{path.stem}" for path in package.glob("*.py") if path.stem != "__init__"}
    top |= {f"nao_lab.{path.name}" for path in package.iterdir() if (path / "__init__.py").exists()}
    assert top - named == set(), f"in no layer: {sorted(top - named)}"
    assert named - top == set(), f"layers name what is not there: {sorted(named - top)}"
