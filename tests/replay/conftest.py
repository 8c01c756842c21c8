"""Real trial logs for the replay tests: a closed-loop and an open-loop run of 3 s, each with
the metrics run-trial printed and the summary it wrote beside the log."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from nao_lab.cli import main


def _run_trial(directory: Path, *flags: str) -> dict:
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = main(["run-trial", "--fast", "--duration", "3", "--output", str(directory), "--json", "--no-dashboard", *flags])
    assert code == 0
    metrics = json.loads(stdout.getvalue())
    log = Path(metrics["log_path"])
    return {"log": log, "metrics": metrics, "summary": json.loads(log.with_suffix(".json").read_text())}


@pytest.fixture(scope="session")
def closed_loop(tmp_path_factory) -> dict:
    """A closed-loop trial: its log, its --json metrics and its summary file."""
    return _run_trial(tmp_path_factory.mktemp("closed"))


@pytest.fixture(scope="session")
def open_loop(tmp_path_factory) -> dict:
    """An open-loop trial, the baseline without global feedback."""
    return _run_trial(tmp_path_factory.mktemp("open"), "--open-loop")


@pytest.fixture
def cli():
    """Runs `nao-lab ARGV`: the exit code, stdout and stderr."""

    def run(*argv: str) -> tuple[int, str, str]:
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = main(list(argv))
        return code, stdout.getvalue(), stderr.getvalue()

    return run
