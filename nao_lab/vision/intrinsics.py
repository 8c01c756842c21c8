"""Camera intrinsics: camera matrix, lens distortion and image size, with their YAML file.

Pixel coordinates in nao-lab follow OpenCV: the centre of the top-left pixel is (0, 0), x to
the right, y down. The file format is OpenCV-style YAML with the keys OpenCV's calibration
samples use (``camera_matrix``, ``dist_coeffs``, ``image_size``), written as plain YAML lists so
that any YAML reader loads it; files written by ``cv2.FileStorage`` (``%YAML`` header, ``!!opencv-matrix``) are read too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.errors import ConfigError

#: Iteration criteria for cv2.undistortPoints. OpenCV's default runs 5 fixed iterations without
#: checking convergence, which leaves an error toward the image corners; iterate to 1e-10.
UNDISTORT_CRITERIA: tuple[int, int, float] = (3, 50, 1e-10)  # COUNT | EPS
#: rvec and tvec of points given in the camera frame (read-only: shared by every projection).
_NO_ROTATION_OR_TRANSLATION = np.zeros(3)
_NO_ROTATION_OR_TRANSLATION.flags.writeable = False


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics with OpenCV's distortion model.

    Attributes:
        camera_matrix: 3x3 matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] [px].
        dist_coeffs: OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]), float64.
        image_size: (width, height) [px].
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        matrix = np.asarray(self.camera_matrix, dtype=np.float64)
        dist = np.asarray(self.dist_coeffs, dtype=np.float64).reshape(-1)
        if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
            raise ValueError(f"camera_matrix must be a finite 3x3 matrix, got shape {matrix.shape}")
        if matrix[0, 0] <= 0 or matrix[1, 1] <= 0:
            raise ValueError("camera_matrix focal lengths fx, fy must be positive")
        if dist.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
            raise ValueError(f"dist_coeffs must have 0, 4, 5, 8, 12 or 14 finite values, got {dist.size}")
        width, height = (int(v) for v in self.image_size)
        if width <= 0 or height <= 0:
            raise ValueError(f"image_size must be positive (width, height), got {self.image_size}")
        object.__setattr__(self, "camera_matrix", matrix)
        object.__setattr__(self, "dist_coeffs", dist if dist.size else np.zeros(5))
        object.__setattr__(self, "image_size", (width, height))

    @classmethod
    def from_hfov(
        cls,
        image_size: tuple[int, int],
        hfov_deg: float,
        dist_coeffs: np.ndarray | list[float] | None = None,
        principal_point_px: tuple[float, float] | None = None,
    ) -> CameraIntrinsics:
        """Intrinsics of a camera with square pixels and a given horizontal field of view.

        Args:
            image_size: (width, height) [px].
            hfov_deg: Horizontal field of view of the undistorted pinhole [deg].
            dist_coeffs: OpenCV distortion coefficients; none by default.
            principal_point_px: (cx, cy) [px]; the image centre by default.
        """
        width, height = image_size
        focal_px = 0.5 * width / np.tan(0.5 * np.radians(hfov_deg))
        cx, cy = principal_point_px if principal_point_px is not None else ((width - 1) / 2, (height - 1) / 2)
        matrix = np.array([[focal_px, 0.0, cx], [0.0, focal_px, cy], [0.0, 0.0, 1.0]])
        return cls(matrix, np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, float), (width, height))

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view of the undistorted pinhole [deg]."""
        return float(np.degrees(2 * np.arctan(0.5 * self.image_size[0] / self.camera_matrix[0, 0])))

    def undistort_to_normalized(self, points_px: np.ndarray) -> np.ndarray:
        """Normalized undistorted image coordinates (x/z, y/z in the camera frame) of pixels.

        Args:
            points_px: (N, 2) pixel coordinates (OpenCV convention).

        Returns:
            (N, 2) float64 normalized coordinates.
        """
        import cv2

        points = np.ascontiguousarray(np.asarray(points_px, dtype=np.float64).reshape(-1, 1, 2))
        if points.shape[0] == 0:
            return np.zeros((0, 2))
        normalized = cv2.undistortPoints(points, self.camera_matrix, self.dist_coeffs, None, None, None, UNDISTORT_CRITERIA)
        return normalized.reshape(-1, 2)

    def project_camera_points(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixels of 3-D points given in the camera frame (x right, y down, z forward) [m].

        Args:
            points_camera: (N, 3) points [m], z > 0.

        Returns:
            (N, 2) distorted pixel coordinates.
        """
        import cv2

        points = np.ascontiguousarray(np.asarray(points_camera, dtype=np.float64).reshape(-1, 3))
        if points.shape[0] == 0:
            return np.zeros((0, 2))
        pixels, _ = cv2.projectPoints(points, _NO_ROTATION_OR_TRANSLATION, _NO_ROTATION_OR_TRANSLATION, self.camera_matrix, self.dist_coeffs)
        return pixels.reshape(-1, 2)

    def to_dict(self) -> dict[str, Any]:
        """The OpenCV-style mapping written to YAML."""
        return {
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.tolist(),
            "image_size": list(self.image_size),
        }

    @classmethod
    def from_dict(cls, data: Any, path: str | Path | None = None) -> CameraIntrinsics:
        """Parse the mapping of :meth:`to_dict`.

        Raises:
            ConfigError: A key is missing or malformed.
        """
        if not isinstance(data, dict):
            raise ConfigError("expected a mapping with camera_matrix, dist_coeffs, image_size", path)
        for key in ("camera_matrix", "dist_coeffs", "image_size"):
            if key not in data:
                raise ConfigError("missing key", path, key)
        try:
            image_size = tuple(int(v) for v in data["image_size"])
            if len(image_size) != 2:
                raise ValueError("image_size must be [width, height]")
            return cls(np.asarray(data["camera_matrix"], float), np.asarray(data["dist_coeffs"], float), image_size)  # type: ignore[arg-type]
        except (TypeError, ValueError) as error:
            raise ConfigError(str(error), path) from error


def _read_opencv_filestorage(path: Path) -> dict[str, Any]:
    import cv2

    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not storage.isOpened():
            raise ConfigError("OpenCV cannot read this file", path)
        data: dict[str, Any] = {}
        for key in ("camera_matrix", "dist_coeffs"):
            node = storage.getNode(key)
            if node.empty():
                raise ConfigError("missing key", path, key)
            data[key] = node.mat()
        size_node = storage.getNode("image_size")
        if not size_node.empty():
            if size_node.isSeq():
                data["image_size"] = [int(size_node.at(i).real()) for i in range(size_node.size())]
            else:
                data["image_size"] = [int(v) for v in size_node.mat().reshape(-1)]
        else:
            width, height = storage.getNode("image_width"), storage.getNode("image_height")
            if width.empty() or height.empty():
                raise ConfigError("missing key", path, "image_size")
            data["image_size"] = [int(width.real()), int(height.real())]
        return data
    finally:
        storage.release()


def load_intrinsics(path: str | Path) -> CameraIntrinsics:
    """Read an intrinsics YAML file.

    Raises:
        ConfigError: The file is missing, unreadable or malformed.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError("intrinsics file not found", path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"cannot read the file: {error}", path) from error
    if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
        return CameraIntrinsics.from_dict(_read_opencv_filestorage(path), path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ConfigError(f"not valid YAML: {error}", path) from error
    return CameraIntrinsics.from_dict(data, path)


def save_intrinsics(intrinsics: CameraIntrinsics, path: str | Path, extra: dict[str, Any] | None = None) -> None:
    """Write an intrinsics YAML file (with optional extra keys such as the RMS error)."""
    data = intrinsics.to_dict()
    if extra:
        data.update(extra)
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
