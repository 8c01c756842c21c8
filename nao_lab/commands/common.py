"""Helpers shared by the subcommands: output paths, JSON printing, summary tables."""

from __future__ import annotations

import json
import math
import sys
from datetime import datetime, timezone
from pathlib import Path

from nao_lab.errors import ConfigError


def utc_stamp() -> str:
    """UTC time for file names, e.g. 20261212T054400Z."""
    return datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def default_output_path(directory: str | Path, name: str, suffix: str) -> Path:
    """``directory/<UTC time>_<name><suffix>``, or ``..._<name>-2<suffix>`` (-3, ...) when a
    run of the same second has taken it (two trials started at once, a sweep)."""
    stem = f"{utc_stamp()}_{name}"
    path = Path(directory) / f"{stem}{suffix}"
    count = 1
    while path.exists():
        count += 1
        path = Path(directory) / f"{stem}-{count}{suffix}"
    return path


def positive_duration(value: float | None, flag: str = "--duration") -> float | None:
    """``value`` if it is a positive finite number of seconds (or None)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{flag} must be a positive number of seconds, got {value}")
    return value


def print_json(payload: dict) -> None:
    """One JSON object on stdout."""
    json.dump(payload, sys.stdout, indent=2, default=float)
    sys.stdout.write("\n")


def print_table(rows: list[tuple[str, str]], title: str = "") -> None:
    """A two-column summary table on stdout."""
    width = max(len(name) for name, _ in rows)
    if title:
        print(title)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
