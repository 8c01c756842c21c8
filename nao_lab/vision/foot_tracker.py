"""Foot tracking: each frame gives each foot's sole pose (x, y, yaw) in the world.

Detection is ROI-tracked so that the camera rate, not the detector, bounds the pipeline: a
full 1080p search costs ~20 ms, a crop around a tag ~1 ms. Each frame the tracker

1. searches a crop around each foot's predicted position (last position plus its image
   velocity; overlapping crops are merged);
2. searches the full frame instead when no foot has been seen yet, every
   ``full_frame_interval`` frames (to catch a wrong lock), and right away in the frame where a
   foot is lost; while it stays lost, a full search runs every ``lost_retry_interval`` frames
   and, in between, a crop around its last position that grows with each frame lost;
3. maps the corners to the world (:mod:`nao_lab.vision.foot_pose`).

A lost tag is explicit: ``detected`` is False, the pose is NaN, and ``frames_since_seen``
counts the frames since it was last found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.errors import CalibrationError
from nao_lab.vision.calibration import FloorCalibration
from nao_lab.vision.camera import Frame
from nao_lab.vision.detector import TagDetection, TagDetector
from nao_lab.vision.feet import SIDES, FeetConfig
from nao_lab.vision.foot_pose import METHODS, foot_pose_from_corners


@dataclass(frozen=True)
class FootObservation:
    """One foot in one frame.

    Attributes:
        side: "left" or "right".
        stamp_ns: Capture time of the frame [ns].
        detected: Whether the foot's tag was found in this frame.
        x_m: Sole x in the world [m] (NaN when not detected).
        y_m: Sole y in the world [m] (NaN when not detected).
        yaw_rad: Sole heading from X_W [rad] (NaN when not detected).
        tag_id: ID of the foot's tag.
        decision_margin: Detector decoding margin (NaN when not detected).
        reprojection_error_px: RMS corner reprojection error of the fitted tag [px].
        fit_error_mm: RMS misfit of the mapped corners to a flat square of the tag's size [mm].
        frames_since_seen: 0 when detected; else frames since the last detection (-1: never).
        search: "roi", "full" or "none": where the tag was found.
        corners_px: (4, 2) detected tag corners in OpenCV pixels, detector order (None when
            not detected): the raw measurement, logged for re-processing.
        hamming: Bit errors the detector corrected (-1 when not detected).
    """

    side: str
    stamp_ns: int
    detected: bool
    x_m: float
    y_m: float
    yaw_rad: float
    tag_id: int
    decision_margin: float = float("nan")
    reprojection_error_px: float = float("nan")
    fit_error_mm: float = float("nan")
    frames_since_seen: int = -1
    search: str = "none"
    corners_px: np.ndarray | None = None
    hamming: int = -1


@dataclass(frozen=True)
class RoiTracking:
    """Settings of the ROI tracking.

    Attributes:
        enabled: Search crops around the predicted feet; if False, every frame is searched whole.
        roi_scale: Crop edge over the tag's edge in the image.
        min_roi_px: Smallest crop edge [px].
        full_frame_interval: Frames between periodic full-frame searches (0: never).
        lost_retry_interval: Frames between full-frame searches while a foot is lost.
    """

    enabled: bool = True
    roi_scale: float = 3.0
    min_roi_px: int = 96
    full_frame_interval: int = 30
    lost_retry_interval: int = 5

    def __post_init__(self) -> None:
        if self.roi_scale < 1.5:
            raise ValueError(f"roi_scale must be >= 1.5, got {self.roi_scale}")
        if self.min_roi_px < 16:
            raise ValueError(f"min_roi_px must be >= 16, got {self.min_roi_px}")
        if self.full_frame_interval < 0 or self.lost_retry_interval < 1:
            raise ValueError("full_frame_interval must be >= 0 and lost_retry_interval >= 1")


@dataclass
class _Track:
    center_px: np.ndarray
    velocity_px: np.ndarray
    edge_px: float
    last_frame: int


#: How much rarer the whole-frame retries for a lost foot are in ROI-only tracking.
ROI_ONLY_RETRY_FACTOR = 4
#: Frames after which a lost foot's last position is forgotten (then only full searches find it).
FORGET_AFTER_FRAMES = 30
#: Tags at least this big in the image [px] are searched in their crops at quad_decimate 2
#: first (above the ~30 px that decimation detects reliably; same corner accuracy with refined
#: edges, in about 60 % of the time); a crop where that misses is searched at full resolution.
COARSE_ROI_MIN_EDGE_PX = 40.0
#: Growth of a lost foot's crop per frame lost, relative to its normal size (capped at 4x).
LOST_ROI_GROWTH = 0.5


class FootTracker:
    """Tracks both feet's tags and reports their sole poses in the world.

    Args:
        calibration: Floor calibration of the camera.
        feet: The feet's tags and mountings.
        method: "plane" (tag corners on the tag's own plane; needs a calibration with pose)
            or "floor" (floor homography, no height correction).
        roi: ROI tracking settings.
        full_detector: Detector for full frames (default: quad_decimate 2).
        roi_detector: Detector for crops (default: quad_decimate 1, 1 thread; crops are
            small, and full resolution keeps small tags detectable; with the default, tags of
            at least COARSE_ROI_MIN_EDGE_PX are searched at quad_decimate 2).

    Raises:
        CalibrationError: "plane" with a calibration that has no camera pose.
    """

    def __init__(
        self,
        calibration: FloorCalibration,
        feet: FeetConfig,
        method: str = "plane",
        roi: RoiTracking | None = None,
        full_detector: TagDetector | None = None,
        roi_detector: TagDetector | None = None,
    ):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if method == "plane" and not calibration.has_pose:
            raise CalibrationError(
                "the calibration has no camera pose (a floor homography alone), so foot tags cannot be put on their own plane: "
                "re-run nao-lab calibrate without --homography-only, and it solves the pose; "
                "or use the floor method (vision.method: floor in a trial's config; parallax error of tens of mm)"
            )
        self.calibration = calibration
        self.feet = feet
        self.method = method
        self.roi = roi if roi is not None else RoiTracking()
        self._owned: list[TagDetector] = []
        if full_detector is None:
            full_detector = TagDetector(quad_decimate=2.0)
            self._owned.append(full_detector)
        self.coarse_roi_detector: TagDetector | None = None
        if roi_detector is None:
            roi_detector = TagDetector(quad_decimate=1.0)
            self.coarse_roi_detector = TagDetector(quad_decimate=2.0)
            self._owned += [roi_detector, self.coarse_roi_detector]
        self.full_detector = full_detector
        self.roi_detector = roi_detector
        self._ids = {foot.tag_id: foot.side for foot in feet.feet}
        #: Search the feet's crops only while a foot is tracked (a trial's vision that is behind):
        #: a foot lost from its crop is looked for in its growing crop, and in the whole frame
        #: only every :data:`ROI_ONLY_RETRY_FACTOR` retries.
        self.roi_only = False
        self.reset()

    def reset(self) -> None:
        """Forget all tracks (e.g. after a jump in the video)."""
        self._tracks: dict[str, _Track] = {}
        self._last_seen: dict[str, int] = {}
        # Frame of the first miss of each foot not seen in its last frame (0 for never seen).
        self._lost_since: dict[str, int] = {side: 0 for side in SIDES}
        self._frame = -1

    @property
    def detectors(self) -> tuple[TagDetector, ...]:
        """The detectors this tracker searches with (none may be used by another thread meanwhile)."""
        return tuple(d for d in (self.full_detector, self.roi_detector, self.coarse_roi_detector) if d is not None)

    def close(self) -> None:
        """Free the detectors this tracker created."""
        for detector in self._owned:
            detector.close()

    def __enter__(self) -> FootTracker:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _predicted_roi(self, side: str) -> tuple[int, int, int, int]:
        track = self._tracks[side]
        gap = self._frame - track.last_frame
        center = track.center_px + track.velocity_px * min(gap, 3)
        half = 0.5 * max(self.roi.min_roi_px, self.roi.roi_scale * track.edge_px)
        half *= min(1.0 + LOST_ROI_GROWTH * (gap - 1), 4.0)
        half += float(np.linalg.norm(track.velocity_px)) * min(gap, 3)
        return (int(math.floor(center[0] - half)), int(math.floor(center[1] - half)), int(math.ceil(center[0] + half)), int(math.ceil(center[1] + half)))

    def _search_rois(self, image: np.ndarray, sides: list[str]) -> dict[int, TagDetection]:
        boxes = [list(self._predicted_roi(side)) for side in sides]
        merged: list[list[int]] = []
        for box in boxes:
            for other in merged:
                if box[0] < other[2] and other[0] < box[2] and box[1] < other[3] and other[1] < box[3]:
                    other[:] = [min(box[0], other[0]), min(box[1], other[1]), max(box[2], other[2]), max(box[3], other[3])]
                    break
            else:
                merged.append(box)
        found: dict[int, TagDetection] = {}
        height, width = image.shape[:2]
        coarse = self.coarse_roi_detector is not None and min(self._tracks[side].edge_px for side in sides) >= COARSE_ROI_MIN_EDGE_PX
        for box in merged:
            x0, y0, x1, y1 = max(box[0], 0), max(box[1], 0), min(box[2], width), min(box[3], height)
            if x1 - x0 < 16 or y1 - y0 < 16:
                continue
            detections = self.coarse_roi_detector.detect(image, roi=(x0, y0, x1, y1), tag_ids=self._ids) if coarse else []
            if not coarse or len(detections) < sum(1 for side in sides if self._in_box(side, (x0, y0, x1, y1))):
                detections = self.roi_detector.detect(image, roi=(x0, y0, x1, y1), tag_ids=self._ids)
            for detection in detections:
                found.setdefault(detection.tag_id, detection)
        return found

    def _in_box(self, side: str, box: tuple[int, int, int, int]) -> bool:
        x, y = self._tracks[side].center_px
        return box[0] <= x < box[2] and box[1] <= y < box[3]

    def update(self, frame: Frame) -> dict[str, FootObservation]:
        """Detect the feet in ``frame``.

        Args:
            frame: The camera frame (its size must be the calibrated one).

        Returns:
            {"left": FootObservation, "right": FootObservation}, stamped with the frame's
            capture time.

        Raises:
            CalibrationError: The frame's size differs from the calibrated one.
            ImageFormatError: The image is not a uint8 gray or BGR image.
        """
        if frame.image_size != tuple(self.calibration.image_size):
            self.calibration.check_image_size(frame.image_size)
        self._frame += 1
        image = frame.image
        periodic = not self.roi_only and self.roi.full_frame_interval > 0 and self._frame % self.roi.full_frame_interval == 0
        retry_interval = self.roi.lost_retry_interval * (ROI_ONLY_RETRY_FACTOR if self.roi_only else 1)
        retry_due = any((self._frame - since) % retry_interval == 0 for since in self._lost_since.values())
        searched: dict[str, str]
        if not self.roi.enabled or periodic or retry_due or not self._tracks:
            found = {d.tag_id: d for d in self.full_detector.detect(image, tag_ids=self._ids)}
            searched = {side: "full" for side in SIDES}
        else:
            tracked = [side for side in SIDES if side in self._tracks]
            found = self._search_rois(image, tracked)
            searched = {side: "roi" for side in tracked}
            just_lost = [side for side in tracked if side not in self._lost_since and self.feet.foot(side).tag_id not in found]
            if just_lost and not self.roi_only:
                # Lost in its crop: search the whole frame now rather than a frame late.
                for detection in self.full_detector.detect(image, tag_ids=self._ids):
                    found.setdefault(detection.tag_id, detection)
                searched.update({side: "full" for side in just_lost})
        return {side: self._observe(side, found.get(self.feet.foot(side).tag_id), frame.stamp_ns, searched.get(side, "none")) for side in SIDES}

    def _observe(self, side: str, detection: TagDetection | None, stamp_ns: int, search: str) -> FootObservation:
        foot = self.feet.foot(side)
        nan = float("nan")
        if detection is None:
            self._lost_since.setdefault(side, self._frame)
            track = self._tracks.get(side)
            if track is not None and self._frame - track.last_frame > FORGET_AFTER_FRAMES:
                del self._tracks[side]
            last = self._last_seen.get(side)
            return FootObservation(
                side, int(stamp_ns), False, nan, nan, nan, foot.tag_id, frames_since_seen=-1 if last is None else self._frame - last, search="none"
            )
        previous = self._tracks.get(side)
        velocity = np.zeros(2)
        if previous is not None and self._frame - previous.last_frame == 1:
            velocity = detection.center_px - previous.center_px
        self._tracks[side] = _Track(detection.center_px.copy(), velocity, detection.edge_px, self._frame)
        self._last_seen[side] = self._frame
        self._lost_since.pop(side, None)
        pose = foot_pose_from_corners(detection.corners_px, foot, self.calibration, self.method)
        return FootObservation(
            side=side,
            stamp_ns=int(stamp_ns),
            detected=bool(np.isfinite(pose.x_m)),
            x_m=pose.x_m,
            y_m=pose.y_m,
            yaw_rad=pose.yaw_rad,
            tag_id=foot.tag_id,
            decision_margin=detection.decision_margin,
            reprojection_error_px=pose.reprojection_error_px,
            fit_error_mm=pose.fit_error_mm,
            frames_since_seen=0,
            search=search,
            corners_px=np.array(detection.corners_px, dtype=float),
            hamming=int(detection.hamming),
        )
