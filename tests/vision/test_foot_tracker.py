"""Foot tracking against ground truth: default camera, scenes nobody tuned for, lost tags, ROI use."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from nao_lab.errors import CalibrationError
from nao_lab.vision.calibration import FloorCalibration, calibrate_floor, default_calibration
from nao_lab.vision.camera import Frame
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.feet import default_feet
from nao_lab.vision.foot_pose import fit_square
from nao_lab.vision.foot_tracker import FootTracker, RoiTracking
from nao_lab.vision.scenes import ScriptedWalk, StaticWorld, random_setup, world_state_from_soles
from nao_lab.vision.synthetic_camera import SyntheticCamera, SyntheticEffects

from .conftest import rms


class _SteppingClock:
    """A clock the test advances by hand [ns]."""

    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


def _errors(tracker: FootTracker, frames: list[Frame]) -> tuple[list[float], list[float], int]:
    position_errors, yaw_errors, lost = [], [], 0
    for frame in frames:
        observations = tracker.update(frame)
        for side, observation in observations.items():
            truth = frame.ground_truth.feet[side]
            assert observation.stamp_ns == frame.stamp_ns
            if truth.z_m > 1e-9:
                continue  # a swinging foot is not on its tag plane
            if not observation.detected:
                lost += 1
                continue
            position_errors.append(math.hypot(observation.x_m - truth.x_m, observation.y_m - truth.y_m))
            yaw_errors.append(math.atan2(math.sin(observation.yaw_rad - truth.yaw_rad), math.cos(observation.yaw_rad - truth.yaw_rad)))
    return position_errors, yaw_errors, lost


@pytest.fixture(scope="module")
def walk_frames() -> list[Frame]:
    """Frames of a fast scripted walk over the whole path (default camera, default effects)."""
    clock = _SteppingClock()
    camera = SyntheticCamera(ScriptedWalk(clock, start_x_m=-0.1, step_length_m=0.1, step_duration_s=0.25), clock, seed=11)
    frames = []
    for index in range(24):
        clock.now_ns = int(index * 1e9 / 15)
        frames.append(camera.read())
    return frames


def test_default_camera_accuracy_with_height_correction(walk_frames: list[Frame]) -> None:
    calibration = default_calibration()
    with FootTracker(calibration, default_feet(), method="plane") as tracker:
        position_errors, yaw_errors, lost = _errors(tracker, walk_frames)
    with FootTracker(calibration, default_feet(), method="floor") as tracker:
        floor_errors, _, _ = _errors(tracker, walk_frames)
    assert lost == 0 and len(position_errors) >= 24
    assert rms(position_errors) <= 0.002
    assert math.degrees(rms(yaw_errors)) <= 0.5
    # The floor-only homography puts the 45 mm high tag where its ray meets the floor.
    assert rms(floor_errors) > 10 * rms(position_errors)
    assert 0.010 < rms(floor_errors) < 0.060


def test_roi_tracking_after_the_first_frame(walk_frames: list[Frame]) -> None:
    with FootTracker(default_calibration(), default_feet(), roi=RoiTracking(full_frame_interval=10)) as tracker:
        searches = [tracker.update(frame)["left"].search for frame in walk_frames[:12]]
    assert searches[0] == "full" and searches[10] == "full"
    assert searches[1:10].count("roi") >= 8


def test_lost_tag_is_explicit_and_recovered() -> None:
    world = StaticWorld(world_state_from_soles((0.3, 0.05, 0.0), (0.3, -0.05, 0.0)))
    hidden = SyntheticCamera(world, effects=SyntheticEffects(dropout_probability=1.0), seed=2)
    visible = SyntheticCamera(world, seed=2)
    frames = [visible.render_frame(0), hidden.render_frame(1), hidden.render_frame(2), visible.render_frame(3)]
    with FootTracker(default_calibration(), default_feet(), roi=RoiTracking(lost_retry_interval=5)) as tracker:
        observations = [tracker.update(frame)["right"] for frame in frames]
    assert observations[0].detected and observations[0].frames_since_seen == 0
    for lost, frames_since in ((observations[1], 1), (observations[2], 2)):
        assert not lost.detected and lost.frames_since_seen == frames_since and lost.search == "none"
        assert math.isnan(lost.x_m) and math.isnan(lost.y_m) and math.isnan(lost.yaw_rad)
    assert frames[1].ground_truth.feet["right"].dropped
    # Lost since frame 1: frame 3 is not a retry frame, so the tracker searched its last ROI.
    assert observations[3].detected and observations[3].frames_since_seen == 0
    assert observations[3].x_m == pytest.approx(0.3, abs=0.002)


def test_quality_numbers(walk_frames: list[Frame]) -> None:
    with FootTracker(default_calibration(), default_feet()) as tracker:
        observation = tracker.update(walk_frames[0])["left"]
    assert observation.decision_margin > 50
    assert 0 <= observation.reprojection_error_px < 0.5
    assert 0 <= observation.fit_error_mm < 1.0


def test_refuses_plane_method_without_pose_and_wrong_image_size(walk_frames: list[Frame]) -> None:
    calibration = default_calibration()
    homography_only = FloorCalibration(calibration.image_size, calibration.homography_floor_to_image)
    with pytest.raises(CalibrationError, match="no camera pose"):
        FootTracker(homography_only, default_feet(), method="plane")
    with FootTracker(calibration, default_feet()) as tracker:
        small = Frame(image=walk_frames[0].image[:720, :1280].copy(), stamp_ns=0)
        with pytest.raises(CalibrationError, match="1280x720 differs"):
            tracker.update(small)


def test_fit_square_recovers_pose() -> None:
    yaw, size = 0.4, 0.06
    model = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * size / 2
    rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    center, fitted_yaw, residual = fit_square(model @ rotation.T + [0.2, -0.3], size)
    np.testing.assert_allclose(center, [0.2, -0.3], atol=1e-12)
    assert fitted_yaw == pytest.approx(yaw) and residual == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("seed", [101, 202, 303])
def test_untuned_scenes_meet_the_targets(seed: int, detector: TagDetector) -> None:
    camera, layout, feet, state = random_setup(np.random.default_rng(seed))
    assert len(layout.markers) >= 4
    world = StaticWorld(state)
    synthetic = SyntheticCamera(world, camera=camera, layout=layout, feet=feet, seed=seed)
    frames = [synthetic.render_frame(i) for i in range(3)]
    calibration = calibrate_floor(detector.detect(frames[0].image), layout, camera.image_size, camera.intrinsics)
    assert calibration.rms_mm <= 1.0
    with FootTracker(calibration, feet) as tracker:
        position_errors, yaw_errors, lost = _errors(tracker, frames)
    edge_px = np.linalg.norm(np.diff(frames[0].ground_truth.feet["left"].tag_corners_px, axis=0), axis=1).min()
    assert lost == 0, f"tags of {edge_px:.0f} px lost"
    assert rms(position_errors) <= 0.002
    assert math.degrees(rms(yaw_errors)) <= 0.5


def test_estimated_focal_length_corrects_most_of_the_parallax(walk_frames: list[Frame], detector: TagDetector) -> None:
    from nao_lab.vision.layout import default_layout

    image = walk_frames[0].image
    estimated = calibrate_floor(detector.detect(image), default_layout(), walk_frames[0].image_size, None, estimate_focal=True)
    homography = calibrate_floor(detector.detect(image), default_layout(), walk_frames[0].image_size, None)
    with FootTracker(estimated, default_feet(), method="plane") as tracker:
        estimated_errors, _, _ = _errors(tracker, walk_frames[:8])
    with FootTracker(homography, default_feet(), method="floor") as tracker:
        floor_errors, _, _ = _errors(tracker, walk_frames[:8])
    # Lens distortion is ignored, so a few mm remain, against tens of mm of parallax.
    assert rms(estimated_errors) < 0.004 and rms(floor_errors) > 0.010


def _native_threads() -> set[str]:
    return set(os.listdir("/proc/self/task"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux's /proc")
def test_tracking_starts_no_native_worker_threads(walk_frames: list[Frame]) -> None:
    # libapriltag's worker pool can call a freed task while its threads start (a segfault once
    # in a few hundred trials): every detector runs on the calling thread alone.
    before = _native_threads()
    with FootTracker(default_calibration(), default_feet(), roi=RoiTracking(enabled=False)) as tracker:
        observations = [tracker.update(frame) for frame in walk_frames[:3]]
        during = _native_threads()
    assert all(observation[side].detected for observation in observations for side in ("left", "right"))
    assert during - before == set()
