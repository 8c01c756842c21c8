"""Patch rendering: the gridded ray look-up and the patch coverage against direct computation."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.vision.camera_model import default_camera
from nao_lab.vision.render import PatchRenderer, PlanarPatch, RayTable, tag_patch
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


def _tilted(transform: np.ndarray, roll_rad: float) -> np.ndarray:
    """``transform`` rolled about its own x axis by ``roll_rad``."""
    roll = np.eye(4)
    roll[1:3, 1:3] = [[np.cos(roll_rad), -np.sin(roll_rad)], [np.sin(roll_rad), np.cos(roll_rad)]]
    return transform @ roll


def _pose_on_floor_at_pixel(camera, x_px: float, y_px: float, yaw_rad: float, z_m: float = 0.02) -> np.ndarray:
    """A flat pose whose origin the camera sees at pixel (x_px, y_px)."""
    point = camera.pixels_to_plane(np.array([[x_px, y_px]]), z_m)[0]
    return sole_transform(point[0], point[1], yaw_rad, z_m)


def _fast_path_poses(camera) -> list[tuple[str, np.ndarray]]:
    """Poses of a patch for the fast-path tests: in the middle of the image, partly out of it at
    each edge and corner, tilted, and grazing (nearly edge-on to the camera)."""
    width, height = camera.image_size
    poses = [
        ("middle", _pose_on_floor_at_pixel(camera, 960.3, 540.7, 0.3)),
        ("left edge", _pose_on_floor_at_pixel(camera, 5.0, 500.0, 1.1)),
        ("right edge", _pose_on_floor_at_pixel(camera, width - 8.0, 300.0, -0.4)),
        ("top edge", _pose_on_floor_at_pixel(camera, 800.0, 3.0, 0.0)),
        ("bottom corner", _pose_on_floor_at_pixel(camera, width - 2.0, height - 4.0, 2.0)),
        ("tilted", _tilted(_pose_on_floor_at_pixel(camera, 600.0, 700.0, -1.3), 0.7)),
    ]
    # Grazing: the patch's plane nearly holds the ray to its centre (seen almost edge-on).
    middle = _pose_on_floor_at_pixel(camera, 1200.0, 450.0, 0.0, 0.05)
    to_camera = camera.position_in_world_m - middle[:3, 3]
    for name, sign in (("grazing", 1.0), ("grazing, other side", -1.0)):
        pose = middle.copy()
        normal = np.cross(to_camera, [0.0, 0.0, 1.0])
        normal /= np.linalg.norm(normal)
        x_axis = to_camera / np.linalg.norm(to_camera)
        normal = np.cos(np.radians(88.0)) * x_axis * sign + np.sin(np.radians(88.0)) * normal
        y_axis = np.cross(normal, x_axis)
        y_axis /= np.linalg.norm(y_axis)
        x_axis = np.cross(y_axis, normal)
        pose[:3, :3] = np.column_stack([x_axis, y_axis, normal])
        poses.append((name, pose))
    return poses


def _general_coverage(renderer: PatchRenderer, patch, bbox) -> tuple[np.ndarray, np.ndarray]:
    """Coverage and weighted intensity by the general path: a 2-channel texture (intensity, ones)
    sampled by ``cv2.remap``."""
    import cv2

    cell_x, cell_y = renderer.cell_coordinates(patch, bbox)
    texture = np.dstack([patch.cells, np.ones_like(patch.cells)]).astype(np.float32)
    sampled = cv2.remap(texture, cell_x, cell_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    if patch.supersampling > 1:
        sampled = cv2.resize(sampled, (bbox[2] - bbox[0], bbox[3] - bbox[1]), interpolation=cv2.INTER_AREA)
    return sampled[..., 1], sampled[..., 0]


def test_map_grid_interpolates_each_coordinate_as_a_remap_of_its_own() -> None:
    """The one 4-channel remap of u, v, w gives the bits of three single-channel remaps."""
    import cv2

    rays = RayTable(default_camera())
    homography = np.array([[1.0, 0.2, 0.1], [-0.3, 0.9, 0.05], [0.4, -0.2, 1.0]])
    for x0, y0, step in ((700.0, 400.0, 1 / 3), (-3.0, -2.0, 0.25), (1880.0, 1050.0, 1.0)):
        x_px, y_px = x0 + np.arange(70) * step, y0 + np.arange(50) * step
        u, v = rays.map_grid(x_px, y_px, homography)
        node_rows, node_cols = rays._table.shape[:2]
        cols = np.clip((x_px - rays._origin[0]) / rays.step_px, 0.0, node_cols - 1.0)
        rows = np.clip((y_px - rays._origin[1]) / rays.step_px, 0.0, node_rows - 1.0)
        col0, row0 = int(cols.min()), int(rows.min())
        block = rays._table[row0 : int(rows.max()) + 2, col0 : int(cols.max()) + 2]
        map_x, map_y = np.meshgrid((cols - col0).astype(np.float32), (rows - row0).astype(np.float32))
        expected_u, expected_v, expected_w = (
            cv2.remap(np.ascontiguousarray(block @ row[:2] + row[2], dtype=np.float32), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            for row in homography
        )
        assert np.array_equal(u, expected_u / expected_w) and np.array_equal(v, expected_v / expected_w)


def test_single_cell_sampling_is_what_remap_samples() -> None:
    """A 1x1-cell texture sampled directly: the same as remap's nearest, constant-border sample,
    at the half-cell ties, just past them, far out, at NaN and at the -1 of rays behind."""
    import cv2

    from nao_lab.vision.render import _coverage_texture, _sample_single_cell

    half = np.float32(0.5)
    values = np.array(
        [
            0.0,
            half,
            -half,
            np.nextafter(half, 1),
            np.nextafter(half, 0),
            np.nextafter(-half, -1),
            np.nextafter(-half, 0),
            -1.0,
            1.0,
            3e4,
            -4e4,
            1e10,
            np.inf,
            -np.inf,
            np.nan,
        ],
        dtype=np.float32,
    )
    cell_x, cell_y = (grid.astype(np.float32) for grid in np.meshgrid(values, values))
    cells = np.full((1, 1), 0.72, dtype=np.float32)
    expected = cv2.remap(_coverage_texture(cells), cell_x, cell_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    assert np.array_equal(_sample_single_cell(0.72, cell_x, cell_y), expected[..., :2])


def test_single_cell_patches_cover_as_the_general_path() -> None:
    """Uniform 1x1-cell patches (the foot plates), at 1 and 3 samples per pixel, in the image,
    partly out of it, tilted and grazing: the same coverage and intensity bits as the texture remap."""
    camera = default_camera()
    renderer = PatchRenderer(camera)
    drawn = 0
    for name, pose in _fast_path_poses(camera):
        for supersampling in (1, 3):
            patch = PlanarPatch(pose, 0.155, 0.090, np.full((1, 1), 0.72, dtype=np.float32), supersampling)
            bbox = renderer.patch_bbox(patch)
            assert bbox is not None, name
            coverage, weighted = renderer.coverage(patch, bbox)
            expected_coverage, expected_weighted = _general_coverage(renderer, patch, bbox)
            assert np.array_equal(coverage, expected_coverage) and np.array_equal(weighted, expected_weighted), name
            drawn += int(coverage.any())
    assert drawn == 2 * len(_fast_path_poses(camera))


def test_tag_coverage_is_the_two_channel_texture_sampling() -> None:
    """The 4-channel texture gives the bits of the 2-channel one, for tags anywhere in the image."""
    camera = default_camera()
    renderer = PatchRenderer(camera)
    for name, pose in _fast_path_poses(camera):
        for supersampling in (1, 3):
            patch = tag_patch(10, 0.05, pose, supersampling=supersampling)
            bbox = renderer.patch_bbox(patch)
            coverage, weighted = renderer.coverage(patch, bbox)
            expected_coverage, expected_weighted = _general_coverage(renderer, patch, bbox)
            assert np.array_equal(coverage, expected_coverage) and np.array_equal(weighted, expected_weighted), name


def test_single_cell_patch_behind_the_camera_covers_nothing() -> None:
    """Where a plate's plane is met behind the camera (the -1 of map_grid), nothing is covered."""
    camera = default_camera()
    renderer = PatchRenderer(camera)
    # The plane x = 0.5 m of the camera frame: the image's right half sees it in front of the
    # camera, the left half behind.
    pose = np.eye(4)
    pose[:3, :3] = camera.transform_camera_to_world[:3, [1, 2, 0]]
    pose[:3, 3] = camera.position_in_world_m + 0.5 * camera.transform_camera_to_world[:3, 0]
    patch = PlanarPatch(pose, 100.0, 100.0, np.full((1, 1), 0.72, dtype=np.float32), supersampling=1)
    bbox = (900, 500, 1020, 580)
    coverage, weighted = renderer.coverage(patch, bbox)
    expected_coverage, expected_weighted = _general_coverage(renderer, patch, bbox)
    assert np.array_equal(coverage, expected_coverage) and np.array_equal(weighted, expected_weighted)
    assert 0.3 < coverage.mean() < 0.7  # the right half (in front of the camera) only


@pytest.mark.parametrize("channels", [0, 3])
def test_one_sample_patches_are_painted_as_blended(channels: int) -> None:
    """At one sample per pixel (every pixel covered or not) composite paints the blend's bits:
    a plate and a tag, on gray and BGR images, into the whole image and into a crop of it."""
    from nao_lab.vision.render import _blend

    camera = default_camera()
    renderer = PatchRenderer(camera)
    width, height = camera.image_size
    background = np.random.default_rng(3).integers(0, 256, (height, width, channels) if channels else (height, width), dtype=np.uint8)
    for name, pose in _fast_path_poses(camera):
        for patch in (PlanarPatch(pose, 0.155, 0.090, np.full((1, 1), 0.72, dtype=np.float32), 1), tag_patch(11, 0.05, pose, supersampling=1)):
            bbox = renderer.patch_bbox(patch)
            x0, y0, x1, y1 = bbox
            expected = background.copy()
            coverage, weighted = renderer.coverage(patch, bbox)
            _blend(expected[y0:y1, x0:x1], coverage, weighted, 255.0)
            image = background.copy()
            assert renderer.composite(image, patch, bbox=bbox) == bbox
            assert np.array_equal(image, expected), name
            # A crop whose corner is inside the patch's box: only its part is drawn.
            origin = ((x0 + x1) // 2, (y0 + y1) // 2)
            crop = background[origin[1] : origin[1] + 80, origin[0] : origin[0] + 90].copy()
            renderer.composite(crop, patch, origin_px=origin, bbox=bbox)
            assert np.array_equal(crop, expected[origin[1] : origin[1] + 80, origin[0] : origin[0] + 90]), name


@pytest.mark.parametrize("shape", [(60, 65), (60, 65, 1), (60, 65, 3)])
def test_blend_is_the_broadcast_formula(shape: tuple[int, ...]) -> None:
    """The blend's per-channel planes give the bits of numpy broadcasting the coverage over the
    channels, into a view of a larger image; so does painting where coverage is 0 or 1."""
    from nao_lab.vision.render import _blend, _paint_covered

    rng = np.random.default_rng(11)
    background = rng.integers(0, 256, (100, 120) + shape[2:], dtype=np.uint8)
    partial = np.clip(rng.uniform(-0.5, 1.5, shape[:2]), 0.0, 1.0).astype(np.float32)
    binary = (rng.uniform(size=shape[:2]) > 0.5).astype(np.float32)
    for coverage in (partial, binary):
        weighted = (coverage * rng.uniform(0.0, 1.0, shape[:2])).astype(np.float32)
        keep, add = 1.0 - coverage, weighted * np.float32(255.0) + np.float32(0.5)
        if len(shape) == 3:
            keep, add = keep[..., None], add[..., None]
        expected = background.copy()
        region = expected[20:80, 30:95].astype(np.float32)
        expected[20:80, 30:95] = np.clip(region * keep + add, 0, 255)
        image = background.copy()
        _blend(image[20:80, 30:95], coverage, weighted, 255.0)
        assert np.array_equal(image, expected)
        if coverage is binary:
            image = background.copy()
            _paint_covered(image[20:80, 30:95], coverage, weighted, 255.0)
            assert np.array_equal(image, expected)
