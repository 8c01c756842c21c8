"""The camera check: whether the camera moved since its calibration, during a trial.

The pre-trial checklist looks for the floor markers once, before the robot walks. A camera
knocked mid-trial (a cable pulled, a tripod leg kicked) goes on delivering sharp frames, and
every foot pose is then off by the knock: the estimate drifts, and nothing else says why. So
the vision side re-detects the calibration's floor markers at a low rate
(``vision.camera_check_hz``, about 1 Hz) and measures their drift against the calibration:

* **in pixels**: each marker's detected corners against the calibration's projection of the
  marker's corners (:meth:`~nao_lab.vision.calibration.FloorCalibration.world_to_image`),
  the mean over its 4 corners, the median over the markers seen (a marker half hidden by the
  robot is not found at all; the median keeps one odd marker from deciding);
* **on the floor** [mm]: the detected corners back-projected through the calibration to the
  floor (:meth:`~nao_lab.vision.calibration.FloorCalibration.image_to_floor`) against the
  marker's place. That is the shift on the floor that the pixel drift means, and so what a
  foot's pose is off by: a camera moved sideways by d moves every floor point's image as a
  floor shift of d would, and a foot tag's by nearly as much.

Each marker is searched for in a crop around where the calibration puts it
(:data:`CROP_MARGIN_SHARE`), and the whole frame is searched only when a crop misses a marker
that the last whole-frame search saw: a knock that moves the view by more than the margin is
still measured, and a 1080p check costs ~4 ms instead of ~42 ms (the vision worker's core, or
simulated time's second core, is shared with the feet's detection).

A check that passes the warning threshold is checked again on the next frame (one extra
check, not one per frame while it stays there), so that one odd detection never
stops a trial: :class:`CameraMovedWatch` stops it only when two checks in a row agree.

With ``vision.recalibrate_live`` the check re-solves the camera's pose from the markers it
found when two checks in a row pass the floor limit (the calibration's own intrinsics, the
same fit as ``nao-lab calibrate``), and the feet are tracked through the new calibration from
the next frame on: the trial goes on, and says so.

The measuring half (:class:`CameraCheck`) runs where the frames are: in the vision worker's
encoder thread (with a detector of its own), or inline in simulated time. The judging half
(:class:`CameraMovedWatch`) runs in the control loop, which turns its verdict into a warning
or a safe stop.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from dataclasses import replace as dataclass_replace
from typing import Any

import numpy as np

from nao_lab.errors import CalibrationError
from nao_lab.vision.calibration import DEFAULT_MAX_RMS_MM, FloorCalibration, calibrate_floor
from nao_lab.vision.detector import TagDetection, TagDetector, check_roi
from nao_lab.vision.intrinsics import CameraIntrinsics
from nao_lab.vision.layout import MarkerLayout
from nao_lab.vision.rate_schedule import RateSchedule

#: Fewer markers than this seen in a check give no verdict: one marker's drift alone cannot be
#: told from a marker that was moved (or a misdetection).
MIN_CHECK_MARKERS = 2
#: A marker's crop reaches this share of its size [px] beyond the box of its corners where the
#: calibration puts them (at least :data:`MIN_CROP_MARGIN_PX`): room for its white border and
#: for a drift of tens of pixels (the warning is at a few). A larger drift leaves a marker
#: outside its crop, and the whole frame is searched.
CROP_MARGIN_SHARE = 0.5
MIN_CROP_MARGIN_PX = 24


@dataclass(frozen=True)
class CameraDrift:
    """How far the floor markers of one frame are from where the calibration puts them.

    Attributes:
        stamp_ns: Capture time of the frame checked [ns].
        markers_seen: IDs of the calibration's markers found in the frame, sorted.
        markers_expected: How many markers the calibration was fitted to.
        drift_px: Median over the markers seen of their corners' mean pixel error [px] (NaN:
            fewer than :data:`MIN_CHECK_MARKERS` seen).
        drift_mm: Median over the markers seen of their corners' mean floor error, the detected
            corners back-projected through the calibration against the markers' places [mm].
        shift_in_world_mm: Median floor shift (x, y) of the markers seen [mm]: which way the
            view moved, as a shift of the floor.
        processing_ms: Detection and measurement time [ms].
        confirming: This check was made to confirm the previous one (it passed the warning).
        recalibration: The calibration re-solved from this frame's markers (``recalibrate_live``
            and a confirmed move), or None; the drift is the one measured before it.
        camera_shift_in_world_mm: How far the re-solved camera is from the old one (x, y, z)
            [mm] (None: not re-solved, or a calibration without a pose).
    """

    stamp_ns: int
    markers_seen: tuple[int, ...]
    markers_expected: int
    drift_px: float
    drift_mm: float
    shift_in_world_mm: tuple[float, float]
    processing_ms: float
    confirming: bool = False
    recalibration: FloorCalibration | None = None
    camera_shift_in_world_mm: tuple[float, float, float] | None = None

    @property
    def conclusive(self) -> bool:
        """Enough markers were seen to tell whether the camera moved."""
        return math.isfinite(self.drift_px) and math.isfinite(self.drift_mm)

    def describe(self) -> str:
        """The drift in words: "markers 2.1 px (2.6 mm) off the calibration, ..."."""
        if not self.conclusive:
            return f"{len(self.markers_seen)} of {self.markers_expected} markers seen: too few to check the camera"
        dx, dy = self.shift_in_world_mm
        return (
            f"markers {self.drift_px:.1f} px ({self.drift_mm:.1f} mm on the floor) off the calibration, "
            f"the view shifted by ({dx:+.1f}, {dy:+.1f}) mm; {len(self.markers_seen)} of {self.markers_expected} markers seen"
        )


class CameraCheck:
    """Re-detects the calibration's floor markers now and then, and measures their drift.

    Args:
        calibration: The trial's floor calibration.
        layout: The marker layout it was made from.
        rate_hz: Checks per second [Hz] (0: never).
        detector: A full-frame detector (the foot tracker's: a check runs in the same thread,
            after the frame's feet).
        suspect_px: A check whose drift passes this is confirmed on the next frame [px] (the
            warning threshold; inf: never).
        marker_ids: The markers to check (default: those the calibration was fitted to, else
            the layout's fit markers, as the checklist looks for).
        recalibrate_mm: Re-solve the calibration when two checks in a row pass this floor drift
            [mm] (None: never; ``vision.recalibrate_live`` sets the abort limit).
    """

    def __init__(
        self,
        calibration: FloorCalibration,
        layout: MarkerLayout,
        rate_hz: float,
        detector: TagDetector,
        suspect_px: float = math.inf,
        marker_ids: Any = None,
        recalibrate_mm: float | None = None,
    ):
        ids = marker_ids if marker_ids is not None else (calibration.markers_used or [m.tag_id for m in layout.markers])
        self.layout = layout
        self.detector = detector
        self.suspect_px = float(suspect_px)
        self.recalibrate_mm = recalibrate_mm
        self._schedule = RateSchedule(rate_hz)
        known = layout.tag_ids
        self._ids = tuple(sorted(int(i) for i in ids if int(i) in known))
        self._corners_in_world_m = {i: layout.marker(i).corners_in_world()[:, :2] for i in self._ids}
        # the markers the last whole-frame search found (a marker the robot hides is not
        # searched for in the whole frame again and again); before any: all of them
        self._visible: frozenset[int] = frozenset(self._ids)
        self._adopt(calibration)
        self._confirm_next = False
        self._previous_beyond = False  # the last conclusive check passed recalibrate_mm

    def _adopt(self, calibration: FloorCalibration) -> None:
        """Measure against ``calibration`` from now on (where it puts each marker's corners, once)."""
        self.calibration = calibration
        self._corners_px = {i: calibration.world_to_image(self.layout.marker(i).corners_in_world()) for i in self._ids}
        self._crops = {i: _crop(corners, calibration.image_size) for i, corners in self._corners_px.items()}

    @property
    def period_ns(self) -> int:
        """Time between checks [ns] (0: none)."""
        return self._schedule.period_ns

    @property
    def enabled(self) -> bool:
        """Whether checks are made at all."""
        return self.period_ns > 0 and bool(self._ids)

    def due(self, stamp_ns: int) -> bool:
        """Whether the frame of ``stamp_ns`` is checked: the first at or after each 1/rate
        instant, and the one after a suspect check."""
        if not self.enabled:
            return False
        if self._confirm_next:
            return True
        return self._schedule.due(stamp_ns)

    def measure(self, image: np.ndarray, stamp_ns: int) -> CameraDrift:
        """Detect the markers in ``image`` (a whole frame) and measure their drift."""
        began = time.perf_counter()
        confirming, self._confirm_next = self._confirm_next, False
        detections = self._detect(image)
        seen, errors_px, errors_mm, shifts_mm = [], [], [], []
        for detection in detections:
            if detection.tag_id not in self._corners_px:
                continue
            corners_px = np.asarray(detection.corners_px, dtype=float)
            floor_m = self.calibration.image_to_floor(corners_px)
            shift_m = floor_m - self._corners_in_world_m[detection.tag_id]
            seen.append(int(detection.tag_id))
            errors_px.append(float(np.mean(np.linalg.norm(corners_px - self._corners_px[detection.tag_id], axis=1))))
            errors_mm.append(1e3 * float(np.mean(np.linalg.norm(shift_m, axis=1))))
            shifts_mm.append(1e3 * shift_m.mean(axis=0))
        if len(seen) >= MIN_CHECK_MARKERS:
            drift_px, drift_mm = float(np.median(errors_px)), float(np.median(errors_mm))
            shift = np.median(np.array(shifts_mm), axis=0)
            shift_mm = (float(shift[0]), float(shift[1]))
        else:
            drift_px = drift_mm = math.nan
            shift_mm = (math.nan, math.nan)
        # one extra check to confirm a suspect one, never a chain of them
        self._confirm_next = not confirming and drift_px > self.suspect_px
        recalibration, camera_shift_mm = None, None
        if self.recalibrate_mm is not None and math.isfinite(drift_mm):
            beyond = drift_mm > self.recalibrate_mm
            if beyond and self._previous_beyond:  # confirmed, as the watch would stop the trial
                recalibration, camera_shift_mm = self._resolve(detections, stamp_ns)
            self._previous_beyond = beyond and recalibration is None
        return CameraDrift(
            int(stamp_ns),
            tuple(sorted(seen)),
            len(self._ids),
            drift_px,
            drift_mm,
            shift_mm,
            (time.perf_counter() - began) * 1e3,
            confirming,
            recalibration,
            camera_shift_mm,
        )

    def _detect(self, image: np.ndarray) -> list[TagDetection]:
        """The markers in their crops; in the whole frame when a crop missed one the last
        whole-frame search saw (the camera moved by more than the margin, or a marker is hidden
        since), or the crops hold too few for a verdict."""
        found: list[TagDetection] = []
        for tag_id, crop in self._crops.items():
            if crop is not None:
                found += self.detector.detect(image, roi=crop, tag_ids=(tag_id,))
        found_ids = {detection.tag_id for detection in found}
        if self._visible <= found_ids and len(found_ids) >= MIN_CHECK_MARKERS:
            return found
        found = self.detector.detect(image, tag_ids=self._ids)
        self._visible = frozenset(detection.tag_id for detection in found)
        return found

    def _resolve(self, detections: list[TagDetection], stamp_ns: int) -> tuple[FloorCalibration | None, tuple[float, float, float] | None]:
        """The calibration re-solved from ``detections`` with the old one's intrinsics (None
        when the markers do not fit: then the trial stops), adopted for the next checks; and
        how far the camera moved [mm]."""
        old = self.calibration
        intrinsics = None
        if old.has_pose:
            assert old.camera_matrix is not None and old.dist_coeffs is not None
            intrinsics = CameraIntrinsics(old.camera_matrix, old.dist_coeffs, tuple(old.image_size))
        try:
            new = calibrate_floor(
                detections, self.layout, tuple(old.image_size), intrinsics, DEFAULT_MAX_RMS_MM, source=f"re-calibrated live from the frame of {stamp_ns} ns"
            )
        except CalibrationError:
            return None, None
        new = dataclass_replace(new, intrinsics_estimated=old.intrinsics_estimated)
        self._adopt(new)
        before, after = old.camera_position_in_world_m, new.camera_position_in_world_m
        if before is None or after is None:
            return new, None
        shift = 1e3 * (after - before)
        return new, (float(shift[0]), float(shift[1]), float(shift[2]))


def _crop(corners_px: np.ndarray, image_size: tuple[int, int]) -> tuple[int, int, int, int] | None:
    """The crop a marker is searched for in (x0, y0, x1, y1) [px], clipped to the image; None
    where too little of it is in the image (or the calibration puts the marker nowhere)."""
    (min_x, min_y), (max_x, max_y) = corners_px.min(axis=0), corners_px.max(axis=0)
    margin = max(MIN_CROP_MARGIN_PX, CROP_MARGIN_SHARE * max(max_x - min_x, max_y - min_y))
    try:
        return check_roi((math.floor(min_x - margin), math.floor(min_y - margin), math.ceil(max_x + margin), math.ceil(max_y + margin)), image_size)
    except (ValueError, OverflowError):  # outside the image, or not finite
        return None


@dataclass(frozen=True)
class CameraVerdict:
    """What the control loop makes of a check.

    Attributes:
        kind: "warn" (the drift passed the warning: once per episode), "clear" (back under
            it), "abort" (two checks in a row beyond the floor limit), or "recalibrated" (the
            same, with ``recalibrate_live``: the pose was re-solved and the trial goes on).
        message: What was measured and what to do.
    """

    kind: str
    message: str


class CameraMovedWatch:
    """Judges the camera checks of a trial: a warning once per episode of drift, a stop when
    the floor drift passes the limit in two checks in a row.

    Args:
        warn_px: Drift that warns [px] (a static camera stays well below it).
        abort_mm: Floor drift that stops the trial [mm]: the foot estimate is off by about that.
    """

    def __init__(self, warn_px: float, abort_mm: float):
        self.warn_px = float(warn_px)
        self.abort_mm = float(abort_mm)
        self.warned = False
        self.warnings = 0
        self.recalibrations = 0
        self.checks: list[CameraDrift] = []
        self._beyond_abort = False

    def judge(self, drift: CameraDrift) -> CameraVerdict | None:
        """The verdict on one check (None: nothing to say)."""
        self.checks.append(drift)
        if not drift.conclusive:
            return None  # too few markers: neither a move nor its end
        if drift.recalibration is not None:
            self.warned = self._beyond_abort = False  # measured against the new calibration from here
            self.recalibrations += 1
            moved = drift.camera_shift_in_world_mm
            where = "" if moved is None else f"; the camera moved by ({moved[0]:+.1f}, {moved[1]:+.1f}, {moved[2]:+.1f}) mm"
            return CameraVerdict(
                "recalibrated",
                f"the camera moved: {drift.describe()}; re-calibrated live from {len(drift.recalibration.markers_used)} markers, "
                f"residual {drift.recalibration.rms_mm:.2f} mm RMS{where}; the trial goes on (recalibrate_live)",
            )
        beyond_abort = drift.drift_mm > self.abort_mm
        confirmed, self._beyond_abort = beyond_abort and self._beyond_abort, beyond_abort
        if confirmed:
            return CameraVerdict(
                "abort",
                f"the camera moved: {drift.describe()} (limit {self.abort_mm:.1f} mm: the foot estimate is off by as much); "
                "fix the camera and re-run nao-lab calibrate",
            )
        if drift.drift_px > self.warn_px and not self.warned:
            self.warned = True
            self.warnings += 1
            return CameraVerdict("warn", f"the camera may have moved: {drift.describe()} (warning at {self.warn_px:.1f} px)")
        if drift.drift_px <= self.warn_px and self.warned:
            self.warned = False
            return CameraVerdict("clear", f"the camera check is back within {self.warn_px:.1f} px: {drift.describe()}")
        return None

    @property
    def reason(self) -> str | None:
        """While warned: the drift in a few words, for the progress line and the dashboard."""
        if not self.warned:
            return None
        last = next(d for d in reversed(self.checks) if d.conclusive)
        return f"camera moved? {last.drift_px:.1f} px ({last.drift_mm:.1f} mm)"

    def summary(self) -> dict[str, Any]:
        """The checks of the trial in numbers (for the summary and --json)."""
        conclusive = [d for d in self.checks if d.conclusive]
        px = np.array([d.drift_px for d in conclusive])
        mm = np.array([d.drift_mm for d in conclusive])

        def rounded(values: np.ndarray, reduce: Any) -> float | None:
            return round(float(reduce(values)), 3) if len(values) else None

        return {
            "checks": len(self.checks),
            "conclusive": len(conclusive),
            "drift_px_median": rounded(px, np.median),
            "drift_px_max": rounded(px, np.max),
            "drift_mm_median": rounded(mm, np.median),
            "drift_mm_max": rounded(mm, np.max),
            "warnings": self.warnings,
            "recalibrations": self.recalibrations,
            "warn_px": self.warn_px,
            "abort_mm": self.abort_mm,
        }
