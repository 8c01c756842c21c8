"""The validated detector wrapper: input checks, pixel convention, ROI, teardown."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from nao_lab.errors import ImageFormatError, NaoLabError
from nao_lab.vision.camera import Frame
from nao_lab.vision.detector import TagDetector, as_gray_image
from nao_lab.vision.scenes import StaticWorld, world_state_from_soles
from nao_lab.vision.synthetic_camera import IDEAL_EFFECTS, SyntheticCamera

from .conftest import LEFT_SOLE, RIGHT_SOLE, rms


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((100, 100), dtype=np.float32), "dtype float32"),
        (np.zeros((100, 100), dtype=np.uint16), "dtype uint16"),
        (np.zeros((100, 100, 2), dtype=np.uint8), r"shape \(100, 100, 2\)"),
        (np.zeros((4, 100), dtype=np.uint8), "too small"),
        (np.zeros(100, dtype=np.uint8), r"shape \(100,\)"),
        ([[0, 1], [2, 3]], "got list"),
    ],
)
def test_bad_images_raise_informative_errors(image: object, message: str, detector: TagDetector) -> None:
    with pytest.raises(ImageFormatError, match=message) as info:
        detector.detect(image)  # type: ignore[arg-type]
    assert isinstance(info.value, NaoLabError) and isinstance(info.value, ValueError)


def test_color_and_strided_images_are_accepted() -> None:
    bgr = np.zeros((20, 30, 3), dtype=np.uint8)
    bgr[..., 1] = 200
    gray = as_gray_image(bgr)
    assert gray.shape == (20, 30) and gray.flags.c_contiguous
    strided = np.zeros((40, 60), dtype=np.uint8)[::2, ::2]
    assert as_gray_image(strided).flags.c_contiguous


def test_empty_roi_raises(detector: TagDetector) -> None:
    with pytest.raises(ValueError, match="region of interest"):
        detector.detect(np.zeros((100, 100), dtype=np.uint8), roi=(200, 200, 300, 300))


@pytest.fixture(scope="module")
def ideal_frame() -> Frame:
    world = StaticWorld(world_state_from_soles(LEFT_SOLE, RIGHT_SOLE))
    return SyntheticCamera(world, effects=IDEAL_EFFECTS, seed=3).render_frame(0)


def test_corners_match_ground_truth_without_bias(ideal_frame: Frame, detector: TagDetector) -> None:
    truth = ideal_frame.ground_truth
    errors = []
    for detection in detector.detect(ideal_frame.image, tag_ids=truth.marker_corners_px):
        errors.append(detection.corners_px - truth.marker_corners_px[detection.tag_id])
    errors_px = np.vstack(errors)
    assert len(errors_px) == 4 * len(truth.marker_corners_px)
    # Without the -0.5 px correction the mean error would be +0.5 px in x and y.
    assert np.all(np.abs(errors_px.mean(axis=0)) < 0.05)
    assert rms(errors_px) < 0.1


def test_roi_detection_equals_full_frame(ideal_frame: Frame, detector: TagDetector) -> None:
    truth = ideal_frame.ground_truth.feet["left"]
    full = {d.tag_id: d for d in detector.detect(ideal_frame.image)}[truth.tag_id]
    center = truth.tag_corners_px.mean(axis=0).astype(int)
    roi = (center[0] - 70, center[1] - 70, center[0] + 70, center[1] + 70)
    cropped = detector.detect(ideal_frame.image, roi=roi, tag_ids=[truth.tag_id])
    assert len(cropped) == 1
    # Full-image coordinates: the crop offset is added back. (The decimation grid's phase
    # differs between crop and frame, so the corners differ by a few hundredths of a pixel.)
    np.testing.assert_allclose(cropped[0].corners_px, full.corners_px, atol=0.3)
    assert rms(cropped[0].corners_px - truth.tag_corners_px) < 0.15
    assert rms(full.corners_px - truth.tag_corners_px) < 0.15


def test_closed_detector_refuses_and_close_is_idempotent() -> None:
    detector = TagDetector()
    detector.close()
    detector.close()
    with pytest.raises(RuntimeError, match="closed"):
        detector.detect(np.zeros((32, 32), dtype=np.uint8))


def test_many_detectors_tear_down_cleanly() -> None:
    # pupil-apriltags' own __del__ frees the family before the detector (use-after-free);
    # a process that creates and drops detectors then corrupts its heap and crashes at exit.
    code = (
        "import numpy as np\n"
        "from nao_lab.vision.detector import TagDetector\n"
        "from nao_lab.vision.tag36h11 import tag_image\n"
        "image = np.pad(tag_image(3, 6), 30, constant_values=255)\n"
        "for i in range(40):\n"
        "    d = TagDetector(quad_decimate=1.0 + i % 2)\n"
        "    assert [t.tag_id for t in d.detect(image)] == [3]\n"
        "    if i % 2: d.close()\n"
        "kept = [TagDetector() for _ in range(5)]\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
