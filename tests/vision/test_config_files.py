"""Marker layouts, foot tags, camera descriptions and intrinsics files: validation and defaults."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from nao_lab.errors import ConfigError
from nao_lab.vision.camera_model import camera_from_dict, default_camera, look_at
from nao_lab.vision.feet import default_feet, feet_from_dict, load_feet
from nao_lab.vision.intrinsics import CameraIntrinsics, load_intrinsics, save_intrinsics
from nao_lab.vision.layout import default_layout, layout_from_dict, load_layout

GOOD_MARKERS = [
    {"id": 0, "size_m": 0.1, "center_m": [0.0, 0.4], "yaw_rad": 0.0},
    {"id": 1, "size_m": 0.1, "center_m": [1.2, 0.4]},
    {"id": 2, "size_m": 0.1, "center_m": [0.0, -0.4]},
    {"id": 3, "size_m": 0.1, "center_m": [1.2, -0.4]},
]


def test_default_layout_and_its_geometry() -> None:
    layout = default_layout()
    assert len(layout.markers) >= 4 and layout.family == "tag36h11"
    marker = layout.marker(layout.markers[0].tag_id)
    corners = marker.corners_in_world()
    np.testing.assert_allclose(corners.mean(axis=0)[:2], marker.center_m)
    np.testing.assert_allclose(np.linalg.norm(corners[1] - corners[0]), marker.size_m)
    assert layout.sha256() == default_layout().sha256()


def test_yaw_turns_the_corners() -> None:
    layout = layout_from_dict({"markers": [dict(GOOD_MARKERS[0], yaw_rad=math.pi / 2)] + GOOD_MARKERS[1:]})
    corners = layout.markers[0].corners_in_world()
    x_axis = corners[1] - corners[0]
    np.testing.assert_allclose(x_axis[:2] / np.linalg.norm(x_axis), [0.0, 1.0], atol=1e-12)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"markers": GOOD_MARKERS[:3]}, "at least 4 markers"),
        ({"markers": GOOD_MARKERS + [dict(GOOD_MARKERS[0], center_m=[0.5, 0.5])]}, "duplicate marker ID 0"),
        ({"markers": GOOD_MARKERS, "check_markers": [dict(GOOD_MARKERS[1])]}, "duplicate marker ID 1"),
        ({"family": "tag25h9", "markers": GOOD_MARKERS}, "only the tag36h11"),
        ({"markers": [dict(m, center_m=[i * 0.3, 0.0]) for i, m in enumerate(GOOD_MARKERS)]}, "collinear"),
        ({"markers": [dict(GOOD_MARKERS[0], size_m=-0.1)] + GOOD_MARKERS[1:]}, "must be positive"),
        ({"markers": [dict(GOOD_MARKERS[0], id=999)] + GOOD_MARKERS[1:]}, "0..586"),
        ({"markers": [dict(GOOD_MARKERS[0], center_m=[0.0])] + GOOD_MARKERS[1:]}, r"must be \[x, y\]"),
        ({"markers": [dict(GOOD_MARKERS[0], size="0.1")] + GOOD_MARKERS[1:]}, "unknown keys"),
        ({"markers": [{"id": 0, "center_m": [0, 0]}] + GOOD_MARKERS[1:]}, "missing key"),
        ({"markers": "none"}, "must be a list"),
        ([1, 2], "must be a mapping"),
    ],
)
def test_bad_layouts_are_refused(data: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        layout_from_dict(data)


def test_layout_files(tmp_path: Path) -> None:
    path = tmp_path / "layout.yaml"
    path.write_text(yaml.safe_dump({"family": "tag36h11", "markers": GOOD_MARKERS}))
    assert len(load_layout(path).markers) == 4
    with pytest.raises(ConfigError, match="not found"):
        load_layout(tmp_path / "missing.yaml")
    path.write_text("markers: [\n")
    with pytest.raises(ConfigError, match="cannot read"):
        load_layout(path)


def test_feet_default_and_mounting_inverse() -> None:
    feet = default_feet()
    assert feet.left.tag_id != feet.right.tag_id
    foot = feet_from_dict(
        {
            "feet": {
                "left": {"id": 10, "size_m": 0.06, "offset_m": [0.03, 0.01], "height_m": 0.045, "yaw_rad": 0.3},
                "right": {"id": 11, "size_m": 0.06, "offset_m": [0.02, 0.0], "height_m": 0.045},
            }
        }
    ).left
    # Place a sole, compute where its tag is, and recover the sole from the tag.
    sole = np.eye(4)
    yaw = 0.7
    sole[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    sole[:2, 3] = (0.4, -0.1)
    tag = sole @ foot.transform_tag_to_sole
    x, y, recovered_yaw = foot.sole_pose_from_tag(tag[:2, 3], math.atan2(tag[1, 0], tag[0, 0]))
    np.testing.assert_allclose([x, y, recovered_yaw], [0.4, -0.1, yaw], atol=1e-12)


@pytest.mark.parametrize(
    ("feet", "message"),
    [
        ({"left": {"id": 10, "size_m": 0.06, "offset_m": [0, 0], "height_m": 0.04}}, "missing foot"),
        (
            {
                "left": {"id": 10, "size_m": 0.06, "offset_m": [0, 0], "height_m": 0.04},
                "right": {"id": 10, "size_m": 0.06, "offset_m": [0, 0], "height_m": 0.04},
            },
            "both feet carry tag ID 10",
        ),
        (
            {
                "left": {"id": 10, "size_m": 0.06, "offset_m": [0, 0], "height_m": 2.0},
                "right": {"id": 11, "size_m": 0.06, "offset_m": [0, 0], "height_m": 0.04},
            },
            "height above the sole",
        ),
        (
            {
                "left": {"id": 10, "size_m": 0.06, "offset_m": [0, 0], "height_m": 0.04},
                "right": {"id": 11, "size_m": 0.06, "offset_m": [0, 0], "height_m": 0.04},
                "middle": {},
            },
            "unknown feet",
        ),
    ],
)
def test_bad_feet_are_refused(feet: dict, message: str, tmp_path: Path) -> None:
    path = tmp_path / "feet.yaml"
    path.write_text(yaml.safe_dump({"feet": feet}))
    with pytest.raises(ConfigError, match=message):
        load_feet(path)


def test_default_camera_matches_the_set_up() -> None:
    camera = default_camera()
    assert camera.image_size == (1920, 1080)
    assert camera.intrinsics.hfov_deg == pytest.approx(78.0)
    assert camera.position_in_world_m[2] == pytest.approx(1.5)
    optical_axis = camera.transform_camera_to_world[:3, 2]
    assert optical_axis[2] < -0.5  # looking down, obliquely
    # The whole walking path (x from -0.1 to 1.3 m at y = 0) is in view.
    path = np.column_stack([np.linspace(-0.1, 1.3, 15), np.zeros(15), np.zeros(15)])
    pixels = camera.project(path)
    assert np.all((pixels > 100) & (pixels < [1820, 980]))


def test_look_at_and_camera_description_errors() -> None:
    with pytest.raises(ValueError, match="parallel"):
        look_at(np.array([0, 0, 1.0]), np.array([0, 0, 0.0]))
    with pytest.raises(ConfigError, match="position_m"):
        camera_from_dict({"image_size": [640, 480], "hfov_deg": 70, "look_at_m": [0, 0, 0]})


def test_intrinsics_round_trip_and_opencv_filestorage(tmp_path: Path) -> None:
    import cv2

    intrinsics = CameraIntrinsics.from_hfov((1920, 1080), 78.0, [0.08, -0.18, 0.0, 0.0, 0.09])
    path = tmp_path / "intrinsics.yaml"
    save_intrinsics(intrinsics, path)
    loaded = load_intrinsics(path)
    np.testing.assert_allclose(loaded.camera_matrix, intrinsics.camera_matrix)
    np.testing.assert_allclose(loaded.dist_coeffs, intrinsics.dist_coeffs)
    storage_path = tmp_path / "opencv.yaml"
    storage = cv2.FileStorage(str(storage_path), cv2.FILE_STORAGE_WRITE)
    storage.write("camera_matrix", intrinsics.camera_matrix)
    storage.write("dist_coeffs", intrinsics.dist_coeffs.reshape(1, -1))
    storage.write("image_width", 1920)
    storage.write("image_height", 1080)
    storage.release()
    from_opencv = load_intrinsics(storage_path)
    assert from_opencv.image_size == (1920, 1080)
    np.testing.assert_allclose(from_opencv.camera_matrix, intrinsics.camera_matrix)
    path.write_text(yaml.safe_dump({"camera_matrix": [[1, 0], [0, 1]], "dist_coeffs": [], "image_size": [10, 10]}))
    with pytest.raises(ConfigError, match="3x3"):
        load_intrinsics(path)
    with pytest.raises(ConfigError, match="not found"):
        load_intrinsics(tmp_path / "none.yaml")
