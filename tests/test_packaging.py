"""The package installs whole: every subpackage is listed, the default config ships with it."""

from __future__ import annotations

from pathlib import Path

import tomllib

from nao_lab.config import default_config_path, load_config

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "nao_lab").rglob("__init__.py")}
    found.add("nao_lab.configs")
    assert found <= listed, f"add to pyproject.toml [tool.setuptools] packages: {sorted(found - listed)}"


def test_embedded_default_config_loads_from_the_package():
    path = default_config_path()
    assert path.name == "default.yaml" and path.exists()
    loaded = load_config()
    assert loaded.gait.order == 6
    assert loaded.xd.position(0.0) == -0.01


def test_import_and_help_need_no_optional_sdk():
    import subprocess
    import sys

    code = "import sys; sys.modules['qi'] = None; sys.modules['mujoco'] = None; from nao_lab.cli import main; main(['--help'])"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "simulate" in result.stdout
