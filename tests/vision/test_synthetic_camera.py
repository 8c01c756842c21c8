"""The synthetic camera: determinism, ground truth, effects, interface."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.errors import CameraError
from nao_lab.vision.camera import Frame
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.scenes import ScriptedWalk, StaticWorld, world_state_from_soles
from nao_lab.vision.synthetic_camera import IDEAL_EFFECTS, SyntheticCamera, SyntheticEffects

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


# ------------------------------------------------------------------ cached background, fast path


def _walk_states(count: int) -> list:
    now = [0]
    walk = ScriptedWalk(lambda: now[0], start_x_m=-0.1, step_length_m=0.06, step_duration_s=0.3)
    states = []
    for index in range(count):
        now[0] = index * 70_000_000
        states.append(walk.world_state())
    return states


@pytest.mark.parametrize(
    "effects",
    [SyntheticEffects(), SyntheticEffects(occlusion_probability=0.6, motion_blur_px=4.0, blur_sigma_px=1.2), IDEAL_EFFECTS],
    ids=["default", "occluded-motion-blur", "ideal"],
)
def test_render_over_cached_background_is_the_whole_frame_render(effects: SyntheticEffects) -> None:
    """Feet drawn in crops over the cached, blurred background give exactly the frame drawn whole."""
    states = _walk_states(12)
    # Feet at and across the image border too, where crops are clipped.
    states += [world_state_from_soles((x, y + 0.05, 0.4), (x + 0.04, y - 0.06, -0.3)) for x, y in ((-1.35, 0.0), (1.75, 0.6), (0.3, -0.95), (0.3, 0.95))]
    camera = SyntheticCamera(StaticWorld(states[0]), effects=effects, seed=5)
    occluded = 0
    for index, state in enumerate(states):
        fast, truth = camera.render(state, index)
        whole, whole_truth = camera.render(state, index, full_frame=True)
        np.testing.assert_array_equal(fast, whole)
        assert whole_truth.exposure_gain == truth.exposure_gain
        occluded += sum(foot.occluded for foot in truth.feet.values())
    assert effects.occlusion_probability == 0 or occluded > 0


def test_only_the_feet_change_between_frames() -> None:
    """With an ideal sensor, frames differ from the bare floor only around the feet, and a frame
    does not depend on the frames rendered before it (no stale feet in the cache)."""
    first = world_state_from_soles((0.10, 0.05, 0.0), (0.12, -0.05, 0.0))
    second = world_state_from_soles((0.45, 0.06, 0.3), (0.30, -0.04, -0.2))
    camera = SyntheticCamera(StaticWorld(first), effects=IDEAL_EFFECTS, seed=2)
    bare, _ = SyntheticCamera(
        StaticWorld(first), effects=SyntheticEffects(noise_sigma=0.0, blur_sigma_px=0.0, exposure_jitter=0.0, dropout_probability=1.0), seed=2
    ).render(first, 0)
    image_first, truth_first = camera.render(first, 0)
    image_second, truth_second = camera.render(second, 1)
    np.testing.assert_array_equal(image_second, SyntheticCamera(StaticWorld(second), effects=IDEAL_EFFECTS, seed=2).render(second, 1)[0])
    height, width = bare.shape[:2]
    rows, cols = np.mgrid[0:height, 0:width]
    for image, truth in ((image_first, truth_first), (image_second, truth_second)):
        near_feet = np.zeros((height, width), dtype=bool)
        for foot in truth.feet.values():
            center = foot.tag_corners_px.mean(axis=0)
            edge_px = float(np.linalg.norm(foot.tag_corners_px[1] - foot.tag_corners_px[0]))
            # The foot plate (155 x 90 mm around a 60 mm tag) lies within 2 tag edges of its centre.
            near_feet |= np.hypot(cols - center[0], rows - center[1]) < 2.0 * edge_px
        changed = np.any(image != bare, axis=2)
        assert changed.sum() > 5000  # two plates and tags are drawn
        assert not np.any(changed & ~near_feet)


def test_sensor_noise_has_the_configured_spread() -> None:
    state = world_state_from_soles(LEFT_SOLE, RIGHT_SOLE)
    noisy = SyntheticCamera(StaticWorld(state), effects=SyntheticEffects(noise_sigma=3.0, exposure_jitter=0.0), seed=9)
    clean = SyntheticCamera(StaticWorld(state), effects=SyntheticEffects(noise_sigma=0.0, exposure_jitter=0.0), seed=9)
    noise = noisy.render(state, 4)[0].astype(float) - clean.render(state, 4)[0]
    assert abs(noise.mean()) < 0.05
    assert noise.std() == pytest.approx(3.0, rel=0.05)
    again = noisy.render(state, 5)[0].astype(float) - clean.render(state, 5)[0]
    assert abs(np.corrcoef(noise.ravel(), again.ravel())[0, 1]) < 0.05  # a fresh window per frame


def test_a_prepared_background_gives_the_same_frame() -> None:
    """A live pipeline exposes the next frame's background ahead of its capture."""
    from nao_lab.vision.scenes import world_state_from_soles

    state = world_state_from_soles((0.2, 0.05, 0.05), (0.25, -0.05, -0.02))
    camera = SyntheticCamera(world=None, seed=5)
    direct, _ = camera.render(state, 7)
    camera.prepare(7)
    prepared, _ = camera.render(state, 7)
    camera.prepare(8)  # prepared for another frame: not used for frame 7
    again, _ = camera.render(state, 7)
    np.testing.assert_array_equal(prepared, direct)
    np.testing.assert_array_equal(again, direct)
    assert not np.array_equal(camera.render(state, 8)[0], direct)  # each frame its own exposure


def test_a_rate_schedule_takes_the_first_frame_at_or_after_each_instant_of_its_grid():
    from nao_lab.vision.rate_schedule import RateSchedule

    stamps_ns = [round(k * 1e9 / 30) for k in range(30)]  # 30 fps
    schedule = RateSchedule(10.0)
    assert [k for k, stamp in enumerate(stamps_ns) if schedule.due(stamp)] == list(range(0, 30, 3))  # 10 Hz, not 7.5
    assert not any(RateSchedule(0.0).due(stamp) for stamp in stamps_ns)
