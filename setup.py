"""Build hook: record the git commit the package is built from.

Everything else about the package is in pyproject.toml. ``pip install .`` from a checkout
copies the sources without .git, so the trial logs could not tell which code ran; this writes
``nao_lab/_build_info.json`` into the build (read by ``nao_lab.trial.factory.git_commit``).
"""

import json
import subprocess
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


def _git_commit() -> str:
    try:
        result = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    commit = result.stdout.strip() if result.returncode == 0 else ""
    if commit:
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=10)
        if dirty.returncode == 0 and dirty.stdout.strip():
            commit += "-dirty"
    return commit or "unknown"


class BuildPyWithCommit(build_py):
    """build_py that also writes nao_lab/_build_info.json."""

    def run(self) -> None:
        super().run()
        target = Path(self.build_lib) / "nao_lab" / "_build_info.json"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps({"git_commit": _git_commit()}) + "\n")


setup(cmdclass={"build_py": BuildPyWithCommit})
