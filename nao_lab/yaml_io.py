"""Reading YAML files with errors that name the file (one place for every config-like file)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from nao_lab.errors import ConfigError


def read_yaml(path: str | Path, what: str) -> Any:
    """The parsed content of the YAML file ``path``.

    Args:
        path: The file.
        what: What the file is, for messages ("config file", "gait file", ...).

    Raises:
        ConfigError: The file is missing, unreadable or not YAML; the message names it.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} not found", path=path)
    try:
        return yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise ConfigError(f"cannot read the {what}: {error}", path=path) from None
