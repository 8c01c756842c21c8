"""Sole pose (x, y, yaw) in the world from a foot tag's detected corners. Pure geometry.

The corners are mapped to the world through the calibration, either onto the tag's own plane
(Z_W = tag height, needs the camera pose) or onto the floor (homography only, with parallax).
An ideal square of the tag's size is then fitted to them (2-D rigid least squares), which
gives the tag centre and heading; the known mounting turns that into the sole pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.vision.calibration import FloorCalibration
from nao_lab.vision.feet import FootTag
from nao_lab.vision.tag36h11 import corners_in_tag_frame

#: Ways to map tag corners to the world.
METHODS = ("plane", "floor")


@dataclass(frozen=True)
class FootPose:
    """A sole pose measured from its tag.

    Attributes:
        x_m: Sole x in the world [m].
        y_m: Sole y in the world [m].
        yaw_rad: Sole heading from X_W [rad].
        tag_center_m: (x, y) of the tag centre in the world [m].
        fit_error_mm: RMS distance of the mapped corners from the fitted square [mm]
            (large when the foot is not flat or the tag is misdetected).
        reprojection_error_px: RMS pixel distance of the fitted square's corners, projected
            back, from the detected corners [px].
    """

    x_m: float
    y_m: float
    yaw_rad: float
    tag_center_m: np.ndarray
    fit_error_mm: float
    reprojection_error_px: float


def fit_square(points_xy_m: np.ndarray, size_m: float) -> tuple[np.ndarray, float, float]:
    """Rigid 2-D fit of a square tag (detector corner order) to four mapped corners.

    Args:
        points_xy_m: (4, 2) corners in the world [m], detector order.
        size_m: Edge of the tag's black square [m].

    Returns:
        (centre (2,) [m], yaw [rad] of the tag's x axis from X_W, RMS residual [m]).
    """
    model = corners_in_tag_frame(size_m)[:, :2]
    points = np.asarray(points_xy_m, dtype=np.float64).reshape(4, 2)
    centroid = points.mean(axis=0)
    centred = points - centroid
    # The model is centred on the origin: the optimal rotation angle has a closed form.
    cross = float(np.sum(model[:, 0] * centred[:, 1] - model[:, 1] * centred[:, 0]))
    dot = float(np.sum(model[:, 0] * centred[:, 0] + model[:, 1] * centred[:, 1]))
    yaw = math.atan2(cross, dot)
    rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    residual = centred - model @ rotation.T
    return centroid, yaw, float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))


def foot_pose_from_corners(corners_px: np.ndarray, foot: FootTag, calibration: FloorCalibration, method: str = "plane") -> FootPose:
    """Sole pose from the detected corners of its tag.

    Args:
        corners_px: (4, 2) detected corners (OpenCV pixels, detector order).
        foot: The foot's tag and mounting.
        calibration: The floor calibration.
        method: "plane" (corners on the tag's plane, needs the camera pose) or "floor"
            (floor homography; ignores the tag height).

    Returns:
        The pose and its quality numbers.

    Raises:
        ValueError: Unknown method.
        CalibrationError: "plane" with a calibration that has no camera pose.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    height_m = foot.height_m if method == "plane" else 0.0
    if method == "plane":
        plane_points = calibration.image_to_plane(corners_px, height_m)
    else:
        plane_points = calibration.image_to_floor(corners_px)
    if not np.all(np.isfinite(plane_points)):
        nan = float("nan")
        return FootPose(nan, nan, nan, np.full(2, nan), nan, nan)
    center, tag_yaw, residual_m = fit_square(plane_points, foot.size_m)
    x_m, y_m, yaw_rad = foot.sole_pose_from_tag(center, tag_yaw)
    # Reproject the fitted square to judge the detection in pixels.
    model = corners_in_tag_frame(foot.size_m)
    rotation = np.array([[math.cos(tag_yaw), -math.sin(tag_yaw)], [math.sin(tag_yaw), math.cos(tag_yaw)]])
    fitted = np.column_stack([model[:, :2] @ rotation.T + center, np.full(4, height_m)])
    reprojected = calibration.world_to_image(fitted)
    reprojection_px = float(np.sqrt(np.mean(np.sum((reprojected - np.asarray(corners_px)) ** 2, axis=1))))
    return FootPose(x_m, y_m, yaw_rad, center, 1000.0 * residual_m, reprojection_px)
