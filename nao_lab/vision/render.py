"""Rendering of flat textured patches (tags, foot plates, targets) and a textured floor.

Pure computation: arrays in, arrays out. Every output pixel is traced back through the lens
(undistortion) to a ray, the ray is intersected with the patch's plane, and the patch texture is
looked up there with nearest-cell sampling, so the printed edges are exact. Each pixel averages
``supersampling**2`` such samples, which anti-aliases the edges as a real sensor would; this
keeps the corners the detector finds within a few hundredths of a pixel of the truth.

Pixel convention: OpenCV's (the centre of the top-left pixel is (0, 0)).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from nao_lab.vision.camera_model import PinholeCamera
from nao_lab.vision.tag36h11 import PRINTED_OVER_SIZE, tag_cells

#: Grid step of the pixel-to-ray table [px]; bilinear interpolation on it errs < 0.001 px.
RAY_TABLE_STEP_PX = 4
#: Where along each edge of a patch's outline its box is sampled (fractions of the edge).
_EDGE_FRACTIONS = np.linspace(0.0, 1.0, 9)
_EDGE_FRACTIONS.flags.writeable = False


@dataclass(frozen=True)
class PlanarPatch:
    """A flat rectangle with a cell texture, lying in the x-y plane of its own frame.

    Attributes:
        transform_patch_to_world: 4x4 pose; the patch is centred on its frame's origin.
        width_m: Extent along the patch's x axis [m].
        height_m: Extent along the patch's y axis [m].
        cells: (rows, cols) intensities in [0, 1]; row 0 is the +y edge (the top of the print),
            column 0 the -x edge.
        supersampling: Samples per pixel along each axis.
    """

    transform_patch_to_world: np.ndarray
    width_m: float
    height_m: float
    cells: np.ndarray
    supersampling: int = 4

    def outline_in_world(self) -> np.ndarray:
        """(4, 3) world corners of the rectangle [m]."""
        half_w, half_h = 0.5 * self.width_m, 0.5 * self.height_m
        local = np.array([[-half_w, -half_h, 0, 1], [half_w, -half_h, 0, 1], [half_w, half_h, 0, 1], [-half_w, half_h, 0, 1]])
        return (local @ self.transform_patch_to_world.T)[:, :3]


def tag_patch(
    tag_id: int,
    size_m: float,
    transform_tag_to_world: np.ndarray,
    black: float = 0.06,
    white: float = 0.92,
    supersampling: int = 4,
) -> PlanarPatch:
    """The printed tag (black square of edge ``size_m`` plus its white quiet zone) as a patch.

    Args:
        tag_id: tag36h11 ID.
        size_m: Edge of the black square [m].
        transform_tag_to_world: 4x4 pose of the tag frame (detector convention).
        black: Intensity of the ink.
        white: Intensity of the paper.
        supersampling: Samples per pixel along each axis.
    """
    printed_m = size_m * PRINTED_OVER_SIZE
    return PlanarPatch(np.asarray(transform_tag_to_world, float), printed_m, printed_m, _printed_tag_cells(tag_id, black, white), supersampling)


@functools.cache
def _printed_tag_cells(tag_id: int, black: float, white: float) -> np.ndarray:
    """(10, 10) float32 intensities of a printed tag (read-only: the feet's tags are drawn every frame)."""
    cells = np.where(tag_cells(tag_id) > 0, white, black).astype(np.float32)
    cells.flags.writeable = False
    return cells


class RayTable:
    """Normalized undistorted image coordinates of every point of the image, by interpolation.

    Undistortion is iterative; tabulating it on a coarse grid once per camera and interpolating
    bilinearly is ~100x faster and errs < 0.001 px for ordinary lenses.
    """

    def __init__(self, camera: PinholeCamera, step_px: int = RAY_TABLE_STEP_PX):
        width, height = camera.image_size
        self.step_px = step_px
        xs = np.arange(-2 * step_px, width + 3 * step_px, step_px, dtype=np.float64)
        ys = np.arange(-2 * step_px, height + 3 * step_px, step_px, dtype=np.float64)
        self._origin = (xs[0], ys[0])
        grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        self._table = camera.intrinsics.undistort_to_normalized(grid).reshape(len(ys), len(xs), 2)

    def lookup(self, points_px: np.ndarray) -> np.ndarray:
        """(N, 2) normalized coordinates of (N, 2) pixels inside the image (+/- 2 steps)."""
        points = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        normalized_x, normalized_y = self.lookup_xy(points[:, 0], points[:, 1])
        return np.column_stack([normalized_x, normalized_y])

    def lookup_xy(self, x_px: np.ndarray, y_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalized (x, y) of pixels given as two flat coordinate arrays."""
        from scipy.ndimage import map_coordinates

        coordinates = np.stack([(y_px - self._origin[1]) / self.step_px, (x_px - self._origin[0]) / self.step_px])
        return (
            map_coordinates(self._table[..., 0], coordinates, order=1, mode="nearest"),
            map_coordinates(self._table[..., 1], coordinates, order=1, mode="nearest"),
        )

    def map_grid(self, x_px: np.ndarray, y_px: np.ndarray, homography: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``homography @ (x_n, y_n, 1)``, dehomogenized, at every pixel of the grid ``x_px`` x ``y_px``.

        (x_n, y_n) are the normalized coordinates of :meth:`lookup_xy`. The homography is
        affine in them before the division, so it is applied to the table nodes first, and
        the grid is then interpolated from them with one ``cv2.remap`` instead of N * M
        scattered look-ups (the same bilinear interpolation, in float32).

        Args:
            x_px: (M,) column coordinates [px].
            y_px: (N,) row coordinates [px].
            homography: 3x3 matrix, e.g. from normalized coordinates to a plane's coordinates.

        Returns:
            (u, v): two (N, M) float32 arrays; -1 where the third coordinate is <= 0 (for a
            plane: rays that meet it behind the camera).
        """
        import cv2

        homography = np.asarray(homography, dtype=np.float64)
        node_rows, node_cols = self._table.shape[:2]
        # Table coordinates of the grid, clamped as lookup_xy's map_coordinates(mode="nearest").
        cols = np.clip((np.asarray(x_px, dtype=np.float64) - self._origin[0]) / self.step_px, 0.0, node_cols - 1.0)
        rows = np.clip((np.asarray(y_px, dtype=np.float64) - self._origin[1]) / self.step_px, 0.0, node_rows - 1.0)
        if _remap_interpolates_exactly() or _on_fixed_point_grid(cols) and _on_fixed_point_grid(rows):
            col0, row0 = int(cols.min()), int(rows.min())
            block = self._table[row0 : int(rows.max()) + 2, col0 : int(cols.max()) + 2]
            map_x, map_y = _grid_maps((cols - col0).astype(np.float32), (rows - row0).astype(np.float32))
            # u, v, w at the nodes as channels 0-2 of one 4-channel image (channel 3 unused): one
            # 4-channel remap costs about a third of three single-channel ones (or of one
            # 3-channel one), and interpolates each channel to the same bits as a remap of its own.
            nodes = np.zeros(block.shape[:2] + (4,), dtype=np.float32)
            for channel, row in enumerate(homography):
                nodes[..., channel] = block @ row[:2] + row[2]
            uvw = cv2.remap(nodes, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            u, v, w = uvw[..., 0], uvw[..., 1], uvw[..., 2]
        else:
            grid_x, grid_y = np.meshgrid(np.asarray(x_px, dtype=np.float64), np.asarray(y_px, dtype=np.float64))
            normalized_x, normalized_y = self.lookup_xy(grid_x.ravel(), grid_y.ravel())
            u, v, w = ((row[0] * normalized_x + row[1] * normalized_y + row[2]).reshape(grid_x.shape).astype(np.float32) for row in homography)
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = u / w, v / w  # new, contiguous arrays: cv2.remap takes them as maps
        if not w.min() > 0:  # rarely: a min is cheaper than the mask (NaN, too, takes the mask's path)
            behind = w <= 0
            u[behind] = -1.0
            v[behind] = -1.0
        return u, v

    def full_grid(self, width: int, height: int) -> np.ndarray:
        """(height, width, 2) float32 normalized coordinates of every pixel centre.

        Uses OpenCV's fixed-point remap (errors ~0.05 px): good for textures, not for edges.
        """
        import cv2

        xs = ((np.arange(width, dtype=np.float32) - self._origin[0]) / self.step_px).astype(np.float32)
        ys = ((np.arange(height, dtype=np.float32) - self._origin[1]) / self.step_px).astype(np.float32)
        map_x, map_y = np.meshgrid(xs, ys)
        return cv2.remap(self._table.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR)


def _grid_maps(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.meshgrid(x, y)`` of two float32 vectors, filled by broadcasting (about 3x faster)."""
    map_x = np.empty((len(y), len(x)), dtype=np.float32)
    map_x[...] = x
    map_y = np.empty((len(y), len(x)), dtype=np.float32)
    map_y[...] = y[:, None]
    return map_x, map_y


@functools.cache
def _sample_offsets(samples: int) -> np.ndarray:
    """Offsets of a pixel's ``samples`` samples along one axis from its centre [px]."""
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    offsets.flags.writeable = False
    return offsets


def _coverage_texture(cells: np.ndarray) -> np.ndarray:
    """(rows, cols, 4) float32 texture for ``cv2.remap``: channel 0 the cells' intensity, channel 1
    ones (sampled together they give weighted and coverage), 2 and 3 zeros.

    Four channels, not two: OpenCV samples a 4-channel float image about three times faster, and
    a nearest-neighbour sample is a copy, so the two channels used hold the same values.
    """
    texture = np.zeros(cells.shape + (4,), dtype=np.float32)
    texture[..., 0] = cells
    texture[..., 1] = 1.0
    return texture


def _sample_single_cell(intensity: float, cell_x: np.ndarray, cell_y: np.ndarray) -> np.ndarray:
    """What ``cv2.remap`` samples of a 1x1-cell texture (nearest, constant zero border), directly.

    Nearest-neighbour sampling rounds a coordinate to the nearest integer (a half to even), and
    only (0, 0) is inside: so a sample is in the cell where both coordinates lie in [-0.5, 0.5]
    (NaN is outside, as are the -1 of rays behind the camera).

    Returns:
        (..., 2) float32 samples: channel 0 the intensity, channel 1 the coverage (as the first
        two channels of :func:`_coverage_texture`).
    """
    inside = np.abs(cell_x) <= 0.5
    inside &= np.abs(cell_y) <= 0.5
    sampled = np.empty(cell_x.shape + (2,), dtype=np.float32)
    sampled[..., 0] = np.where(inside, np.float32(intensity), np.float32(0.0))
    sampled[..., 1] = inside
    return sampled


@functools.cache
def _remap_interpolates_exactly() -> bool:
    """Whether this OpenCV's ``remap`` interpolates float32 images bilinearly at exact positions.

    OpenCV 4.11 and later do; older versions round the positions to 1/32 of a source pixel.
    """
    import cv2

    ramp = np.array([[0.0, 3.0], [0.0, 3.0]], dtype=np.float32)
    at_third = cv2.remap(ramp, np.full((1, 1), 1 / 3, np.float32), np.zeros((1, 1), np.float32), cv2.INTER_LINEAR)
    return bool(abs(float(at_third[0, 0]) - 1.0) < 1e-5)


def _on_fixed_point_grid(positions: np.ndarray) -> bool:
    """Whether ``positions`` are multiples of 1/32 (where even a fixed-point remap is exact)."""
    scaled = np.asarray(positions) * 32.0
    return bool(np.all(scaled == np.round(scaled)))


class PatchRenderer:
    """Composites :class:`PlanarPatch` objects into images of one camera.

    Args:
        camera: The posed camera.
        ray_table: Precomputed rays of ``camera`` (built if not given).
    """

    def __init__(self, camera: PinholeCamera, ray_table: RayTable | None = None):
        self.camera = camera
        self.rays = ray_table if ray_table is not None else RayTable(camera)
        self._transform_world_to_camera = camera.transform_world_to_camera

    def patch_bbox(self, patch: PlanarPatch, margin_px: int = 3) -> tuple[int, int, int, int] | None:
        """Pixel box (x0, y0, x1, y1), exclusive ends, that holds the patch; None if unseen."""
        outline_camera = patch.outline_in_world() @ self._transform_world_to_camera[:3, :3].T + self._transform_world_to_camera[:3, 3]
        if np.any(outline_camera[:, 2] <= 1e-3):
            return None
        # Project a densified outline: with distortion the edges bow between the corners.
        starts = outline_camera[:, None, :]
        ends = outline_camera[[1, 2, 3, 0], None, :]
        edges = starts + _EDGE_FRACTIONS[None, :, None] * (ends - starts)  # (edge, point, xyz)
        pixels = self.camera.intrinsics.project_camera_points(edges.reshape(-1, 3))
        (min_x, min_y), (max_x, max_y) = pixels.min(axis=0), pixels.max(axis=0)
        width, height = self.camera.image_size
        x0 = max(math.floor(min_x) - margin_px, 0)
        y0 = max(math.floor(min_y) - margin_px, 0)
        x1 = min(math.ceil(max_x) + margin_px + 1, width)
        y1 = min(math.ceil(max_y) + margin_px + 1, height)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1

    def coverage(self, patch: PlanarPatch, bbox: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel coverage and coverage-weighted intensity of ``patch`` in ``bbox``.

        Every sample's ray is mapped onto the patch's plane and into its cells by one homography;
        the cells are then sampled nearest-neighbour and the samples of each pixel averaged, with
        OpenCV (which releases the GIL).

        Returns:
            (coverage, weighted): two (y1 - y0, x1 - x0) float32 arrays; the composited pixel is
            ``background * (1 - coverage) + weighted``.
        """
        import cv2

        x0, y0, x1, y1 = bbox
        cell_x, cell_y = self.cell_coordinates(patch, bbox)
        if patch.cells.shape == (1, 1):
            sampled = _sample_single_cell(float(patch.cells[0, 0]), cell_x, cell_y)
        else:
            sampled = cv2.remap(_coverage_texture(patch.cells), cell_x, cell_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if patch.supersampling > 1:
            # An integer-factor INTER_AREA resize is the mean over each pixel's samples.
            sampled = cv2.resize(sampled, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        return sampled[..., 1], sampled[..., 0]

    def cell_coordinates(self, patch: PlanarPatch, bbox: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Cell (column, row) of every sample of ``bbox`` on ``patch``, offset for nearest sampling.

        Returns:
            (cell_x, cell_y): two float32 arrays of ``supersampling`` samples per pixel along each
            axis; a sample lies in cell (c, r) where they round to (c, r) (minus half a cell:
            ``cv2.remap``'s nearest-neighbour sampling rounds, and cell floor(c) is wanted);
            -1 for rays that meet the patch's plane behind the camera.
        """
        x0, y0, x1, y1 = bbox
        offsets = _sample_offsets(patch.supersampling)
        xs = (np.arange(x0, x1)[:, None] + offsets[None, :]).ravel()
        ys = (np.arange(y0, y1)[:, None] + offsets[None, :]).ravel()
        transform_patch_to_camera = self._transform_world_to_camera @ patch.transform_patch_to_world
        # Normalized image point (x_n, y_n, 1) -> patch plane (a, b, 1) -> cell (column, row).
        plane_from_normalized = np.linalg.inv(transform_patch_to_camera[:3, [0, 1, 3]])
        rows, cols = patch.cells.shape
        cell_from_plane = np.array([[cols / patch.width_m, 0.0, 0.5 * cols - 0.5], [0.0, -rows / patch.height_m, 0.5 * rows - 0.5], [0.0, 0.0, 1.0]])
        return self.rays.map_grid(xs, ys, cell_from_plane @ plane_from_normalized)

    def composite(
        self,
        image: np.ndarray,
        patch: PlanarPatch,
        scale: float = 255.0,
        origin_px: tuple[int, int] = (0, 0),
        bbox: tuple[int, int, int, int] | None = None,
    ) -> tuple[int, int, int, int] | None:
        """Draw ``patch`` into ``image`` (uint8 gray or BGR, in place); return its box or None.

        Args:
            image: The camera image, or a crop of it whose top-left pixel is the image's pixel
                ``origin_px`` (x, y) [px]; only the part of the patch inside the crop is drawn.
            patch: The patch.
            scale: Image value of intensity 1.
            origin_px: Position of ``image`` in the camera image [px].
            bbox: The patch's :meth:`patch_bbox` when already known.

        Returns:
            The patch's box in camera-image pixels, or None if it is unseen or misses the crop.
        """
        if bbox is None:
            bbox = self.patch_bbox(patch)
        if bbox is None:
            return None
        origin_x, origin_y = origin_px
        x0, y0 = max(bbox[0], origin_x), max(bbox[1], origin_y)
        x1, y1 = min(bbox[2], origin_x + image.shape[1]), min(bbox[3], origin_y + image.shape[0])
        if x1 <= x0 or y1 <= y0:
            return None
        coverage, weighted = self.coverage(patch, (x0, y0, x1, y1))
        target = image[y0 - origin_y : y1 - origin_y, x0 - origin_x : x1 - origin_x]
        if patch.supersampling == 1:
            _paint_covered(target, coverage, weighted, scale)
        else:
            _blend(target, coverage, weighted, scale)
        return bbox


def _blend(target: np.ndarray, coverage: np.ndarray, weighted: np.ndarray, scale: float) -> None:
    """``target = target * (1 - coverage) + weighted * scale``, rounded, in place (uint8 gray or BGR)."""
    import cv2

    region = target.astype(np.float32)
    keep, add = 1.0 - coverage, weighted * np.float32(scale) + np.float32(0.5)
    if region.ndim == 3:
        # Repeated per channel by cv2.merge: numpy's broadcasting over a last axis of 3 takes twice
        # as long as the arithmetic on contiguous arrays (the same products and sums).
        keep, add = (cv2.merge([plane] * region.shape[2]).reshape(region.shape) for plane in (keep, add))
    # In place, and rounded by the +0.5 and the truncating cast.
    region *= keep
    region += add
    target[...] = np.clip(region, 0, 255, out=region)


def _paint_covered(target: np.ndarray, coverage: np.ndarray, weighted: np.ndarray, scale: float) -> None:
    """:func:`_blend` where every pixel is covered entirely or not at all (one sample per pixel).

    The blend then keeps an uncovered pixel (``p * 1 + 0.5`` truncates to ``p``) and gives a
    covered one ``weighted * scale + 0.5`` truncated (``p * 0`` is 0): the same bits, written
    by one masked ``cv2.copyTo`` instead of a float pass over every channel of the box (numpy's
    masked copies broadcast over the channels cost more than that pass).
    """
    import cv2

    covered = (coverage > 0).view(np.uint8)
    value = np.clip(weighted * np.float32(scale) + np.float32(0.5), 0, 255).astype(np.uint8)
    if target.ndim == 3:
        value = cv2.merge([value] * target.shape[2]).reshape(target.shape)
    # target may be a view into a larger image: paint a contiguous copy, then write it back.
    target[...] = cv2.copyTo(value, covered, np.ascontiguousarray(target))


def floor_texture(seed: int, texels: int = 512) -> np.ndarray:
    """A tileable procedural floor texture (soft blotches plus grain) in [0, 1].

    Synthesized in the frequency domain, so it repeats without seams.

    Args:
        seed: Texture seed (the floor does not change from frame to frame).
        texels: Edge of the square texture [texels].

    Returns:
        (texels, texels) float32 texture.
    """
    rng = np.random.default_rng(seed)
    frequency = np.fft.fftfreq(texels)
    radius = np.hypot(frequency[:, None], frequency[None, :])
    radius[0, 0] = 1.0
    # A 1/f^1.5 amplitude spectrum: mostly gentle blotches with some fine grain.
    spectrum = (rng.standard_normal((texels, texels)) + 1j * rng.standard_normal((texels, texels))) * radius**-1.5
    spectrum[0, 0] = 0.0
    texture = np.real(np.fft.ifft2(spectrum))
    texture /= max(float(texture.std()), 1e-12)
    grain = rng.standard_normal((texels, texels))
    return np.clip(0.47 + 0.06 * texture + 0.02 * grain, 0.2, 0.7).astype(np.float32)


def render_floor(
    camera: PinholeCamera,
    rays: RayTable,
    texture: np.ndarray,
    texel_m: float = 0.004,
    tint_bgr: tuple[float, float, float] = (0.80, 0.95, 1.10),
    background: float = 0.55,
) -> np.ndarray:
    """The floor (plane Z_W = 0) as the camera sees it, tiled with ``texture``.

    Args:
        camera: The posed camera.
        rays: Its ray table.
        texture: (rows, cols) texture in [0, 1], tiled over the floor.
        texel_m: Size of one texel on the floor [m].
        tint_bgr: Colour of the floor (multiplies the texture), per BGR channel.
        background: Intensity where the rays miss the floor (above the horizon).

    Returns:
        (H, W, 3) uint8 BGR image.
    """
    import cv2

    width, height = camera.image_size
    normalized = rays.full_grid(width, height)
    rotation = camera.transform_camera_to_world[:3, :3].astype(np.float32)
    origin = camera.transform_camera_to_world[:3, 3]
    normalized_x, normalized_y = normalized[..., 0], normalized[..., 1]
    # Ray direction in the world, then its intersection with Z_W = 0 (float32 is ample here).
    ray_x = rotation[0, 0] * normalized_x + rotation[0, 1] * normalized_y + rotation[0, 2]
    ray_y = rotation[1, 0] * normalized_x + rotation[1, 1] * normalized_y + rotation[1, 2]
    ray_z = rotation[2, 0] * normalized_x + rotation[2, 1] * normalized_y + rotation[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.float32(-origin[2]) / ray_z
    valid = scale > 0
    rows, cols = texture.shape
    map_x = np.mod((np.float32(origin[0]) + scale * ray_x) / np.float32(texel_m), cols)
    map_y = np.mod(-(np.float32(origin[1]) + scale * ray_y) / np.float32(texel_m), rows)
    valid &= np.isfinite(map_x) & np.isfinite(map_y)
    map_x[~valid] = 0
    map_y[~valid] = 0
    gray = cv2.remap(texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    gray[~valid] = background
    image = np.empty((height, width, 3), dtype=np.uint8)
    for channel, tint in enumerate(tint_bgr):
        image[..., channel] = np.clip(gray * tint * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return image


def chessboard_patch(inner_corners: tuple[int, int], square_m: float, transform_board_to_world: np.ndarray, supersampling: int = 3) -> PlanarPatch:
    """A printed chessboard (for intrinsics calibration) with a one-square white margin.

    Args:
        inner_corners: (cols, rows) of inner corners, as OpenCV's findChessboardCorners counts.
        square_m: Edge of one square [m].
        transform_board_to_world: 4x4 pose of the board's centre.
        supersampling: Samples per pixel along each axis.
    """
    cols, rows = inner_corners
    squares_x, squares_y = cols + 1, rows + 1
    cells = np.full((squares_y + 2, squares_x + 2), 0.92, dtype=np.float32)
    parity = (np.add.outer(np.arange(squares_y), np.arange(squares_x)) % 2).astype(bool)
    cells[1:-1, 1:-1] = np.where(parity, 0.92, 0.06)
    return PlanarPatch(np.asarray(transform_board_to_world, float), (squares_x + 2) * square_m, (squares_y + 2) * square_m, cells, supersampling)
