"""The camera moved mid-trial: the floor markers' drift against the calibration, checked about
once a second, warns, and past the floor limit stops the trial (camera_moved) standing.

Trials run in simulated time on the synthetic camera; the knock replaces the synthetic camera
with the same one moved by a few millimetres (the calibration stays the old pose's).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_lab.config import load_config
from nao_lab.log import schemas
from nao_lab.log.reader import read_log
from nao_lab.log.recorder import Recorder
from nao_lab.trial.factory import build_trial
from nao_lab.trial.outcome import STOP_CONFIRMED_EVENT
from nao_lab.trial.safety import ABORT_REASONS
from nao_lab.vision.camera_check import CameraCheck, CameraDrift, CameraMovedWatch
from nao_lab.vision.camera_model import PinholeCamera
from nao_lab.vision.synthetic_camera import SyntheticCamera
from tests.conftest import assert_stands, stop_events

#: When the camera is knocked [s of the trial]: checks fall about a second apart, near 1.0 s,
#: 2.0 s, ... (the primed frame takes the grid's first instant), so a knock at 2.1 s is one
#: just after a check, the latest to be caught.
KNOCK_AT_S = 2.0


def _moved(camera: SyntheticCamera, offset_in_world_m: tuple[float, float, float]) -> SyntheticCamera:
    """The same synthetic camera, its pose translated by ``offset_in_world_m`` (the floor and its
    markers drawn anew from there)."""
    transform = camera.camera.transform_camera_to_world.copy()
    transform[:3, 3] += offset_in_world_m
    pose = PinholeCamera(camera.camera.intrinsics, transform, camera.camera.name)
    return SyntheticCamera(camera.world, camera=pose, layout=camera.layout, feet=camera.feet, effects=camera.effects, seed=camera.seed)


def _run(tmp_path, duration_s: float, knock_m: float | None = None, knock_at_s: float = KNOCK_AT_S, config: str | None = None):
    """A trial, its camera knocked sideways by ``knock_m`` at ``knock_at_s`` (None: never).
    The result, the log's path, the parts and the clock's instant of the knock [ns]. ``config``:
    the text of a config file (None: the shipped one)."""
    if config is not None:
        (tmp_path / "config.yaml").write_text(config)
    parts = build_trial(load_config(tmp_path / "config.yaml" if config is not None else None), duration_s=duration_s, realtime=False)
    knocked_ns: list[int] = []
    parts.degraded = []  # what the progress line and the dashboard said, tick by tick
    moved = _moved(parts.vision.camera, (knock_m, 0.0, 0.0)) if knock_m is not None else None  # drawn before the trial

    def knock(status) -> None:
        parts.degraded.append(status.degraded)
        if moved is not None and not knocked_ns and status.t_s >= knock_at_s:
            parts.vision.camera = moved
            knocked_ns.append(parts.runner.clock.now_ns())

    parts.runner.on_tick = knock
    path = tmp_path / "trial.mcap"
    with parts.robot, parts.vision:
        with Recorder(path, metadata=parts.metadata, attachments=parts.attachments) as recorder:
            parts.runner.recorder = recorder
            result = parts.runner.run()
    if moved is not None:
        moved.close()
    return result, path, parts, knocked_ns[0] if knocked_ns else None


def _check_events(path) -> list[tuple[int, str, str]]:
    return [
        (m.stamp_ns, m.message["level"], m.message["message"])
        for m in read_log(path).messages
        if m.topic == schemas.EVENTS_TOPIC and m.message["name"] == schemas.CAMERA_CHECK_EVENT
    ]


def test_a_static_camera_never_warns_and_drifts_well_under_the_warning(tmp_path):
    cfg = load_config().config.vision
    result, path, _, _ = _run(tmp_path, 4.0)
    assert result.abort is None and result.stop.standing
    check = result.metrics["camera_check"]
    # about one check a second, every one with the markers in view
    assert check["checks"] >= 3 and check["conclusive"] == check["checks"]
    assert check["warnings"] == 0
    assert check["drift_px_max"] < 0.25 * cfg.camera_moved_warn_px  # 0.1 px on the synthetic camera
    assert check["drift_mm_max"] < 0.25 * cfg.camera_moved_abort_mm
    levels = [level for _, level, _ in _check_events(path)]
    assert levels == [_level("INFO")]  # the first check, which says what a static camera reads


def _level(name: str):
    """An event's level as the log holds it (foxglove.Log's number)."""
    return schemas.log_event(0, name, "")["level"]


# (the knock just after a check, the latest caught, is a trial more: .ci/run runs it after the default suite)
@pytest.mark.parametrize("knock_at_s", [KNOCK_AT_S, pytest.param(KNOCK_AT_S + 0.1, marks=pytest.mark.slow)])
def test_a_camera_knocked_by_5_mm_stops_the_trial_within_2_s_standing(tmp_path, knock_at_s):
    result, path, parts, knocked_ns = _run(tmp_path, 6.0, knock_m=0.005, knock_at_s=knock_at_s)
    assert knocked_ns is not None
    assert result.abort is not None and result.abort.reason == "camera_moved"
    delay_s = (result.abort.stamp_ns - knocked_ns) * 1e-9
    assert 0.0 < delay_s <= 2.0, delay_s
    assert "5.0 mm" in result.abort.message or "4.9 mm" in result.abort.message or "5.1 mm" in result.abort.message
    assert result.metrics["abort_reason"] == "camera_moved"
    assert stop_events(path) == [STOP_CONFIRMED_EVENT] and result.stop.standing
    assert_stands(parts.robot.world_state())
    log = read_log(path)
    names = [m.message["name"] for m in log.messages if m.topic == schemas.EVENTS_TOPIC]
    assert schemas.ABORT_EVENT_PREFIX + "camera_moved" in names
    assert [level for _, level, _ in _check_events(path)] == [_level("INFO"), _level("WARNING")]  # the first check; the warning before the stop


@pytest.mark.slow  # one of many seconds: .ci/run runs it after the default suite
def test_in_simulated_time_checks_run_aside_and_land_at_a_fixed_frame_whatever_the_machine(tmp_path):
    # A check runs in a thread of its own beside the next frames; its result joins the batch a
    # fixed number of frames later, so a simulated trial gives the same checks, at the same
    # instants, each time.
    for i in range(2):
        (tmp_path / str(i)).mkdir()
    runs = [_run(tmp_path / str(i), 4.0, knock_m=0.003) for i in range(2)]
    for _, _, parts, _ in runs:
        assert parts.vision._checker is not None
        assert parts.vision.camera_check.detector not in parts.vision.tracker.detectors
    # each run's clock starts at its own instant: the checks' times from the knock on
    first, second = ([(stamp - knocked_ns, level, text) for stamp, level, text in _check_events(path)] for _, path, _, knocked_ns in runs)
    assert len(first) >= 2 and first == second  # the first check and the warning
    drifts = [result.metrics["camera_check"] for result, _, _, _ in runs]
    assert drifts[0] == drifts[1] and drifts[0]["warnings"] == 1


@pytest.mark.slow  # a trial of several seconds
def test_a_smaller_drift_warns_once_and_the_trial_completes(tmp_path):
    result, path, parts, knocked_ns = _run(tmp_path, 5.0, knock_m=0.003)
    assert result.abort is None and result.stop.standing
    check = result.metrics["camera_check"]
    assert check["warnings"] == 1
    warnings = [(stamp, text) for stamp, level, text in _check_events(path) if level == _level("WARNING")]
    assert len(warnings) == 1 and (warnings[0][0] - knocked_ns) * 1e-9 <= 2.0
    assert "3.0 mm" in warnings[0][1] or "2.9 mm" in warnings[0][1] or "3.1 mm" in warnings[0][1]
    assert check["drift_mm_max"] < load_config().config.vision.camera_moved_abort_mm
    # the progress line and the dashboard's DEGRADED badge say it from the warning on
    said = [reasons for reasons in parts.degraded if any(r.startswith("camera moved?") for r in reasons)]
    assert said and "2.3 px (3.0 mm)" in said[-1][-1] and not any(parts.degraded[:50])


@pytest.mark.slow  # a trial of several seconds
def test_with_recalibrate_live_a_knocked_camera_is_re_solved_and_the_trial_goes_on(tmp_path):
    result, path, parts, knocked_ns = _run(tmp_path, 5.0, knock_m=0.005, config="vision: {recalibrate_live: true}\n")
    assert result.abort is None and result.stop.standing
    check = result.metrics["camera_check"]
    assert check["recalibrations"] == 1
    warnings = [(stamp, text) for stamp, level, text in _check_events(path) if level == _level("WARNING")]
    stamp_ns, text = warnings[-1]
    assert "re-calibrated live" in text and (stamp_ns - knocked_ns) * 1e-9 <= 2.0
    resolved = next(d for d in parts.runner.camera_watch.checks if d.recalibration is not None)
    assert np.allclose(resolved.camera_shift_in_world_mm, (5.0, 0.0, 0.0), atol=0.5), resolved.camera_shift_in_world_mm
    # the feet through the new pose: the checks after it read a static camera again, and the
    # estimate stays as good as a static camera's (3.5 mm RMS)
    after = [d for d in parts.runner.camera_watch.checks if d.stamp_ns > stamp_ns]
    assert after and max(d.drift_px for d in after) < 0.25
    assert parts.vision.tracker.calibration is not parts.calibration
    assert result.metrics["rms_estimate_error_m"] < 0.005


@pytest.mark.slow
def test_a_static_camera_over_30_s_stays_at_its_noise(tmp_path):
    """The static noise the default warning is chosen against: a 30 s trial, every check."""
    result, _, _, _ = _run(tmp_path, 30.0)
    check = result.metrics["camera_check"]
    assert result.abort is None and check["checks"] >= 29 and check["warnings"] == 0
    assert check["drift_px_max"] < 0.25 * load_config().config.vision.camera_moved_warn_px


def test_camera_moved_is_an_abort_reason_and_the_settings_reach_the_check(tmp_path):
    assert "camera_moved" in ABORT_REASONS
    (tmp_path / "mine.yaml").write_text("vision:\n  camera_check_hz: 2.0\n  camera_moved_warn_px: 1.5\n  camera_moved_abort_mm: 3.0\n")
    parts = build_trial(load_config(tmp_path / "mine.yaml"), duration_s=1.0, realtime=False)
    with parts.robot, parts.vision:
        check = parts.vision.camera_check
        assert check.period_ns == 500_000_000 and check.suspect_px == 1.5
        assert parts.runner.camera_watch.warn_px == 1.5 and parts.runner.camera_watch.abort_mm == 3.0
    (tmp_path / "off.yaml").write_text("vision:\n  camera_check_hz: 0\n")
    parts = build_trial(load_config(tmp_path / "off.yaml"), duration_s=1.0, realtime=False)
    with parts.robot, parts.vision:
        assert parts.vision.camera_check is None and parts.runner.camera_watch is None


def _drift(px: float, mm: float, confirming: bool = False) -> CameraDrift:
    return CameraDrift(0, (0, 1, 2), 3, px, mm, (mm, 0.0), 1.0, confirming)


def test_the_watch_warns_once_per_episode_and_stops_only_on_two_checks_in_a_row():
    watch = CameraMovedWatch(warn_px=2.0, abort_mm=4.0)
    assert watch.judge(_drift(0.1, 0.1)) is None
    assert watch.judge(_drift(2.5, 3.0)).kind == "warn"
    assert watch.judge(_drift(2.6, 3.1)) is None  # the same episode: said once
    assert watch.reason is not None and "2.6 px" in watch.reason
    assert watch.judge(_drift(0.2, 0.2)).kind == "clear" and watch.reason is None
    assert watch.judge(_drift(5.0, 6.0)).kind == "warn"  # one check beyond the limit: not yet a stop
    assert watch.judge(_drift(0.2, 0.2)).kind == "clear"  # an odd detection: no stop
    watch.judge(_drift(5.0, 6.0))
    assert watch.judge(_drift(math.nan, math.nan)) is None  # too few markers: no verdict, nothing forgotten
    verdict = watch.judge(_drift(5.0, 6.0, confirming=True))
    assert verdict.kind == "abort" and "6.0 mm" in verdict.message
    assert watch.summary()["warnings"] == 3 and watch.summary()["drift_mm_max"] == 6.0


def test_a_suspect_check_is_confirmed_on_the_next_frame_only():
    parts = build_trial(load_config(), duration_s=1.0, realtime=False)
    with parts.robot, parts.vision:
        camera = parts.vision.camera
        check = CameraCheck(parts.calibration, camera.layout, 1.0, parts.vision.tracker.full_detector, suspect_px=2.0)
        state = parts.robot.world_state()
        image, _ = camera.render(state, 0)
        moved = _moved(camera, (0.005, 0.0, 0.0))
        knocked, _ = moved.render(state, 1)
        moved.close()
        assert check.due(0) and not check.due(33_000_000)
        rest = check.measure(image, 0)
        assert rest.conclusive and rest.drift_px < 0.5 and len(rest.markers_seen) == rest.markers_expected
        assert check.due(1_000_000_000)
        drift = check.measure(knocked, 1_000_000_000)
        # a sideways move of 5 mm shifts the view of the floor by 5 mm, against the move
        assert drift.drift_mm == pytest.approx(5.0, abs=0.3) and drift.shift_in_world_mm[0] == pytest.approx(-5.0, abs=0.3)
        assert drift.drift_px > 2.0 and not drift.confirming
        assert check.due(1_033_000_000)  # the next frame confirms it ...
        assert check.measure(knocked, 1_033_000_000).confirming
        assert not check.due(1_066_000_000)  # ... and only that one
        assert np.isfinite(drift.processing_ms)


class _Searches:
    """A real detector that remembers where it was asked to look (None: the whole frame)."""

    def __init__(self, detector):
        self.detector = detector
        self.rois: list = []

    def detect(self, image, roi=None, tag_ids=None):
        self.rois.append(roi)
        return self.detector.detect(image, roi=roi, tag_ids=tag_ids)


def test_a_check_searches_the_markers_crops_and_the_whole_frame_only_when_a_crop_misses():
    parts = build_trial(load_config(), duration_s=1.0, realtime=False)
    with parts.robot, parts.vision:
        camera = parts.vision.camera
        searches = _Searches(parts.vision.tracker.full_detector)
        check = CameraCheck(parts.calibration, camera.layout, 1.0, searches, suspect_px=2.0)
        state = parts.robot.world_state()
        image, _ = camera.render(state, 0)
        width, height = parts.calibration.image_size
        rest = check.measure(image, 0)
        assert len(rest.markers_seen) == rest.markers_expected == len(searches.rois)
        assert None not in searches.rois  # one crop per marker, no whole frame
        assert sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in searches.rois) < 0.1 * width * height
        # a marker covered (the robot on it): the whole frame once, then the other markers' crops
        x0, y0, x1, y1 = searches.rois[0]
        covered = image.copy()
        covered[y0:y1, x0:x1] = 128
        for whole_frame in (True, False):
            searches.rois.clear()
            drift = check.measure(covered, 0)
            assert drift.conclusive and len(drift.markers_seen) == rest.markers_expected - 1
            assert (None in searches.rois) == whole_frame
        # a knock within the crops' margin is measured in them; one beyond it in the whole frame
        for knock_m, whole_frame in ((0.05, False), (0.2, True)):
            moved = _moved(camera, (knock_m, 0.0, 0.0))
            knocked, _ = moved.render(state, 1)
            moved.close()
            searches.rois.clear()
            drift = check.measure(knocked, 0)
            assert (None in searches.rois) == whole_frame, knock_m
            assert drift.conclusive and drift.drift_mm == pytest.approx(1e3 * knock_m, rel=0.02)


@pytest.mark.slow
def test_a_live_trials_worker_checks_the_camera_after_the_feet(tmp_path):
    """In real time the checks run in the vision worker, after each frame's result is sent: they
    reach the loop, and the feet lose no frame to them."""
    parts = build_trial(load_config(), duration_s=4.0, realtime=True)
    with parts.robot, parts.vision:
        result = parts.runner.run()
    check = result.metrics["camera_check"]
    assert result.abort is None and check["checks"] >= 3 and check["warnings"] == 0
    assert check["drift_px_max"] < 0.25 * load_config().config.vision.camera_moved_warn_px
    assert result.metrics["frames_processed"] >= 0.9 * result.metrics["frames_captured"]


@pytest.mark.slow
@pytest.mark.parametrize("recalibrate_live", [False, True])
def test_a_live_trials_camera_knocked_by_its_pose_effect_stops_it_standing(tmp_path, recalibrate_live):
    """The synthetic camera's own knock (camera.effects.pose) in the vision worker: the check in
    its encoder thread sees it, and the loop stops the trial within 2 s, standing; with
    recalibrate_live the worker's tracker takes up the re-solved pose and the trial goes on."""
    (tmp_path / "knock.yaml").write_text(
        f"vision: {{recalibrate_live: {str(recalibrate_live).lower()}}}\n"
        "camera:\n  effects:\n    pose: {kind: knock, at_s: 2.0, translation_mm: [5, 0, 0], rotation_mrad: [0, 0, 0]}\n"
    )
    parts = build_trial(load_config(tmp_path / "knock.yaml"), duration_s=5.0, realtime=True)
    with parts.robot, parts.vision:
        result = parts.runner.run()
    assert result.stop.standing
    assert_stands(parts.robot.world_state())
    if recalibrate_live:
        assert result.abort is None and result.metrics["camera_check"]["recalibrations"] == 1
        after = parts.runner.camera_watch.checks[-1]
        assert after.drift_px < 0.25 and result.metrics["rms_estimate_error_m"] < 0.005
        return
    assert result.abort is not None and result.abort.reason == "camera_moved", result.abort
    assert result.times_s[-1] <= 2.0 + 2.0  # the knock on the camera's clock is ~2 frames behind the trial's
