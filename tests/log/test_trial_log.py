"""The read model of a trial's log: a trial written by the Recorder with known values and read
back, the same log cut short at any byte, a real run-trial log, and its events' fields."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from nao_lab.errors import LogReadError
from nao_lab.log import schemas
from nao_lab.log.recorder import Recorder
from nao_lab.log.trial_log import DEFAULT_NOMINAL_FOOT_Y_M, JOINT_STATES_TOPIC, Event, Foothold, parse_event, read_trial_log
from nao_lab.model.output_names import OUTPUT_NAMES
from nao_lab.world import WorldState

RATE_HZ = 50.0
PERIOD_NS = 20_000_000
TICKS = 40
FIRST_TICK = 3  # the grid's ticks before the first logged one (a late start)
#: Ticks at which the true stance and the controller's step change (left first).
SWITCHES = (10, 20, 30)
JPEG = b"\xff\xd8\xff\xe0" + bytes(range(256)) * 8 + b"\xff\xd9"


def _transform(x_m: float, y_m: float, yaw_rad: float = 0.0) -> np.ndarray:
    transform = np.eye(4)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    transform[:2, :2] = [[c, -s], [s, c]]
    transform[:3, 3] = (x_m, y_m, 0.0)
    return transform


def _stance(k: int) -> str:
    return ("left", "right")[sum(k >= switch for switch in SWITCHES) % 2]


def _sole(side: str, k: int) -> tuple[float, float, float]:
    """A sole's known planar pose at tick k: it moves along X_W with the ticks."""
    return 0.001 * k + (0.0 if side == "left" else 0.0005), 0.05 if side == "left" else -0.05, 0.01 * k


def _write_trial(path: Path, start_ns: int, truth: bool = True) -> None:
    """A trial's messages as the runner writes them, tick by tick, with values of the tick."""
    run = {"duration_s": 1.0, "rate_hz": RATE_HZ, "robot": "kinematic", "open_loop": False}
    metadata = {"config": {"name": "known", "resolved_json": json.dumps({"_run": run, "vision": {"method": "plane"}})}}
    attachments = [("calibration.yaml", "application/yaml", b"image_size: [1920, 1080]\n")]
    with Recorder(path, metadata=metadata, attachments=attachments, flush_message_count=25) as recorder:
        recorder.wait_when_full = True
        if truth:  # the start phase's truth is no tick's
            recorder.record(
                "/sim/ground_truth",
                start_ns - 5,
                schemas.ground_truth(WorldState(start_ns - 5, _transform(0, 0), _transform(0, 0.05), _transform(0, -0.05), "left")),
            )
        for k in range(TICKS):
            tick = FIRST_TICK + k
            deadline_ns = start_ns + tick * PERIOD_NS
            reading_ns = deadline_ns - 1_000_000
            stance, step = _stance(k), sum(k >= switch for switch in SWITCHES)
            recorder.record(
                "/estimate/base",
                reading_ns,
                schemas.base_estimate(reading_ns, np.array([0.01 * k, -0.002 * k, 0.3]), 0.0, stance, "lost" if k == 7 else "vision", 5.0),
            )
            desired = np.zeros(len(OUTPUT_NAMES))
            desired[:2] = (0.011 * k, 0.001 * k)
            recorder.record("/control/desired", reading_ns, schemas.control_outputs(reading_ns, OUTPUT_NAMES, desired))
            recorder.record("/control/phase", reading_ns, schemas.phase(reading_ns, 0.005 * k, 0.1, stance, step))
            recorder.record(JOINT_STATES_TOPIC, reading_ns, schemas.example_messages(reading_ns)[JOINT_STATES_TOPIC])
            if truth:
                sole = {side: _transform(*_sole(side, k)) for side in ("left", "right")}
                recorder.record(
                    "/sim/ground_truth",
                    reading_ns,
                    schemas.ground_truth(WorldState(reading_ns, _transform(0.02 * k, 0.003, 0), sole["left"], sole["right"], stance)),
                )
            recorder.record(schemas.FOOTPRINTS_TOPIC, reading_ns, schemas.poses_in_frame("world", reading_ns, [_transform(*_sole(stance, k))]))
            feet = [schemas.foot_on_floor("left", 1, 0.001 * k, 0.05, 0.0)]
            recorder.record("/vision/detections", reading_ns - 500, schemas.tag_detections(reading_ns - 500, [], feet, "tracked", 1.0, tick_index=tick))
            recorder.record_image_jpeg(reading_ns - 500, JPEG + bytes([k]))
            recorder.record(
                "/control/status", deadline_ns, schemas.control_status(deadline_ns, tick, 3, 1e-9, True, 0.1 * k, 2.0, k // 10, frame_to_command_ms=[10.0 + k])
            )
            if k in SWITCHES:
                name, text = schemas.step_event_name(step, stance), schemas.step_event_text(step, stance)
                recorder.record(schemas.EVENTS_TOPIC, reading_ns, schemas.log_event(reading_ns, "INFO", text, name=name))
        end_ns = start_ns + (FIRST_TICK + TICKS) * PERIOD_NS
        abort = schemas.abort_event_text("tags_lost", "the tag was not seen")
        recorder.record(schemas.EVENTS_TOPIC, end_ns, schemas.log_event(end_ns, "ERROR", abort, name=schemas.ABORT_EVENT_PREFIX + "tags_lost"))
        recorder.record(schemas.EVENTS_TOPIC, end_ns + 1, schemas.log_event(end_ns + 1, "INFO", "stood", name=schemas.STOP_EVENT_PREFIX + "confirmed"))


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    path = tmp_path_factory.mktemp("trial-log") / "known.mcap"
    start_ns = time.time_ns() // PERIOD_NS * PERIOD_NS
    _write_trial(path, start_ns)
    return path, start_ns


def test_a_trial_written_by_the_recorder_reads_back_with_its_values(written) -> None:
    path, start_ns = written
    log = read_trial_log(path)
    log.require_trial()
    k = np.arange(TICKS)
    assert not log.truncated and log.format_version == schemas.LOG_FORMAT_VERSION
    assert log.run["rate_hz"] == RATE_HZ and log.config_name == "known" and log.resolved_config["vision"] == {"method": "plane"}
    ticks = log.ticks
    assert len(ticks) == TICKS and list(ticks.tick_index) == list(FIRST_TICK + k)
    assert log.start_ns == start_ns  # the grid through the first logged tick
    np.testing.assert_allclose(log.times_s, (FIRST_TICK + k) / RATE_HZ, atol=1e-12)
    np.testing.assert_array_equal(ticks.reading_ns, start_ns + (FIRST_TICK + k) * PERIOD_NS - 1_000_000)
    np.testing.assert_allclose(ticks.lateness_ms, 0.1 * k)
    np.testing.assert_array_equal(ticks.overruns, k // 10)
    np.testing.assert_allclose(ticks.desired_component("x_b"), 0.011 * k)
    np.testing.assert_allclose(ticks.desired_component("y_b"), 0.001 * k)
    np.testing.assert_allclose(ticks.base_estimate_m, np.column_stack([0.01 * k, -0.002 * k, np.full(TICKS, 0.3)]))
    assert [i for i, mode in enumerate(ticks.estimate_mode) if mode == "lost"] == [7]
    assert ticks.stance == tuple(_stance(i) for i in k) and list(ticks.step_index) == [sum(i >= s for s in SWITCHES) for i in k]
    np.testing.assert_allclose(ticks.theta_m, 0.005 * k)
    assert ticks.frame_to_command_ms == tuple((10.0 + i,) for i in k)
    # the truth: the start phase's sample is counted but is no tick's
    assert log.truth is not None and log.truth.samples == TICKS + 1
    np.testing.assert_allclose(log.truth.torso_xy_m, np.column_stack([0.02 * k, np.full(TICKS, 0.003)]), atol=1e-12)
    np.testing.assert_allclose(log.truth.sole_xy_yaw["right"], [_sole("right", i) for i in k], atol=1e-12)
    # frames: stamps only, each JPEG read back exactly
    assert [f.stamp_ns for f in log.frames] == list(ticks.reading_ns - 500) and {f.occurrence for f in log.frames} == {0}
    assert log.frame_jpeg(log.frames[17]) == JPEG + bytes([17])
    assert [d.tick_index for d in log.detections] == list(FIRST_TICK + k) and log.detections[5].feet[0].x_m == pytest.approx(0.005)
    assert log.detections[5].capture_ns == log.detections[5].stamp_ns
    assert log.attachment("calibration.yaml") == b"image_size: [1920, 1080]\n" and log.yaml_attachment("calibration.yaml") == {"image_size": [1920, 1080]}
    assert log.attachment("gait.yaml") is None and log.nominal_foot_y_m == DEFAULT_NOMINAL_FOOT_Y_M
    assert log.messages_per_topic["/camera/image"] == TICKS and log.result is None


def test_events_carry_their_fields_and_footholds_are_the_true_stance_changes(written) -> None:
    path, start_ns = written
    log = read_trial_log(path)
    steps = [(e.step_index, e.side) for e in log.events if e.step_index is not None]
    assert steps == [(1, "right"), (2, "left"), (3, "right")]
    assert log.abort is not None and (log.abort.abort_reason, log.abort.abort_message) == ("tags_lost", "the tag was not seen")
    assert [e.stop for e in log.events if e.stop] == ["confirmed"] and not log.camera_ended
    expected = [Foothold((FIRST_TICK + s) / RATE_HZ, _stance(s), *_sole(_stance(s), s), DEFAULT_NOMINAL_FOOT_Y_M[_stance(s)]) for s in SWITCHES]
    assert len(log.footholds) == len(expected)
    for found, want in zip(log.footholds, expected):
        assert found.side == want.side and found.t_s == pytest.approx(want.t_s)
        assert (found.x_m, found.y_m, found.yaw_rad) == pytest.approx((want.x_m, want.y_m, want.yaw_rad), abs=1e-12)


def test_without_a_truth_footholds_are_the_controllers_steps_at_their_footprints(tmp_path: Path) -> None:
    path = tmp_path / "no_truth.mcap"
    _write_trial(path, time.time_ns() // PERIOD_NS * PERIOD_NS, truth=False)
    log = read_trial_log(path)
    assert log.truth is None
    assert [(f.side, f.x_m) for f in log.footholds] == [(_stance(s), pytest.approx(_sole(_stance(s), s)[0], abs=1e-12)) for s in SWITCHES]


def test_joints_are_each_ticks_own_reading(written) -> None:
    path, _ = written
    ticks = read_trial_log(path, joints=True).ticks
    assert ticks.joints is not None and len(ticks.joints) == TICKS
    assert all(JOINT_STATES_TOPIC in tick for tick in ticks.joints)
    assert read_trial_log(path).ticks.joints is None  # not read unless asked


def test_a_log_cut_at_any_byte_reads_every_whole_tick(written, tmp_path: Path) -> None:
    path, _ = written
    full = read_trial_log(path)
    data = path.read_bytes()
    previous = -1
    for fraction in (0.3, 0.5, 0.7, 0.9, 0.99):
        cut = tmp_path / f"cut_{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        log = read_trial_log(cut)
        n = len(log.ticks)
        assert log.truncated and log.statistics is None and previous <= n <= TICKS, fraction
        assert log.start_ns == full.start_ns
        np.testing.assert_array_equal(log.ticks.tick_index, full.ticks.tick_index[:n])
        np.testing.assert_allclose(log.ticks.base_estimate_m, full.ticks.base_estimate_m[:n])
        np.testing.assert_allclose(log.truth.torso_xy_m, full.truth.torso_xy_m[:n])
        assert log.footholds == [f for f in full.footholds if f.t_s <= log.times_s[-1]]
        assert log.frames == full.frames[: len(log.frames)] and log.frame_jpeg(log.frames[-1]) == full.frame_jpeg(log.frames[-1])
        assert {**log.metadata, **full.metadata} == full.metadata and "config" in log.metadata  # the close's stats may be cut off
        assert log.attachments == full.attachments
        previous = n
    assert previous > 0


def test_a_run_trial_log_reads_as_its_run_scored_it(trial_log_path: Path) -> None:
    log = read_trial_log(trial_log_path)
    log.require_trial()
    assert log.format_version == schemas.LOG_FORMAT_VERSION and log.result is not None
    assert len(log.ticks) == log.result.ticks and log.truth is not None
    assert len(log.frames) == log.messages_per_topic["/camera/image"]
    # the runner's step events are the controller's step changes, by name
    steps = [(e.step_index, e.side) for e in log.events if e.step_index is not None]
    changes = [(int(log.ticks.step_index[k]), log.ticks.stance[k]) for k in range(1, len(log.ticks)) if log.ticks.step_index[k] != log.ticks.step_index[k - 1]]
    assert steps and steps == changes
    assert all(abs(f.y_m - f.nominal_y_m) < 0.02 for f in log.footholds)


def test_an_event_is_read_from_its_name_and_an_older_logs_from_its_text() -> None:
    def event(name: str, text: str) -> Event:
        return parse_event(1, schemas.log_event(1, "INFO", text, name=name))

    message = "the stance foot's tag has not been seen for 2.01 s (timeout 2.0 s): check the view"
    text = schemas.abort_event_text("tags_lost", message)
    for name in (schemas.ABORT_EVENT_PREFIX + "tags_lost", schemas.TRIAL_EVENT_NAME):
        assert (event(name, text).abort_reason, event(name, text).abort_message) == ("tags_lost", message)
    # a reason in the name wins over a text that looks like another abort's
    assert event(schemas.ABORT_EVENT_PREFIX + "e-stop", "abort (e-stop): pressed (on the page)").abort_message == "pressed (on the page)"
    assert event(schemas.TRIAL_EVENT_NAME, "phase: stop (tags_lost: ...)").abort_reason is None
    assert event("nao_lab.trial.start", text).abort_reason is None  # another component's text is not the runner's abort
    assert event(schemas.CAMERA_ENDED_EVENT, "anything").camera_ended and event(schemas.TRIAL_EVENT_NAME, "camera ended: no more frames").camera_ended
    new, old = event(schemas.step_event_name(3, "left"), "whatever it says"), event(schemas.TRIAL_EVENT_NAME, "step 3: left foot down")
    assert (new.step_index, new.side) == (old.step_index, old.side) == (3, "left") and not old.camera_ended
    for text in ("step 3: middle foot down", "step x: left foot down", "step 3: left foot down twice"):
        assert event(schemas.TRIAL_EVENT_NAME, text).step_index is None, text
    assert event(schemas.STOP_EVENT_PREFIX + "failed", "it fell").stop == "failed"
    assert event(schemas.TRIAL_EVENT_NAME, "stood").stop is None


def test_a_log_that_is_no_trial_is_refused_with_its_reason(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log")
    with pytest.raises(LogReadError, match="not an MCAP file"):
        read_trial_log(junk)
    events_only = tmp_path / "events.mcap"
    with Recorder(events_only) as recorder:
        recorder.record(schemas.EVENTS_TOPIC, time.time_ns(), schemas.log_event(time.time_ns(), "INFO", "hello"))
    log = read_trial_log(events_only)  # it reads, with no tick
    assert len(log.ticks) == 0 and log.start_ns is None and log.footholds == [] and [e.text for e in log.events] == ["hello"]
    with pytest.raises(LogReadError, match="not a nao-lab trial log: its metadata has no config record"):
        log.require_trial()
