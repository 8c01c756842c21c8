"""A webcam sensor's exposure of each frame: its gain (auto-exposure drift, flicker and steps)
and its sensor noise.

The synthetic camera and the MuJoCo-rendered one expose their frames through the same model and
the same random streams, so a seed gives either camera the same gain and noise in each frame.
Gain and noise come from a stream of their own, apart from the scene's effects: they do not
depend on the scene, and a frame's exposed background can be made ahead of it.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

#: Pre-drawn sensor-noise fields and the margin by which their windows shift from frame to frame.
NOISE_FIELDS = 2
NOISE_MARGIN_PX = 64
#: Zero of the stored noise fields [DN]: they are uint8 so that gain and noise take one
#: ``cv2.addWeighted`` pass; noise beyond +/-127 DN (sigma above ~40 DN) is clipped.
NOISE_ZERO_DN = 128
#: Random stream of the exposure (gain and noise), apart from the scene's effects.
EXPOSURE_STREAM = 1
#: Random stream of the pre-drawn noise fields.
NOISE_FIELD_STREAM = 0x6E6F697365


@functools.lru_cache(maxsize=4)
def _noise_fields(seed: int, image_size: tuple[int, int], sigma: float) -> tuple[np.ndarray, ...]:
    """The pre-drawn noise fields of a seed (read-only): drawing them costs ~0.2 s at 1080p, and
    a process that builds several cameras of one seed (a checklist, a sweep, a re-run) draws
    them once (~14 MB each entry)."""
    width, height = image_size
    rng = np.random.default_rng([seed, NOISE_FIELD_STREAM])
    shape = (height + NOISE_MARGIN_PX, width + NOISE_MARGIN_PX, 3)
    fields = []
    for _ in range(NOISE_FIELDS):
        field = np.clip(np.round(rng.standard_normal(shape, dtype=np.float32) * sigma) + NOISE_ZERO_DN, 0, 255).astype(np.uint8)
        field.flags.writeable = False
        fields.append(field)
    return tuple(fields)


class SensorExposure:
    """Gain and noise of each frame of one camera.

    Args:
        effects: The camera's :class:`~nao_lab.vision.synthetic_camera.SyntheticEffects`
            (``noise_sigma``, ``exposure_jitter`` and the webcam's ``auto_exposure``).
        seed: The camera's seed.
        image_size: (width, height) of the frames [px].
    """

    def __init__(self, effects: Any, seed: int, image_size: tuple[int, int]):
        self.effects = effects
        self.seed = int(seed)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        sigma = float(effects.noise_sigma)
        self._noise_bank = _noise_fields(self.seed, self.image_size, sigma) if sigma > 0 else ()

    def of_frame(self, index: int) -> tuple[float, np.ndarray | None]:
        """Gain and (H, W, 3) uint8 noise (zero at NOISE_ZERO_DN; None: no noise) of frame ``index``."""
        rng = np.random.default_rng([self.seed, index, EXPOSURE_STREAM])
        return self._gain(index, rng), self._noise_window(rng)

    def _gain(self, index: int, rng: np.random.Generator) -> float:
        """A slow auto-exposure drift plus a small frame-to-frame flicker, and the auto-exposure's steps."""
        effects = self.effects
        gain = 1.0
        if effects.exposure_jitter > 0:
            phase = 2 * math.pi * index / 90.0 + (self.seed % 97)
            gain = float(1.0 + effects.exposure_jitter * (0.8 * math.sin(phase) + 0.2 * rng.uniform(-1, 1)))
        auto_exposure = effects.webcam.auto_exposure
        if auto_exposure is not None:
            gain *= auto_exposure.gain(self.seed, effects.webcam.time_s(index))
        return gain

    def _noise_window(self, rng: np.random.Generator) -> np.ndarray | None:
        """A window of a pre-drawn field at a random offset (drawing 6 M fresh normals per frame
        would cost more than the rendering)."""
        if not self._noise_bank:
            return None
        width, height = self.image_size
        field = self._noise_bank[int(rng.integers(len(self._noise_bank)))]
        dy, dx = (int(v) for v in rng.integers(0, NOISE_MARGIN_PX, size=2))
        return field[dy : dy + height, dx : dx + width]


def expose(image: np.ndarray, gain: float, noise: np.ndarray | None) -> np.ndarray:
    """A new image: ``image`` times ``gain`` plus ``noise`` (same shape), rounded and saturated."""
    import cv2

    if noise is not None:
        return cv2.addWeighted(image, gain, noise, 1.0, -float(NOISE_ZERO_DN))
    if gain != 1.0:
        return cv2.convertScaleAbs(image, alpha=gain)
    return image.copy()
