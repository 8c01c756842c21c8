"""A posed pinhole camera: intrinsics plus the camera's pose in the world.

Frames: the camera frame is OpenCV's (x right, y down, z forward along the optical axis); the
world frame W has Z_W up and its origin on the floor. ``transform_camera_to_world`` maps camera
coordinates to world coordinates.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.errors import ConfigError
from nao_lab.math.rotations import rigid_inverse
from nao_lab.vision.intrinsics import CameraIntrinsics
from nao_lab.vision.resources import read_config_text
from nao_lab.yaml_io import read_yaml

#: Shipped description of the default camera (a Logitech 4K PRO in its 1920x1080 mode).
DEFAULT_CAMERA_RESOURCE = "camera/logitech_4k_pro_1080p.yaml"


#: The world's up direction, Z_W (the default "up" of :func:`look_at`).
Z_UP = (0.0, 0.0, 1.0)


def look_at(position_m: np.ndarray, target_m: np.ndarray, up: np.ndarray | tuple[float, float, float] = Z_UP) -> np.ndarray:
    """Pose of a camera at ``position_m`` whose optical axis points at ``target_m`` (no roll).

    Args:
        position_m: Camera centre in the world [m].
        target_m: Point the optical axis passes through [m].
        up: World direction that appears "up" in the image.

    Returns:
        4x4 ``transform_camera_to_world``.

    Raises:
        ValueError: The axis is parallel to ``up`` or the target is the position.
    """
    position = np.asarray(position_m, dtype=np.float64)
    forward = np.asarray(target_m, dtype=np.float64) - position
    if np.linalg.norm(forward) < 1e-9:
        raise ValueError("look_at target coincides with the camera position")
    z_axis = forward / np.linalg.norm(forward)
    x_axis = np.cross(z_axis, np.asarray(up, dtype=float))
    if np.linalg.norm(x_axis) < 1e-9:
        raise ValueError("look_at: the optical axis is parallel to the up direction; give another up vector")
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    transform = np.eye(4)
    transform[:3, 0], transform[:3, 1], transform[:3, 2], transform[:3, 3] = x_axis, y_axis, z_axis, position
    return transform


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics and pose of a camera.

    Attributes:
        intrinsics: Camera matrix, distortion, image size.
        transform_camera_to_world: 4x4 pose of the camera frame in the world.
        name: Human-readable description.
    """

    intrinsics: CameraIntrinsics
    transform_camera_to_world: np.ndarray
    name: str = "camera"

    def __post_init__(self) -> None:
        transform = np.asarray(self.transform_camera_to_world, dtype=np.float64)
        if transform.shape != (4, 4):
            raise ValueError(f"transform_camera_to_world must be 4x4, got {transform.shape}")
        object.__setattr__(self, "transform_camera_to_world", transform)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return self.intrinsics.image_size

    @functools.cached_property
    def transform_world_to_camera(self) -> np.ndarray:
        """4x4 inverse of ``transform_camera_to_world`` (computed once: every projection uses it; read-only)."""
        inverse = rigid_inverse(self.transform_camera_to_world)
        inverse.flags.writeable = False
        return inverse

    @property
    def position_in_world_m(self) -> np.ndarray:
        """Camera centre in the world [m]."""
        return self.transform_camera_to_world[:3, 3].copy()

    def world_to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points [m] in the camera frame [m]."""
        transform = self.transform_world_to_camera
        points = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        return points @ transform[:3, :3].T + transform[:3, 3]

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Pixels (OpenCV convention, with distortion) of (N, 3) world points [m]."""
        return self.intrinsics.project_camera_points(self.world_to_camera(points_world))

    def pixels_to_plane(self, points_px: np.ndarray, height_m: float = 0.0) -> np.ndarray:
        """Intersect the rays of pixels with the horizontal plane Z_W = ``height_m``.

        Args:
            points_px: (N, 2) pixels.
            height_m: Height of the plane above the floor [m].

        Returns:
            (N, 3) world points [m]; NaN where the ray does not reach the plane in front.
        """
        normalized = self.intrinsics.undistort_to_normalized(points_px)
        return rays_to_plane(normalized, self.transform_camera_to_world, height_m)


def rays_to_plane(normalized: np.ndarray, transform_camera_to_world: np.ndarray, height_m: float) -> np.ndarray:
    """Intersect camera rays (normalized image coordinates) with the plane Z_W = ``height_m``.

    Args:
        normalized: (N, 2) undistorted normalized image coordinates.
        transform_camera_to_world: 4x4 camera pose.
        height_m: Plane height [m].

    Returns:
        (N, 3) world points [m], NaN for rays parallel to or pointing away from the plane.
    """
    normalized = np.asarray(normalized, dtype=np.float64).reshape(-1, 2)
    rays_camera = np.column_stack([normalized, np.ones(len(normalized))])
    rotation = transform_camera_to_world[:3, :3]
    origin = transform_camera_to_world[:3, 3]
    rays_world = rays_camera @ rotation.T
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = (height_m - origin[2]) / rays_world[:, 2]
    scale[~(scale > 0)] = np.nan
    return origin + rays_world * scale[:, None]


def camera_from_dict(data: Any, path: str | Path | None = None) -> PinholeCamera:
    """Build a camera from its description.

    The mapping has ``image_size`` [w, h], either ``hfov_deg`` or ``camera_matrix``, optional
    ``dist_coeffs`` and ``principal_point_px``, ``position_m`` [x, y, z] and ``look_at_m``
    [x, y, z], and an optional ``name``.

    Raises:
        ConfigError: A field is missing or malformed.
    """
    if not isinstance(data, dict):
        raise ConfigError("a camera description must be a mapping", path)
    try:
        image_size = tuple(int(v) for v in data["image_size"])
        if "camera_matrix" in data:
            intrinsics = CameraIntrinsics(np.asarray(data["camera_matrix"], float), np.asarray(data.get("dist_coeffs", []), float), image_size)  # type: ignore[arg-type]
        else:
            principal = data.get("principal_point_px")
            intrinsics = CameraIntrinsics.from_hfov(
                image_size,  # type: ignore[arg-type]
                float(data["hfov_deg"]),
                data.get("dist_coeffs"),
                None if principal is None else (float(principal[0]), float(principal[1])),
            )
        transform = look_at(np.asarray(data["position_m"], float), np.asarray(data["look_at_m"], float))
    except KeyError as error:
        raise ConfigError("missing field", path, str(error.args[0])) from error
    except (TypeError, ValueError, IndexError) as error:
        raise ConfigError(str(error), path) from error
    return PinholeCamera(intrinsics, transform, str(data.get("name", "camera")))


def load_camera(path: str | Path) -> PinholeCamera:
    """Read a camera description YAML file (see :func:`camera_from_dict`).

    Raises:
        ConfigError: The file is missing or malformed.
    """
    path = Path(path)
    return camera_from_dict(read_yaml(path, "camera description"), path)


def default_camera() -> PinholeCamera:
    """The default synthetic camera: a Logitech 4K PRO at 1920x1080, ~78 deg HFOV, 1.5 m up."""
    return camera_from_dict(yaml.safe_load(read_config_text(DEFAULT_CAMERA_RESOURCE)), DEFAULT_CAMERA_RESOURCE)
