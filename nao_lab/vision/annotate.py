"""The annotated calibration image: markers found, a reprojected world grid, residual arrows, and the
mark in its PNG that says it is one."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from nao_lab.errors import ImageFormatError
from nao_lab.vision.calibration import FloorCalibration, residual_vectors_mm
from nao_lab.vision.detector import TagDetection
from nao_lab.vision.layout import MarkerLayout
from nao_lab.vision.png_text import read_text, with_text

#: Length of a residual arrow per millimetre of floor error [px/mm].
ARROW_PX_PER_MM = 40.0
#: Spacing of the reprojected world grid [m].
GRID_STEP_M = 0.1
#: PNG text keyword that marks an annotated calibration image. Its text is the source the
#: calibration was made from (``--camera 0``, ``--image floor.png``): the annotated image looks
#: like a camera's, and a calibration fitted to its drawn-over markers would be wrong.
ANNOTATED_PNG_KEYWORD = "nao-lab annotated calibration"


def annotate_calibration(image: np.ndarray, calibration: FloorCalibration, detections: Iterable[TagDetection], layout: MarkerLayout) -> np.ndarray:
    """A BGR copy of ``image`` with the calibration drawn on it.

    Green outlines: fit markers; orange: check markers; thin blue lines: the world grid every
    0.1 m reprojected through the calibration, with the X_W / Y_W axes in red / green; magenta
    arrows: residual at each corner, ``ARROW_PX_PER_MM`` px per mm of floor error.
    """
    import cv2

    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    fit_ids = {m.tag_id for m in layout.markers}
    detections = [d for d in detections if d.tag_id in layout.tag_ids]
    centers = np.array([m.center_m for m in layout.all_markers])
    x_min, y_min = centers.min(axis=0) - 0.2
    x_max, y_max = centers.max(axis=0) + 0.2
    samples = np.linspace(0.0, 1.0, 50)
    for x in np.arange(np.floor(x_min / GRID_STEP_M) * GRID_STEP_M, x_max + 1e-9, GRID_STEP_M):
        line = np.column_stack([np.full_like(samples, x), y_min + samples * (y_max - y_min), np.zeros_like(samples)])
        _polyline(canvas, calibration.world_to_image(line), (255, 120, 0), 1)
    for y in np.arange(np.floor(y_min / GRID_STEP_M) * GRID_STEP_M, y_max + 1e-9, GRID_STEP_M):
        line = np.column_stack([x_min + samples * (x_max - x_min), np.full_like(samples, y), np.zeros_like(samples)])
        _polyline(canvas, calibration.world_to_image(line), (255, 120, 0), 1)
    axis = np.linspace(0.0, 0.3, 20)
    _polyline(canvas, calibration.world_to_image(np.column_stack([axis, 0 * axis, 0 * axis])), (0, 0, 255), 3)
    _polyline(canvas, calibration.world_to_image(np.column_stack([0 * axis, axis, 0 * axis])), (0, 200, 0), 3)
    for detection in detections:
        color = (0, 220, 0) if detection.tag_id in fit_ids else (0, 160, 255)
        cv2.polylines(canvas, [np.round(detection.corners_px).astype(np.int32)], True, color, 2, cv2.LINE_AA)
        x, y = detection.center_px
        cv2.putText(canvas, str(detection.tag_id), (int(x) - 10, int(y) - 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, color, 2, cv2.LINE_AA)
    for _, corners_px, errors_mm in residual_vectors_mm(calibration, detections, layout):
        for corner, error in zip(corners_px, errors_mm):
            # Draw the error in image directions: map a point displaced by the error on the floor.
            floor = calibration.image_to_floor(corner[None])[0]
            tip_floor = floor + error / 1000.0 * ARROW_PX_PER_MM * _mm_per_px(calibration, corner)
            tip = calibration.world_to_image(np.array([[tip_floor[0], tip_floor[1], 0.0]]))[0]
            cv2.arrowedLine(canvas, _point(corner), _point(tip), (255, 0, 255), 2, cv2.LINE_AA, tipLength=0.3)
    lines = [
        f"{'pose' if calibration.has_pose else 'homography'} calibration, markers {list(calibration.markers_used)}",
        f"residual {calibration.rms_mm:.2f} mm RMS, {calibration.max_mm:.2f} mm max (arrows x{ARROW_PX_PER_MM:g} px/mm)",
    ]
    if calibration.check_rms_mm is not None:
        lines.append(f"check markers {calibration.check_rms_mm:.2f} mm RMS, {calibration.check_max_mm:.2f} mm max")
    for row, text in enumerate(lines):
        origin = (20, 40 + 36 * row)
        cv2.putText(canvas, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.9, (0, 0, 0), 5, cv2.LINE_AA)
        cv2.putText(canvas, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 255), 2, cv2.LINE_AA)
    return canvas


def annotated_png(canvas: np.ndarray, made_from: str) -> bytes:
    """The PNG file of an annotated calibration image, marked as one (made from ``made_from``)."""
    import cv2

    ok, encoded = cv2.imencode(".png", canvas, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise ImageFormatError("cannot encode the annotated image as PNG", shape=canvas.shape, dtype=str(canvas.dtype))
    return with_text(encoded.tobytes(), ANNOTATED_PNG_KEYWORD, made_from)


def annotated_from(path: str | Path) -> str | None:
    """The source an annotated calibration image at ``path`` was made from, or None when the
    file is not one."""
    return read_text(path).get(ANNOTATED_PNG_KEYWORD)


def _mm_per_px(calibration: FloorCalibration, pixel: np.ndarray) -> float:
    # Local scale of the floor at this pixel, so that arrows are ARROW_PX_PER_MM long per mm.
    a, b = calibration.image_to_floor(np.array([pixel, pixel + [1.0, 0.0]]))
    return float(np.linalg.norm(b - a)) * 1000.0


def _point(xy: np.ndarray) -> tuple[int, int]:
    return int(round(float(xy[0]))), int(round(float(xy[1])))


def _polyline(canvas: np.ndarray, points_px: np.ndarray, color: tuple[int, int, int], thickness: int) -> None:
    import cv2

    height, width = canvas.shape[:2]
    finite = np.all(np.isfinite(points_px), axis=1) & (np.abs(points_px) < 4 * max(width, height)).all(axis=1)
    if finite.sum() >= 2:
        cv2.polylines(canvas, [np.round(points_px[finite]).astype(np.int32)], False, color, thickness, cv2.LINE_AA)
