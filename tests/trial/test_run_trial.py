"""`nao-lab run-trial`: the closed loop from the synthetic camera to the kinematic mock, and its log.

Trials here run in simulated time (--fast): the same code as a live trial, paced by a
simulated clock, so the suite stays quick and the numbers repeatable.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.config import load_config
from nao_lab.errors import CameraError, RobotConnectionError
from nao_lab.log.reader import read_log, validate_log
from nao_lab.log.recorder import Recorder
from nao_lab.trial.factory import build_trial
from nao_lab.trial.outcome import STOP_CONFIRMED_EVENT
from nao_lab.vision.camera import Camera, Frame
from tests.conftest import assert_stands, stop_events


def _run(parts, tmp_path, name="trial.mcap"):
    path = tmp_path / name
    with parts.robot, parts.vision:
        with Recorder(path, metadata=parts.metadata, attachments=parts.attachments) as recorder:
            parts.runner.recorder = recorder
            result = parts.runner.run()
    return result, path


@pytest.fixture(scope="module")
def default_trial(tmp_path_factory):
    parts = build_trial(load_config(), duration_s=8.0, realtime=False)
    return _run(parts, tmp_path_factory.mktemp("trial"))


def test_closed_loop_on_vision_tracks_x_d(default_trial):
    result, _ = default_trial
    m = result.metrics
    assert m["abort_reason"] is None and not m["aborted"]
    assert m["rms_x_error_m"] <= 0.003
    # the plant's links are off by up to 2 % from the model the estimator composes with (as a
    # real NAO's are): about 2 mm along x and 3 mm across stay in p_b, the rest is vision's
    assert m["rms_estimate_error_m"] <= 0.005
    assert m["overruns"] == 0
    assert m["lost_ticks"] == 0 and m["frames_processed"] == m["frames_captured"]


def test_log_has_every_topic_with_a_schema_and_valid_messages(default_trial):
    _, path = default_trial
    report = validate_log(path)
    assert report.ok, report.summary()
    log = read_log(path)
    assert not log.truncated
    topics = {m.topic for m in log.messages}
    for topic in (
        "/camera/image",
        "/tf",
        "/footprints",
        "/trial/events",
        "/vision/detections",
        "/estimate/base",
        "/control/desired",
        "/control/actual",
        "/control/error",
        "/control/phase",
        "/robot/joint_targets",
        "/robot/joint_states",
        "/control/status",
        "/sim/ground_truth",
    ):
        assert topic in topics, topic
        assert log.channels[topic].schema_name
    assert log.channels["/camera/image"].schema_name == "foxglove.CompressedImage"
    assert log.channels["/tf"].schema_name == "foxglove.FrameTransforms"


def test_log_metadata_and_attachments(default_trial):
    _, path = default_trial
    log = read_log(path)
    assert {"config", "gait", "gains", "calibration", "software"} <= set(log.metadata)
    assert len(log.metadata["gait"]["sha256"]) == 64
    assert {a.name for a in log.attachments} >= {"config.yaml", "gait.yaml", "calibration.yaml"}
    assert b"camera_matrix" in next(a.data for a in log.attachments if a.name == "calibration.yaml")
    resolved = json.loads(log.metadata["config"]["resolved_json"])
    assert resolved["controller"]["rate_hz"] == 50.0


def test_stamps_are_real_utc_and_joint_names_are_naoqi(default_trial):
    _, path = default_trial
    log = read_log(path)
    stamps = np.array([m.stamp_ns for m in log.messages])
    assert stamps.min() > 1_600_000_000 * 10**9  # after 2020: never epoch 0
    targets = [m.message for m in log.messages if m.topic == "/robot/joint_targets"]
    assert len(targets) >= 8 * 50
    names = targets[0]["names"]
    index = {n: i for i, n in enumerate(names)}
    for message in targets:
        values = np.array(message["positions_rad"])
        assert np.all(np.isfinite(values))
        assert values[index["LHipYawPitch"]] == values[index["RHipYawPitch"]]


@pytest.mark.slow  # a trial of several seconds
def test_open_loop_drifts(tmp_path):
    parts = build_trial(load_config(), duration_s=8.0, realtime=False, open_loop=True)
    result, _ = _run(parts, tmp_path)
    assert result.abort is None
    assert abs(result.metrics["final_x_error_m"]) >= 0.030


# ---------------------------------------------------------------------- faults
class _BlindfoldCamera(Camera):
    """Wraps the synthetic camera and covers its view between two frame indices (someone
    walks past)."""

    def __init__(self, camera: Camera, start_frame: int, stop_frame: int):
        self.camera = camera
        self.start_frame, self.stop_frame = start_frame, stop_frame

    @property
    def image_size(self):
        return self.camera.image_size

    def render(self, state, index):
        image, truth = self.camera.render(state, index)
        if self.start_frame <= index < self.stop_frame:
            return np.full_like(image, 128), truth
        return image, truth

    def read(self) -> Frame:
        raise NotImplementedError

    def _close(self) -> None:
        self.camera.close()


def _with_camera(parts, wrap):
    parts.vision.camera = wrap(parts.vision.camera)
    return parts


def test_tag_occluded_half_a_second_falls_back_then_recovers(tmp_path):
    parts = build_trial(load_config(), duration_s=6.0, realtime=False)
    _with_camera(parts, lambda camera: _BlindfoldCamera(camera, 60, 75))  # 0.5 s at 30 fps
    result, path = _run(parts, tmp_path)
    assert result.abort is None
    modes = [m.message["mode"] for m in read_log(path).messages if m.topic == "/estimate/base"]
    assert "lost" in modes and modes[-1] != "lost"
    sources = [m.message["source"] for m in read_log(path).messages if m.topic == "/control/phase"]
    assert "time" in sources[100:] and sources[-1] == "state"
    assert result.metrics["rms_estimate_error_m"] <= 0.005


def test_tag_occluded_five_seconds_aborts_with_a_safe_stop(tmp_path):
    parts = build_trial(load_config(), duration_s=9.0, realtime=False)
    _with_camera(parts, lambda camera: _BlindfoldCamera(camera, 60, 210))
    result, path = _run(parts, tmp_path)
    assert result.abort is not None and result.abort.reason == "tags_lost"
    assert "not been seen" in result.abort.message
    assert validate_log(path).ok
    events = [m.message["message"] for m in read_log(path).messages if m.topic == "/trial/events"]
    assert any("abort (tags_lost)" in e for e in events)
    assert stop_events(path) == [STOP_CONFIRMED_EVENT] and result.stop.standing
    assert_stands(parts.robot.world_state())


@pytest.mark.slow  # a trial of several seconds
def test_camera_that_stops_delivering_aborts(tmp_path):
    parts = build_trial(load_config(), duration_s=8.0, realtime=False)
    parts.runner.vision = _StalledVision(parts.vision, after_frames=60)
    result, path = _run(parts, tmp_path)
    assert result.abort is not None and result.abort.reason == "camera_failed"
    assert "no camera frame" in result.abort.message
    assert result.metrics["duration_s"] == pytest.approx(2.0 + 2.0, abs=0.3)  # 60 frames at 30 fps, then the 2 s timeout
    assert validate_log(path).ok


class _StalledVision:
    """A vision pipeline whose camera stops delivering after some frames (a hung driver)."""

    def __init__(self, vision, after_frames: int):
        self.vision, self.after_frames = vision, after_frames

    def __getattr__(self, name):
        return getattr(self.vision, name)

    def poll(self):
        batch = self.vision.poll()
        if self.vision.frames_processed > self.after_frames:
            batch.results = [r for r in batch.results if r.frame_index < self.after_frames]
            batch.images = []
        return batch


class _FailingCamera(_BlindfoldCamera):
    def render(self, state, index):
        if index >= 40:
            raise CameraError("USB camera unplugged")
        return self.camera.render(state, index)


def test_camera_that_raises_aborts_with_its_message(tmp_path):
    parts = build_trial(load_config(), duration_s=5.0, realtime=False)
    _with_camera(parts, lambda camera: _FailingCamera(camera, 0, 0))
    result, path = _run(parts, tmp_path)
    assert result.abort.reason == "camera_failed" and "unplugged" in result.abort.message
    assert validate_log(path).ok


def test_robot_backend_that_raises_aborts_and_the_log_stays_valid(tmp_path):
    parts = build_trial(load_config(), duration_s=5.0, realtime=False)
    robot = parts.robot
    original = robot.command
    calls = {"n": 0}

    def flaky_send(names=(), positions=(), **stiffness):
        calls["n"] += 1
        if calls["n"] > 100:
            raise RobotConnectionError("connection reset by peer", url="tcp://nao.local:9559")
        original(names, positions, **stiffness)

    robot.command = flaky_send
    result, path = _run(parts, tmp_path)
    assert result.abort.reason == "robot_link_lost" and "nao.local" in result.abort.message
    assert validate_log(path).ok


def test_ctrl_c_ends_with_a_safe_stop_and_a_valid_log(tmp_path):
    def interrupt(status):
        if status.t_s >= 1.0:
            raise KeyboardInterrupt

    parts = build_trial(load_config(), duration_s=5.0, realtime=False, on_tick=interrupt)
    result, path = _run(parts, tmp_path)
    assert result.abort.reason == "interrupted"
    assert stop_events(path) == [STOP_CONFIRMED_EVENT] and result.stop.standing
    assert_stands(parts.robot.world_state())


def test_e_stop_event_stops_the_trial(tmp_path):
    import threading

    stop = threading.Event()

    def press(status):
        if status.t_s >= 0.5:
            stop.set()

    parts = build_trial(load_config(), duration_s=5.0, realtime=False, stop_event=stop, on_tick=press)
    result, _ = _run(parts, tmp_path)
    assert result.abort.reason == "e-stop"


def _run_from_the_start(parts, tmp_path):
    """As run-trial runs it: the start (checks, the move into the start posture), then the walk."""
    path = tmp_path / "trial.mcap"
    with parts.robot, parts.vision:
        with Recorder(path, metadata=parts.metadata, attachments=parts.attachments) as recorder:
            parts.runner.recorder = recorder
            parts.runner.start_up()
            result = parts.runner.run()
    return result, path


@pytest.mark.slow  # a trial of several seconds
def test_a_trial_that_ends_while_a_landed_foot_settles_stops_on_both_feet(tmp_path, capsys):
    # run-trial --fast --duration 4 ends the default walk just after a touchdown, its sole
    # still rolling flat: a stand planned on that tilt lifted the other foot 1.6 mm as the sole
    # settled, and the robot's own foot pressure said so (the log holds no truth past the walk;
    # the truth is asserted by the in-process trials below)
    assert main(["run-trial", "--fast", "--duration", "4", "--json", "--output", str(tmp_path)]) == 0
    path = json.loads(capsys.readouterr().out)["log_path"]
    assert stop_events(path) == [STOP_CONFIRMED_EVENT]


# (the second end, at another phase of the step, is a trial more: .ci/run runs it after the default suite)
@pytest.mark.parametrize("duration_s", [4.0, pytest.param(4.3, marks=pytest.mark.slow)])
def test_a_trial_that_ends_mid_step_stands_on_both_feet_by_the_truth(tmp_path, duration_s):
    parts = build_trial(load_config(), duration_s=duration_s, realtime=False)
    result, path = _run_from_the_start(parts, tmp_path)
    assert result.abort is None and result.stop.standing, result.stop.summary
    assert stop_events(path) == [STOP_CONFIRMED_EVENT]
    assert_stands(parts.robot.world_state())  # the truth, not only the robot's sensors


@pytest.mark.slow  # twelve trials: .ci/run runs it after the default suite
@pytest.mark.parametrize("duration_s", [3.4 + 0.1 * k for k in range(12)])
def test_a_trial_that_ends_anywhere_in_a_step_stops_on_both_feet(tmp_path, duration_s):
    parts = build_trial(load_config(), duration_s=duration_s, realtime=False)
    result, _ = _run_from_the_start(parts, tmp_path)
    assert result.stop.standing, f"ended at {duration_s:.1f} s: {result.stop.summary}"
    assert_stands(parts.robot.world_state())


def test_cli_json_keys_and_log_path(tmp_path, capsys):
    code = main(["run-trial", "--fast", "--duration", "2", "--json", "--output", str(tmp_path)])
    payload = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in (
        "duration_s",
        "steps",
        "rms_x_error_m",
        "max_abs_x_error_m",
        "final_x_error_m",
        "rms_y_error_m",
        "max_abs_foot_y_error_m",
        "fell",
        "aborted",
        "log_path",
        "rms_estimate_error_m",
        "overruns",
        "abort_reason",
    ):
        assert key in payload
    assert payload["abort_reason"] is None
    assert payload["log_path"].startswith(str(tmp_path)) and payload["log_path"].endswith("_default.mcap")


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["run-trial", "--camera", "/nonexistent/video.mp4", "--duration", "1"], "not found"),
        (["run-trial", "--calibration", "/nonexistent/cal.yaml", "--duration", "1"], "cal.yaml"),
        (["run-trial", "--duration", "-1"], "--duration"),
    ],
)
def test_cli_bad_inputs_exit_2(tmp_path, capsys, argv, expected):
    code = main(argv + ["--output", str(tmp_path), "--fast"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert expected in err and "Traceback" not in err


def test_a_link_lost_before_the_first_tick_is_an_abort_too(tmp_path):
    parts = build_trial(load_config(), duration_s=3.0, realtime=False)

    def dead_world():
        raise RobotConnectionError("peer vanished", url="tcp://nao.local:9559")

    parts.robot.world_state = dead_world  # the first frame already needs the world
    result, path = _run(parts, tmp_path)
    assert result.abort.reason == "robot_link_lost" and "peer vanished" in result.abort.message
    assert validate_log(path).ok
    events = [m.message["message"] for m in read_log(path).messages if m.topic == "/trial/events"]
    assert any("abort (robot_link_lost)" in e for e in events)


def test_a_run_without_flags_takes_its_duration_from_the_config_and_writes_a_summary(tmp_path, capsys):
    config = tmp_path / "short.yaml"
    config.write_text("name: short\ntrial:\n  duration_s: 2\n")
    code = main(["run-trial", "--fast", "--config", str(config), "--output", str(tmp_path), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    metrics = json.loads(captured.out)
    assert metrics["duration_s"] == pytest.approx(2.0, abs=0.05)
    assert "dashboard on http://127.0.0.1:" in captured.err
    (summary,) = tmp_path.glob("*.json")
    assert json.loads(summary.read_text())["rms_x_error_m"] == metrics["rms_x_error_m"]


def test_a_start_interrupted_in_the_checklist_names_the_log_it_wrote(tmp_path, capsys, monkeypatch):
    from nao_lab.trial.runner import TrialRunner

    survey = TrialRunner._survey

    def interrupted_in_the_checklist(self):
        found = survey(self)
        self.signals.requested.set()  # Ctrl-C while the checklist looked at the tags
        return found

    monkeypatch.setattr(TrialRunner, "_survey", interrupted_in_the_checklist)
    assert main(["run-trial", "--fast", "--duration", "2", "--no-dashboard", "--output", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    logs = list(tmp_path.glob("*.mcap"))
    assert len(logs) == 1 and "interrupted before the trial started" in err and f"the start is logged in {logs[0]}" in err
    assert validate_log(logs[0]).ok and "Traceback" not in err
