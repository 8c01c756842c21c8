"""A webcam's faults on the synthetic camera (camera.effects): off, each frame is as before;
on, each changes the frame as the fault does, repeatably for a seed."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nao_lab.config import load_config
from nao_lab.vision.calibration import default_calibration
from nao_lab.vision.camera_model import PinholeCamera
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.feet import default_feet
from nao_lab.vision.foot_tracker import FootTracker
from nao_lab.vision.scenes import ScriptedWalk, world_state_from_soles
from nao_lab.vision.synthetic_camera import IDEAL_EFFECTS, SyntheticCamera, SyntheticEffects
from nao_lab.vision.webcam_effects import (
    AutoExposure,
    FrameFaults,
    Mjpeg,
    MotionBlur,
    PoseChange,
    RollingShutter,
    WebcamEffects,
)

EFFECTS = ("motion_blur", "noise", "auto_exposure", "mjpeg", "rolling_shutter", "frame_faults", "pose")
FRAME_PERIOD_S = 1.0 / 30.0


def _sliding(index: int, speed_m_s: float = 0.3) -> object:
    """Frame ``index`` of the left sole sliding along X_W at ``speed_m_s``; the right one still."""
    time_s = index * FRAME_PERIOD_S
    return world_state_from_soles((0.25 + speed_m_s * time_s, 0.06, 0.0), (0.30, -0.07, 0.0), stamp_ns=round(time_s * 1e9))


def _camera(webcam: WebcamEffects, base: SyntheticEffects = IDEAL_EFFECTS, seed: int = 1) -> SyntheticCamera:
    return SyntheticCamera(None, effects=replace(base, webcam=webcam), seed=seed)


def _config(tmp_path, text: str):
    path = tmp_path / "camera.yaml"
    path.write_text(text)
    return load_config(path)


@pytest.fixture(scope="module")
def today() -> SyntheticCamera:
    """The synthetic camera as it was before its webcam effects (its own default effects)."""
    return SyntheticCamera(None, seed=1)


@pytest.mark.parametrize("name", EFFECTS)
def test_each_effect_is_off_by_default_and_off_leaves_the_frames_as_they_were(tmp_path, today, name) -> None:
    assert load_config().synthetic_effects() == SyntheticEffects()  # the shipped config: all off
    effects = _config(tmp_path, f"camera: {{effects: {{{name}: false}}}}\n").synthetic_effects()
    assert effects == SyntheticEffects()
    camera = SyntheticCamera(None, effects=effects, seed=1)
    for index in range(3):  # a moving foot: no effect looks at the motion while off
        expected, _ = today.render(_sliding(index), index)
        image, truth = camera.render(_sliding(index), index)
        np.testing.assert_array_equal(image, expected)
        assert truth.frame_fault is None
    np.testing.assert_array_equal(camera.render(_sliding(3), 3, full_frame=True)[0], today.render(_sliding(3), 3)[0])


def test_true_is_a_typical_webcam_and_a_mapping_sets_the_parameters(tmp_path) -> None:
    typical = _config(tmp_path, "camera:\n  effects: {" + ", ".join(f"{name}: true" for name in EFFECTS) + "}\n").synthetic_effects()
    webcam = typical.webcam
    assert webcam.motion_blur == MotionBlur() and webcam.motion_blur.exposure_s == pytest.approx(1 / 60)
    assert typical.noise_sigma == 4.0 and webcam.auto_exposure == AutoExposure() and webcam.mjpeg == Mjpeg(quality=75)
    assert webcam.rolling_shutter == RollingShutter() and webcam.frame_faults == FrameFaults(0.01, 0.005) and webcam.pose == PoseChange()
    assert webcam.frame_period_s == pytest.approx(1 / 30)
    given = _config(
        tmp_path,
        "trial: {camera_fps: 60}\ncamera:\n  effects:\n    noise: {sigma_dn: 6}\n    mjpeg: {quality: 70}\n"
        "    pose: {kind: drift, rate_mm_s: 0.2}\n    frame_faults: {drop_probability: 0.02}\n",
    ).synthetic_effects()
    assert given.noise_sigma == 6.0 and given.webcam.mjpeg.quality == 70 and given.webcam.frame_period_s == pytest.approx(1 / 60)
    assert given.webcam.pose.kind == "drift" and given.webcam.pose.rate_mm_s == 0.2
    assert given.webcam.frame_faults == FrameFaults(drop_probability=0.02, duplicate_probability=0.005)
    assert given.blur_sigma_px == SyntheticEffects().blur_sigma_px and given.webcam.motion_blur is None


def test_every_effect_setting_reaches_the_trials_camera(tmp_path) -> None:
    """Each field of every camera.effects.<name>, set to another value, is the one the trial's
    synthetic camera has (the config declares them once; the effects' classes hold the defaults)."""
    from nao_lab.config import CameraEffectsSection
    from nao_lab.trial.factory import build_trial

    changed = {
        "motion_blur": {"exposure_s": 0.02, "samples": 4},
        "noise": {"sigma_dn": 3.0},
        "auto_exposure": {"period_s": 2.0, "step_fraction": 0.02, "max_steps": 1},
        "mjpeg": {"quality": 72},
        "rolling_shutter": {"readout_s": 0.025},
        "frame_faults": {"drop_probability": 0.02, "duplicate_probability": 0.01},
        "pose": {
            "kind": "drift",
            "at_s": 1.0,
            "translation_mm": [1.0, 0.0, 0.0],
            "rotation_mrad": [0.0, 1.0, 0.0],
            "rate_mm_s": 0.3,
            "direction": [1.0, 0.0, 0.0],
            "rate_mrad_s": 0.1,
            "axis": [0.0, 0.0, 1.0],
        },
    }
    assert set(changed) == set(EFFECTS) == set(CameraEffectsSection.model_fields)
    for name, fields in changed.items():
        section = CameraEffectsSection.model_fields[name].annotation.__args__[0]
        assert set(fields) == set(section.model_fields), name
        for field, value in fields.items():
            assert section.model_fields[field].default != (tuple(value) if isinstance(value, list) else value), (name, field)
    text = "camera:\n  effects:\n" + "".join(f"    {name}: {fields}\n" for name, fields in changed.items())
    parts = build_trial(_config(tmp_path, text.replace("'", "")), duration_s=1.0, realtime=False)
    with parts.robot, parts.vision:
        effects = parts.vision.camera.effects
    assert effects.noise_sigma == 3.0
    for name, fields in changed.items():
        if name == "noise":
            continue
        for field, value in fields.items():
            got = getattr(getattr(effects.webcam, name), field)
            assert (tuple(got) if isinstance(got, tuple) else got) == (tuple(value) if isinstance(value, list) else value), (name, field)


def _tag_box(truth, side: str, margin_px: int = 6) -> tuple[slice, slice]:
    corners = truth.feet[side].tag_corners_px
    x0, y0 = np.floor(corners.min(axis=0)).astype(int) - margin_px
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + margin_px
    return slice(y0, y1), slice(x0, x1)


def _edge_width_px(image: np.ndarray, box: tuple[slice, slice], direction: np.ndarray) -> float:
    """How wide the tag's edges are along ``direction`` [px]: total gradient over the peak gradient,
    per edge crossing (a step edge blurred over L px has width ~L)."""
    gray = image[box].mean(axis=2) if image.ndim == 3 else image[box].astype(float)
    gradient_y, gradient_x = np.gradient(gray)
    along = np.abs(gradient_x * direction[0] + gradient_y * direction[1])
    return float(along.sum() / np.sort(along.ravel())[-50:].mean()) / max(gray.shape)


def test_motion_blur_widens_a_moving_tags_edges_and_leaves_a_still_one() -> None:
    blurred = _camera(WebcamEffects(motion_blur=MotionBlur()))
    sharp = _camera(WebcamEffects())
    blurred.render(_sliding(0), 0)  # the state before: the motion comes from it
    image, truth = blurred.render(_sliding(1), 1)
    reference, reference_truth = sharp.render(_sliding(1), 1)
    still = _tag_box(truth, "right")
    np.testing.assert_array_equal(image[still], reference[still])
    motion_px = truth.feet["left"].tag_corners_px.mean(axis=0) - _camera_truth_before(sharp, 0).feet["left"].tag_corners_px.mean(axis=0)
    streak_px = float(np.linalg.norm(motion_px)) * (1 / 60) / FRAME_PERIOD_S  # 0.3 m/s over 1/60 s
    assert streak_px > 2.0
    direction = motion_px / np.linalg.norm(motion_px)
    moving = _tag_box(truth, "left")
    widened = _edge_width_px(image, moving, direction) / _edge_width_px(reference, moving, direction)
    assert widened > 1.5
    across = np.array([-direction[1], direction[0]])  # across the motion the edges stay sharp
    assert _edge_width_px(image, moving, across) / _edge_width_px(reference, moving, across) < 1.25
    assert np.abs(image.astype(int) - reference).max() > 40 and reference_truth.feet["left"].visible


def _camera_truth_before(camera: SyntheticCamera, index: int):
    return camera.render(_sliding(index), index)[1]


def test_rolling_shutter_skews_a_moving_tag_by_its_motion_over_the_readout(detector: TagDetector) -> None:
    shutter = RollingShutter(readout_s=FRAME_PERIOD_S)
    camera = _camera(WebcamEffects(rolling_shutter=shutter))
    fast = 1.5  # m/s: a skew of a few pixels over the tag's ~60 rows
    before = camera.render(_sliding(0, fast), 0)[1]
    image, truth = camera.render(_sliding(1, fast), 1)
    true_px = truth.feet["left"].tag_corners_px
    velocity_px_s = (true_px - before.feet["left"].tag_corners_px).mean(axis=0) / FRAME_PERIOD_S
    height = camera.image_size[1]
    # each corner where the tag was when its row was read out (to first order in the row time)
    expected_px = true_px + np.outer(shutter.row_time_s(true_px[:, 1], height), velocity_px_s)
    detected = {d.tag_id: d.corners_px for d in detector.detect(image)}[truth.feet["left"].tag_id]
    np.testing.assert_allclose(detected, expected_px, atol=0.35)
    skew_px = float(np.abs(np.ptp(expected_px - true_px, axis=0)).max())
    assert skew_px > 1.0 and np.abs(detected - true_px).max() > 1.0
    still = {d.tag_id: d.corners_px for d in detector.detect(image)}[truth.feet["right"].tag_id]
    np.testing.assert_allclose(still, truth.feet["right"].tag_corners_px, atol=0.35)  # a still tag is not skewed


def test_mjpeg_decodes_and_differs_by_a_bounded_psnr() -> None:
    state = _sliding(0)
    plain = _camera(WebcamEffects(), SyntheticEffects(), seed=2).render(state, 0)[0]
    image, _ = _camera(WebcamEffects(mjpeg=Mjpeg()), SyntheticEffects(), seed=2).render(state, 0)
    assert image.shape == plain.shape and image.dtype == np.uint8
    mse = float(np.mean((image.astype(np.float64) - plain) ** 2))
    psnr_db = 10 * math.log10(255**2 / mse)
    assert 32.0 < psnr_db < 48.0, psnr_db


def test_auto_exposure_steps_the_gain_every_period() -> None:
    exposure = AutoExposure(period_s=1.0, step_fraction=0.03, max_steps=2)
    camera = _camera(WebcamEffects(auto_exposure=exposure))
    gains = [exposure.gain(1, index * FRAME_PERIOD_S) for index in range(30 * 12)]
    levels = [gains[30 * k : 30 * (k + 1)] for k in range(12)]
    assert all(len(set(level)) == 1 for level in levels)  # held for a period
    assert levels[0][0] == 1.0 and len({level[0] for level in levels}) >= 3  # then stepped
    for level in levels:
        assert round((level[0] - 1.0) / 0.03, 9) in {-2.0, -1.0, 0.0, 1.0, 2.0}
    state = world_state_from_soles((0.3, 0.06, 0.0), (0.3, -0.06, 0.0))
    first, first_truth = camera.render(state, 0)
    for k in (2, 5, 7):
        image, truth = camera.render(state, 30 * k + 3)
        assert truth.exposure_gain == pytest.approx(levels[k][0])
        assert image.mean() / first.mean() == pytest.approx(levels[k][0] / first_truth.exposure_gain, rel=0.005)


def test_frame_faults_drop_and_duplicate_at_the_seeded_rates() -> None:
    faults = FrameFaults(drop_probability=0.01, duplicate_probability=0.005)
    drawn = [faults.fault(5, index) for index in range(12000)]
    assert drawn.count("dropped") / 12000 == pytest.approx(0.01, abs=3 * math.sqrt(0.01 / 12000))
    assert drawn.count("duplicated") / 12000 == pytest.approx(0.005, abs=3 * math.sqrt(0.005 / 12000))
    assert drawn[:2000] == [faults.fault(5, index) for index in range(2000)] != [faults.fault(6, index) for index in range(2000)]
    # through the camera, often enough to see: a dropped frame's index is skipped when read; a
    # duplicated one is the frame before again, and so is a driven capture's dropped frame
    often = FrameFaults(drop_probability=0.2, duplicate_probability=0.2)
    now = [0]
    walk = ScriptedWalk(lambda: now[0])
    camera = SyntheticCamera(walk, effects=replace(IDEAL_EFFECTS, webcam=WebcamEffects(frame_faults=often)), seed=3)
    frames = []
    for read in range(30):
        now[0] = round(read * FRAME_PERIOD_S * 1e9)
        frames.append(camera.read())
    indices = [frame.index for frame in frames]
    skipped = {i for i in range(indices[-1]) if i not in indices}
    assert skipped == {i for i in range(indices[-1]) if often.fault(3, i) == "dropped"} and skipped
    for before, frame in zip(frames, frames[1:]):
        repeated = often.fault(3, frame.index) == "duplicated"
        assert (frame.ground_truth.frame_fault == "duplicated") == repeated
        assert np.array_equal(frame.image, before.image) == repeated
    dropped = next(i for i in range(1, 100) if often.fault(3, i) == "dropped" and often.fault(3, i - 1) is None)
    driven = SyntheticCamera(None, effects=replace(IDEAL_EFFECTS, webcam=WebcamEffects(frame_faults=often)), seed=3)
    shown, _ = driven.render(_sliding(dropped - 1), dropped - 1)
    image, truth = driven.render(_sliding(dropped), dropped)
    assert truth.frame_fault == "dropped" and np.array_equal(image, shown)


def test_a_knock_moves_the_markers_projections_at_its_time(detector: TagDetector) -> None:
    knock = PoseChange(kind="knock", at_s=1.0, translation_mm=(5.0, 0.0, 0.0), rotation_mrad=(0.0, 0.0, 2.0))
    camera = _camera(WebcamEffects(pose=knock))
    nominal = camera.camera
    state = world_state_from_soles((0.3, 0.06, 0.0), (0.3, -0.06, 0.0))
    _, before = camera.render(state, 29)  # 0.967 s
    image, after = camera.render(state, 31)  # 1.033 s
    offset = np.eye(4)
    offset[:3, :3] = Rotation.from_rotvec([0.0, 0.0, 0.002]).as_matrix()
    offset[:3, 3] = (0.005, 0.0, 0.0)
    knocked = PinholeCamera(nominal.intrinsics, nominal.transform_camera_to_world @ offset)
    detected = {d.tag_id: d.corners_px for d in detector.detect(image)}
    shifts = []
    for marker in camera.layout.all_markers:
        if marker.tag_id not in before.marker_corners_px:
            continue
        np.testing.assert_allclose(before.marker_corners_px[marker.tag_id], nominal.project(marker.corners_in_world()))
        expected = knocked.project(marker.corners_in_world())
        np.testing.assert_allclose(after.marker_corners_px[marker.tag_id], expected)
        np.testing.assert_allclose(detected[marker.tag_id], expected, atol=0.35)
        shifts.append(np.linalg.norm(expected - before.marker_corners_px[marker.tag_id], axis=1).mean())
    assert len(shifts) >= 4 and min(shifts) > 2.0  # 5 mm at ~1.5 m, and 2 mrad of roll


def test_a_drift_grows_with_time() -> None:
    assert PoseChange(kind="drift").start_s == 0.0 and PoseChange().start_s == 10.0  # unless told: a drift from the start
    drift = PoseChange(kind="drift", rate_mm_s=1.0, direction=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(drift.offset(2.5)[0], (2.5, 0.0, 0.0))
    camera = _camera(WebcamEffects(pose=drift))
    state = world_state_from_soles((0.3, 0.06, 0.0), (0.3, -0.06, 0.0))
    corners = [camera.render(state, index)[1].marker_corners_px[0] for index in (0, 30, 60)]
    first, second = (np.linalg.norm(corners[k + 1] - corners[k], axis=1).mean() for k in (0, 1))
    assert first > 0.5 and second == pytest.approx(first, rel=0.1)  # steady: 1 mm a second


def test_seeded_effects_repeat_with_the_seed() -> None:
    webcam = WebcamEffects(
        motion_blur=MotionBlur(),
        auto_exposure=AutoExposure(period_s=0.05),
        mjpeg=Mjpeg(),
        rolling_shutter=RollingShutter(),
        frame_faults=FrameFaults(0.2, 0.2),
    )  # (the pose's knock and drift draw nothing: they are the same for every seed)
    runs = []
    for seed in (4, 4, 5):
        camera = _camera(webcam, SyntheticEffects(noise_sigma=4.0), seed=seed)
        runs.append([camera.render(_sliding(index), index) for index in range(4)])
    for (first, first_truth), (again, again_truth) in zip(runs[0], runs[1]):
        np.testing.assert_array_equal(first, again)
        assert first_truth.exposure_gain == again_truth.exposure_gain and first_truth.frame_fault == again_truth.frame_fault
    assert not all(np.array_equal(a, b) for (a, _), (b, _) in zip(runs[0], runs[2]))


def test_the_foot_tracker_finds_both_tags_with_blur_and_noise() -> None:
    now = [0]
    walk = ScriptedWalk(lambda: now[0], start_x_m=-0.05, step_length_m=0.05, step_duration_s=0.5)
    effects = replace(SyntheticEffects(noise_sigma=4.0), webcam=WebcamEffects(motion_blur=MotionBlur()))
    camera = SyntheticCamera(walk, effects=effects, seed=9)
    errors_m = []
    with FootTracker(default_calibration(), default_feet()) as tracker:
        for index in range(15):
            now[0] = round(index * 2 * FRAME_PERIOD_S * 1e9)
            frame = camera.read()
            for side, observation in tracker.update(frame).items():
                assert observation.detected, (index, side)
                truth = frame.ground_truth.feet[side]
                if truth.z_m < 1e-9:
                    errors_m.append(math.hypot(observation.x_m - truth.x_m, observation.y_m - truth.y_m))
    assert len(errors_m) >= 15 and float(np.sqrt(np.mean(np.square(errors_m)))) < 0.002
