"""Live trials on a lab's own recordings: a video file and an image folder of its own set-up.

The lab here is not the embedded default: a 1280x720 camera on another pose with lens
distortion, its own floor markers (other ids, sizes and places), its own foot tags, its own
calibration made with `nao-lab calibrate`, and a config that names only what differs. The
recording shows a real walk: the ground truth of a simulated trial, rendered through that
camera. The trials run in real time, as a lab would replay a recording.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from nao_lab.cli import main
from nao_lab.config import load_config
from nao_lab.log import schemas
from nao_lab.log.reader import read_log, validate_log
from nao_lab.log.recorder import Recorder
from nao_lab.trial.factory import build_trial
from nao_lab.trial.outcome import STOP_CONFIRMED_EVENT
from nao_lab.vision.camera_model import PinholeCamera, look_at
from nao_lab.vision.feet import FeetConfig, FootTag
from nao_lab.vision.intrinsics import CameraIntrinsics, save_intrinsics
from nao_lab.vision.layout import FloorMarker, MarkerLayout
from nao_lab.vision.synthetic_camera import SyntheticCamera
from nao_lab.world import WorldState
from tests.conftest import naoqi_peer, start_naoqi_peer, stop_events

FPS = 30.0
RECORDING_S = 4.0


#: slow (a trial through a browser, an emulator, a physics robot or a recording): .ci/run runs it after the default suite
pytestmark = pytest.mark.slow


def _world_states(path: Path) -> list[WorldState]:
    states = []
    for message in read_log(path).messages:
        if message.topic == "/sim/ground_truth":
            m = message.message
            states.append(
                WorldState(
                    schemas.stamp_ns_from_timestamp(m["timestamp"]),
                    schemas.transform_from_pose(m["torso"]),
                    schemas.transform_from_pose(m["left_sole"]),
                    schemas.transform_from_pose(m["right_sole"]),
                    m["stance"],
                )
            )
    return states


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> dict[str, Path]:
    """A lab's recording of a walk (video and image folder), its files and a partial config."""
    folder = tmp_path_factory.mktemp("lab")
    # the walk: a simulated trial's ground truth, so that the plant and the recording agree
    parts = build_trial(load_config(), duration_s=RECORDING_S + 0.5, realtime=False)
    source = folder / "source.mcap"
    with parts.robot, parts.vision, Recorder(source, metadata=parts.metadata) as recorder:
        parts.runner.recorder = recorder
        parts.runner.run()
    states = _world_states(source)
    start_ns = states[0].stamp_ns
    # the lab's own set-up
    intrinsics = CameraIntrinsics.from_hfov((1280, 720), 80.0, [0.06, -0.03, 0.0, 0.0, 0.0])
    camera = PinholeCamera(intrinsics, look_at(np.array([0.15, 0.7, 1.45]), np.array([0.15, 0.0, 0.0])), name="lab camera")
    markers = [
        FloorMarker(20 + i, 0.12, (x, y), yaw)
        for i, (x, y, yaw) in enumerate([(-0.35, -0.35, 0.3), (0.15, -0.42, -0.2), (0.6, -0.33, 0.1), (-0.3, 0.38, 0.0), (0.2, 0.45, 0.5), (0.62, 0.36, -0.4)])
    ]
    layout = MarkerLayout("tag36h11", tuple(markers), source="lab layout")
    feet = FeetConfig(FootTag("left", 31, 0.055, (0.025, 0.005), 0.04, 0.1), FootTag("right", 32, 0.055, (0.025, -0.005), 0.04, -0.1))
    (folder / "layout.yaml").write_text(yaml.safe_dump(layout.to_dict()))
    (folder / "feet.yaml").write_text(
        yaml.safe_dump(
            {
                "feet": {
                    foot.side: {"id": foot.tag_id, "size_m": foot.size_m, "offset_m": list(foot.offset_m), "height_m": foot.height_m, "yaw_rad": foot.yaw_rad}
                    for foot in (feet.left, feet.right)
                }
            }
        )
    )
    save_intrinsics(intrinsics, folder / "intrinsics.yaml")
    renderer = SyntheticCamera(world=None, camera=camera, layout=layout, feet=feet, seed=11)
    images = folder / "frames"
    images.mkdir()
    video = cv2.VideoWriter(str(folder / "walk.avi"), cv2.VideoWriter_fourcc(*"MJPG"), FPS, intrinsics.image_size)
    stamps = np.array([s.stamp_ns for s in states])
    for n in range(int(RECORDING_S * FPS)):
        state = states[int(np.argmin(np.abs(stamps - (start_ns + n * 1e9 / FPS))))]
        image, _ = renderer.render(state, n)
        video.write(image)
        cv2.imwrite(str(images / f"frame_{n:04d}.png"), image)
    video.release()
    still = folder / "still.png"
    cv2.imwrite(str(still), renderer.render(states[0], 0)[0])
    code = main(
        [
            "calibrate",
            "--image",
            str(still),
            "--layout",
            str(folder / "layout.yaml"),
            "--intrinsics",
            str(folder / "intrinsics.yaml"),
            "--output",
            str(folder / "cal.yaml"),
        ]
    )
    assert code == 0
    # the lab's config names only what differs; its paths are relative to it
    (folder / "lab.yaml").write_text("name: lab\nvision:\n  feet: feet.yaml\n  calibration: cal.yaml\n  layout: layout.yaml\n")
    return {"folder": folder, "video": folder / "walk.avi", "images": images, "config": folder / "lab.yaml"}


def _live_trial(lab, camera: Path, duration_s: float, capsys) -> tuple[int, dict, str]:
    output = lab["folder"] / f"trials_{camera.name}_{duration_s}"
    # (no dashboard: its live view is encoded by the vision worker, which here also decodes the
    # recording's 1280x720 frames; what a page costs vision is the real-time benchmark's to measure)
    code = main(
        [
            "run-trial",
            "--no-dashboard",
            "--camera",
            str(camera),
            "--config",
            str(lab["config"]),
            "--duration",
            str(duration_s),
            "--json",
            "--output",
            str(output),
        ]
    )
    captured = capsys.readouterr()
    return code, json.loads(captured.out), captured.err


@pytest.mark.parametrize("source", ["video", "images"])
def test_a_live_trial_runs_on_a_recording_of_the_labs_own_set_up(lab, source, capsys):
    before_ns = time.time_ns()
    code, metrics, err = _live_trial(lab, lab[source], 3.0, capsys)
    after_ns = time.time_ns()
    assert code == 0, err
    assert metrics["abort_reason"] is None and not metrics["camera_ended"]
    # the checklist looked at the lab's first frame, with the lab's markers, tags and calibration
    assert "[ok] markers: 6 of 6 visible" in err and "[ok] foot tags: left 31, right 32 visible" in err
    assert any(line.strip().startswith("[ok] calibration:") and "cal.yaml" in line for line in err.splitlines())
    # the feedback is the recording's: the plant walked the same walk, so p_b stays close to it
    assert metrics["rms_estimate_error_m"] < 0.01
    # every frame whose instant came during the trial counts as captured (a busy machine
    # misses some, as a live camera's would be missed); the bench measures the share itself
    assert metrics["frames_captured"] >= 0.95 * 3.0 * FPS
    assert metrics["frames_processed"] >= 0.7 * metrics["frames_captured"]
    log = read_log(metrics["log_path"])
    assert validate_log(metrics["log_path"]).ok
    detections = [m for m in log.messages if m.topic == "/vision/detections"]
    stamps = np.array([schemas.stamp_ns_from_timestamp(m.message["timestamp"]) for m in detections])
    # real UTC stamps on the run's clock, at the recording's frame rate
    assert before_ns < stamps.min() and stamps.max() < after_ns
    assert np.median(np.diff(stamps)) == pytest.approx(1e9 / FPS, rel=0.02)
    tags = {d["tag_id"] for m in detections for d in m.message["detections"]}
    assert tags == {31, 32}
    corners = detections[-1].message["detections"][0]["corners_px"]
    assert len(corners) == 4 and all(0 <= c["x"] < 1280 and 0 <= c["y"] < 720 for c in corners)


def test_a_recording_that_ends_before_the_trial_stops_it_safely(lab, capsys):
    code, metrics, err = _live_trial(lab, lab["video"], 10.0, capsys)
    assert code == 0, err
    assert metrics["camera_ended"] and metrics["abort_reason"] is None
    assert metrics["duration_s"] == pytest.approx(RECORDING_S, abs=0.3)
    assert "stopped early" in metrics["metrics_window"]
    events = [m.message["message"] for m in read_log(metrics["log_path"]).messages if m.topic == "/trial/events"]
    assert any("camera ended" in e for e in events) and stop_events(metrics["log_path"]) == [STOP_CONFIRMED_EVENT]
    assert "recording ended" in err


def test_a_recording_plays_as_fast_as_the_loop_consumes_it_in_simulated_time(lab, capsys):
    output = lab["folder"] / "fast"
    code = main(["run-trial", "--fast", "--camera", str(lab["video"]), "--config", str(lab["config"]), "--duration", "3", "--json", "--output", str(output)])
    metrics = json.loads(capsys.readouterr().out)
    assert code == 0
    assert metrics["frames_processed"] == metrics["frames_captured"] == int(3.0 * FPS)  # one per 1/30 s, none dropped
    assert metrics["rms_estimate_error_m"] < 0.01


def test_on_a_robot_without_ground_truth_the_summary_marks_the_estimate(lab):
    """A NAOqi peer that is not our emulator publishes no world: every figure is of p_b."""
    pytest.importorskip("qi")
    import subprocess
    import sys

    with naoqi_peer("minimal_almotion_peer.py") as url:
        argv = ["run-trial", "--robot", "naoqi", "--naoqi-url", url, "--camera", str(lab["video"]), "--config", str(lab["config"]), "--duration", "2"]
        argv += ["--output", str(lab["folder"] / "peer")]
        table = subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=120)
    assert table.returncode == 0, table.stderr
    marked = [line for line in table.stdout.splitlines() if "(estimate)" in line]
    assert {line.split("(estimate)")[0].strip() for line in marked} >= {"rms x error", "max |x error|", "final x error", "rms y error"}
    assert "n/a (no ground truth)" in table.stdout


def _documented_peer(*args: str):
    """Start tests/naoqi/documented_peer.py; (process, url)."""
    return start_naoqi_peer("documented_peer.py", *args)


def test_a_peer_written_from_naoqis_documentation_that_tips_over_aborts_with_fell_and_a_complete_log(lab):
    """Not our emulator: StandInit, the fall manager on, the inertial unit in ALMemory, no FSR, no
    world. The trial starts from StandInit, streams, and aborts when the peer tips over."""
    qi = pytest.importorskip("qi")
    import subprocess
    import sys

    from nao_lab.model.joints import JOINT_NAMES
    from nao_lab.model.params import robot_params

    peer, url = _documented_peer("--tip-after", "250")
    output = lab["folder"] / "documented_peer"
    try:
        argv = [
            "run-trial",
            "--robot",
            "naoqi",
            "--naoqi-url",
            url,
            "--camera",
            str(lab["video"]),
            "--config",
            str(lab["config"]),
            "--duration",
            "3.5",
            "--json",
            "--output",
            str(output),
        ]
        result = subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=120)
        session = qi.Session()
        session.connect(url)
        peer_log = session.service("PeerLog")
        commands, stiffness_calls, tipped_ns = peer_log.commands(), peer_log.stiffnessCalls(), peer_log.tipNotedNs()
        session.close()
    finally:
        peer.terminate()
        peer.wait(10)
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    # the checklist is what the peer's documented services said
    assert "[ok] fall manager: on" in result.stderr and "[ok] joint temperatures: all regular" in result.stderr
    metrics = json.loads(result.stdout)
    assert metrics["abort_reason"] == "fell" and "inertial unit" in metrics["abort_message"]
    log = read_log(metrics["log_path"])
    assert not log.truncated and validate_log(metrics["log_path"]).ok
    events = [m for m in log.messages if m.topic == "/trial/events"]
    abort = next(m for m in events if m.message["message"].startswith("abort (fell)"))
    # within 0.2 s of the tilt crossing 30 deg; the reading is stamped when it was asked for, and
    # a peer on the same machine that answers late (behind the trial's real-time threads, on a
    # busy machine) sampled the tilt up to a reply's time after that stamp
    assert -50_000_000 < abort.stamp_ns - tipped_ns <= 200_000_000
    assert any(m.message["name"] == "nao_lab.trial.start" and "lift_step" in m.message["message"] for m in events)
    assert [m for m in log.messages if m.topic == schemas.BODY_SENSORS_TOPIC]
    # what the peer received: 50 Hz, NAOqi joint names within the limits, no NaN, one hip motor
    params = robot_params("V6")
    stamps_s = np.array([c[0] for c in commands]) * 1e-9
    assert len(commands) >= 250 and abs(np.median(np.diff(stamps_s)) - 0.02) < 0.003
    for _stamp, names, values, fraction in commands:
        assert set(names) <= set(JOINT_NAMES) and 0.0 < fraction <= 1.0
        targets = dict(zip(names, values))
        assert all(np.isfinite(v) and params.joint(n).lower_rad <= v <= params.joint(n).upper_rad for n, v in targets.items())
        assert targets["LHipYawPitch"] == targets["RHipYawPitch"]
    # stiffness only ever rises: the legs are never dropped, not even by the abort
    assert stiffness_calls and all(value >= 1.0 for _stamp, _method, _names, value in stiffness_calls)


def test_the_death_of_a_peer_written_from_naoqis_documentation_aborts_with_a_complete_log(lab):
    pytest.importorskip("qi")
    import subprocess
    import sys

    peer, url = _documented_peer()
    output = lab["folder"] / "documented_peer_dies"
    argv = [
        "run-trial",
        "--robot",
        "naoqi",
        "--naoqi-url",
        url,
        "--camera",
        str(lab["video"]),
        "--config",
        str(lab["config"]),
        "--duration",
        "3.5",
        "--json",
        "--output",
        str(output),
    ]
    trial = subprocess.Popen([sys.executable, "-m", "nao_lab.cli", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(output.glob("*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(3.0)  # into the trial, past the start
        peer.kill()
        killed_ns = time.time_ns()
        stdout, stderr = trial.communicate(timeout=60)
    finally:
        peer.kill()
        peer.wait(10)
        if trial.poll() is None:
            trial.kill()
    assert trial.returncode == 1 and "Traceback" not in stderr
    metrics = json.loads(stdout)
    assert metrics["abort_reason"] == "robot_link_lost"
    log = read_log(metrics["log_path"])
    assert not log.truncated and validate_log(metrics["log_path"]).ok
    abort = next(m for m in log.messages if m.topic == "/trial/events" and m.message["message"].startswith("abort (robot_link_lost)"))
    assert abort.stamp_ns - killed_ns <= 500_000_000
