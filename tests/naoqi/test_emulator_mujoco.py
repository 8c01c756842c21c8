"""A NAOqi rehearsal that meets physics: `nao-lab fake-naoqi --world mujoco` serves the MuJoCo
NAO over qi, and `run-trial --robot naoqi` starts it from StandInit and walks it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("qi")
pytest.importorskip("mujoco")

from nao_lab.log.reader import read_log, validate_log
from nao_lab.naoqi.emulator_process import FakeNaoqiProcess

#: slow (a trial through a browser, an emulator, a physics robot or a recording): .ci/run runs it after the default suite
pytestmark = pytest.mark.slow


def test_the_physics_robot_over_qi_moves_from_stand_init_into_the_trial(tmp_path):
    with FakeNaoqiProcess(extra_args=("--world", "mujoco")) as emulator:
        argv = ["run-trial", "--robot", "naoqi", "--naoqi-url", emulator.url, "--duration", "1.5", "--json", "--no-dashboard", "--output", str(tmp_path)]
        result = subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=120)
    assert result.returncode in (0, 1), result.stderr
    assert "Traceback" not in result.stderr and "[ok] fall manager: on" in result.stderr
    metrics = json.loads(result.stdout)
    assert metrics["ground_truth"] and metrics["abort_reason"] != "fell"
    log = read_log(metrics["log_path"], topics=["/trial/events", "/sim/ground_truth"])
    assert validate_log(metrics["log_path"]).ok
    events = [m.message["message"] for m in log.messages if m.topic == "/trial/events"]
    # the physics robot stands awake in StandInit, and the planned move brings it into the trial
    assert any(e.startswith("start: standing already: both soles down") for e in events) and any(e.startswith("trial started") for e in events)
    started = next(m.stamp_ns for m in log.messages if m.topic == "/trial/events" and m.message["message"].startswith("trial started"))
    torso_z = [m.message["torso"]["position"]["z"] for m in log.messages if m.topic == "/sim/ground_truth" and m.stamp_ns <= started]
    assert torso_z and min(torso_z) > 0.25, "the robot sagged or fell during the start"
    assert metrics["duration_s"] > 1.0 and np.isfinite(metrics["rms_x_error_m"])


def test_a_live_trial_sees_the_emulators_physics_through_the_rendered_camera(tmp_path):
    """--robot naoqi --camera mujoco against fake-naoqi --world mujoco: the world states the
    emulator serves carry its physics, and the trial's vision process renders them live, at a
    frame rate this machine can render (a CPU renders a 1080p frame in 0.1-0.4 s)."""
    config = tmp_path / "one_fps.yaml"
    # a frame a second: each holds the feet until the next, and a busy machine may drop some
    config.write_text("trial:\n  tag_hold_s: 1.5\n  tag_lost_timeout_s: 5.0\n  min_frame_share: 0.3\n")
    with FakeNaoqiProcess(extra_args=("--world", "mujoco", "--config", str(config))) as emulator:
        argv = ["run-trial", "--robot", "naoqi", "--naoqi-url", emulator.url, "--camera", "mujoco", "--fps", "1", "--duration", "4"]
        argv += ["--config", str(config), "--json", "--no-dashboard", "--output", str(tmp_path)]
        result = subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=300)
    assert result.returncode in (0, 1) and "Traceback" not in result.stderr, result.stderr
    metrics = json.loads(result.stdout)
    assert metrics["frames_processed"] >= 2 and metrics["abort_reason"] in (None, "vision_starved"), metrics
    # completed or starved, the physics NAO ends standing
    assert metrics["stop_confirmed"] and "both soles down" in metrics["stop_summary"], metrics["stop_summary"]
    log = read_log(metrics["log_path"], topics=["/vision/detections"])
    seen = {d["tag_id"] for m in log.messages for d in m.message["detections"]}
    assert {10, 11} & seen, "the rendered frames showed no foot tag"
    assert log.metadata["camera"]["source"] == "mujoco" and log.metadata["camera"]["body"].startswith("drawn")


def test_a_live_rendered_camera_faster_than_this_machine_renders_is_refused_with_what_it_can(tmp_path):
    argv = ["run-trial", "--robot", "mujoco", "--camera", "mujoco", "--fps", "1000", "--json", "--no-dashboard", "--output", str(tmp_path)]
    result = subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "Traceback" not in result.stderr, result.stderr
    assert "renders a 1080p frame in" in result.stderr and "--fast" in result.stderr and "--fps" in result.stderr
    assert not list(tmp_path.glob("*.mcap"))  # refused before anything moved
