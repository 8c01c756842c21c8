"""The synthetic camera: determinism, ground truth, effects, interface."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.errors import CameraError
from nao_lab.vision.camera import Frame
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.scenes import ScriptedWalk, StaticWorld, world_state_from_soles
from nao_lab.vision.synthetic_camera import SyntheticCamera, SyntheticEffects

from .conftest import LEFT_SOLE, RIGHT_SOLE


def test_frames_are_deterministic_for_a_seed(still_camera: SyntheticCamera, still_frame: Frame) -> None:
    again = still_camera.render_frame(0)
    np.testing.assert_array_equal(again.image, still_frame.image)
    other_frame = still_camera.render_frame(1)
    assert np.abs(other_frame.image.astype(int) - still_frame.image).mean() > 0.5  # fresh noise
    other_seed = SyntheticCamera(still_camera.world, seed=8).render_frame(0)
    assert not np.array_equal(other_seed.image, still_frame.image)


def test_ground_truth_describes_the_frame(still_frame: Frame, detector: TagDetector) -> None:
    truth = still_frame.ground_truth
    assert still_frame.image.shape == (1080, 1920, 3) and still_frame.image.dtype == np.uint8
    assert still_frame.stamp_ns == 123  # the world state's stamp without a clock
    left = truth.feet["left"]
    assert (left.x_m, left.y_m, left.yaw_rad) == pytest.approx(LEFT_SOLE)
    assert left.visible and left.z_m == 0.0
    assert sorted(truth.marker_corners_px) == list(range(8))
    detected = {d.tag_id: d for d in detector.detect(still_frame.image)}
    for side in ("left", "right"):
        foot = truth.feet[side]
        np.testing.assert_allclose(detected[foot.tag_id].corners_px, foot.tag_corners_px, atol=0.4)


def test_clock_stamps_frames_and_world_moves() -> None:
    now = [0]
    walk = ScriptedWalk(lambda: now[0], step_duration_s=0.5, step_length_m=0.05)
    camera = SyntheticCamera(walk, clock_ns=lambda: now[0] + 7, seed=1)
    first = camera.read()
    now[0] = 1_250_000_000
    second = camera.read()
    assert (first.index, second.index) == (0, 1)
    assert (first.stamp_ns, second.stamp_ns) == (7, 1_250_000_007)
    assert second.ground_truth.world_state.stamp_ns == 1_250_000_000
    moved = [second.ground_truth.feet[s].x_m - first.ground_truth.feet[s].x_m for s in ("left", "right")]
    assert max(moved) > 0.04


def test_dropout_and_occlusion_effects(detector: TagDetector) -> None:
    world = StaticWorld(world_state_from_soles(LEFT_SOLE, RIGHT_SOLE))
    dropped = SyntheticCamera(world, effects=SyntheticEffects(dropout_probability=1.0), seed=4).render_frame(0)
    assert all(dropped.ground_truth.feet[s].dropped and not dropped.ground_truth.feet[s].visible for s in ("left", "right"))
    assert not {10, 11} & {d.tag_id for d in detector.detect(dropped.image)}
    occluded = SyntheticCamera(world, effects=SyntheticEffects(occlusion_probability=1.0), seed=4).render_frame(0)
    assert all(occluded.ground_truth.feet[s].occluded for s in ("left", "right"))


def test_grayscale_output_and_interface() -> None:
    world = StaticWorld(world_state_from_soles(LEFT_SOLE, RIGHT_SOLE))
    with SyntheticCamera(world, grayscale=True, effects=SyntheticEffects(noise_sigma=0.0, motion_blur_px=5)) as camera:
        frame = camera.read()
        assert frame.image.shape == (1080, 1920) and camera.image_size == (1920, 1080)
    camera.close()  # idempotent
    assert camera.closed
    with pytest.raises(CameraError, match="closed"):
        camera.read()


@pytest.mark.parametrize("field", ["noise_sigma", "blur_sigma_px", "exposure_jitter"])
def test_effects_are_validated(field: str) -> None:
    with pytest.raises(ValueError, match=field):
        SyntheticEffects(**{field: -1.0})
    with pytest.raises(ValueError, match="dropout_probability"):
        SyntheticEffects(dropout_probability=1.5)
