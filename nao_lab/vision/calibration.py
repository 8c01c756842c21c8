"""Floor calibration: the image-to-floor mapping from tag36h11 reference markers.

Two results, depending on what is known about the camera:

* **Homography only** (no intrinsics): a plane-to-image homography fitted to the markers'
  corners. It maps pixels to the floor (Z_W = 0) exactly, but a foot tag 45 mm above the floor
  lands where its ray meets the floor: the parallax error is ``h / (H - h)`` times the tag's
  horizontal distance from the camera (~30 mm in the default set-up). Lens distortion is not
  modelled either.
* **Full camera pose** (with intrinsics from ``nao-lab calibrate-intrinsics``): the pixels are
  undistorted and the camera pose is solved (planar PnP, IPPE then Levenberg-Marquardt), so a
  point can be intersected with any horizontal plane, e.g. a foot tag's own plane.

The homography is stored in the same form for both: it maps floor points (x, y, 1) [m] to
*undistorted* pixels (pixels of an ideal camera with the same camera matrix); without
intrinsics the camera matrix is the identity and undistorted pixels are the raw ones.

A calibration carries the marker layout it was fitted to (``layout``, hashed in
``layout_sha256``): a trial's checklist, overlays and log, and a replay through it, take their
markers from it (:func:`calibration_layout`).

All pixel coordinates follow OpenCV's convention (see :mod:`nao_lab.vision.detector`).
"""

from __future__ import annotations

import datetime as _dt
import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.errors import CalibrationError, ConfigError
from nao_lab.math.rotations import rigid_inverse
from nao_lab.vision.camera_model import rays_to_plane
from nao_lab.vision.detector import TagDetection
from nao_lab.vision.intrinsics import UNDISTORT_CRITERIA, CameraIntrinsics
from nao_lab.vision.layout import MIN_FIT_MARKERS, MIN_SPREAD_RATIO, MarkerLayout, default_layout, layout_from_dict, spread_ratio
from nao_lab.vision.resources import read_config_text

#: Version of the calibration file format written by this nao-lab.
CALIBRATION_FORMAT_VERSION = 1
#: Default refusal threshold on the RMS residual at the fit markers [mm].
DEFAULT_MAX_RMS_MM = 2.0
#: Shipped calibration of the default synthetic camera.
DEFAULT_CALIBRATION_RESOURCE = "calibration/default_synthetic.yaml"
#: The shipped calibration of a camera that sees the rendered robot's feet: 2 m above the
#: walking path's end, looking straight down, the robot walking toward it. From behind or beside
#: the robot (the synthetic camera's oblique pose, or above the path's middle) its near hand or
#: its head lies over the tags once it has walked past the camera.
RENDERED_BODY_CALIBRATION_RESOURCE = "calibration/rendered_overhead.yaml"
#: Where a camera's intrinsics come from, for the messages that ask for them.
INTRINSICS_SOURCES = (
    "the shipped configs/camera/logitech_4k_pro_1080p_intrinsics.yaml (the synthetic camera's: a Logitech 4K PRO at 1920x1080, 78 deg), "
    "or your camera's from nao-lab calibrate-intrinsics FOLDER (chessboard images)"
)


@dataclass(frozen=True)
class FloorCalibration:
    """The mapping between image and world of one fixed camera.

    Attributes:
        image_size: (width, height) of the calibrated images [px].
        homography_floor_to_image: 3x3 map of floor (x, y, 1) [m] to undistorted pixels.
        camera_matrix: 3x3 intrinsics, or None for a homography-only calibration.
        dist_coeffs: Distortion coefficients, or None.
        transform_world_to_camera: 4x4 camera pose (world to OpenCV camera frame), or None.
        layout_sha256: Hash of the marker layout it was fitted to.
        markers_used: IDs of the fit markers seen.
        layout: The marker layout it was fitted to, or None (a file from before calibrations
            carried their layout: see :func:`calibration_layout`).
        rms_mm: RMS residual at the fit markers' corners, on the floor [mm].
        max_mm: Largest residual at the fit markers' corners [mm].
        check_rms_mm: RMS error at the check markers' corners [mm], None without check markers.
        check_max_mm: Largest error at the check markers' corners [mm].
        created: ISO-8601 UTC time of the calibration.
        source: Description of the image(s) used.
        intrinsics_estimated: The camera matrix was estimated from the markers' homography
            (square pixels, centred principal point, no distortion), not given.
    """

    image_size: tuple[int, int]
    homography_floor_to_image: np.ndarray
    camera_matrix: np.ndarray | None = None
    dist_coeffs: np.ndarray | None = None
    transform_world_to_camera: np.ndarray | None = None
    layout_sha256: str = ""
    markers_used: tuple[int, ...] = ()
    layout: MarkerLayout | None = None
    rms_mm: float = float("nan")
    max_mm: float = float("nan")
    check_rms_mm: float | None = None
    check_max_mm: float | None = None
    created: str = ""
    source: str = ""
    intrinsics_estimated: bool = False
    _homography_image_to_floor: np.ndarray = field(default=None, repr=False, compare=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        homography = np.asarray(self.homography_floor_to_image, dtype=np.float64)
        object.__setattr__(self, "homography_floor_to_image", homography)
        object.__setattr__(self, "_homography_image_to_floor", np.linalg.inv(homography))

    @property
    def has_pose(self) -> bool:
        """Whether the camera pose (and intrinsics) are known: tags can be put on their own plane."""
        return self.transform_world_to_camera is not None and self.camera_matrix is not None

    @functools.cached_property
    def transform_camera_to_world(self) -> np.ndarray | None:
        """4x4 camera pose in the world, or None (computed once: every foot's pose uses it; read-only)."""
        if self.transform_world_to_camera is None:
            return None
        transform = rigid_inverse(self.transform_world_to_camera)
        transform.flags.writeable = False
        return transform

    @functools.cached_property
    def _rotation_vector_world_to_camera(self) -> np.ndarray:
        """Rodrigues vector of the world-to-camera rotation, for ``cv2.projectPoints`` (needs the pose)."""
        import cv2

        assert self.transform_world_to_camera is not None
        rvec, _ = cv2.Rodrigues(self.transform_world_to_camera[:3, :3])
        rvec.flags.writeable = False
        return rvec

    @property
    def camera_position_in_world_m(self) -> np.ndarray | None:
        """Camera centre in the world [m], or None."""
        transform = self.transform_camera_to_world
        return None if transform is None else transform[:3, 3]

    def check_image_size(self, image_size: tuple[int, int]) -> None:
        """Refuse images whose size differs from the calibrated one.

        Raises:
            CalibrationError: The sizes differ.
        """
        if tuple(image_size) != tuple(self.image_size):
            raise CalibrationError(
                f"image size {image_size[0]}x{image_size[1]} differs from the calibrated "
                f"{self.image_size[0]}x{self.image_size[1]}: use the camera mode that was calibrated, or re-run nao-lab calibrate"
            )

    def undistort_px(self, points_px: np.ndarray) -> np.ndarray:
        """(N, 2) undistorted pixels of (N, 2) pixels (identity without intrinsics)."""
        points = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        if self.camera_matrix is None or self.dist_coeffs is None or len(points) == 0:
            return points.copy()
        import cv2

        undistorted = cv2.undistortPoints(
            np.ascontiguousarray(points.reshape(-1, 1, 2)), self.camera_matrix, self.dist_coeffs, None, None, self.camera_matrix, UNDISTORT_CRITERIA
        )
        return undistorted.reshape(-1, 2)

    def image_to_floor(self, points_px: np.ndarray) -> np.ndarray:
        """Floor points (x, y) [m] where the rays of (N, 2) pixels meet Z_W = 0."""
        undistorted = self.undistort_px(points_px)
        homogeneous = np.column_stack([undistorted, np.ones(len(undistorted))]) @ self._homography_image_to_floor.T
        return homogeneous[:, :2] / homogeneous[:, 2:3]

    def image_to_plane(self, points_px: np.ndarray, height_m: float) -> np.ndarray:
        """Points (x, y) [m] where the rays of (N, 2) pixels meet the plane Z_W = ``height_m``.

        Raises:
            CalibrationError: ``height_m`` is not 0 and the calibration has no camera pose.
        """
        if height_m == 0.0 and not self.has_pose:
            return self.image_to_floor(points_px)
        if not self.has_pose:
            raise CalibrationError(
                "this calibration has no camera pose (a floor homography alone); it maps pixels to the floor only: "
                "re-run nao-lab calibrate without --homography-only, and it solves the pose"
            )
        assert self.camera_matrix is not None  # for type checkers; has_pose checked it
        undistorted = self.undistort_px(points_px)
        normalized = (undistorted - self.camera_matrix[:2, 2]) / np.diag(self.camera_matrix)[:2]
        return rays_to_plane(normalized, self.transform_camera_to_world, height_m)[:, :2]  # type: ignore[arg-type]

    def world_to_image(self, points_world: np.ndarray) -> np.ndarray:
        """Pixels of (N, 3) world points [m] (with distortion when intrinsics are known).

        Without a pose only floor points (z = 0) can be mapped; z is ignored then.
        """
        points = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        if self.has_pose:
            import cv2

            assert self.transform_world_to_camera is not None and self.camera_matrix is not None
            translation = self.transform_world_to_camera[:3, 3]
            pixels, _ = cv2.projectPoints(
                np.ascontiguousarray(points), self._rotation_vector_world_to_camera, translation, self.camera_matrix, self.dist_coeffs
            )
            return pixels.reshape(-1, 2)
        homogeneous = np.column_stack([points[:, :2], np.ones(len(points))]) @ self.homography_floor_to_image.T
        return homogeneous[:, :2] / homogeneous[:, 2:3]

    def check_layout(self, layout: MarkerLayout, calibration_file: str = "") -> None:
        """Refuse a calibration made with another marker layout.

        Args:
            calibration_file: The calibration's file, named in the message.

        Raises:
            CalibrationError: The layout hashes differ.
        """
        if self.layout_sha256 and self.layout_sha256 != layout.sha256():
            calibration = f"the calibration {calibration_file}" if calibration_file else "the calibration"
            raise CalibrationError(
                f"{calibration} was made with another marker layout than {layout.source}: layout sha256 {layout.sha256()}, "
                f"the calibration's layout_sha256 {self.layout_sha256}; give the layout it was made from, or re-run nao-lab calibrate with this one"
            )

    def to_dict(self) -> dict[str, Any]:
        """The YAML mapping of the calibration."""

        def matrix(value: np.ndarray | None) -> Any:
            return None if value is None else np.asarray(value).tolist()

        return {
            "format_version": CALIBRATION_FORMAT_VERSION,
            "created": self.created,
            "source": self.source,
            "image_size": list(self.image_size),
            "camera_matrix": matrix(self.camera_matrix),
            "dist_coeffs": matrix(self.dist_coeffs),
            "homography_floor_to_image": matrix(self.homography_floor_to_image),
            "transform_world_to_camera": matrix(self.transform_world_to_camera),
            "intrinsics_estimated": self.intrinsics_estimated,
            "layout_sha256": self.layout_sha256,
            "markers_used": list(self.markers_used),
            "residual_rms_mm": _round(self.rms_mm),
            "residual_max_mm": _round(self.max_mm),
            "check_rms_mm": None if self.check_rms_mm is None else _round(self.check_rms_mm),
            "check_max_mm": None if self.check_max_mm is None else _round(self.check_max_mm),
            # the markers themselves: the file alone tells a trial (and a replay) where they are
            "layout": None if self.layout is None else self.layout.to_dict(),
        }

    def summary(self) -> dict[str, Any]:
        """Numbers worth printing: method, residuals, markers, camera position."""
        position = self.camera_position_in_world_m
        return {
            "method": ("pose (estimated focal length)" if self.intrinsics_estimated else "pose") if self.has_pose else "homography",
            "image_size": list(self.image_size),
            "markers_used": list(self.markers_used),
            "residual_rms_mm": _round(self.rms_mm),
            "residual_max_mm": _round(self.max_mm),
            "check_rms_mm": None if self.check_rms_mm is None else _round(self.check_rms_mm),
            "check_max_mm": None if self.check_max_mm is None else _round(self.check_max_mm),
            "camera_position_m": None if position is None else [round(float(v), 4) for v in position],
        }


def _round(value: float) -> float:
    return float(round(value, 4)) if math.isfinite(value) else float("nan")


def _matrix(data: dict[str, Any], key: str, shape: tuple[int, ...] | None, optional: bool, path: str) -> np.ndarray | None:
    if key not in data:
        raise CalibrationError(f"corrupt calibration file {path}: missing key '{key}'; re-run nao-lab calibrate")
    value = data[key]
    if value is None:
        if optional:
            return None
        raise CalibrationError(f"corrupt calibration file {path}: '{key}' is empty; re-run nao-lab calibrate")
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise CalibrationError(f"corrupt calibration file {path}: '{key}' is not numeric ({error})") from error
    if shape is not None and array.shape != shape:
        raise CalibrationError(f"corrupt calibration file {path}: '{key}' has shape {array.shape}, expected {shape}")
    if not np.all(np.isfinite(array)):
        raise CalibrationError(f"corrupt calibration file {path}: '{key}' has non-finite values")
    return array


def calibration_from_dict(data: Any, path: str = "<memory>") -> FloorCalibration:
    """Validate and build a calibration from its YAML mapping.

    Raises:
        CalibrationError: The content is corrupt, inconsistent or of another format version (stale).
    """
    if not isinstance(data, dict):
        raise CalibrationError(f"corrupt calibration file {path}: expected a mapping; re-run nao-lab calibrate")
    version = data.get("format_version")
    if version != CALIBRATION_FORMAT_VERSION:
        raise CalibrationError(
            f"stale calibration file {path}: format version {version!r}, this nao-lab reads version {CALIBRATION_FORMAT_VERSION}; re-run nao-lab calibrate"
        )
    size = data.get("image_size")
    if not isinstance(size, list) or len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size):
        raise CalibrationError(f"corrupt calibration file {path}: image_size must be [width, height] in pixels, got {size!r}")
    homography = _matrix(data, "homography_floor_to_image", (3, 3), False, path)
    camera_matrix = _matrix(data, "camera_matrix", (3, 3), True, path)
    dist = _matrix(data, "dist_coeffs", None, True, path)
    pose = _matrix(data, "transform_world_to_camera", (4, 4), True, path)
    assert homography is not None
    if abs(np.linalg.det(homography)) < 1e-12:
        raise CalibrationError(f"corrupt calibration file {path}: the homography is singular")
    if (camera_matrix is None) != (dist is None) or (pose is not None and camera_matrix is None):
        raise CalibrationError(f"corrupt calibration file {path}: camera_matrix, dist_coeffs and the pose must be given together")
    if pose is not None:
        assert camera_matrix is not None
        rotation = pose[:3, :3]
        if np.abs(rotation @ rotation.T - np.eye(3)).max() > 1e-6 or np.abs(pose[3] - [0, 0, 0, 1]).max() > 1e-9:
            raise CalibrationError(f"corrupt calibration file {path}: transform_world_to_camera is not a rigid transform")
        expected = camera_matrix @ pose[:3, [0, 1, 3]]
        if np.abs(expected / expected[2, 2] - homography / homography[2, 2]).max() > 1e-6 * np.abs(expected / expected[2, 2]).max():
            raise CalibrationError(f"corrupt calibration file {path}: the homography does not match the camera pose (edited by hand?)")
    layout = _carried_layout(data, path)
    try:
        return FloorCalibration(
            image_size=(int(size[0]), int(size[1])),
            homography_floor_to_image=homography,
            camera_matrix=camera_matrix,
            dist_coeffs=None if dist is None else dist.reshape(-1),
            transform_world_to_camera=pose,
            layout_sha256=str(data.get("layout_sha256", "")),
            markers_used=tuple(int(v) for v in data.get("markers_used", []) or []),
            layout=layout,
            rms_mm=float(data.get("residual_rms_mm", float("nan"))),
            max_mm=float(data.get("residual_max_mm", float("nan"))),
            check_rms_mm=None if data.get("check_rms_mm") is None else float(data["check_rms_mm"]),
            check_max_mm=None if data.get("check_max_mm") is None else float(data["check_max_mm"]),
            created=str(data.get("created", "")),
            source=str(data.get("source", "")),
            intrinsics_estimated=bool(data.get("intrinsics_estimated", False)),
        )
    except (TypeError, ValueError) as error:
        raise CalibrationError(f"corrupt calibration file {path}: {error}") from error


def _carried_layout(data: dict[str, Any], path: str) -> MarkerLayout | None:
    """The marker layout a calibration file carries (None in files from before they did)."""
    if data.get("layout") is None:
        return None
    try:
        layout = layout_from_dict(data["layout"])
    except ConfigError as error:
        raise CalibrationError(f"corrupt calibration file {path}: its layout: {error}; re-run nao-lab calibrate") from None
    if str(data.get("layout_sha256", "")) != layout.sha256():
        raise CalibrationError(f"corrupt calibration file {path}: its layout does not match its layout_sha256 (edited by hand?); re-run nao-lab calibrate")
    return replace(layout, source=f"the layout in {path}")


def calibration_layout(
    calibration: FloorCalibration, calibration_file: str, given: MarkerLayout | None = None, known: Sequence[MarkerLayout] = ()
) -> MarkerLayout:
    """The marker layout ``calibration`` was made from: the one a trial's checklist, overlays and
    log use, and a replay through it.

    ``given`` (a lab's ``--layout`` or ``vision.layout``) must be that layout. Else the layout the
    calibration carries; else the first of ``known`` (a trial's logged layout, say) and the
    shipped layout whose hash is the calibration's. A calibration without a layout hash (made by
    hand) takes the shipped layout.

    Args:
        calibration_file: The calibration's file, named in the messages.

    Raises:
        CalibrationError: ``given`` is another layout (its hash is not the calibration's), or
            the calibration does not carry its layout and none known has its hash.
    """
    if given is not None:
        calibration.check_layout(given, calibration_file)
        return given
    if calibration.layout is not None:
        return calibration.layout
    shipped = default_layout()
    if not calibration.layout_sha256:
        return shipped
    for layout in (*known, shipped):
        if layout.sha256() == calibration.layout_sha256:
            return layout
    raise CalibrationError(
        f"the calibration {calibration_file} was made from a marker layout (layout_sha256 {calibration.layout_sha256}) that it does not carry "
        f"and that is not the shipped one ({shipped.sha256()}): give that layout with --layout FILE (or vision.layout in the config), or re-run nao-lab calibrate"
    )


def load_calibration(path: str | Path) -> FloorCalibration:
    """Read a calibration YAML file.

    Raises:
        CalibrationError: Missing, unreadable, corrupt or stale file.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"calibration file {path} not found; create it with nao-lab calibrate")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise CalibrationError(f"corrupt calibration file {path}: not readable YAML ({error})") from error
    return calibration_from_dict(data, str(path))


def save_calibration(calibration: FloorCalibration, path: str | Path) -> None:
    """Write a calibration YAML file."""
    header = "# nao-lab floor calibration (written by nao-lab calibrate)\n"
    Path(path).write_text(header + yaml.safe_dump(calibration.to_dict(), sort_keys=False, default_flow_style=None))


def default_calibration(resource: str = DEFAULT_CALIBRATION_RESOURCE) -> FloorCalibration:
    """A shipped calibration (with the default layout): by default the synthetic camera's."""
    return calibration_from_dict(yaml.safe_load(read_config_text(resource)), resource)


@dataclass(frozen=True)
class Correspondences:
    """Marker corners seen in an image, paired with their world positions.

    Attributes:
        tag_ids: (N,) ID of the marker of each corner.
        world_xy_m: (N, 2) floor positions [m].
        image_px: (N, 2) detected pixels.
    """

    tag_ids: np.ndarray
    world_xy_m: np.ndarray
    image_px: np.ndarray


def match_markers(detections: Iterable[TagDetection], layout: MarkerLayout) -> tuple[Correspondences, Correspondences]:
    """Pair detected corners with the layout's fit and check markers (other IDs are ignored)."""
    fit: list[tuple[int, np.ndarray, np.ndarray]] = []
    check: list[tuple[int, np.ndarray, np.ndarray]] = []
    fit_ids = {m.tag_id for m in layout.markers}
    check_ids = {m.tag_id for m in layout.check_markers}
    for detection in detections:
        if detection.tag_id in fit_ids or detection.tag_id in check_ids:
            marker = layout.marker(detection.tag_id)
            target = fit if detection.tag_id in fit_ids else check
            target.append((detection.tag_id, marker.corners_in_world()[:, :2], detection.corners_px))

    def pack(items: list[tuple[int, np.ndarray, np.ndarray]]) -> Correspondences:
        if not items:
            return Correspondences(np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)))
        return Correspondences(
            np.repeat([i for i, _, _ in items], 4),
            np.vstack([w for _, w, _ in items]),
            np.vstack([p for _, _, p in items]),
        )

    return pack(fit), pack(check)


def _errors_mm(calibration: FloorCalibration, data: Correspondences) -> np.ndarray:
    if len(data.image_px) == 0:
        return np.zeros(0)
    floor = calibration.image_to_floor(data.image_px)
    return 1000.0 * np.linalg.norm(floor - data.world_xy_m, axis=1)


def estimate_intrinsics_from_homography(homography_floor_to_image: np.ndarray, image_size: tuple[int, int]) -> CameraIntrinsics:
    """A pinhole camera matrix consistent with a floor homography (Zhang's constraints).

    Assumes square pixels, the principal point at the image centre and no distortion; the
    focal length then follows from the rotation's two columns being orthogonal and of equal
    length.

    Raises:
        CalibrationError: The focal length is unobservable (camera looking straight down at the
            floor) or the homography is inconsistent with a pinhole.
    """
    width, height = image_size
    shift = np.array([[1.0, 0.0, (width - 1) / 2], [0.0, 1.0, (height - 1) / 2], [0.0, 0.0, 1.0]])
    centred = np.linalg.inv(shift) @ homography_floor_to_image
    h1, h2 = centred[:, 0], centred[:, 1]
    scale = max(np.linalg.norm(h1[:2]), np.linalg.norm(h2[:2]))
    h1, h2 = h1 / scale, h2 / scale
    coefficients = np.array([h1[0] * h2[0] + h1[1] * h2[1], h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2])
    targets = np.array([-h1[2] * h2[2], h2[2] ** 2 - h1[2] ** 2])
    if float(coefficients @ coefficients) < 1e-10:
        raise CalibrationError(f"the focal length cannot be estimated from this view of the markers; give --intrinsics FILE: {INTRINSICS_SOURCES}")
    inverse_focal_sq = float(coefficients @ targets / (coefficients @ coefficients))
    # For a camera square to the floor the constraints carry no focal length (w -> 0).
    hfov_deg = math.degrees(2 * math.atan(0.5 * width * math.sqrt(inverse_focal_sq))) if inverse_focal_sq > 0 else float("nan")
    if not 20.0 <= hfov_deg <= 150.0:
        raise CalibrationError(
            "the focal length cannot be estimated from the markers (the camera looks nearly straight down, "
            f"or the layout does not fit the image: field of view {hfov_deg:.0f} deg); give --intrinsics FILE: {INTRINSICS_SOURCES}"
        )
    focal_px = 1.0 / math.sqrt(inverse_focal_sq)
    return CameraIntrinsics.from_hfov(image_size, math.degrees(2 * math.atan(0.5 * width / focal_px)))


def calibrate_floor(
    detections: Iterable[TagDetection],
    layout: MarkerLayout,
    image_size: tuple[int, int],
    intrinsics: CameraIntrinsics | None = None,
    max_rms_mm: float = DEFAULT_MAX_RMS_MM,
    source: str = "",
    estimate_focal: bool = False,
) -> FloorCalibration:
    """Fit the image-to-floor mapping to the detected floor markers.

    Args:
        detections: Tags detected in the calibration image (any IDs; non-markers are ignored).
        layout: The floor markers and their world positions.
        image_size: (width, height) of the image [px].
        intrinsics: Camera intrinsics; with them the full camera pose is solved.
        max_rms_mm: Refuse the result if the RMS residual at the fit markers exceeds this [mm].
        source: Description of the image, stored in the result.
        estimate_focal: Without ``intrinsics``, estimate a distortion-free camera matrix from
            the markers (:func:`estimate_intrinsics_from_homography`) and solve the pose with
            it, so that tags can still be put on their own plane (less accurate than
            calibrated intrinsics: lens distortion is ignored).

    Returns:
        The calibration, with its residuals.

    Raises:
        CalibrationError: Too few markers seen, markers (nearly) collinear, intrinsics for
            another image size, or a residual above ``max_rms_mm``.
    """
    import cv2

    detections = list(detections)
    fit, check = match_markers(detections, layout)
    seen = sorted(set(int(i) for i in fit.tag_ids))
    missing = sorted(m.tag_id for m in layout.markers if m.tag_id not in seen)
    if len(seen) < MIN_FIT_MARKERS:
        raise CalibrationError(
            f"only {len(seen)} of the layout's {len(layout.markers)} fit markers are visible (missing IDs {missing}); "
            f"at least {MIN_FIT_MARKERS} are needed: check the lighting, the camera view and the layout file"
        )
    centers = np.array([layout.marker(i).center_m for i in seen])
    ratio = spread_ratio(centers)
    if ratio < MIN_SPREAD_RATIO:
        raise CalibrationError(
            f"the visible fit markers {seen} are (nearly) collinear (spread ratio {ratio:.3f} < {MIN_SPREAD_RATIO}): "
            "the floor plane is not determined; make markers off their line visible"
        )
    if intrinsics is not None and tuple(intrinsics.image_size) != tuple(image_size):
        raise CalibrationError(
            f"the intrinsics are for {intrinsics.image_size[0]}x{intrinsics.image_size[1]} images, "
            f"the calibration image is {image_size[0]}x{image_size[1]}: calibrate the intrinsics in this camera mode"
        )
    world_xyz = np.column_stack([fit.world_xy_m, np.zeros(len(fit.world_xy_m))])
    camera_matrix = dist = pose = None
    estimated = False
    if intrinsics is None and estimate_focal:
        homography, _ = cv2.findHomography(fit.world_xy_m, fit.image_px, 0)
        if homography is None:
            raise CalibrationError("no homography fits the markers: check the layout's marker positions")
        intrinsics = estimate_intrinsics_from_homography(homography / homography[2, 2], image_size)
        estimated = True
    if intrinsics is not None:
        camera_matrix, dist = intrinsics.camera_matrix, intrinsics.dist_coeffs
        image_points = np.ascontiguousarray(fit.image_px.reshape(-1, 1, 2))
        ok, rvec, tvec = cv2.solvePnP(np.ascontiguousarray(world_xyz), image_points, camera_matrix, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            raise CalibrationError("solvePnP found no camera pose for the markers: check the intrinsics and the layout")
        rvec, tvec = cv2.solvePnPRefineLM(np.ascontiguousarray(world_xyz), image_points, camera_matrix, dist, rvec, tvec)
        rotation, _ = cv2.Rodrigues(rvec)
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rotation, tvec.reshape(3)
        if pose[2, 3] <= 0 or (rigid_inverse(pose)[2, 3] <= 0):
            raise CalibrationError("the solved camera pose is below the floor or behind the markers: check the layout's marker positions")
        homography = camera_matrix @ pose[:3, [0, 1, 3]]
    else:
        homography, _ = cv2.findHomography(fit.world_xy_m, fit.image_px, 0)
        if homography is None:
            raise CalibrationError("no homography fits the markers: check the layout's marker positions")
    homography = homography / homography[2, 2]
    calibration = FloorCalibration(
        image_size=(int(image_size[0]), int(image_size[1])),
        homography_floor_to_image=homography,
        camera_matrix=camera_matrix,
        dist_coeffs=dist,
        transform_world_to_camera=pose,
        layout_sha256=layout.sha256(),
        markers_used=tuple(seen),
        layout=layout,
        created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        source=source,
        intrinsics_estimated=estimated,
    )
    errors = _errors_mm(calibration, fit)
    check_errors = _errors_mm(calibration, check)
    calibration = replace(
        calibration,
        rms_mm=float(np.sqrt(np.mean(errors**2))),
        max_mm=float(errors.max()),
        check_rms_mm=float(np.sqrt(np.mean(check_errors**2))) if len(check_errors) else None,
        check_max_mm=float(check_errors.max()) if len(check_errors) else None,
    )
    if calibration.rms_mm > max_rms_mm:
        hint = "" if intrinsics is not None and not estimated else f"; without --intrinsics lens distortion is not modelled: {INTRINSICS_SOURCES}"
        raise CalibrationError(
            f"calibration residual {calibration.rms_mm:.2f} mm RMS at the markers exceeds the threshold {max_rms_mm:.2f} mm: "
            f"check the marker positions in the layout and that the markers lie flat{hint}",
            residual_mm=calibration.rms_mm,
            threshold_mm=max_rms_mm,
        )
    return calibration


def residual_vectors_mm(calibration: FloorCalibration, detections: Iterable[TagDetection], layout: MarkerLayout) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Per marker: (ID, detected corner pixels (4, 2), floor error vectors (4, 2) [mm])."""
    result = []
    for detection in detections:
        if detection.tag_id not in layout.tag_ids:
            continue
        truth = layout.marker(detection.tag_id).corners_in_world()[:, :2]
        floor = calibration.image_to_floor(detection.corners_px)
        result.append((detection.tag_id, detection.corners_px, 1000.0 * (floor - truth)))
    return result
