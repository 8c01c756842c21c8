"""A synthetic webcam: renders what the lab's overhead camera sees of a world state.

The scene is the paper's set-up (Fig. 3): a textured floor with tag36h11 reference markers, and
a tag on each foot at its true 3-D pose, taken from a
:class:`~nao_lab.world.WorldStateProvider` (a simulated robot's ground truth).
The camera is a posed pinhole with lens distortion; by default the Logitech 4K PRO of
``configs/camera/logitech_4k_pro_1080p.yaml``. Sensor effects (noise, blur, exposure changes,
occlusions, tag dropouts) are deterministic for a seed: frame ``n`` of a seed is always the same.
Each frame carries its :class:`SyntheticGroundTruth`.

Only the feet move, so the floor and its markers are rendered (and blurred) once; a frame is the
cached background with each foot's plate and tag drawn into a small crop around the foot, the
crop blurred, and exposure gain plus sensor noise applied in one OpenCV pass. That is the same
image, pixel for pixel, as drawing and blurring the whole frame (``render(..., full_frame=True)``).

A webcam's faults (motion blur, rolling shutter, MJPEG, auto-exposure steps, dropped or repeated
frames, a knocked or drifting camera) are options on top, all off by default
(:mod:`nao_lab.vision.webcam_effects`, config ``camera.effects``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from nao_lab.vision.camera import Camera, Frame
from nao_lab.vision.camera_model import PinholeCamera, default_camera
from nao_lab.vision.feet import SIDES, FeetConfig, FootTag, default_feet
from nao_lab.vision.layout import MarkerLayout, default_layout
from nao_lab.vision.render import PatchRenderer, PlanarPatch, RayTable, floor_texture, render_floor, tag_patch
from nao_lab.vision.sensor_exposure import SensorExposure, expose
from nao_lab.vision.tag36h11 import corners_in_tag_frame
from nao_lab.vision.webcam_effects import (
    MAX_SUBFRAME_SAMPLES,
    NO_WEBCAM_EFFECTS,
    SUBFRAME_STEP_PX,
    WebcamEffects,
    extrapolated_transform,
    moved_transform,
    quantized_offset,
    subframe_weights,
)
from nao_lab.world import WorldState, WorldStateProvider

#: Top of NAO's foot seen from above, in the left sole frame: centre (x, y) and size [m]
#: (bounding box of the V6 sole outline: x -0.0547..0.1001, y -0.0388..0.0517; right = mirror).
FOOT_PLATE_CENTER_LEFT_M = (0.0227, 0.0065)
FOOT_PLATE_SIZE_M = (0.155, 0.090)
#: Samples per pixel along each axis of a foot tag, drawn every frame (the still floor
#: markers keep the default 4): 3 anti-aliases the edges as well for the detector's corner fit.
FOOT_TAG_SUPERSAMPLING = 3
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
        webcam: A webcam's faults on top (:mod:`nao_lab.vision.webcam_effects`); all off by default.
    """

    noise_sigma: float = 2.0
    blur_sigma_px: float = 0.6
    motion_blur_px: float = 0.0
    exposure_jitter: float = 0.05
    occlusion_probability: float = 0.0
    dropout_probability: float = 0.0
    webcam: WebcamEffects = NO_WEBCAM_EFFECTS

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
        frame_fault: "dropped" or "duplicated" when the image is the frame before's (the
            truth is then that frame's too), else None.
    """

    world_state: WorldState
    feet: dict[str, FootTruth]
    marker_corners_px: dict[int, np.ndarray] = field(default_factory=dict)
    exposure_gain: float = 1.0
    frame_fault: str | None = None


def _yaw_of(transform: np.ndarray) -> float:
    return math.atan2(transform[1, 0], transform[0, 0])


@dataclass(frozen=True)
class FootTagView:
    """Where a foot's tag is, seen by a camera: the sole and tag poses in the world, the tag's
    corners in the image, whether it faces the camera, and whether all of it is in the image."""

    transform_sole_to_world: np.ndarray
    transform_tag_to_world: np.ndarray
    corners_px: np.ndarray
    faces_camera: bool
    in_view: bool

    @classmethod
    def of(cls, camera: PinholeCamera, foot: FootTag, state: WorldState, side: str) -> FootTagView:
        """The view of ``side``'s tag in ``state`` (one definition for every camera that draws
        the feet: the synthetic one and the rendered one)."""
        width, height = camera.image_size
        transform_sole = np.asarray(state.transform_sole_to_world(side), dtype=np.float64)
        transform_tag = transform_sole @ foot.transform_tag_to_sole
        corners_world = corners_in_tag_frame(foot.size_m) @ transform_tag[:3, :3].T + transform_tag[:3, 3]
        corners_px = camera.project(corners_world)
        faces_camera = float(np.dot(transform_tag[:3, 2], camera.position_in_world_m - transform_tag[:3, 3])) > 0
        in_view = faces_camera and bool(np.all((corners_px >= 0) & (corners_px <= [width - 1, height - 1])))
        return cls(transform_sole, transform_tag, corners_px, faces_camera, in_view)

    def truth(self, side: str, tag_id: int, dropped: bool, occluded: bool) -> FootTruth:
        """The frame's truth of this foot."""
        transform_sole = self.transform_sole_to_world
        return FootTruth(
            side=side,
            tag_id=tag_id,
            transform_sole_to_world=transform_sole,
            x_m=float(transform_sole[0, 3]),
            y_m=float(transform_sole[1, 3]),
            yaw_rad=_yaw_of(transform_sole),
            z_m=float(transform_sole[2, 3]),
            tag_corners_px=self.corners_px,
            in_view=self.in_view,
            dropped=dropped,
            occluded=occluded,
        )


Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class _FootDrawing:
    """What one frame draws of one foot, in drawing order.

    Attributes:
        patches: (patch, box) of the foot plate and the tag; box (x0, y0, x1, y1) [px, exclusive ends].
        occluder: (centre_px, axes_px, angle_deg) of the occluding ellipse, or None.
        box_px: Box around everything drawn, clipped to the image [px, exclusive ends].
    """

    patches: tuple[tuple[PlanarPatch, Box], ...]
    occluder: tuple[tuple[int, int], tuple[int, int], float] | None
    box_px: Box

    def draw(self, renderer: PatchRenderer, image: np.ndarray, origin_px: tuple[int, int]) -> None:
        """Draw into ``image``, a crop of the camera image with its top-left pixel at ``origin_px``."""
        import cv2

        for patch, box in self.patches:
            renderer.composite(image, patch, origin_px=origin_px, bbox=box)
        if self.occluder is not None:
            (center_x, center_y), axes, angle_deg = self.occluder
            # A blob over a part of the tag, like a cable or the other foot's edge.
            cv2.ellipse(image, (center_x - origin_px[0], center_y - origin_px[1]), axes, angle_deg, 0, 360, (40, 45, 50), -1, cv2.LINE_AA)


def _merge_boxes(boxes: list[Box], margin_px: int) -> list[Box]:
    """``boxes`` with every two that come within ``2 * margin_px`` of each other replaced by their union."""
    merged: list[Box] = []
    for box in boxes:
        while True:
            near = [
                other
                for other in merged
                if box[0] - margin_px < other[2] + margin_px
                and other[0] - margin_px < box[2] + margin_px
                and box[1] - margin_px < other[3] + margin_px
                and other[1] - margin_px < box[3] + margin_px
            ]
            if not near:
                break
            for other in near:
                merged.remove(other)
                box = (min(box[0], other[0]), min(box[1], other[1]), max(box[2], other[2]), max(box[3], other[3]))
        merged.append(box)
    return merged


def _grow(box: Box, margin_px: int, image_size: tuple[int, int]) -> Box:
    """``box`` grown by ``margin_px`` on every side, clipped to an image of (width, height)."""
    width, height = image_size
    return max(box[0] - margin_px, 0), max(box[1] - margin_px, 0), min(box[2] + margin_px, width), min(box[3] + margin_px, height)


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
        self._prepared: tuple[int, np.ndarray, float, np.ndarray | None] | None = None  # (frame index, exposed background, gain, noise)
        self._nominal_camera = self.camera  # where the stand holds it; a pose effect moves it
        self._pose_offset: tuple[tuple[float, ...], tuple[float, ...]] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._floor_texture = floor_texture(self.seed)
        self._extra_patches = tuple(extra_patches)
        # the latest world state given (the feet's motion) and the latest frame delivered (a fault repeats it)
        self._motion_from: WorldState | None = None
        self._delivered: tuple[np.ndarray, SyntheticGroundTruth] | None = None
        self._build_background()
        self._exposure = SensorExposure(self.effects, self.seed, self.camera.image_size)

    def _build_background(self) -> None:
        """Draw (and blur) the floor, its markers and the extra patches as ``self.camera`` sees them."""
        rays = RayTable(self.camera)
        self.renderer = PatchRenderer(self.camera, rays)
        base = render_floor(self.camera, rays, self._floor_texture)
        self._marker_corners_px: dict[int, np.ndarray] = {}
        width, height = self.camera.image_size
        for marker in self.layout.all_markers:
            patch = tag_patch(marker.tag_id, marker.size_m, marker.transform_tag_to_world)
            if self.renderer.composite(base, patch) is None:
                continue
            corners = self.camera.project(marker.corners_in_world())
            if np.all((corners >= 0) & (corners <= [width - 1, height - 1])):
                self._marker_corners_px[marker.tag_id] = corners
        for patch in self._extra_patches:
            self.renderer.composite(base, patch)
        self._base = base
        self._blur_reach_px = self._blur_reach()
        self._blurred_base = base
        if self._blur_reach_px > 0:
            self._blurred_base = base.copy()
            self._blur(self._blurred_base)

    def _place_camera(self, index: int) -> None:
        """Move the camera where the pose effect has it at frame ``index`` (redrawing the background
        when it moved): the tracker keeps the calibration of the camera where it was."""
        pose = self.effects.webcam.pose
        if pose is None:
            return
        offset = quantized_offset(pose, self.effects.webcam.time_s(index))
        if offset == self._pose_offset:
            return
        self._pose_offset = offset
        nominal = self._nominal_camera
        self.camera = PinholeCamera(nominal.intrinsics, moved_transform(nominal.transform_camera_to_world, *offset), name=nominal.name)
        self._build_background()
        self._prepared = None

    def _blur_reach(self) -> int:
        """How far the blur effects carry a pixel's value [px] (0: no blur)."""
        effects = self.effects
        reach = 0
        if effects.blur_sigma_px > 0:
            # OpenCV's 8-bit Gaussian kernel spans +/- 3 sigma; 4 sigma + 1 is a safe bound.
            reach += int(math.ceil(4.0 * effects.blur_sigma_px)) + 1
        if effects.motion_blur_px >= 1:
            reach += int(round(effects.motion_blur_px)) // 2 + 1
        return reach

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return self.camera.image_size

    @property
    def frame_index(self) -> int:
        """Index of the next frame."""
        return self._index

    def render(self, state: WorldState, index: int, full_frame: bool = False) -> tuple[np.ndarray, SyntheticGroundTruth]:
        """Image and ground truth of ``state`` as frame ``index`` (pure; no clock, no counter).

        Args:
            state: The world state to draw.
            index: Frame index: with the seed, it fixes every random effect of the frame.
            full_frame: Draw and blur the whole frame instead of the feet's crops over the cached
                background (slower, same pixels; the reference the fast path is tested against).
        """
        effects = self.effects
        webcam = effects.webcam
        self._place_camera(index)
        before, interval_s = self._motion_since(state)
        fault = webcam.frame_faults.fault(self.seed, index) if webcam.frame_faults is not None else None
        if fault is not None and self._delivered is not None:
            # the host still holds the frame before: that image (and what it showed) again
            self._prepared = None
            image, truth = self._delivered
            return image.copy(), replace(truth, frame_fault=fault)
        rng = np.random.default_rng([self.seed, index])
        drawings: list[_FootDrawing] = []
        moving: list[tuple[FootTag, np.ndarray, np.ndarray, _FootDrawing]] = []  # (foot, sole now, sole before, drawing)
        feet_truth: dict[str, FootTruth] = {}
        for side in SIDES:
            foot = self.feet.foot(side)
            view = FootTagView.of(self.camera, foot, state, side)
            transform_sole, transform_tag, corners_px, faces_camera = (
                view.transform_sole_to_world,
                view.transform_tag_to_world,
                view.corners_px,
                view.faces_camera,
            )
            dropped = bool(rng.random() < effects.dropout_probability)
            occluded = bool(rng.random() < effects.occlusion_probability)
            if not dropped and faces_camera:
                drawing = self._foot_drawing(foot, transform_sole, transform_tag, corners_px if occluded else None, rng)
                if drawing is not None:
                    drawings.append(drawing)
                    if before is not None:
                        moving.append((foot, transform_sole, np.asarray(before.transform_sole_to_world(side), dtype=np.float64), drawing))
            feet_truth[side] = view.truth(side, foot.tag_id, dropped, occluded and not dropped and faces_camera)
        timed = self._subframe_drawings(moving, interval_s) if moving else None
        gain, noise = self._exposure_of(index)
        if full_frame:
            image = self._draw_whole_frame(drawings, gain, noise, timed)
        else:
            image = self._draw_over_background(drawings, gain, noise, index, timed)
        if webcam.mjpeg is not None:  # the webcam sends colour JPEGs; a gray frame is the host's conversion
            image = webcam.mjpeg.round_trip(image)
        if self.grayscale:
            import cv2

            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        truth = SyntheticGroundTruth(state, feet_truth, dict(self._marker_corners_px), gain)
        if webcam.frame_faults is not None:
            self._delivered = (image.copy(), truth)
        return image, truth

    def _motion_since(self, state: WorldState) -> tuple[WorldState | None, float]:
        """The world state before ``state`` and the time between them [s], when the effects need the
        feet's motion and the two are 0.1 ms to 0.25 s apart (else None: the feet are taken still)."""
        if not self.effects.webcam.needs_motion:
            return None, 0.0
        before, self._motion_from = self._motion_from, state
        if before is None:
            return None, 0.0
        interval_s = (int(state.stamp_ns) - int(before.stamp_ns)) * 1e-9
        return (before, interval_s) if 1e-4 <= interval_s <= 0.25 else (None, 0.0)

    def _subframe_drawings(
        self, moving: list[tuple[FootTag, np.ndarray, np.ndarray, _FootDrawing]], interval_s: float
    ) -> tuple[np.ndarray, list[list[_FootDrawing]], float] | None:
        """The moving feet drawn at the sub-frame instants their pixels integrate over.

        Returns:
            (instants relative to the frame's [s], the drawings at each, exposure time [s]),
            or None when the feet move less than 0.01 px over those instants.
        """
        webcam = self.effects.webcam
        exposure_s = webcam.motion_blur.exposure_s if webcam.motion_blur is not None else 0.0
        height = self.camera.image_size[1]
        rows = (min(d.box_px[1] for *_, d in moving) - 16, max(d.box_px[3] for *_, d in moving) + 16)
        row_times_s = webcam.rolling_shutter.row_time_s(np.asarray(rows), height) if webcam.rolling_shutter is not None else np.zeros(2)
        first_s, last_s = float(row_times_s[0]) - exposure_s / 2, float(row_times_s[1]) + exposure_s / 2
        if last_s - first_s <= 0:
            return None

        def tag_transform(foot: FootTag, now: np.ndarray, previous: np.ndarray, dt_s: float) -> np.ndarray:
            return extrapolated_transform(now, previous, interval_s, dt_s) @ foot.transform_tag_to_sole

        travel_px = 0.0
        for foot, now, previous, _ in moving:
            centres = [self.camera.project(tag_transform(foot, now, previous, dt_s)[:3, 3][None, :])[0] for dt_s in (first_s, last_s)]
            travel_px = max(travel_px, float(np.linalg.norm(centres[1] - centres[0])))
        if travel_px < 0.01:
            return None
        least = webcam.motion_blur.samples if webcam.motion_blur is not None else 2
        count = int(min(max(math.ceil(travel_px / SUBFRAME_STEP_PX) + 1, least), MAX_SUBFRAME_SAMPLES))
        instants_s = np.linspace(first_s, last_s, count)
        drawings_at: list[list[_FootDrawing]] = []
        for dt_s in instants_s:
            at_instant = []
            for foot, now, previous, drawing in moving:
                sole = extrapolated_transform(now, previous, interval_s, float(dt_s))
                # no occluder drawn here (so no random draw): the frame's own is reused below
                moved = self._foot_drawing(foot, sole, sole @ foot.transform_tag_to_sole, None, np.random.default_rng(0))
                if moved is not None:
                    # the occluder is in the scene, not on the foot: it stays where the frame has it
                    at_instant.append(replace(moved, occluder=drawing.occluder, box_px=_union(moved.box_px, drawing.box_px)))
            drawings_at.append(at_instant)
        return instants_s, drawings_at, exposure_s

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
        faults = self.effects.webcam.frame_faults
        while faults is not None and faults.fault(self.seed, index) == "dropped":
            index += 1  # never arrives: the frame read next is the one after (its index tells)
        self._index = index + 1
        return self.render_frame(index)

    def _close(self) -> None:
        self._base = self._blurred_base = np.zeros((0, 0, 3), dtype=np.uint8)

    def _foot_plate(self, foot: FootTag, transform_sole: np.ndarray) -> PlanarPatch:
        return PlanarPatch(transform_sole @ _transform_plate_to_sole(foot), FOOT_PLATE_SIZE_M[0], FOOT_PLATE_SIZE_M[1], _FOOT_PLATE_CELLS, supersampling=1)

    def _foot_drawing(
        self,
        foot: FootTag,
        transform_sole: np.ndarray,
        transform_tag: np.ndarray,
        occluded_corners_px: np.ndarray | None,
        rng: np.random.Generator,
    ) -> _FootDrawing | None:
        """The foot's plate, tag and (given the tag's corners) occluder; None if nothing is in view."""
        patches = []
        for patch in (self._foot_plate(foot, transform_sole), tag_patch(foot.tag_id, foot.size_m, transform_tag, supersampling=FOOT_TAG_SUPERSAMPLING)):
            box = self.renderer.patch_bbox(patch)
            if box is not None:
                patches.append((patch, box))
        boxes = [box for _, box in patches]
        occluder = None
        if occluded_corners_px is not None:
            center = occluded_corners_px.mean(axis=0)
            edge_px = float(np.linalg.norm(occluded_corners_px[1] - occluded_corners_px[0]))
            offset = rng.uniform(-0.5, 0.5, size=2) * edge_px
            axes = (max(int(edge_px * rng.uniform(0.25, 0.5)), 2), max(int(edge_px * rng.uniform(0.15, 0.35)), 2))
            center_px = (int(center[0] + offset[0]), int(center[1] + offset[1]))
            occluder = (center_px, axes, float(rng.uniform(0, 180)))
            # The ellipse lies within its long semi-axis of its centre; anti-aliasing adds a pixel.
            reach = max(axes) + 2
            boxes.append((center_px[0] - reach, center_px[1] - reach, center_px[0] + reach + 1, center_px[1] + reach + 1))
        if not boxes:
            return None
        box = _grow((min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes)), 0, self.camera.image_size)
        if box[2] <= box[0] or box[3] <= box[1]:
            return None
        return _FootDrawing(tuple(patches), occluder, box)

    def _blur(self, image: np.ndarray) -> None:
        """Optics and motion blur, in place."""
        import cv2

        effects = self.effects
        if effects.blur_sigma_px > 0:
            cv2.GaussianBlur(image, (0, 0), effects.blur_sigma_px, dst=image)
        if effects.motion_blur_px >= 1:
            length = int(round(effects.motion_blur_px))
            kernel = np.full((1, length), 1.0 / length, dtype=np.float32)
            cv2.filter2D(image, -1, kernel, dst=image)

    def prepare(self, index: int) -> None:
        """Expose the background of frame ``index`` now, ahead of :meth:`render` (a live
        pipeline does it while it waits for the frame's capture: the capture then costs only
        the feet). The frame's pixels are the same either way."""
        self._place_camera(index)
        gain, noise = self._exposure.of_frame(index)
        self._prepared = (index, expose(self._blurred_base, gain, noise), gain, noise)

    def _exposure_of(self, index: int) -> tuple[float, np.ndarray | None]:
        """Gain and noise of frame ``index``: the prepared frame's when it is that one (the same
        values, from the same seeded streams, not drawn twice)."""
        prepared = self._prepared
        if prepared is not None and prepared[0] == index:
            return prepared[2], prepared[3]
        return self._exposure.of_frame(index)

    def _draw_whole_frame(self, drawings: list[_FootDrawing], gain: float, noise: np.ndarray | None, timed=None) -> np.ndarray:
        """The frame made the direct way: draw on the sharp background, blur all of it, expose."""
        image = self._base.copy()
        self._draw_feet(image, (0, 0), drawings, timed)
        self._blur(image)
        return expose(image, gain, noise)

    def _draw_over_background(self, drawings: list[_FootDrawing], gain: float, noise: np.ndarray | None, index: int = -1, timed=None) -> np.ndarray:
        """The same frame from the cached blurred background, redrawing only around the feet.

        A pixel within ``reach`` of a foot's drawing differs from the blurred background; it is
        redrawn from a sharp crop reaching ``reach`` further, so that the blur sees every pixel it
        would see in the whole frame (at the image border the crop's border is the image's, with
        the same reflection). Feet whose crops would overlap share one crop, and every drawing
        meeting a crop is drawn into it in frame order, so each pixel is what the whole frame has.
        """
        prepared, self._prepared = self._prepared, None
        image = prepared[1] if prepared is not None and prepared[0] == index else expose(self._blurred_base, gain, noise)
        size = self.camera.image_size
        reach = self._blur_reach_px
        boxes = [drawing.box_px for drawing in drawings]
        if timed is not None:  # the feet's pixels over the whole exposure (and readout)
            boxes += [drawing.box_px for at_instant in timed[1] for drawing in at_instant]
        for box in _merge_boxes(boxes, 2 * reach):
            x0, y0, x1, y1 = _grow(box, reach, size)
            crop_x0, crop_y0, crop_x1, crop_y1 = _grow(box, 2 * reach, size)
            # A copy, not a view: OpenCV's filters would read the parent's pixels past a view's edge.
            crop = self._base[crop_y0:crop_y1, crop_x0:crop_x1].copy()
            self._draw_feet(crop, (crop_x0, crop_y0), drawings, timed)
            self._blur(crop)
            redrawn = crop[y0 - crop_y0 : y1 - crop_y0, x0 - crop_x0 : x1 - crop_x0]
            image[y0:y1, x0:x1] = expose(redrawn, gain, None if noise is None else noise[y0:y1, x0:x1])
        return image

    def _draw_feet(self, image: np.ndarray, origin_px: tuple[int, int], drawings: list[_FootDrawing], timed) -> None:
        """Draw the feet into ``image`` (a crop at ``origin_px``): as they are at the frame's instant,
        or, given sub-frame drawings, each row the mean of the drawings over its own exposure."""
        if timed is None:
            for drawing in drawings:
                drawing.draw(self.renderer, image, origin_px)
            return
        instants_s, drawings_at, exposure_s = timed
        rows_px = origin_px[1] + np.arange(image.shape[0])
        shutter = self.effects.webcam.rolling_shutter
        row_times_s = shutter.row_time_s(rows_px, self.camera.image_size[1]) if shutter is not None else np.zeros(len(rows_px))
        weights = subframe_weights(instants_s, row_times_s, exposure_s).astype(np.float32)
        shape = (-1,) + (1,) * (image.ndim - 1)
        total = np.zeros(image.shape, dtype=np.float32)
        for k, at_instant in enumerate(drawings_at):
            layer = image.copy()
            for drawing in at_instant:
                drawing.draw(self.renderer, layer, origin_px)
            total += layer.astype(np.float32) * weights[:, k].reshape(shape)
        np.copyto(image, np.clip(np.rint(total), 0, 255).astype(image.dtype))


#: The foot plate's one cell (read-only: shared by every frame's plates).
_FOOT_PLATE_CELLS = np.full((1, 1), FOOT_PLATE_INTENSITY, dtype=np.float32)
_FOOT_PLATE_CELLS.flags.writeable = False


@functools.cache
def _transform_plate_to_sole(foot: FootTag) -> np.ndarray:
    """4x4 pose of ``foot``'s plate in its sole frame (read-only: shared by every frame)."""
    center_x, center_y = FOOT_PLATE_CENTER_LEFT_M
    if foot.side == "right":
        center_y = -center_y
    plate = np.eye(4)
    # Just below the tag so that the tag is drawn on top of it.
    plate[:3, 3] = (center_x, center_y, max(foot.height_m - 1e-4, 0.0))
    plate.flags.writeable = False
    return plate


def _union(first: Box, second: Box) -> Box:
    return min(first[0], second[0]), min(first[1], second[1]), max(first[2], second[2]), max(first[3], second[3])
