"""The tag36h11 AprilTag family: bit patterns, printed geometry and corner convention.

The bit patterns are OpenCV's ``DICT_APRILTAG_36h11``, turned by 180 deg: OpenCV draws the
libapriltag codes upside down, and pupil-apriltags (libapriltag) is the detector we trust.
With that turn, a tag printed by :func:`tag_cells` is read by pupil-apriltags with its corners
in this order, on the upright printed pattern:

    corner 0: bottom-left, corner 1: bottom-right, corner 2: top-right, corner 3: top-left.

The tag frame follows from it: x from corner 0 to corner 1 (to the right on the print), y from
corner 1 to corner 2 (up on the print), z = x cross y out of the paper, toward the camera.
Its origin is the tag centre.

Geometry: a tag36h11 is 10 x 10 cells: a white quiet zone of one cell, a black border of one
cell and 6 x 6 data cells. ``size_m`` everywhere in nao-lab is the edge of the black square
(8 cells), which is what the detector's corners span and what libapriltag calls the tag size.
"""

from __future__ import annotations

from functools import cache

import numpy as np

#: Number of codes in tag36h11 (valid IDs are 0 .. 586).
TAG36H11_CODE_COUNT: int = 587
#: Cells across the black square that the detector's corners span.
BLACK_SQUARE_CELLS: int = 8
#: Cells across the whole printed tag including the white quiet zone.
PRINTED_TAG_CELLS: int = 10
#: Printed edge (with quiet zone) over black-square edge.
PRINTED_OVER_SIZE: float = PRINTED_TAG_CELLS / BLACK_SQUARE_CELLS


def check_tag_id(tag_id: int) -> int:
    """Return ``tag_id`` if it is a valid tag36h11 ID.

    Raises:
        ValueError: The ID is outside 0 .. 586.
    """
    if not isinstance(tag_id, (int, np.integer)) or not 0 <= int(tag_id) < TAG36H11_CODE_COUNT:
        raise ValueError(f"tag36h11 IDs run from 0 to {TAG36H11_CODE_COUNT - 1}, got {tag_id!r}")
    return int(tag_id)


@cache
def _cells_cached(tag_id: int) -> bytes:
    import cv2  # imported here so that `import nao_lab.vision.tag36h11` stays light

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    # One pixel per cell, border of one black cell: an 8x8 image of the black square.
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, BLACK_SQUARE_CELLS, borderBits=1)
    data = (marker[1:-1, 1:-1] > 127).astype(np.uint8)
    # OpenCV's drawing is libapriltag's code rotated by 180 deg.
    data = np.rot90(data, 2)
    cells = np.ones((PRINTED_TAG_CELLS, PRINTED_TAG_CELLS), dtype=np.uint8)
    cells[1:-1, 1:-1] = 0
    cells[2:-2, 2:-2] = data
    return cells.tobytes()


def tag_cells(tag_id: int) -> np.ndarray:
    """The printed pattern of a tag as a 10 x 10 array of cells, 1 = white, 0 = black.

    Row 0 is the top of the upright print, column 0 its left side; the outer ring is the white
    quiet zone.

    Args:
        tag_id: tag36h11 ID, 0 .. 586.

    Returns:
        (10, 10) uint8 array (a fresh copy).
    """
    tag_id = check_tag_id(tag_id)
    return np.frombuffer(_cells_cached(tag_id), dtype=np.uint8).reshape(PRINTED_TAG_CELLS, PRINTED_TAG_CELLS).copy()


def tag_image(tag_id: int, pixels_per_cell: int = 10) -> np.ndarray:
    """A printable grayscale image of a tag with its quiet zone.

    Args:
        tag_id: tag36h11 ID.
        pixels_per_cell: Edge of one cell [px].

    Returns:
        (10 * pixels_per_cell, 10 * pixels_per_cell) uint8 image, 255 = white.
    """
    if pixels_per_cell < 1:
        raise ValueError(f"pixels_per_cell must be >= 1, got {pixels_per_cell}")
    cells = tag_cells(tag_id) * np.uint8(255)
    return np.kron(cells, np.ones((pixels_per_cell, pixels_per_cell), dtype=np.uint8))


def corners_in_tag_frame(size_m: float) -> np.ndarray:
    """The four detector corners in the tag frame, in the detector's order.

    Args:
        size_m: Edge of the black square [m].

    Returns:
        (4, 3) array [m]: bottom-left, bottom-right, top-right, top-left, all at z = 0.
    """
    half = 0.5 * size_m
    return np.array(
        [[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0], [-half, half, 0.0]],
        dtype=np.float64,
    )
