"""run-trial --render: the MuJoCo trial drawn offscreen after it, or one line saying it cannot be."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

pytest.importorskip("mujoco")


#: slow (a trial through a browser, an emulator, a physics robot or a recording): .ci/run runs it after the default suite
pytestmark = pytest.mark.slow


def _trial(tmp_path, *extra: str, env: dict | None = None) -> subprocess.CompletedProcess:
    argv = ["run-trial", "--robot", "mujoco", "--fast", "--duration", "1", "--json", "--no-dashboard", "--output", str(tmp_path), *extra]
    return subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=120, env=env)


def test_a_rendered_trial_has_its_video_beside_its_log(tmp_path):
    result = _trial(tmp_path, "--render")
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)
    if metrics["video_path"] is None:
        pytest.skip(f"this machine cannot render: {result.stderr.strip().splitlines()[-1]}")
    assert metrics["video_path"] == metrics["log_path"].replace(".mcap", ".mp4")
    video = cv2.VideoCapture(metrics["video_path"])
    frames = []
    while True:
        ok, frame = video.read()
        if not ok:
            break
        frames.append(frame.astype(np.int16))
    assert video.get(cv2.CAP_PROP_FPS) == 25.0 and 24 <= len(frames) <= 27  # 1 s of trial time
    assert frames[0].shape == (480, 640, 3) and np.abs(frames[-1] - frames[0]).max() > 0  # the robot moved


def test_a_machine_that_cannot_render_says_so_and_the_trial_completes(tmp_path):
    """OSMesa is a valid backend that this kind of machine lacks (where it has it, it renders)."""
    result = _trial(tmp_path, "--render", env=dict(os.environ, MUJOCO_GL="osmesa"))
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
    metrics = json.loads(result.stdout)
    if metrics["video_path"] is None:
        assert "nao-lab run-trial: no video: this machine cannot render offscreen" in result.stderr
    assert metrics["abort_reason"] is None and os.path.exists(metrics["log_path"])


def test_render_needs_the_mujoco_robot(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "nao_lab.cli", "run-trial", "--render", "--output", str(tmp_path)], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "--robot mujoco" in result.stderr


def test_a_mujoco_gl_that_mujoco_does_not_know_is_refused_in_one_line(tmp_path):
    result = _trial(tmp_path, env=dict(os.environ, MUJOCO_GL="no-such-backend"))
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.count("\n") == 1 and "MUJOCO_GL" in result.stderr and "Traceback" not in result.stderr
