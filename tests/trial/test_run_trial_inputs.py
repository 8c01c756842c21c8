"""`nao-lab run-trial` on bad inputs and failing parts: refused up front, or ended with the cause.

Bad inputs run in a subprocess, so that anything a native library prints to the real stderr
(OpenCV's own log lines) is seen too.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from nao_lab.config import load_config
from nao_lab.trial.factory import build_trial


def _run_cli(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nao_lab.cli", "run-trial", *argv], cwd=cwd, capture_output=True, text=True, timeout=120)


def _bad_cameras(tmp_path: Path) -> dict[str, tuple[str, str]]:
    (tmp_path / "notes.txt").write_text("not a video\n")
    (tmp_path / "empty").mkdir()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "0001.png").write_bytes(b"not a png")
    small = tmp_path / "small.avi"
    writer = cv2.VideoWriter(str(small), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    for _ in range(3):
        writer.write(np.full((480, 640, 3), 90, np.uint8))
    writer.release()
    return {
        "text file": ("notes.txt", "cannot open notes.txt as a video"),
        "missing device": ("7", "cannot open camera '7'"),
        "missing device path": ("/dev/video57", "/dev/video57 not found"),
        "empty folder": ("empty", "no images"),
        "broken images": ("broken", "cannot read image"),
        "missing file": ("missing.mp4", "'missing.mp4' not found"),
        "other image size": ("small.avi", "640x480"),
    }


@pytest.mark.parametrize("case", ["text file", "missing device", "missing device path", "empty folder", "broken images", "missing file", "other image size"])
def test_a_bad_camera_is_refused_before_anything_moves(tmp_path, case):
    camera, expected = _bad_cameras(tmp_path)[case]
    result = _run_cli("--camera", camera, "--duration", "1", "--output", "out", cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr  # one line: no OpenCV warnings, no traceback
    assert f"--camera {camera}:" in lines[0]
    assert expected in lines[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())  # no trial started


def test_a_live_camera_in_simulated_time_is_refused(tmp_path):
    result = _run_cli("--camera", "0", "--fast", "--duration", "1", cwd=tmp_path)
    assert result.returncode == 2
    assert "--camera" in result.stderr and "simulated time" in result.stderr and "Traceback" not in result.stderr


def test_the_vision_process_dying_mid_trial_ends_it_with_the_cause(tmp_path):
    def kill_vision(status):
        if status.t_s >= 1.0 and not killed:
            killed.append(True)
            os.kill(parts.vision.pid, signal.SIGKILL)

    killed: list[bool] = []
    parts = build_trial(load_config(), duration_s=4.0, realtime=True, on_tick=kill_vision)
    with parts.robot, parts.vision:
        result = parts.runner.run()
    assert result.abort is not None and result.abort.reason == "camera_failed"
    assert "vision process died" in result.abort.message and "SIGKILL" in result.abort.message
    assert result.metrics["duration_s"] < 2.0  # seen at once, not after a timeout


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
def test_interrupt_exits_130_with_a_complete_log(tmp_path):
    process = subprocess.Popen(
        [sys.executable, "-m", "nao_lab.cli", "run-trial", "--duration", "20", "--output", "out"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        import time

        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not list((tmp_path / "out").glob("*.mcap")):
            time.sleep(0.2)
        time.sleep(1.5)
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, stderr
    assert "interrupted" in stderr and "log is complete" in stderr
    from nao_lab.log.reader import validate_log

    assert validate_log(next((tmp_path / "out").glob("*.mcap"))).ok


def test_two_runs_in_the_same_second_get_two_logs(tmp_path, monkeypatch):
    """Two trials (or a sweep's) started within one second do not collide on one file name."""
    from nao_lab.commands import common

    monkeypatch.setattr(common, "utc_stamp", lambda: "20261216T120000Z")
    first = common.default_output_path(tmp_path, "default", ".mcap")
    first.write_bytes(b"")
    second = common.default_output_path(tmp_path, "default", ".mcap")
    second.write_bytes(b"")
    assert (first.name, second.name) == ("20261216T120000Z_default.mcap", "20261216T120000Z_default-2.mcap")
    assert common.default_output_path(tmp_path, "default", ".mcap").name == "20261216T120000Z_default-3.mcap"
