"""A webcam sensor's gain and noise per frame, shared by the synthetic and the rendered camera."""

from __future__ import annotations

import numpy as np

from nao_lab.vision.scenes import StaticWorld, world_state_from_soles
from nao_lab.vision.sensor_exposure import NOISE_ZERO_DN, SensorExposure, expose
from nao_lab.vision.synthetic_camera import IDEAL_EFFECTS, SyntheticCamera, SyntheticEffects

from .conftest import LEFT_SOLE, RIGHT_SOLE

SIZE = (320, 240)


def test_a_frames_gain_and_noise_depend_on_its_seed_and_index_alone() -> None:
    effects = SyntheticEffects(noise_sigma=6.0, exposure_jitter=0.05)
    first, again = SensorExposure(effects, 3, SIZE), SensorExposure(effects, 3, SIZE)
    gain, noise = first.of_frame(7)
    gain_again, noise_again = again.of_frame(7)
    assert gain == gain_again and np.array_equal(noise, noise_again)
    assert noise.shape == (SIZE[1], SIZE[0], 3) and noise.dtype == np.uint8
    # the noise has the asked-for spread around its zero, and moves from frame to frame
    assert abs(float(np.std(noise.astype(float) - NOISE_ZERO_DN)) - 6.0) < 0.3
    assert not np.array_equal(noise, first.of_frame(8)[1])
    gains = [first.of_frame(i)[0] for i in range(90)]
    assert 0.9 < min(gains) < 1.0 < max(gains) < 1.1
    assert SensorExposure(effects, 4, SIZE).of_frame(7)[0] != gain


def test_cameras_of_one_seed_share_their_noise_fields_which_no_frame_can_change() -> None:
    effects = SyntheticEffects(noise_sigma=6.0)
    first, again, other = SensorExposure(effects, 3, SIZE), SensorExposure(effects, 3, SIZE), SensorExposure(effects, 4, SIZE)
    assert all(a is b for a, b in zip(first._noise_bank, again._noise_bank, strict=True))  # drawn once
    assert not np.array_equal(first._noise_bank[0], other._noise_bank[0])
    noise = first.of_frame(0)[1]
    assert not noise.flags.writeable
    louder = SensorExposure(SyntheticEffects(noise_sigma=12.0), 3, SIZE)
    assert float(np.std(louder.of_frame(0)[1].astype(float) - NOISE_ZERO_DN)) > 10.0  # the spread is part of the key


def test_without_noise_or_jitter_a_frame_is_exposed_as_it_was_drawn() -> None:
    exposure = SensorExposure(IDEAL_EFFECTS, 0, SIZE)
    gain, noise = exposure.of_frame(5)
    image = np.full((SIZE[1], SIZE[0], 3), 200, np.uint8)
    assert gain == 1.0 and noise is None
    assert np.array_equal(expose(image, gain, noise), image)
    # gain and noise saturate instead of wrapping around
    bright = expose(image, 1.5, np.full_like(image, NOISE_ZERO_DN + 10))
    assert bright.dtype == np.uint8 and int(bright.min()) == 255


def test_the_synthetic_camera_exposes_its_frames_with_the_shared_model() -> None:
    effects = SyntheticEffects(noise_sigma=2.0, exposure_jitter=0.05)
    camera = SyntheticCamera(StaticWorld(world_state_from_soles(LEFT_SOLE, RIGHT_SOLE, stamp_ns=1)), effects=effects, seed=11)
    model = SensorExposure(effects, 11, camera.image_size)
    for index in range(3):
        frame = camera.render_frame(index)
        assert frame.ground_truth.exposure_gain == model.of_frame(index)[0]
