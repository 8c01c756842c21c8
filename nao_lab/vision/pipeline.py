"""The vision pipeline of a trial: frames in, both feet's sole poses out (and logged JPEGs).

Two ways a frame is captured:

- **Driven** (the synthetic camera, and recorded sources in simulated time): the trial loop
  calls :meth:`VisionPipeline.capture` at the frame's capture instant, with the world state
  to show. The loop schedules those instants so that a frame is processed by the next
  control tick (see :mod:`nao_lab.trial.runner`).
- **Free-running** (a device, and a video file or image folder played in real time): the
  source captures on its own clock, the run's; every frame is processed as it comes.

Two implementations behind one interface:

- :class:`InlineVision` processes in the caller's thread, at capture. Deterministic, for
  simulated time (`run-trial --fast`, tests) and offline use.
- :class:`ProcessVision` does it all in a worker process, for live trials. A 1080p frame
  costs milliseconds to tens of milliseconds (rendering, detection, a full-frame search now
  and then, JPEG encoding): in the control loop's process that would make 50 Hz ticks
  overrun, and a thread would fight the loop for the GIL. The loop sends small requests and
  picks up small results without waiting; the observations of a frame are sent before its
  JPEG is encoded, so logging an image never delays the feedback.

Every frame is stamped on the run's clock at the instant it shows (its capture), never when
it was processed: the frame-to-command latency runs from there.
"""

from __future__ import annotations

import abc
import concurrent.futures
import dataclasses
import multiprocessing
import multiprocessing.connection
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import cv2

from nao_lab.clock import Clock
from nao_lab.errors import CameraError
from nao_lab.ipc import enlarge_pipe, keep_to_the_last_core, name_this_process, send_quietly, stop_process
from nao_lab.priorities import GIL_SWITCH_INTERVAL_S, HELPER_NICE, PriorityPlan, favour_companions, favour_this_thread, yield_this_thread
from nao_lab.vision.camera import Camera, EndOfStream, Frame
from nao_lab.vision.camera_check import CameraCheck, CameraDrift
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.foot_tracker import FootObservation, FootTracker, RoiTracking
from nao_lab.vision.rate_schedule import RateSchedule
from nao_lab.vision.video_recorder import VideoRecorder

#: Width of the live view's frames [px] (the log keeps the camera's own). A 1920x1080 page
#: shows the camera ~870 px wide; 640 px scaled up to it costs the browser on the trial's
#: laptop ~3 % of a core less than 960 px at 10 frames a second (decoding and compositing
#: scale with the pixels), and the encoder beside the trial less too.
LIVE_VIEW_WIDTH_PX = 640

#: Quality of the frames the vision encodes for the log and the live view (IJG scale). A
#: synthetic 1080p frame of the default trial is 118 KB at 55 against 199 KB at 80, and the
#: tags found in the decoded frame are those of the frame itself nearly as closely at either
#: (tools/bench_log_quality.py, the default trial's 151 logged frames, 1510 tags): none lost,
#: corners within 0.14 / 0.25 / 0.36 px (mean / p95 / max) of the raw frame's at 55 and
#: 0.09 / 0.24 / 0.35 px at 80, decision margins 0.3 lower. At 5 Hz that is 0.59 MB per second
#: of trial in place of 0.99 (``trial.jpeg_quality`` sets it).
LOG_JPEG_QUALITY = 55
#: Logged frames that may wait for the encoder before the oldest is dropped (and counted);
#: the live view keeps only its newest (a starved encoder lowers the view's rate).
LOG_IMAGE_BACKLOG = 8
#: The worker counts itself behind when a frame's capture-to-result time passes this share of
#: the frame period (averaged over a few frames), or when captures were dropped meanwhile:
#: then a foot lost from its crop is searched in a larger crop, not in the whole frame (a
#: full frame costs 5-10 crops, and would make it later still).
BEHIND_SHARE_OF_PERIOD = 0.8
#: Weight of the newest frame in the worker's average latency.
LATENCY_SMOOTHING = 0.2
#: How long the worker may take to start and open its camera [s].
FIRST_RESULT_TIMEOUT_S = 60.0
#: Seconds between checks of the worker's health while no result comes.
_HEALTH_CHECK_S = 0.5


@dataclass(frozen=True)
class VisionResult:
    """What the pipeline made of one frame.

    Attributes:
        frame_index: Frame number in its source.
        stamp_ns: Capture (exposure) time on the run's clock [ns].
        observations: Each foot's observation, by side.
        processing_ms: Detection and pose time [ms].
        ground_truth: Synthetic frames' ground truth, else None.
        ready_ns: When the result was ready, on the run's clock [ns] (None: processed at
            capture, in simulated time): ``ready_ns - stamp_ns`` is the capture-to-result time
            a driven camera's lead must cover.
        roi_only: The worker was behind, and searched the feet's crops only.
    """

    frame_index: int
    stamp_ns: int
    observations: dict[str, FootObservation]
    processing_ms: float = 0.0
    ground_truth: Any = field(default=None, repr=False)
    ready_ns: int | None = None
    roi_only: bool = False


@dataclass
class VisionBatch:
    """Everything the pipeline finished since the last :meth:`VisionPipeline.poll`.

    Attributes:
        results: Processed frames, oldest first.
        images: Logged frames as (capture stamp [ns], JPEG bytes).
        previews: Frames for the live view only, not logged, as (capture stamp [ns], JPEG bytes).
        ended: A recorded source played its last frame.
        drifts: The camera checks made (see :mod:`nao_lab.vision.camera_check`), oldest first.
    """

    results: list[VisionResult] = field(default_factory=list)
    images: list[tuple[int, bytes]] = field(default_factory=list)
    previews: list[tuple[int, bytes]] = field(default_factory=list)
    ended: bool = False
    drifts: list[CameraDrift] = field(default_factory=list)

    def joined(self, later: VisionBatch) -> VisionBatch:
        """This batch followed by a later one (a tick that could not use its frames hands them on)."""
        return VisionBatch(
            self.results + later.results, self.images + later.images, self.previews + later.previews, self.ended or later.ended, self.drifts + later.drifts
        )


@dataclass(frozen=True)
class TagSurvey:
    """Every tag a full-frame search found in one frame (the pre-trial checklist's view).

    Attributes:
        tag_ids: The ids found, sorted.
        processing_ms: Detection time [ms].
    """

    tag_ids: tuple[int, ...]
    processing_ms: float


def _survey(tracker: FootTracker, image: Any) -> TagSurvey:
    began = time.perf_counter()
    found = sorted({d.tag_id for d in tracker.full_detector.detect(image)})
    return TagSurvey(tuple(found), (time.perf_counter() - began) * 1e3)


def _encode(image, quality: int, max_width_px: int | None = None) -> bytes | None:
    if max_width_px is not None and image.shape[1] > max_width_px:
        scale = max_width_px / image.shape[1]
        image = cv2.resize(image, (max_width_px, round(image.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return buffer.tobytes() if ok else None


class _Encoding:
    """Which frames are encoded, and for what: the log's at full size and its own rate; the
    live view's smaller, at a higher rate (a browser decodes a 1080p JPEG slowly, and the
    overlays scale with the camera's size, not the picture's)."""

    def __init__(self, log_rate_hz: float, preview_rate_hz: float):
        self._log = RateSchedule(log_rate_hz)
        self._preview = RateSchedule(preview_rate_hz)

    def due(self, stamp_ns: int, watched_ns: int | None = None) -> list[str]:
        """What the frame is encoded for: "image" (the log), "preview" (the live view), both or none.

        ``watched_ns``: the instant the live view is watched at, when that is not the frame's
        stamp (simulated time: the wall clock's) [ns]."""
        preview = self._preview.due(stamp_ns if watched_ns is None else watched_ns)
        return [kind for kind, due in (("image", self._log.due(stamp_ns)), ("preview", preview)) if due]

    @staticmethod
    def encode(kind: str, image, quality: int) -> bytes | None:
        return _encode(image, quality, LIVE_VIEW_WIDTH_PX if kind == "preview" else None)


class VisionPipeline(abc.ABC):
    """Frames to foot observations. A context manager; ``close()`` is idempotent.

    Attributes:
        driven: Whether frames are captured by :meth:`capture` (else the source runs on its own).
        renders_world: Whether :meth:`capture` needs the world state to show (the synthetic camera).
        fps: Frame rate of the source [Hz] (the capture schedule of a driven pipeline).
        frames_captured: Frames the camera captured so far (processed or not).
        frames_processed: Frames processed and handed out so far.
        worker_core: Whether the work runs in a worker process on a core of its own.
        preview_rate_hz: Frames encoded per second for the live view [Hz] (0: none; a live
            view shows the logged frames).
        priority: The detection's priority, in words (a worker's; inline: the caller's).
        pid: The worker process's id (None: vision runs in the caller's process).
    """

    driven: bool = True
    priority: str = "the trial's own thread"
    worker_core: bool = False
    renders_world: bool = False
    fps: float = 30.0
    frames_captured: int = 0
    frames_processed: int = 0
    preview_rate_hz: float = 0.0
    pid: int | None = None

    def start(self) -> None:  # noqa: B027 - an optional hook: a driven source has nothing to start
        """The trial starts: a free-running source starts capturing (playback starts now)."""

    @property
    def in_flight(self) -> bool:
        """Whether a driven capture's frame is still being processed (never, inline: a
        capture processes its frame before it returns)."""
        return False

    def wait_result(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for the frame in flight; whether a result (or news of the
        worker) is there to :meth:`poll`."""
        return False

    def wait_idle(self) -> VisionBatch:
        """Wait until no frame is being processed; what finished meanwhile (an inline
        pipeline processes at capture, so it has nothing in flight)."""
        return self.poll()

    def capture(self, stamp_ns: int, state: Any = None) -> bool:
        """Capture a frame now (driven pipelines), showing ``state`` for the synthetic camera.

        Returns:
            False when the previous frame is still being processed and this one is dropped.
        """
        raise NotImplementedError("this pipeline's source captures on its own")

    def survey(self, state: Any = None) -> TagSurvey:
        """A full-frame search for every tag in a frame of now, before the trial (the
        pre-trial checklist's "markers and foot tags visible"). It waits for the frame.

        A recording's frame is not lost: it is still the trial's first. ``state`` is the
        world the synthetic camera shows.

        Raises:
            CameraError: The camera gave no frame (the message says why).
        """
        raise NotImplementedError

    @abc.abstractmethod
    def poll(self) -> VisionBatch:
        """What finished since the last call; never waits.

        Raises:
            CameraError: The camera or the vision process failed (the message says why).
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Release the camera and the detectors."""

    def __enter__(self) -> VisionPipeline:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


#: ROI tracking in a trial. The crops are searched for the feet's tag ids only, so a crop that
#: finds its id has found its foot: the periodic full search that guards offline tracking
#: against a wrong lock would only hold up the next frames (~25 ms on the worker's one core).
#: A foot lost from its crop is still searched for in the whole frame at once.
TRIAL_ROI_TRACKING = RoiTracking(full_frame_interval=0)


def trial_tracker(calibration: Any, feet: Any, method: str = "plane") -> FootTracker:
    """The foot tracker of a trial's pipeline (inline or in the worker)."""
    return FootTracker(calibration, feet, method=method, roi=TRIAL_ROI_TRACKING)


def trial_camera_check(
    calibration: Any, layout: Any, detector: TagDetector, rate_hz: float, warn_px: float, recalibrate_mm: float | None = None
) -> CameraCheck:
    """The camera check of a trial's pipeline: the calibration's markers in a whole frame, with
    ``detector`` (inline: the tracker's full-frame one, after each frame's feet; in the worker:
    the encoder thread's own)."""
    if layout is None:
        from nao_lab.vision.calibration import calibration_layout

        layout = calibration_layout(calibration, "")
    return CameraCheck(calibration, layout, rate_hz, detector, suspect_px=warn_px, recalibrate_mm=recalibrate_mm)


#: A camera check made aside (in simulated time) joins the batch of the frame this many frames
#: after the one it measured: ~0.17 s at 30 fps, well inside the 2 s a knock must be caught in.
CHECK_FRAMES_LATER = 5


class InlineVision(VisionPipeline):
    """Camera and tracker in the caller's thread; always driven.

    A synthetic camera renders the state it is given; a recorded source hands out its next
    frame, restamped with the capture instant (in simulated time a recording plays as fast as
    the loop consumes it). The synthetic camera's next background is exposed meanwhile in a
    helper thread (OpenCV releases the GIL): the pixels are the same, the loop is faster.

    Args:
        camera: Frame source (a :class:`~nao_lab.vision.synthetic_camera.SyntheticCamera` or a
            recorded source).
        tracker: Foot tracker calibrated for the camera.
        jpeg_quality: Quality of logged JPEGs.
        image_log_rate_hz: Frames logged per second [Hz] (0: none).
        fps: Frame rate of the capture schedule [Hz].
        preview_rate_hz: Frames encoded per second of the wall clock for the live view [Hz]
            (0: only the logged ones).
        video_path: Write every frame to this video file too (None: none).
        camera_check: Re-detects the floor markers now and then, after a frame's feet (None: never).
            With a detector of its own (not the tracker's) and a rendering camera, a check runs
            in a thread of its own beside the next frames (a check that misses a marker's crop
            searches the whole frame, ~45 ms, three frames' work of the loop in simulated
            time), and its result joins the batch of the frame :data:`CHECK_FRAMES_LATER`
            frames on, whatever the machine's speed:
            a simulated trial stays reproducible. A detector of its own is closed with the
            pipeline.

    Raises:
        CameraError: The video cannot be written.
    """

    def __init__(
        self,
        camera: Camera,
        tracker: FootTracker,
        jpeg_quality: int = LOG_JPEG_QUALITY,
        image_log_rate_hz: float = 0.0,
        fps: float = 30.0,
        preview_rate_hz: float = 0.0,
        video_path: str | None = None,
        camera_check: CameraCheck | None = None,
    ):
        self.camera = camera
        self.tracker = tracker
        self.camera_check = camera_check
        self.jpeg_quality = jpeg_quality
        self.fps = float(fps)
        self.renders_world = callable(getattr(camera, "render", None))
        self._images = _Encoding(image_log_rate_hz, preview_rate_hz)
        self.preview_rate_hz = float(preview_rate_hz)
        self._batch = VisionBatch()
        self._index = 0
        self._held: Frame | None = None  # a recording's frame the survey looked at: still the trial's
        self._helper = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="nao-lab-vision") if self.renders_world else None
        self._prepared: concurrent.futures.Future | None = None
        self._encoding: list[tuple[str, int, concurrent.futures.Future]] = []
        self._video = VideoRecorder(video_path, self.fps, camera.image_size) if video_path else None
        checks_aside = self._helper is not None and camera_check is not None and camera_check.detector not in tracker.detectors
        self._checker = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="nao-lab-check") if checks_aside else None
        self._check: tuple[int, concurrent.futures.Future] | None = None  # (the frame it joins, the check)

    def survey(self, state: Any = None) -> TagSurvey:
        if self.renders_world:
            image, _ = self.camera.render(state, self._index)
            return _survey(self.tracker, image)
        if self._held is None:
            try:
                self._held = self.camera.read()
            except EndOfStream:
                raise CameraError("the recording has no frame to look at") from None
        return _survey(self.tracker, self._held.image)

    def capture(self, stamp_ns: int, state: Any = None) -> bool:
        self.frames_captured += 1
        try:
            if self.renders_world:
                if self._prepared is not None:
                    self._prepared.result()  # the background this frame is drawn on
                    self._prepared = None
                image, truth = self.camera.render(state, self._index)
                prepare = getattr(self.camera, "prepare", None)
                if prepare is not None and self._helper is not None:  # the next background, on the other core meanwhile
                    self._prepared = self._helper.submit(prepare, self._index + 1)
                frame = Frame(image=image, stamp_ns=int(stamp_ns), index=self._index, ground_truth=truth)
            else:
                frame, self._held = (self._held or self.camera.read()), None
                frame = dataclasses.replace(frame, stamp_ns=int(stamp_ns))
        except EndOfStream:
            self.frames_captured -= 1
            self._batch.ended = True
            return True
        self._index += 1
        self._batch.results.append(_process(self.tracker, frame))
        self.frames_processed += 1
        self._camera_check(frame)
        # a person watches the live view on the wall clock: in simulated time, faster than it,
        # previews at the frames' rate would be encoded for a page that shows a few of them
        for kind in self._images.due(frame.stamp_ns, time.monotonic_ns()):
            if self._helper is not None:  # the frame is never drawn on again: encode it on the other core
                self._encoding.append((kind, frame.stamp_ns, self._helper.submit(_Encoding.encode, kind, frame.image, self.jpeg_quality)))
            else:
                self._add_image(kind, frame.stamp_ns, _Encoding.encode(kind, frame.image, self.jpeg_quality))
        if self._video is not None:  # in order on the helper, as the JPEGs are
            if self._helper is not None:
                self._helper.submit(self._video.write, frame.stamp_ns, frame.image)
            else:
                self._video.write(frame.stamp_ns, frame.image)
        return True

    def _camera_check(self, frame: Frame) -> None:
        """Check the camera on ``frame`` if due; a check aside joins the batch its frames later."""
        if self._check is not None:
            if frame.index < self._check[0]:
                return  # one check at a time, and none is due while one is out
            self._collect_check()
        if self.camera_check is None or not self.camera_check.due(frame.stamp_ns):
            return
        if self._checker is None:
            self._add_drift(self.camera_check.measure(frame.image, frame.stamp_ns))
        else:  # the frame is never drawn on again
            self._check = (frame.index + CHECK_FRAMES_LATER, self._checker.submit(self.camera_check.measure, frame.image, frame.stamp_ns))

    def _collect_check(self) -> None:
        """The check made aside, waited for, into the batch."""
        _, check = self._check
        self._check = None
        self._add_drift(check.result())

    def _add_drift(self, drift: CameraDrift) -> None:
        self._batch.drifts.append(drift)
        if drift.recalibration is not None:  # recalibrate_live: the next frame's feet through the new pose
            self.tracker.calibration = drift.recalibration

    def _add_image(self, kind: str, stamp_ns: int, jpeg: bytes | None) -> None:
        if jpeg is not None:
            (self._batch.images if kind == "image" else self._batch.previews).append((stamp_ns, jpeg))

    def _collect_images(self, wait: bool) -> None:
        while self._encoding and (wait or self._encoding[0][2].done()):
            kind, stamp_ns, encoded = self._encoding.pop(0)
            self._add_image(kind, stamp_ns, encoded.result())

    def poll(self) -> VisionBatch:
        self._collect_images(wait=False)
        batch, self._batch = self._batch, VisionBatch()
        return batch

    def wait_idle(self) -> VisionBatch:
        self._collect_images(wait=True)
        if self._check is not None:
            self._collect_check()
        return self.poll()

    def close(self) -> None:
        if self._helper is not None:
            self._helper.shutdown(wait=True)
        if self._checker is not None:
            self._checker.shutdown(wait=True)
        if self.camera_check is not None and self.camera_check.detector not in self.tracker.detectors:
            self.camera_check.detector.close()  # the check's own
        if self._video is not None:
            self._video.close()
        self.camera.close()
        self.tracker.close()


def _process(tracker: FootTracker, frame: Frame) -> VisionResult:
    began = time.perf_counter()
    observations = tracker.update(frame)
    processing_ms = (time.perf_counter() - began) * 1e3
    return VisionResult(frame.index, frame.stamp_ns, observations, processing_ms, frame.ground_truth)


@dataclass(frozen=True)
class VisionSpec:
    """Everything the worker process needs to build its camera and tracker (picklable).

    Attributes:
        source: "synthetic", or a source for :func:`nao_lab.vision.sources.open_camera`.
        calibration: The floor calibration.
        feet: The feet's tags.
        method: Foot-pose method ("plane" or "floor").
        seed: Seed of the synthetic camera.
        fps: Frame rate of a device, or of an image folder [Hz].
        jpeg_quality: Quality of logged JPEGs.
        image_log_rate_hz: Frames logged per second [Hz] (0: none).
        layout: Floor markers the synthetic camera shows (None: the shipped layout).
        clock: The run's clock (it pickles: a UTC origin on the system's monotonic clock).
        preview_rate_hz: Frames encoded per second for the live view [Hz] (0: only the logged ones).
        priorities: The trial's priorities: the worker runs at the control loop's (see
            :mod:`nao_lab.priorities`), its JPEG encoder after any ordinary program.
        folder_stamps: How an image folder's frames are stamped ("auto", "names" or "fps").
        device_latency_s: A device's exposure-to-host latency, subtracted from its stamps [s]
            (None: one frame period, see :func:`~nao_lab.vision.sources.open_camera`).
        video_path: Write every frame to this video file too, in the encoder's thread (None: none).
        camera_check_hz: Camera checks per second, after a frame's result is sent [Hz] (0: none;
            see :mod:`nao_lab.vision.camera_check`).
        camera_moved_warn_px: A check past this drift is confirmed on the next frame [px].
        camera_recalibrate_mm: Re-solve the calibration past this confirmed floor drift [mm]
            (``vision.recalibrate_live``; None: never).
        synthetic_effects: The synthetic camera's effects (None: its defaults).
        rendered: How the worker builds its rendered camera (``--camera mujoco``; a
            :class:`~nao_lab.vision.mujoco_camera.RenderedCameraSpec`), which draws the states
            it is given, as the synthetic camera does (None: another source).
    """

    source: str
    calibration: Any
    feet: Any
    method: str = "plane"
    seed: int = 0
    fps: float = 30.0
    jpeg_quality: int = LOG_JPEG_QUALITY
    image_log_rate_hz: float = 0.0
    layout: Any = None
    clock: Clock | None = None
    preview_rate_hz: float = 0.0
    priorities: PriorityPlan = field(default_factory=PriorityPlan)
    folder_stamps: str = "auto"
    device_latency_s: float | None = None
    video_path: str | None = None
    camera_check_hz: float = 0.0
    camera_moved_warn_px: float = float("inf")
    camera_recalibrate_mm: float | None = None
    synthetic_effects: Any = None
    rendered: Any = None

    @property
    def driven(self) -> bool:
        """Whether the camera renders the states the trial sends (synthetic or rendered)."""
        return self.source == "synthetic" or self.rendered is not None


def _own_session() -> None:
    """The worker in a session of its own: where the kernel groups tasks by session for the
    CPU (autogroup, on by default in desktop Linux), its detection then gets a session's fair
    share of its core, not one task's share among the many of a browser started from the
    same terminal. No privilege is needed. (Ctrl-C no longer reaches it: the trial stops it.)"""
    try:
        os.setsid()
    except (OSError, AttributeError):
        pass  # a session leader already, or not a POSIX system


def _favour_vision(plan: PriorityPlan) -> str:
    """The worker's detection at the control loop's priority, on the last core (the loop
    keeps to the first): a browser or an editor never takes its core. Under real time its
    encoder follows it there, just below it (it shares the GIL). What it got, in words."""
    cv2.setNumThreads(1)  # one core: more threads would only take turns on it
    keep_to_the_last_core()
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)  # a frame's request is never held up by the encoder's Python
    got = favour_this_thread(plan, "vision")
    favour_companions(plan)
    return got


class _ImageEncoder:
    """The worker's JPEG encoding (the log's frames and the live view's, and the video's
    frames when one is recorded, after the log's and before the view's), in a thread of its
    own after any ordinary program, free to use either core (under real time: just below the
    detection, on its core, see :mod:`nao_lab.priorities`): encoding never delays a frame's
    feedback, and a starved encoder lowers the live view's rate (only the newest waiting
    preview is kept) and drops the log's oldest waiting frames past :data:`LOG_IMAGE_BACKLOG`
    (counted, and said in the log). It sends on a pipe of its own: a send of the results never
    waits for it. The camera checks run here too, with their own detector (six markers' crops cost
    about as much as a frame's feet, and a whole frame, when a crop misses, ten times that: in
    the detection's thread it would hold up the next frame and raise the capture lead of every
    frame); a starved encoder keeps only the newest waiting check."""

    def __init__(self, connection: multiprocessing.connection.Connection, quality: int):
        self._connection = connection
        self._quality = quality
        self._waiting = {"image": deque(), "video": deque(), "check": deque(), "preview": deque()}
        self._limits = {"image": LOG_IMAGE_BACKLOG, "video": LOG_IMAGE_BACKLOG, "check": 1, "preview": 1}
        #: The video every frame goes to (set before the first frame), or None.
        self.video: VideoRecorder | None = None
        #: The camera check its "check" frames go to (set before the first frame), or None.
        self.check: CameraCheck | None = None
        #: A calibration the check re-solved, for the detection's thread to take up, or None.
        self.recalibration: Any = None
        self._wake = threading.Condition()
        self._stopping = False
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._run, name="nao-lab-encoder", daemon=True)
        self._thread.start()
        self._started.wait(5.0)  # its own priority set before the detection's sets it again

    def submit(self, kind: str, stamp_ns: int, image: Any) -> None:
        """Encode ``image`` for ``kind`` ("image": the log, "video": the video, "check": the
        camera check, "preview": the live view)."""
        with self._wake:
            waiting = self._waiting[kind]
            if len(waiting) >= self._limits[kind]:
                waiting.popleft()
                send_quietly(self._connection, ("dropped", kind))
            waiting.append((stamp_ns, image))
            self._wake.notify()

    def _next(self) -> tuple[str, int, Any] | None:
        with self._wake:
            while not self._stopping and not any(self._waiting.values()):
                self._wake.wait()
            for kind in ("image", "video", "check", "preview"):  # the log's first: what is lost there is lost for good
                if self._waiting[kind]:
                    return (kind, *self._waiting[kind].popleft())
            return None  # stopping, and nothing left

    def _run(self) -> None:
        yield_this_thread(HELPER_NICE)
        self._started.set()
        while (item := self._next()) is not None:
            kind, stamp_ns, image = item
            if kind == "video":
                self.video.write(stamp_ns, image)
                continue
            if kind == "check":
                drift = self.check.measure(image, stamp_ns)
                if drift.recalibration is not None:
                    self.recalibration = drift.recalibration  # taken up by the next frame (one assignment: no lock)
                send_quietly(self._connection, ("drift", drift))
                continue
            jpeg = _Encoding.encode(kind, image, self._quality)
            if jpeg is not None:
                send_quietly(self._connection, (kind, stamp_ns, jpeg))
        if self.video is not None:
            self.video.close()  # here, after its last frame (an MP4 is readable once closed)

    def close(self) -> None:
        """Encode what waits, then stop."""
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._thread.join(timeout=5.0)


class _Lag:
    """Whether the worker is behind: its smoothed capture-to-result time against the frame
    period, and the captures the loop dropped while a frame was in flight."""

    def __init__(self, fps: float):
        self.limit_ms = BEHIND_SHARE_OF_PERIOD * 1e3 / fps
        self.latency_ms: float | None = None
        self.behind = False
        self.previews_skipped = 0

    def update(self, latency_ms: float, dropped: int = 0) -> bool:
        previous = self.latency_ms if self.latency_ms is not None else latency_ms
        self.latency_ms = previous + LATENCY_SMOOTHING * (latency_ms - previous)
        self.behind = dropped > 0 or self.latency_ms > self.limit_ms
        return self.behind


def _open_worker_camera(spec: VisionSpec) -> Camera:
    if spec.rendered is not None:  # states, with their physics, come with requests
        return spec.rendered.build(spec.layout, spec.feet, spec.synthetic_effects, spec.seed)
    if spec.source == "synthetic":
        from nao_lab.vision.synthetic_camera import SyntheticCamera

        # states come with requests
        return SyntheticCamera(world=None, feet=spec.feet, layout=spec.layout, seed=spec.seed, effects=spec.synthetic_effects)
    from nao_lab.vision.sources import open_camera

    return open_camera(spec.source, fps=spec.fps, latency_s=spec.device_latency_s, clock=spec.clock, folder_stamps=spec.folder_stamps)


def _first_frame(camera: Camera, spec: VisionSpec) -> Frame:
    """A frame to survey before the trial: a device's current one; a recording's first, read
    from a copy of the source, so that its playback still starts with the trial."""
    from nao_lab.vision.sources import is_device, open_camera

    if is_device(spec.source):
        return camera.read()
    copy = open_camera(spec.source, fps=spec.fps, folder_stamps=spec.folder_stamps)
    try:
        return copy.read()
    finally:
        copy.close()


def _worker(
    requests: multiprocessing.connection.Connection,
    connection: multiprocessing.connection.Connection,
    image_connection: multiprocessing.connection.Connection,
    spec: VisionSpec,
) -> None:
    """Serve the trial's frames until told to stop (runs in the worker process)."""
    from nao_lab.vision.sources import quiet_opencv

    name_this_process("nao-lab-vision")
    _own_session()
    quiet_opencv()
    # the encoder first: its thread keeps the process's cores and ordinary policy (then lowers
    # its own), while the detection's thread goes to the last core and the loop's priority
    encoder = _ImageEncoder(image_connection, spec.jpeg_quality)
    priority = _favour_vision(spec.priorities)
    camera = None
    tracker = None
    check_detector: TagDetector | None = None
    images = _Encoding(spec.image_log_rate_hz, spec.preview_rate_hz)
    lag = _Lag(spec.fps)
    now_ns = spec.clock.now_ns if spec.clock is not None else None

    def finish(frame: Frame, dropped: int = 0) -> None:
        if encoder.recalibration is not None:  # recalibrate_live: this frame's feet through the re-solved pose
            tracker.calibration, encoder.recalibration = encoder.recalibration, None
        result = _process(tracker, frame)
        ready_ns = now_ns() if now_ns is not None else None
        result = dataclasses.replace(result, ready_ns=ready_ns, roi_only=tracker.roi_only)
        connection.send(("result", result, frame.index + 1))
        if ready_ns is not None:
            tracker.roi_only = lag.update((ready_ns - frame.stamp_ns) / 1e6, dropped)
        for kind in images.due(frame.stamp_ns):  # after the result: encoding never delays the feedback
            if kind == "preview" and lag.behind:
                lag.previews_skipped += 1
                if lag.previews_skipped % 2:
                    continue  # behind: the live view at half its rate, the CPU to the detection
            encoder.submit(kind, frame.stamp_ns, frame.image)
        if encoder.video is not None:  # every frame, after its result, written in the encoder's thread
            encoder.submit("video", frame.stamp_ns, frame.image)
        if encoder.check is not None and encoder.check.due(frame.stamp_ns):  # in the encoder's thread: a check never delays the feet
            encoder.submit("check", frame.stamp_ns, frame.image)

    try:
        camera = _open_worker_camera(spec)
        tracker = trial_tracker(spec.calibration, spec.feet, spec.method)
        if spec.camera_check_hz > 0:
            check_detector = TagDetector(quad_decimate=2.0)  # the encoder's own: detectors are not shared between threads
            encoder.check = trial_camera_check(
                spec.calibration, spec.layout, check_detector, spec.camera_check_hz, spec.camera_moved_warn_px, spec.camera_recalibrate_mm
            )
        fps = float(getattr(camera, "fps", spec.fps) or spec.fps)
        if spec.video_path:
            encoder.video = VideoRecorder(spec.video_path, fps, camera.image_size)
        connection.send(("ready", fps, priority))
        if spec.driven:
            prepare = getattr(camera, "prepare", None)  # the synthetic camera's next background
            while True:
                request = requests.recv()
                if request is None:
                    break
                if request[0] == "survey":
                    connection.send(("survey", _survey(tracker, camera.render(request[1], 0)[0])))
                    continue
                index, stamp_ns, state, dropped = request
                image, truth = camera.render(state, index)
                finish(Frame(image=image, stamp_ns=int(stamp_ns), index=index, ground_truth=truth), dropped)
                if prepare is not None:
                    prepare(index + 1)  # while the next capture is awaited
        else:
            while (request := requests.recv()) != "start":
                if request is None:
                    return
                connection.send(("survey", _survey(tracker, _first_frame(camera, spec).image)))
            last_index = -1
            while not requests.poll():
                frame = camera.read()
                finish(frame, max(0, frame.index - last_index - 1) if last_index >= 0 else 0)  # the frames skipped are the lag
                last_index = frame.index
    except EndOfStream:
        encoder.close()
        send_quietly(connection, ("end",))
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        pass
    except Exception as error:  # reported to the loop, which turns it into a camera fault
        send_quietly(connection, ("error", str(error) if isinstance(error, CameraError) else f"{type(error).__name__}: {error}"))
    finally:
        encoder.close()
        for part in (tracker, camera, check_detector):
            if part is not None:
                part.close()


class ProcessVision(VisionPipeline):
    """Camera, detection and JPEG encoding in a worker process.

    The synthetic camera is driven (one frame in flight at a time: a capture while the
    previous frame is still being processed is dropped, and counted). Any other source runs
    free in the worker from :meth:`start` on.

    Args:
        spec: How to build the camera and tracker.

    Raises:
        CameraError: The worker could not open the camera (the message says why).
    """

    def __init__(self, spec: VisionSpec):
        self.spec = spec
        self.preview_rate_hz = float(spec.preview_rate_hz)
        self.driven = self.renders_world = spec.driven
        self.worker_core = True
        context = multiprocessing.get_context("spawn")
        # one-way pipes (a duplex Pipe is a socket): requests; results; and the encoder's
        # JPEGs on their own, enlarged so that a JPEG arrives in one write, never half-sent
        # while a tick reads (and a result never waits behind one)
        request_receiver, self._requests = context.Pipe(duplex=False)
        self._connection, result_sender = context.Pipe(duplex=False)
        self._images, image_sender = context.Pipe(duplex=False)
        enlarge_pipe(image_sender.fileno())
        self._process = context.Process(target=_worker, args=(request_receiver, result_sender, image_sender, spec), name="nao-lab-vision", daemon=True)
        self._process.start()
        for end in (request_receiver, result_sender, image_sender):
            end.close()
        self._closed = False
        self._in_flight = False
        self._next_index = 0
        self._dropped = 0  # captures dropped since the last request: the worker's lag
        self._ended = False
        self._pending = VisionBatch()
        #: Frames the encoder dropped for lack of time, by kind ("image": the log's, "preview").
        self.images_dropped = {"image": 0, "video": 0, "preview": 0}
        reply = self._receive(FIRST_RESULT_TIMEOUT_S)
        if reply[0] != "ready":
            self.close()
            self._raise(reply)
        self.fps = float(reply[1])
        #: The worker's priority, in words (see nao_lab.priorities).
        self.priority = str(reply[2])

    @property
    def pid(self) -> int | None:
        """The worker process's id."""
        return self._process.pid

    def start(self) -> None:
        if not self.driven:
            self._requests.send("start")

    def capture(self, stamp_ns: int, state: Any = None) -> bool:
        if not self.driven:
            raise NotImplementedError("this pipeline's source captures on its own")
        self._check_open()
        self.frames_captured += 1
        self._drain(self._pending)  # a result waiting in the pipe frees the worker: keep it for poll()
        if self._in_flight:
            self._dropped += 1
            return False
        self._requests.send((self._next_index, int(stamp_ns), state, self._dropped))
        self._dropped = 0
        self._next_index += 1
        self._in_flight = True
        return True

    def survey(self, state: Any = None, timeout_s: float = FIRST_RESULT_TIMEOUT_S) -> TagSurvey:
        self._check_open()
        self.wait_idle(timeout_s)
        self._requests.send(("survey", state))
        reply = self._receive(timeout_s)
        if reply[0] != "survey":
            self._raise(reply)
        return reply[1]

    def wait_idle(self, timeout_s: float = FIRST_RESULT_TIMEOUT_S) -> VisionBatch:
        """Wait for the frame in flight (before a trial starts: the first frame is slow)."""
        batch = VisionBatch()
        deadline = time.monotonic() + timeout_s
        while self._in_flight and time.monotonic() < deadline:
            self._connection.poll(0.05)
            self._drain(batch)
            if not self._process.is_alive() and not self._connection.poll():
                raise CameraError(self._death_message())
        return batch

    @property
    def in_flight(self) -> bool:
        return self._in_flight

    def wait_result(self, timeout_s: float) -> bool:
        self._check_open()
        if not self._in_flight:
            return False
        try:
            return self._connection.poll(max(0.0, timeout_s))
        except (EOFError, OSError):
            return True  # poll() says what became of the worker

    def poll(self) -> VisionBatch:
        self._check_open()
        batch, self._pending = self._pending, VisionBatch()
        batch.ended = batch.ended or self._ended
        self._drain(batch)
        if not batch.results and not self._process.is_alive() and not self._connection.poll():
            raise CameraError(self._death_message())
        return batch

    def _drain(self, batch: VisionBatch) -> None:
        try:
            while self._connection.poll():
                reply = self._connection.recv()
                kind = reply[0]
                if kind == "result":
                    batch.results.append(reply[1])
                    self.frames_processed += 1
                    if not self.driven:
                        self.frames_captured = max(self.frames_captured, int(reply[2]))
                    self._in_flight = False
                elif kind == "end":
                    self._ended = batch.ended = True
                    self._in_flight = False
                else:
                    self._raise(reply)
            # after the results: a JPEG sent before the last result (or the end) is here by now
            while self._images.poll():
                reply = self._images.recv()
                if reply[0] == "image":
                    batch.images.append((reply[1], reply[2]))
                elif reply[0] == "preview":
                    batch.previews.append((reply[1], reply[2]))
                elif reply[0] == "drift":
                    batch.drifts.append(reply[1])
                elif reply[0] == "dropped" and reply[1] in self.images_dropped:
                    self.images_dropped[reply[1]] += 1
        except (EOFError, OSError):
            raise CameraError(self._death_message()) from None

    def _death_message(self) -> str:
        self._process.join(timeout=0.5)
        code = self._process.exitcode
        if code is None:
            return "the vision process stopped answering"
        if code < 0:
            import signal

            return f"the vision process died (killed by signal {signal.Signals(-code).name})"
        return f"the vision process died (exit code {code})"

    def _check_open(self) -> None:
        if self._closed:
            raise CameraError("the vision pipeline is closed")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        send_quietly(self._requests, None)
        stop_process(self._process)
        for end in (self._requests, self._connection, self._images):
            end.close()

    def _receive(self, timeout_s: float) -> tuple:
        deadline = time.monotonic() + timeout_s
        try:
            while not self._connection.poll(_HEALTH_CHECK_S):
                if not self._process.is_alive() and not self._connection.poll():
                    raise CameraError(self._death_message())
                if time.monotonic() > deadline:
                    raise CameraError(f"the camera delivered nothing for {timeout_s:.0f} s")
            return self._connection.recv()
        except (EOFError, OSError):
            raise CameraError(self._death_message()) from None

    @staticmethod
    def _raise(reply: tuple) -> None:
        if reply[0] == "end":
            raise EndOfStream()
        raise CameraError(str(reply[1]) if len(reply) > 1 else f"unexpected reply from the vision process: {reply!r}")
