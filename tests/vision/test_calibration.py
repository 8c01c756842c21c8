"""Floor calibration: accuracy on synthetic frames, refusals, file round trip and validation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from nao_lab.errors import CalibrationError
from nao_lab.vision.calibration import (
    FloorCalibration,
    calibrate_floor,
    calibration_from_dict,
    default_calibration,
    load_calibration,
    save_calibration,
)
from nao_lab.vision.camera import Frame
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.intrinsics import CameraIntrinsics
from nao_lab.vision.layout import layout_from_dict
from nao_lab.vision.synthetic_camera import SyntheticCamera


def test_pose_calibration_is_submillimetre(pose_calibration: FloorCalibration, still_camera: SyntheticCamera) -> None:
    assert pose_calibration.has_pose
    assert pose_calibration.rms_mm <= 1.0
    assert pose_calibration.check_rms_mm is not None and pose_calibration.check_rms_mm <= 1.0
    assert pose_calibration.markers_used == (0, 1, 2, 3, 4, 5)
    np.testing.assert_allclose(pose_calibration.camera_position_in_world_m, still_camera.camera.position_in_world_m, atol=0.003)


def test_plane_mapping_inverts_projection(pose_calibration: FloorCalibration, still_camera: SyntheticCamera) -> None:
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(-0.1, 1.3, 20), rng.uniform(-0.2, 0.2, 20), np.full(20, 0.045)])
    pixels = still_camera.camera.project(points)
    np.testing.assert_allclose(pose_calibration.image_to_plane(pixels, 0.045), points[:, :2], atol=0.002)
    np.testing.assert_allclose(pose_calibration.world_to_image(points), pixels, atol=1.0)


def test_homography_only_calibration_reports_larger_error(still_frame: Frame, still_camera: SyntheticCamera, detector: TagDetector) -> None:
    detections = detector.detect(still_frame.image)
    homography = calibrate_floor(detections, still_camera.layout, still_frame.image_size, None, max_rms_mm=50.0)
    assert not homography.has_pose
    # Lens distortion is not modelled without intrinsics: worse than the pose fit, still a few mm.
    assert 0.3 < homography.rms_mm < 5.0
    with pytest.raises(CalibrationError, match="no camera pose"):
        homography.image_to_plane(np.zeros((1, 2)), 0.045)


def test_refuses_too_few_visible_markers(still_frame: Frame, still_camera: SyntheticCamera, detector: TagDetector) -> None:
    detections = [d for d in detector.detect(still_frame.image) if d.tag_id in (0, 1, 2)]
    with pytest.raises(CalibrationError, match=r"only 3 of the layout's 6 fit markers are visible \(missing IDs \[3, 4, 5\]\)"):
        calibrate_floor(detections, still_camera.layout, still_frame.image_size, still_camera.camera.intrinsics)


def test_refuses_collinear_visible_markers(still_frame: Frame, detector: TagDetector) -> None:
    # A layout where the four markers the camera sees... are claimed to lie on one line.
    layout = layout_from_dict(
        {
            "markers": [
                {"id": 0, "size_m": 0.1, "center_m": [0.0, 0.0]},
                {"id": 1, "size_m": 0.1, "center_m": [0.5, 0.0]},
                {"id": 2, "size_m": 0.1, "center_m": [1.0, 0.0]},
                {"id": 3, "size_m": 0.1, "center_m": [1.5, 0.0]},
                {"id": 4, "size_m": 0.1, "center_m": [0.5, 1.0]},
            ]
        }
    )
    detections = [d for d in detector.detect(still_frame.image) if d.tag_id in (0, 1, 2, 3)]
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate_floor(detections, layout, still_frame.image_size)


def test_refuses_residual_above_threshold(still_frame: Frame, still_camera: SyntheticCamera, detector: TagDetector) -> None:
    detections = detector.detect(still_frame.image)
    with pytest.raises(CalibrationError, match="exceeds the threshold") as info:
        calibrate_floor(detections, still_camera.layout, still_frame.image_size, None, max_rms_mm=0.05)
    assert info.value.residual_mm is not None and info.value.residual_mm > info.value.threshold_mm == 0.05


def test_refuses_intrinsics_of_another_size(still_frame: Frame, still_camera: SyntheticCamera, detector: TagDetector) -> None:
    other = CameraIntrinsics.from_hfov((1280, 720), 78.0)
    with pytest.raises(CalibrationError, match="intrinsics are for 1280x720"):
        calibrate_floor(detector.detect(still_frame.image), still_camera.layout, still_frame.image_size, other)


def test_image_size_check(pose_calibration: FloorCalibration) -> None:
    pose_calibration.check_image_size((1920, 1080))
    with pytest.raises(CalibrationError, match="1280x720 differs from the calibrated 1920x1080"):
        pose_calibration.check_image_size((1280, 720))


def test_file_round_trip(pose_calibration: FloorCalibration, tmp_path: Path) -> None:
    path = tmp_path / "calibration.yaml"
    save_calibration(pose_calibration, path)
    loaded = load_calibration(path)
    np.testing.assert_allclose(loaded.homography_floor_to_image, pose_calibration.homography_floor_to_image)
    np.testing.assert_allclose(loaded.transform_world_to_camera, pose_calibration.transform_world_to_camera)
    assert loaded.layout_sha256 == pose_calibration.layout_sha256
    assert loaded.rms_mm == pytest.approx(pose_calibration.rms_mm, abs=1e-4)
    pixels = np.array([[100.0, 900.0], [1500.0, 400.0]])
    np.testing.assert_allclose(loaded.image_to_plane(pixels, 0.04), pose_calibration.image_to_plane(pixels, 0.04))


def _edited(calibration: FloorCalibration, **changes: object) -> dict:
    data = calibration.to_dict()
    data.update(changes)
    return data


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"format_version": 0}, "stale calibration file"),
        ({"homography_floor_to_image": [[1, 0], [0, 1]]}, "shape"),
        ({"homography_floor_to_image": [[0, 0, 0], [0, 0, 0], [0, 0, 0]]}, "singular"),
        ({"image_size": [1920]}, "image_size"),
        ({"camera_matrix": None}, "together"),
        ({"transform_world_to_camera": np.diag([2.0, 1, 1, 1]).tolist()}, "not a rigid transform"),
        ({"homography_floor_to_image": np.eye(3).tolist()}, "does not match the camera pose"),
        ({"dist_coeffs": ["a", "b"]}, "not numeric"),
        ({"transform_world_to_camera": [[float("nan")] * 4] * 4}, "non-finite"),
    ],
)
def test_corrupt_and_stale_contents_are_refused(pose_calibration: FloorCalibration, change: dict, message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        calibration_from_dict(_edited(pose_calibration, **change))


def test_unreadable_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="not found"):
        load_calibration(tmp_path / "missing.yaml")
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("key: [unclosed\n")
    with pytest.raises(CalibrationError, match="not readable YAML"):
        load_calibration(garbage)
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(CalibrationError):
        load_calibration(binary)
    listing = tmp_path / "list.yaml"
    listing.write_text(yaml.safe_dump([1, 2, 3]))
    with pytest.raises(CalibrationError, match="expected a mapping"):
        load_calibration(listing)


def test_layout_hash_check(pose_calibration: FloorCalibration, still_camera: SyntheticCamera) -> None:
    pose_calibration.check_layout(still_camera.layout)
    moved = still_camera.layout.to_dict()
    moved["markers"][0]["center_m"] = [-0.25, -0.40]
    with pytest.raises(CalibrationError, match="another marker layout"):
        pose_calibration.check_layout(layout_from_dict(moved))


def test_shipped_default_calibration_matches_default_camera(still_camera: SyntheticCamera) -> None:
    calibration = default_calibration()
    assert calibration.has_pose and calibration.rms_mm <= 1.0
    assert calibration.image_size == still_camera.camera.image_size
    calibration.check_layout(still_camera.layout)
    np.testing.assert_allclose(calibration.camera_position_in_world_m, still_camera.camera.position_in_world_m, atol=0.003)


def test_estimated_focal_length_gives_an_approximate_pose(still_frame: Frame, still_camera: SyntheticCamera, detector: TagDetector) -> None:
    detections = detector.detect(still_frame.image)
    calibration = calibrate_floor(detections, still_camera.layout, still_frame.image_size, None, estimate_focal=True)
    assert calibration.has_pose and calibration.intrinsics_estimated
    true_focal = still_camera.camera.intrinsics.camera_matrix[0, 0]
    assert calibration.camera_matrix[0, 0] == pytest.approx(true_focal, rel=0.05)
    np.testing.assert_allclose(calibration.camera_position_in_world_m, still_camera.camera.position_in_world_m, atol=0.05)
    assert calibration_from_dict(calibration.to_dict()).intrinsics_estimated


def test_estimated_focal_length_refused_for_a_camera_looking_straight_down(detector: TagDetector) -> None:
    from nao_lab.vision.camera_model import PinholeCamera
    from nao_lab.vision.layout import default_layout
    from nao_lab.vision.scenes import StaticWorld, world_state_from_soles

    down = np.eye(4)
    down[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical axis along -Z_W
    down[:3, 3] = (0.6, 0.0, 2.2)
    camera = PinholeCamera(CameraIntrinsics.from_hfov((1920, 1080), 78.0), down)
    frame = SyntheticCamera(StaticWorld(world_state_from_soles((0.3, 0.05, 0.0), (0.3, -0.05, 0.0))), camera=camera).render_frame(0)
    with pytest.raises(CalibrationError, match="focal length cannot be estimated"):
        calibrate_floor(detector.detect(frame.image), default_layout(), frame.image_size, None, estimate_focal=True)
