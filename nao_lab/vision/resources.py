"""Access to the files shipped in ``nao_lab.configs`` (the repository's ``configs/`` folder).

After a ``pip install`` the folder is the package ``nao_lab.configs``; in a source checkout that
is not installed, the folder next to the ``nao_lab`` package is used instead.
"""

from __future__ import annotations

import importlib.resources
from importlib.abc import Traversable
from pathlib import Path

import nao_lab


def config_resource(relative_path: str) -> Traversable:
    """The shipped configuration file ``relative_path`` (e.g. ``"markers/default.yaml"``).

    Raises:
        FileNotFoundError: The file is not shipped.
    """
    try:
        root: Traversable = importlib.resources.files("nao_lab.configs")
    except ModuleNotFoundError:
        root = Path(nao_lab.__file__).resolve().parent.parent / "configs"
    resource = root.joinpath(*relative_path.split("/"))
    if not resource.is_file():
        raise FileNotFoundError(f"shipped configuration '{relative_path}' not found in {root}")
    return resource


def read_config_text(relative_path: str) -> str:
    """Text of the shipped configuration file ``relative_path``."""
    return config_resource(relative_path).read_text(encoding="utf-8")
