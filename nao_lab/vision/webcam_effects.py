"""A webcam's faults, as options of the synthetic camera (config ``camera.effects``).

Each effect is off (None) by default; a frame with every one off is the synthetic camera's
frame of before, pixel for pixel. Every random choice is drawn from a stream of the camera's
seed and the frame index, so a seed repeats its faults exactly. Time-based effects (the
auto-exposure's steps, the pose's knock or drift, the frame faults) run on the camera's own
clock, its frame counter: frame ``n`` is exposed at ``n * frame_period_s`` after the first.
The effects that need the feet's motion (motion blur, rolling shutter) take it from the two
latest world states the camera was given (their stamps); a still scene is left untouched.

The sensor noise of a webcam is no new effect: ``camera.effects.noise`` sets the existing
:attr:`~nao_lab.vision.synthetic_camera.SyntheticEffects.noise_sigma` (its noise bank).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

#: Random streams of the effects, apart from the scene's (0) and the exposure's (1).
AUTO_EXPOSURE_STREAM = 2
FRAME_FAULT_STREAM = 3
#: Sub-frame instants a foot crop is drawn at, at most (motion blur and rolling shutter).
MAX_SUBFRAME_SAMPLES = 12
#: The foot may move this far between two sub-frame instants [px]: finer would cost more
#: drawings for no visible change, coarser would show as ghosts instead of a smear.
SUBFRAME_STEP_PX = 1.0


@dataclass(frozen=True)
class MotionBlur:
    """The exposure integrated over its duration: the moving feet drawn at sub-frame instants
    across the exposure and averaged (the still floor is unaffected).

    Attributes:
        exposure_s: Exposure time [s]. A webcam at 30 fps indoors exposes 1/60 s to 1/30 s
            (auto-exposure lengthens it up to the frame period in a dim room; 1/60 s is a
            lit lab's, and what an anti-flicker setting at 50/60 Hz mains gives).
        samples: Drawings per exposure, at least (more where the foot moves faster).
    """

    exposure_s: float = 1.0 / 60.0
    samples: int = 5

    def __post_init__(self) -> None:
        if not 0 < self.exposure_s <= 0.5:
            raise ValueError(f"exposure_s must be in (0, 0.5], got {self.exposure_s}")
        if not 2 <= self.samples <= MAX_SUBFRAME_SAMPLES:
            raise ValueError(f"samples must be in [2, {MAX_SUBFRAME_SAMPLES}], got {self.samples}")


@dataclass(frozen=True)
class SensorNoise:
    """A webcam's sensor noise: the synthetic camera's noise model at this sigma.

    Attributes:
        sigma_dn: Standard deviation of the additive noise [digital numbers, 0..255]. A 1080p
            UVC webcam at a lab's light (a few hundred lux) under auto gain shows 3-5 DN on a
            mid-gray patch; 4 is taken (the synthetic camera's own default, 2, is a clean sensor).
    """

    sigma_dn: float = 4.0

    def __post_init__(self) -> None:
        if not 0 <= self.sigma_dn <= 40:
            raise ValueError(f"sigma_dn must be in [0, 40], got {self.sigma_dn}")


@dataclass(frozen=True)
class AutoExposure:
    """The auto-exposure hunting: the gain held for a while, then stepped by a few percent.

    Attributes:
        period_s: How long each gain level is held [s].
        step_fraction: Size of one step, relative [1].
        max_steps: A level is 1 + step_fraction * k, k drawn in [-max_steps, max_steps].
    """

    period_s: float = 3.0
    step_fraction: float = 0.03
    max_steps: int = 2

    def __post_init__(self) -> None:
        if not self.period_s > 0:
            raise ValueError(f"period_s must be > 0, got {self.period_s}")
        if not 0 <= self.step_fraction * self.max_steps < 1:
            raise ValueError("step_fraction * max_steps must be in [0, 1)")

    def gain(self, seed: int, time_s: float) -> float:
        """The gain factor at ``time_s`` on the camera's clock (a level per period, by the seed)."""
        level = int(math.floor(time_s / self.period_s))
        if level <= 0:
            return 1.0  # the first period is the exposure the camera settled on
        rng = np.random.default_rng([seed, level, AUTO_EXPOSURE_STREAM])
        return 1.0 + self.step_fraction * int(rng.integers(-self.max_steps, self.max_steps + 1))


@dataclass(frozen=True)
class Mjpeg:
    """The MJPEG a UVC webcam sends at 1080p30 (USB 2 has no bandwidth for raw 1080p30).

    Attributes:
        quality: JPEG quality the frame is encoded at, then decoded by the host (webcams'
            encoders measure as IJG quality 70-85; 75 is taken).
    """

    quality: int = 75

    def __post_init__(self) -> None:
        if not 10 <= self.quality <= 100:
            raise ValueError(f"quality must be in [10, 100], got {self.quality}")

    def round_trip(self, image: np.ndarray) -> np.ndarray:
        """``image`` as the host decodes it (same shape and dtype)."""
        import cv2

        ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(self.quality)])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        flags = cv2.IMREAD_GRAYSCALE if image.ndim == 2 else cv2.IMREAD_COLOR
        return cv2.imdecode(encoded, flags)


@dataclass(frozen=True)
class RollingShutter:
    """Rows exposed at successive instants: row ``y`` of ``H`` at ``(y + 0.5) / H - 0.5`` of the
    readout time after the frame's instant (the middle row is exposed at the frame's stamp).

    Attributes:
        readout_s: Time from the first row to the last [s]. A webcam's CMOS at 1080p30 reads
            out in most of the frame period (~30 ms of its 33 ms).
    """

    readout_s: float = 0.030

    def __post_init__(self) -> None:
        if not 0 < self.readout_s <= 0.2:
            raise ValueError(f"readout_s must be in (0, 0.2], got {self.readout_s}")

    def row_time_s(self, row_px: np.ndarray | float, height_px: int) -> np.ndarray:
        """Exposure instant of image rows, relative to the frame's instant [s]."""
        return ((np.asarray(row_px, dtype=np.float64) + 0.5) / height_px - 0.5) * self.readout_s


FrameFault = Literal["dropped", "duplicated"]


@dataclass(frozen=True)
class FrameFaults:
    """Frames lost or repeated on the way from the webcam (USB bandwidth, the driver's buffers).

    A dropped frame never arrives: a camera that is read skips its index (as a recording's
    missing frame); a capture at a set instant (the trial's driven pipeline) gets the newest
    buffer the host holds, the frame before. A duplicated frame is the frame before, again.

    Attributes:
        drop_probability: Chance per frame that it is dropped.
        duplicate_probability: Chance per frame that the frame before is delivered instead.
    """

    drop_probability: float = 0.01
    duplicate_probability: float = 0.005

    def __post_init__(self) -> None:
        # a camera that drops every frame would never deliver one
        if not (0 <= self.drop_probability < 1 and 0 <= self.duplicate_probability <= 1 and self.drop_probability + self.duplicate_probability <= 1):
            raise ValueError("drop_probability must be in [0, 1), duplicate_probability in [0, 1], and they sum to at most 1")

    def fault(self, seed: int, index: int) -> FrameFault | None:
        """What befalls frame ``index`` (None: it arrives)."""
        draw = float(np.random.default_rng([seed, index, FRAME_FAULT_STREAM]).random())
        if draw < self.drop_probability:
            return "dropped"
        if draw < self.drop_probability + self.duplicate_probability:
            return "duplicated"
        return None


#: When a knock comes unless told [s]: in a trial's walk, after its start-up.
KNOCK_AT_S = 10.0


@dataclass(frozen=True)
class PoseChange:
    """The camera moved on its stand: a sudden knock, or a slow drift (the head creeping).

    Offsets are in the camera's own frame (x right in the image, y down, z along the view).

    Attributes:
        kind: "knock" (the offset from ``at_s`` on) or "drift" (growing from ``at_s`` at the rates).
        at_s: When, on the camera's clock [s] (None: a knock at 10 s, a drift from the start).
        translation_mm: A knock's shift of the camera [mm].
        rotation_mrad: A knock's rotation of the camera, as a rotation vector [mrad].
        rate_mm_s: A drift's speed along ``direction`` [mm/s].
        direction: Unit direction of the drift (normalised).
        rate_mrad_s: A drift's rotation rate about ``axis`` [mrad/s].
        axis: Axis of the drift's rotation (normalised).
    """

    kind: Literal["knock", "drift"] = "knock"
    at_s: float | None = None
    translation_mm: tuple[float, float, float] = (5.0, 0.0, 0.0)
    rotation_mrad: tuple[float, float, float] = (0.0, 0.0, 2.0)
    rate_mm_s: float = 0.1
    direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    rate_mrad_s: float = 0.0
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.at_s is not None and not self.at_s >= 0:
            raise ValueError(f"at_s must be >= 0, got {self.at_s}")
        if self.kind not in ("knock", "drift"):
            raise ValueError(f"kind must be knock or drift, got {self.kind}")
        for name in ("direction", "axis"):
            if not np.linalg.norm(getattr(self, name)) > 0:
                raise ValueError(f"{name} must not be zero")

    @property
    def start_s(self) -> float:
        """When the camera starts to move, on its clock [s]."""
        if self.at_s is not None:
            return self.at_s
        return KNOCK_AT_S if self.kind == "knock" else 0.0

    def offset(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(translation [mm], rotation vector [mrad]) of the camera at ``time_s``, in its own frame."""
        if time_s < self.start_s:
            return np.zeros(3), np.zeros(3)
        if self.kind == "knock":
            return np.asarray(self.translation_mm, dtype=np.float64), np.asarray(self.rotation_mrad, dtype=np.float64)
        elapsed_s = time_s - self.start_s
        direction = np.asarray(self.direction, dtype=np.float64)
        axis = np.asarray(self.axis, dtype=np.float64)
        return self.rate_mm_s * elapsed_s * direction / np.linalg.norm(direction), self.rate_mrad_s * elapsed_s * axis / np.linalg.norm(axis)


#: A drifting camera's floor is redrawn when its offset has grown by this much: 0.1 mm or
#: 0.05 mrad move the image by < 0.1 px at the lab's 1.5 m (f ~ 1400 px).
POSE_QUANTUM_MM = 0.1
POSE_QUANTUM_MRAD = 0.05


def quantized_offset(pose: PoseChange, time_s: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The pose offset at ``time_s`` on a grid (a knock's own value is kept exactly), so that a
    drift redraws the background now and then, not every frame."""
    translation_mm, rotation_mrad = pose.offset(time_s)
    if pose.kind == "knock":
        return tuple(float(v) for v in translation_mm), tuple(float(v) for v in rotation_mrad)
    return (
        tuple(float(v) for v in np.round(translation_mm / POSE_QUANTUM_MM) * POSE_QUANTUM_MM),
        tuple(float(v) for v in np.round(rotation_mrad / POSE_QUANTUM_MRAD) * POSE_QUANTUM_MRAD),
    )


def moved_transform(transform_camera_to_world: np.ndarray, translation_mm: tuple[float, ...], rotation_mrad: tuple[float, ...]) -> np.ndarray:
    """The camera's pose after an offset in its own frame."""
    from scipy.spatial.transform import Rotation

    offset = np.eye(4)
    offset[:3, :3] = Rotation.from_rotvec(np.asarray(rotation_mrad, dtype=np.float64) * 1e-3).as_matrix()
    offset[:3, 3] = np.asarray(translation_mm, dtype=np.float64) * 1e-3
    return np.asarray(transform_camera_to_world, dtype=np.float64) @ offset


def extrapolated_transform(transform_now: np.ndarray, transform_before: np.ndarray, interval_s: float, dt_s: float) -> np.ndarray:
    """A rigid pose ``dt_s`` after ``transform_now``, moving on as it moved from ``transform_before``
    over ``interval_s`` (constant world-frame velocity: a foot over one frame is near enough)."""
    from scipy.spatial.transform import Rotation

    fraction = dt_s / interval_s
    rotation = Rotation.from_matrix(transform_now[:3, :3] @ transform_before[:3, :3].T)
    moved = np.eye(4)
    moved[:3, :3] = Rotation.from_rotvec(rotation.as_rotvec() * fraction).as_matrix() @ transform_now[:3, :3]
    moved[:3, 3] = transform_now[:3, 3] + fraction * (transform_now[:3, 3] - transform_before[:3, 3])
    return moved


def subframe_weights(instants_s: np.ndarray, row_times_s: np.ndarray, exposure_s: float) -> np.ndarray:
    """(rows, instants) weights of drawings at ``instants_s`` (evenly spaced) in each row's pixels.

    A row integrates over ``[t - exposure_s / 2, t + exposure_s / 2]`` around its instant ``t``:
    each drawing stands for the slice of time nearest to it, and weighs by its overlap with
    the row's exposure. Without an exposure (0) a row is the linear blend of the two drawings
    around its instant.
    """
    instants_s = np.asarray(instants_s, dtype=np.float64)
    # rows beyond the drawn span (the crop's margin, where the feet are not) take its ends
    low_s, high_s = instants_s[0] + exposure_s / 2, instants_s[-1] - exposure_s / 2
    rows = np.clip(np.asarray(row_times_s, dtype=np.float64), min(low_s, high_s), max(low_s, high_s))[:, None]
    step_s = float(instants_s[1] - instants_s[0]) if len(instants_s) > 1 else 1.0
    if exposure_s > 0:
        low = np.maximum(rows - exposure_s / 2, instants_s[None, :] - step_s / 2)
        high = np.minimum(rows + exposure_s / 2, instants_s[None, :] + step_s / 2)
        weights = np.clip(high - low, 0.0, None)
    else:
        weights = np.clip(1.0 - np.abs(rows - instants_s[None, :]) / step_s, 0.0, None)
    return weights / np.maximum(weights.sum(axis=1, keepdims=True), 1e-12)


@dataclass(frozen=True)
class WebcamEffects:
    """The webcam's faults the synthetic camera adds (each None: off).

    Attributes:
        motion_blur: Exposure integrated over time (the moving feet smeared).
        auto_exposure: Gain steps of the auto-exposure hunting.
        mjpeg: The USB link's JPEG compression.
        rolling_shutter: Rows exposed one after the other (moving feet skewed).
        frame_faults: Frames dropped or duplicated.
        pose: The camera knocked or drifting on its stand.
        frame_period_s: The camera's frame period [s] (its clock: frame n at n periods).
    """

    motion_blur: MotionBlur | None = None
    auto_exposure: AutoExposure | None = None
    mjpeg: Mjpeg | None = None
    rolling_shutter: RollingShutter | None = None
    frame_faults: FrameFaults | None = None
    pose: PoseChange | None = None
    frame_period_s: float = 1.0 / 30.0

    def __post_init__(self) -> None:
        if not self.frame_period_s > 0:
            raise ValueError(f"frame_period_s must be > 0, got {self.frame_period_s}")

    @property
    def needs_motion(self) -> bool:
        """Whether frames depend on the feet's motion (and so on the world state before)."""
        return self.motion_blur is not None or self.rolling_shutter is not None

    def time_s(self, index: int) -> float:
        """Frame ``index``'s instant on the camera's clock [s]."""
        return index * self.frame_period_s


#: Every effect off.
NO_WEBCAM_EFFECTS = WebcamEffects()
