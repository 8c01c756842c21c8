"""A live trial killed with SIGKILL leaves a log that reads back to within 1 s of the kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nao_lab.log.reader import read_log
from nao_lab.trial.outcome import STOP_CONFIRMED_EVENT
from tests.conftest import stop_events


def _start_trial(tmp_path: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "nao_lab.cli", "run-trial", "--duration", "60", "--output", str(tmp_path), *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )


def _wait_for_log(tmp_path: Path, process: subprocess.Popen, timeout_s: float = 60.0) -> Path:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        logs = list(tmp_path.glob("*.mcap"))
        if logs and logs[0].stat().st_size > 200_000:
            return logs[0]
        assert process.poll() is None, process.stderr.read().decode()
        time.sleep(0.2)
    raise AssertionError("the trial did not start logging")


@pytest.mark.slow
def test_sigkill_mid_trial_keeps_all_but_the_last_second(tmp_path):
    process = _start_trial(tmp_path)
    try:
        path = _wait_for_log(tmp_path, process)
        time.sleep(3.0)
        killed_ns = time.time_ns()
        os.killpg(process.pid, signal.SIGKILL)  # the trial and every process it started
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    log = read_log(path)
    stamps = [m.stamp_ns for m in log.messages if m.topic == "/control/status"]
    assert len(stamps) > 100
    assert killed_ns - max(stamps) <= 1_000_000_000, f"lost {(killed_ns - max(stamps)) / 1e9:.2f} s"


@pytest.mark.slow
def test_sigterm_makes_a_safe_stop_and_a_complete_log(tmp_path):
    process = _start_trial(tmp_path)
    try:
        path = _wait_for_log(tmp_path, process)
        time.sleep(1.0)
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130  # interrupted: still a safe stop and a complete log
    assert b"interrupted" in stderr and b"Traceback" not in stderr
    log = read_log(path)
    assert not log.truncated
    assert stop_events(path) == [STOP_CONFIRMED_EVENT]
