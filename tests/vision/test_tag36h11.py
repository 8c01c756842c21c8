"""The printed tag patterns read back through pupil-apriltags with the documented orientation."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.vision.detector import TagDetector
from nao_lab.vision.tag36h11 import TAG36H11_CODE_COUNT, corners_in_tag_frame, tag_cells, tag_image

CELL_PX = 12
PAD_PX = 40


def _upright_print(tag_id: int) -> np.ndarray:
    return np.pad(tag_image(tag_id, CELL_PX), PAD_PX, constant_values=255)


@pytest.mark.parametrize("tag_id", [0, 1, 10, 11, 123, 586])
def test_printed_tags_read_with_bottom_left_first(tag_id: int, detector: TagDetector) -> None:
    detections = detector.detect(_upright_print(tag_id))
    assert [d.tag_id for d in detections] == [tag_id]
    corners = detections[0].corners_px
    # Black square edges in OpenCV pixel coordinates: pixel centres at integers, so the square
    # spanning pixels [a, b) has its edges at a - 0.5 and b - 0.5.
    low = PAD_PX + CELL_PX - 0.5
    high = PAD_PX + 9 * CELL_PX - 0.5
    expected = np.array([[low, high], [high, high], [high, low], [low, low]])  # BL, BR, TR, TL (y down)
    np.testing.assert_allclose(corners, expected, atol=0.15)


def test_opencv_drawing_is_rotated_by_180_degrees(detector: TagDetector) -> None:
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    opencv_print = cv2.aruco.generateImageMarker(dictionary, 5, 8 * CELL_PX, borderBits=1)
    opencv_print = np.pad(opencv_print, CELL_PX + PAD_PX, constant_values=255)
    ours = detector.detect(_upright_print(5))[0].corners_px
    theirs = detector.detect(opencv_print)[0].corners_px
    # The same code: the corners are the same points, cycled by two places (180 deg).
    np.testing.assert_allclose(np.roll(theirs, 2, axis=0), ours, atol=0.2)


def test_cells_have_quiet_zone_and_black_border() -> None:
    cells = tag_cells(42)
    assert cells.shape == (10, 10)
    assert np.all(cells[0, :] == 1) and np.all(cells[:, 0] == 1)
    assert np.all(cells[1, 1:-1] == 0) and np.all(cells[1:-1, 1] == 0)
    assert len({tag_cells(i).tobytes() for i in range(40)}) == 40


def test_invalid_ids_raise() -> None:
    with pytest.raises(ValueError, match="0 to 586"):
        tag_cells(TAG36H11_CODE_COUNT)
    with pytest.raises(ValueError):
        tag_cells(-1)
    with pytest.raises(ValueError):
        tag_image(3, 0)


def test_corner_frame_is_right_handed_with_normal_up() -> None:
    corners = corners_in_tag_frame(0.1)
    x_axis = corners[1] - corners[0]
    y_axis = corners[2] - corners[1]
    assert np.cross(x_axis, y_axis)[2] > 0
    np.testing.assert_allclose(np.linalg.norm(x_axis), 0.1)
