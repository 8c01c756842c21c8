"""One real trial log for the log tests (read only: a test that cuts or damages it writes a copy)."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from nao_lab.cli import main


@pytest.fixture(scope="session")
def trial_log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The log of a 2 s simulated trial (images, every topic, metadata and attachments)."""
    directory = tmp_path_factory.mktemp("log-tests-trial")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = main(["run-trial", "--fast", "--duration", "2", "--output", str(directory), "--json", "--no-dashboard"])
    assert code == 0
    return Path(json.loads(stdout.getvalue())["log_path"])
