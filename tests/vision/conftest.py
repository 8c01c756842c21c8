"""Shared scenes for the vision tests: rendered once per module or session (rendering is slow)."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.vision.calibration import FloorCalibration, calibrate_floor
from nao_lab.vision.camera import Frame
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.scenes import StaticWorld, world_state_from_soles
from nao_lab.vision.synthetic_camera import SyntheticCamera

#: Feet of the default still scene: (x, y, yaw) [m, m, rad].
LEFT_SOLE = (0.30, 0.05, 0.10)
RIGHT_SOLE = (0.36, -0.05, -0.05)


@pytest.fixture(scope="session")
def detector() -> TagDetector:
    """A full-frame detector shared by the tests."""
    with TagDetector(quad_decimate=2.0) as shared:
        yield shared


@pytest.fixture(scope="session")
def still_camera() -> SyntheticCamera:
    """The default synthetic camera over a still scene."""
    world = StaticWorld(world_state_from_soles(LEFT_SOLE, RIGHT_SOLE, stamp_ns=123))
    return SyntheticCamera(world, seed=7)


@pytest.fixture(scope="session")
def still_frame(still_camera: SyntheticCamera) -> Frame:
    """One frame of the still scene (the camera's first frame)."""
    return still_camera.render_frame(0)


@pytest.fixture(scope="session")
def pose_calibration(still_camera: SyntheticCamera, still_frame: Frame, detector: TagDetector) -> FloorCalibration:
    """Calibration with the true intrinsics (full camera pose)."""
    return calibrate_floor(detector.detect(still_frame.image), still_camera.layout, still_frame.image_size, still_camera.camera.intrinsics)


def rms(values: list[float] | np.ndarray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(np.square(values))))
