"""A synthetic webcam: renders what the lab's overhead camera sees of a world state.

The scene is the paper's set-up (Fig. 3): a textured floor with tag36h11 reference markers, and
a tag on each foot at its true 3-D pose, taken from a
:class:`~nao_lab.robot.world_state.WorldStateProvider` (a simulated robot's ground truth).
The camera is a posed pinhole with lens distortion; by default the Logitech 4K PRO of
``configs/camera/logitech_4k_pro_1080p.yaml``. Sensor effects (noise, blur, exposure changes,
occlusions, tag dropouts) are deterministic for a seed: frame ``n`` of a seed is always the same.
Each frame carries its :class:`SyntheticGroundTruth`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from nao_lab.world import WorldState, WorldStateProvider
from nao_lab.vision.camera import Camera, Frame
from nao_lab.vision.camera_model import PinholeCamera, default_camera
from nao_lab.vision.feet import SIDES, FeetConfig, FootTag, default_feet
from nao_lab.vision.layout import MarkerLayout, default_layout
from nao_lab.vision.render import PatchRenderer, PlanarPatch, RayTable, floor_texture, render_floor, tag_patch
from nao_lab.vision.tag36h11 import corners_in_tag_frame

#: Top of NAO's foot seen from above, in the left sole frame: centre (x, y) and size [m]
#: (bounding box of the V6 sole outline: x -0.0547..0.1001, y -0.0388..0.0517; right = mirror).
FOOT_PLATE_CENTER_LEFT_M = (0.0227, 0.0065)
FOOT_PLATE_SIZE_M = (0.155, 0.090)
#: Pre-drawn sensor-noise fields and the margin by which their windows shift from frame to frame.
NOISE_FIELDS = 2
NOISE_MARGIN_PX = 64
#: Gray level of the foot plastic.
FOOT_PLATE_INTENSITY = 0.72


@dataclass(frozen=True)
class SyntheticEffects:
    """Sensor and scene effects of the synthetic camera (all deterministic for a seed).

    Attributes:
        noise_sigma: Standard deviation of the additive sensor noise [digital numbers, 0..255].
        blur_sigma_px: Gaussian blur of the optics [px]; 0 disables it.
        motion_blur_px: Length of a horizontal motion-blur streak [px]; 0 disables it.
        exposure_jitter: Relative amplitude of exposure (gain) changes from frame to frame.
        occlusion_probability: Chance per frame and foot that a dark blob covers part of the tag.
        dropout_probability: Chance per frame and foot that the tag is hidden entirely.
    """

    noise_sigma: float = 2.0
    blur_sigma_px: float = 0.6
    motion_blur_px: float = 0.0
    exposure_jitter: float = 0.05
    occlusion_probability: float = 0.0
    dropout_probability: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_sigma", "blur_sigma_px", "motion_blur_px", "exposure_jitter"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("occlusion_probability", "dropout_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")


#: No noise, blur or exposure change: an ideal sensor.
IDEAL_EFFECTS = SyntheticEffects(noise_sigma=0.0, blur_sigma_px=0.0, exposure_jitter=0.0)


@dataclass(frozen=True)
class FootTruth:
    """Where one foot and its tag really were in a synthetic frame.

    Attributes:
        side: "left" or "right".
        tag_id: ID of the foot's tag.
        transform_sole_to_world: 4x4 true sole pose.
        x_m: Sole x in the world [m].
        y_m: Sole y in the world [m].
        yaw_rad: Sole heading from X_W [rad].
        z_m: Sole height above the floor [m] (0 in stance).
        tag_corners_px: (4, 2) true tag corners in the image, detector order (OpenCV pixels).
        in_view: All tag corners inside the image and the tag faces the camera.
        dropped: The tag was hidden entirely (dropout effect).
        occluded: A blob covers part of the tag (occlusion effect).
    """

    side: str
    tag_id: int
    transform_sole_to_world: np.ndarray
    x_m: float
    y_m: float
    yaw_rad: float
    z_m: float
    tag_corners_px: np.ndarray
    in_view: bool
    dropped: bool
    occluded: bool

    @property
    def visible(self) -> bool:
        """The whole tag could be seen (in view, not dropped, not occluded)."""
        return self.in_view and not self.dropped and not self.occluded


@dataclass(frozen=True)
class SyntheticGroundTruth:
    """Ground truth of one synthetic frame.

    Attributes:
        world_state: The world state rendered.
        feet: Truth per side ("left", "right").
        marker_corners_px: Detector-order corners (4, 2) of every floor marker in view, by ID.
        exposure_gain: Gain applied to the image.
    """

    world_state: WorldState
    feet: dict[str, FootTruth]
    marker_corners_px: dict[int, np.ndarray] = field(default_factory=dict)
    exposure_gain: float = 1.0


def _yaw_of(transform: np.ndarray) -> float:
    return math.atan2(transform[1, 0], transform[0, 0])


class SyntheticCamera(Camera):
    """Renders the lab's webcam view of a simulated world.

    Args:
        world: Source of the true poses of the soles.
        clock_ns: Capture-time source [ns]; by default the world state's own stamp.
        camera: Posed pinhole camera; default :func:`~nao_lab.vision.camera_model.default_camera`.
        layout: Floor markers to draw; default the shipped layout.
        feet: Foot tags to draw; default the shipped ``feet.yaml``.
        effects: Sensor effects; default :class:`SyntheticEffects()`.
        seed: Seed of every random effect and of the floor texture.
        extra_patches: Further static flat patches (e.g. a calibration target) to draw.
        grayscale: Deliver (H, W) gray frames instead of BGR.
    """

    def __init__(
        self,
        world: WorldStateProvider,
        clock_ns: Callable[[], int] | None = None,
        camera: PinholeCamera | None = None,
        layout: MarkerLayout | None = None,
        feet: FeetConfig | None = None,
        effects: SyntheticEffects | None = None,
        seed: int = 0,
        extra_patches: tuple[PlanarPatch, ...] = (),
        grayscale: bool = False,
    ):
        self.world = world
        self.clock_ns = clock_ns
        self.camera = camera if camera is not None else default_camera()
        self.layout = layout if layout is not None else default_layout()
        self.feet = feet if feet is not None else default_feet()
        self.effects = effects if effects is not None else SyntheticEffects()
        self.seed = int(seed)
        self.grayscale = grayscale
        self._index = 0
        rays = RayTable(self.camera)
        self.renderer = PatchRenderer(self.camera, rays)
        base = render_floor(self.camera, rays, floor_texture(self.seed))
        self._marker_corners_px: dict[int, np.ndarray] = {}
        width, height = self.camera.image_size
        for marker in self.layout.all_markers:
            patch = tag_patch(marker.tag_id, marker.size_m, marker.transform_tag_to_world)
            if self.renderer.composite(base, patch) is None:
                continue
            corners = self.camera.project(marker.corners_in_world())
            if np.all((corners >= 0) & (corners <= [width - 1, height - 1])):
                self._marker_corners_px[marker.tag_id] = corners
        for patch in extra_patches:
            self.renderer.composite(base, patch)
        self._base = base
        self._noise_bank = self._make_noise_bank()

    def _make_noise_bank(self) -> list[np.ndarray]:
        if self.effects.noise_sigma <= 0:
            return []
        width, height = self.camera.image_size
        rng = np.random.default_rng([self.seed, 0x6E6F697365])
        shape = (height + NOISE_MARGIN_PX, width + NOISE_MARGIN_PX, 3)
        return [np.round(rng.standard_normal(shape, dtype=np.float32) * self.effects.noise_sigma).astype(np.int16) for _ in range(NOISE_FIELDS)]

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return self.camera.image_size

    @property
    def frame_index(self) -> int:
        """Index of the next frame."""
        return self._index

    def render(self, state: WorldState, index: int) -> tuple[np.ndarray, SyntheticGroundTruth]:
        """Image and ground truth of ``state`` as frame ``index`` (pure; no clock, no counter)."""
        rng = np.random.default_rng([self.seed, index])
        effects = self.effects
        image = self._base.copy()
        feet_truth: dict[str, FootTruth] = {}
        width, height = self.camera.image_size
        camera_position = self.camera.position_in_world_m
        for side in SIDES:
            foot = self.feet.foot(side)
            transform_sole = np.asarray(state.transform_sole_to_world(side), dtype=np.float64)
            transform_tag = transform_sole @ foot.transform_tag_to_sole
            corners_world = corners_in_tag_frame(foot.size_m) @ transform_tag[:3, :3].T + transform_tag[:3, 3]
            corners_px = self.camera.project(corners_world)
            faces_camera = float(np.dot(transform_tag[:3, 2], camera_position - transform_tag[:3, 3])) > 0
            in_view = faces_camera and bool(np.all((corners_px >= 0) & (corners_px <= [width - 1, height - 1])))
            dropped = bool(rng.random() < effects.dropout_probability)
            occluded = bool(rng.random() < effects.occlusion_probability)
            if not dropped and faces_camera:
                self.renderer.composite(image, self._foot_plate(foot, transform_sole))
                self.renderer.composite(image, tag_patch(foot.tag_id, foot.size_m, transform_tag))
                if occluded:
                    self._draw_occluder(image, corners_px, rng)
            feet_truth[side] = FootTruth(
                side=side,
                tag_id=foot.tag_id,
                transform_sole_to_world=transform_sole,
                x_m=float(transform_sole[0, 3]),
                y_m=float(transform_sole[1, 3]),
                yaw_rad=_yaw_of(transform_sole),
                z_m=float(transform_sole[2, 3]),
                tag_corners_px=corners_px,
                in_view=in_view,
                dropped=dropped,
                occluded=occluded and not dropped and faces_camera,
            )
        gain = self._apply_sensor(image, index, rng)
        if self.grayscale:
            import cv2

            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        truth = SyntheticGroundTruth(state, feet_truth, dict(self._marker_corners_px), gain)
        return image, truth

    def render_frame(self, index: int) -> Frame:
        """Frame ``index`` of the world as it is now, without advancing the frame counter."""
        state = self.world.world_state()
        stamp_ns = int(self.clock_ns()) if self.clock_ns is not None else int(state.stamp_ns)
        image, truth = self.render(state, index)
        return Frame(image=image, stamp_ns=stamp_ns, index=index, ground_truth=truth)

    def read(self) -> Frame:
        """Render the world as it is now."""
        if self.closed:
            from nao_lab.errors import CameraError

            raise CameraError("the synthetic camera is closed")
        index = self._index
        self._index += 1
        return self.render_frame(index)

    def _close(self) -> None:
        self._base = np.zeros((0, 0, 3), dtype=np.uint8)

    def _foot_plate(self, foot: FootTag, transform_sole: np.ndarray) -> PlanarPatch:
        center_x, center_y = FOOT_PLATE_CENTER_LEFT_M
        if foot.side == "right":
            center_y = -center_y
        plate = np.eye(4)
        # Just below the tag so that the tag is drawn on top of it.
        plate[:3, 3] = (center_x, center_y, max(foot.height_m - 1e-4, 0.0))
        cells = np.full((1, 1), FOOT_PLATE_INTENSITY, dtype=np.float32)
        return PlanarPatch(transform_sole @ plate, FOOT_PLATE_SIZE_M[0], FOOT_PLATE_SIZE_M[1], cells, supersampling=1)

    def _draw_occluder(self, image: np.ndarray, corners_px: np.ndarray, rng: np.random.Generator) -> None:
        import cv2

        center = corners_px.mean(axis=0)
        edge_px = float(np.linalg.norm(corners_px[1] - corners_px[0]))
        # A blob over a part of the tag, like a cable or the other foot's edge.
        offset = rng.uniform(-0.5, 0.5, size=2) * edge_px
        axes = (max(int(edge_px * rng.uniform(0.25, 0.5)), 2), max(int(edge_px * rng.uniform(0.15, 0.35)), 2))
        cv2.ellipse(image, (int(center[0] + offset[0]), int(center[1] + offset[1])), axes, float(rng.uniform(0, 180)), 0, 360, (40, 45, 50), -1, cv2.LINE_AA)

    def _apply_sensor(self, image: np.ndarray, index: int, rng: np.random.Generator) -> float:
        import cv2

        effects = self.effects
        # Slow auto-exposure drift plus a small frame-to-frame flicker.
        gain = 1.0
        if effects.exposure_jitter > 0:
            phase = 2 * math.pi * index / 90.0 + (self.seed % 97)
            gain = 1.0 + effects.exposure_jitter * (0.8 * math.sin(phase) + 0.2 * rng.uniform(-1, 1))
            cv2.convertScaleAbs(image, dst=image, alpha=gain)
        if effects.blur_sigma_px > 0:
            cv2.GaussianBlur(image, (0, 0), effects.blur_sigma_px, dst=image)
        if effects.motion_blur_px >= 1:
            length = int(round(effects.motion_blur_px))
            kernel = np.full((1, length), 1.0 / length, dtype=np.float32)
            cv2.filter2D(image, -1, kernel, dst=image)
        if effects.noise_sigma > 0:
            # A window of a pre-drawn noise field at a random offset: drawing 6 M fresh normals
            # per frame would cost more than the rest of the rendering.
            height, width = image.shape[:2]
            field = self._noise_bank[int(rng.integers(len(self._noise_bank)))]
            dy, dx = (int(v) for v in rng.integers(0, NOISE_MARGIN_PX, size=2))
            window = field[dy : dy + height, dx : dx + width]
            cv2.add(image, window, dst=image, dtype=cv2.CV_8U)
        return float(gain)
