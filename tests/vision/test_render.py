"""Patch rendering: the gridded ray look-up and the patch coverage against direct computation."""

from __future__ import annotations

import numpy as np

from nao_lab.vision.camera_model import default_camera
from nao_lab.vision.render import PatchRenderer, RayTable, tag_patch
from nao_lab.vision.scenes import sole_transform


def test_map_grid_is_the_homography_of_the_scattered_look_up() -> None:
    rays = RayTable(default_camera())
    # Thirds of a pixel: off the 1/32-cell grid of a fixed-point remap.
    x_px = 700.0 + np.arange(90) / 3.0
    y_px = 400.0 + np.arange(60) / 3.0
    homography = np.array([[1.0, 0.2, 0.1], [-0.3, 0.9, 0.05], [0.4, -0.2, 1.0]])
    u, v = rays.map_grid(x_px, y_px, homography)
    grid_x, grid_y = np.meshgrid(x_px, y_px)
    normalized = np.column_stack([*rays.lookup_xy(grid_x.ravel(), grid_y.ravel()), np.ones(grid_x.size)])
    projected = normalized @ homography.T
    np.testing.assert_allclose(u.ravel(), projected[:, 0] / projected[:, 2], atol=2e-6)
    np.testing.assert_allclose(v.ravel(), projected[:, 1] / projected[:, 2], atol=2e-6)
    # Where the third coordinate is not positive (a plane behind the camera) the result is -1.
    u_behind, v_behind = rays.map_grid(x_px, y_px, -homography)
    assert np.all(u_behind == -1.0) and np.all(v_behind == -1.0)


def test_tag_coverage_matches_per_sample_evaluation() -> None:
    """Coverage and intensity of a tilted, yawed tag, against each sample traced on its own."""
    camera = default_camera()
    renderer = PatchRenderer(camera)
    tilt = np.eye(4)
    tilt[1:3, 1:3] = [[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]]
    patch = tag_patch(7, 0.06, sole_transform(0.4, 0.2, 0.7, 0.05) @ tilt, supersampling=3)
    bbox = renderer.patch_bbox(patch)
    coverage, weighted = renderer.coverage(patch, bbox)
    x0, y0, x1, y1 = bbox
    offsets = (np.arange(3) + 0.5) / 3 - 0.5
    grid_x, grid_y = np.meshgrid((np.arange(x0, x1)[:, None] + offsets).ravel(), (np.arange(y0, y1)[:, None] + offsets).ravel())
    normalized_x, normalized_y = renderer.rays.lookup_xy(grid_x.ravel(), grid_y.ravel())
    rays_camera = np.column_stack([normalized_x, normalized_y, np.ones_like(normalized_x)])
    transform_camera_to_patch = np.linalg.inv(camera.transform_world_to_camera @ patch.transform_patch_to_world)
    origin, directions = transform_camera_to_patch[:3, 3], rays_camera @ transform_camera_to_patch[:3, :3].T
    points = origin + directions * (-origin[2] / directions[:, 2])[:, None]  # on the patch plane z = 0
    rows, cols = patch.cells.shape
    col = np.floor((points[:, 0] / patch.width_m + 0.5) * cols).astype(int)
    row = np.floor((0.5 - points[:, 1] / patch.height_m) * rows).astype(int)
    inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    values = np.where(inside, patch.cells[np.clip(row, 0, rows - 1), np.clip(col, 0, cols - 1)], 0.0)
    shape = (y1 - y0, 3, x1 - x0, 3)
    expected_coverage = inside.reshape(shape).mean(axis=(1, 3))
    expected_weighted = values.reshape(shape).mean(axis=(1, 3))
    assert 0.2 < expected_coverage.mean() < 0.9  # the box holds the tag and some floor
    # Samples within ~1e-6 px of a cell edge may fall either way: at most one per pixel.
    assert np.abs(coverage - expected_coverage).max() <= 1 / 9 + 1e-6
    assert np.mean(np.abs(coverage - expected_coverage) > 1e-6) < 0.002
    assert np.mean(np.abs(weighted - expected_weighted) > 1e-6) < 0.002
