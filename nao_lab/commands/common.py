"""Helpers shared by the subcommands: output paths, JSON printing, summary tables."""

from __future__ import annotations

import errno
import json
import math
import os
import sys
import tempfile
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


def writable_dir(path: str | Path, flag: str) -> Path:
    """``path`` as a directory the command can write into: created (parents included) and
    proven writable by a probe file, created and removed. Called before any work, so that a
    bad output is refused in one line before a robot moves, a sweep runs or a figure is drawn.

    Raises:
        ConfigError: ``path`` or a parent is a file, or the directory cannot be created or
            written in (permission, a read-only file system); the message names ``flag``,
            ``path`` and why.
    """
    directory = Path(path).expanduser()
    reason = _unwritable(directory, directory)
    if reason is not None:
        raise ConfigError(f"cannot write {flag} {path}: {reason}")
    return directory


def writable_file(path: str | Path, flag: str) -> Path:
    """``path`` as a file the command can write: its directory made and proven writable by
    :func:`writable_dir`'s probe, and the path not a directory nor a read-only file.

    Raises:
        ConfigError: As :func:`writable_dir`, or ``path`` is a directory or a file that cannot
            be written.
    """
    file = Path(path).expanduser()
    if file.is_dir():
        reason = "it is a directory; name a file"
    else:
        reason = _unwritable(file.parent, file)
        if reason is None and file.exists() and not os.access(file, os.W_OK):
            reason = "it exists and is read-only (permission denied)"
    if reason is not None:
        raise ConfigError(f"cannot write {flag} {path}: {reason}")
    return file


def _unwritable(directory: Path, named: Path) -> str | None:
    """Why no file can be created in ``directory`` (made first), or None when one can; the
    culprit is called "it" when it is ``named``, the path the user gave."""

    def call(culprit: Path) -> str:
        return "it" if culprit == named else str(culprit)

    try:
        directory.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # something that is not a directory has its name
        return f"{call(directory)} {'is a file' if directory.is_file() else 'exists'}, not a directory"
    except NotADirectoryError:
        parent = next((p for p in directory.parents if p.exists() and not p.is_dir()), directory.parent)
        return f"{call(parent)} is a file, not a directory"
    except OSError as error:
        return f"cannot create {call(directory)} ({_why(error)})"
    try:
        descriptor, probe = tempfile.mkstemp(prefix=".nao-lab-probe-", dir=directory)
        os.close(descriptor)
        os.unlink(probe)
    except OSError as error:
        return f"cannot create files in {call(directory)} ({_why(error)})"
    return None


def _why(error: OSError) -> str:
    """The cause of an OS error in the words a user looks for."""
    words = {errno.EACCES: "permission denied", errno.EPERM: "permission denied", errno.EROFS: "read-only file system", errno.ENOSPC: "no space left"}
    return words.get(error.errno, (error.strerror or str(error)).lower())


def positive_duration(value: float | None, flag: str = "--duration") -> float | None:
    """``value`` if it is a positive finite number of seconds (or None)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{flag} must be a positive number of seconds, got {value}")
    return value


def print_json(payload: dict) -> None:
    """One JSON object on stdout."""
    json.dump(payload, sys.stdout, indent=2, default=float)
    sys.stdout.write("\n")


def print_table(rows: list[tuple[str, ...]], title: str = "") -> None:
    """A summary table on stdout: each row a name and its value, or its values side by side
    (one column per run compared); every cell but a row's last padded to its column's widest."""
    widths = [max(len(row[i]) for row in rows if len(row) > i + 1) for i in range(max(len(row) for row in rows) - 1)]
    if title:
        print(title)
    for row in rows:
        print("  " + "".join(f"{cell:<{width}}  " for cell, width in zip(row[:-1], widths)) + row[-1])
