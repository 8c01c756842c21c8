"""The camera side of the control loop: what the runner asks of the vision each tick.

The vision runs beside the loop (in its own process in live trials), and the loop only ever
asks it a few things, all here:

* **when a driven camera captures** (the synthetic one, whose frames the loop asks for):
  :class:`CaptureSchedule` puts each frame ``lead`` before the tick that uses it, and the lead
  follows the measured capture-to-result time (:mod:`nao_lab.trial.capture_lead`), so that a
  frame is processed just in time for its tick and is no older than it needs to be;
* **a first frame before the clock starts** (:meth:`VisionFeed.prime`): a worker starting up
  or a scene being set up takes long, and the first tick would overrun;
* **the results finished since the last tick** (:meth:`VisionFeed.poll`), each of which moves
  the lead on and says when the camera was last heard from;
* **whether the vision still serves the walk**: degraded (too few frames processed, too many
  ticks lost), starved (a lost tag or a missing frame while the vision went without the CPU
  is ``vision_starved``, not a view or camera problem; :mod:`nao_lab.trial.vision_health`),
  or a moved camera (a warning, a re-solved calibration, or the safe stop ``camera_moved``;
  :mod:`nao_lab.vision.camera_check`).

The loop keeps the time: it sleeps until a capture instant and then lets the feed capture;
the feed never sleeps. What the frames say about the feet (the stance sole's pose) goes to
the estimator from the runner's tick, not from here.
"""

from __future__ import annotations

import math
from typing import Any

from nao_lab.clock import Clock
from nao_lab.errors import CameraError
from nao_lab.log import schemas
from nao_lab.trial.capture_lead import CaptureLead, frame_wait_s
from nao_lab.trial.runner_settings import RunnerSettings
from nao_lab.trial.safety import Abort
from nao_lab.trial.tick_log import TickLog
from nao_lab.trial.vision_health import VisionHealth
from nao_lab.vision.camera_check import CameraDrift, CameraMovedWatch
from nao_lab.vision.pipeline import VisionBatch, VisionPipeline, VisionResult
from nao_lab.world import WorldStateProvider


class CaptureSchedule:
    """When a driven camera captures: frame n is due at n / fps, and is captured ``lead_ns``
    before the first control tick at or after that instant plus the lead, so that it is
    processed in time for that tick. At most one frame per tick.

    Args:
        start_ns: The walk's first tick [ns, the run's clock].
        period_ns: The control period [ns].
        fps: The camera's frame rate [Hz].
        lead_ns: The capture lead [ns]; it stays under the period (a capture belongs to the
            tick after it). The feed sets it anew from the measured lead before each look.
    """

    def __init__(self, start_ns: int, period_ns: int, fps: float, lead_ns: int):
        self.start_ns = start_ns
        self.period_ns = period_ns
        self.frame_period_ns = 1e9 / fps
        self.lead_ns = min(lead_ns, period_ns - 1)
        self._frame = 0
        self._last_tick = -1

    def next_capture_ns(self) -> int:
        """The next capture instant [ns] (the frame counter moves on in :meth:`taken`)."""
        due_ns = self._frame * self.frame_period_ns
        tick = max(self._last_tick + 1, math.ceil((due_ns + self.lead_ns) / self.period_ns))
        return self.start_ns + tick * self.period_ns - self.lead_ns

    def captured_for(self, deadline_ns: int) -> bool:
        """Whether the last frame captured was for the tick at ``deadline_ns``."""
        return self._last_tick == (deadline_ns - self.start_ns) // self.period_ns

    def taken(self, capture_ns: int) -> None:
        """The frame of ``capture_ns`` was captured; skip frames whose turn passed with it."""
        self._last_tick = (capture_ns + self.lead_ns - self.start_ns) // self.period_ns
        elapsed_ns = capture_ns - self.start_ns
        self._frame = max(self._frame + 1, int(elapsed_ns // self.frame_period_ns) + 1 if elapsed_ns >= 0 else 1)


class VisionFeed:
    """The vision as the control loop sees it, tick by tick.

    Args:
        vision: The vision pipeline (camera and foot tracking). The runner's ``vision`` is
            this attribute: a pipeline put in its place is the one every tick polls.
        clock: The run's clock (the stamps of aborts and events).
        log: Where the feed's events go (degraded, no longer degraded, camera checks).
        settings: The runner's settings (the health window, the thresholds, the initial lead).
        tag_lost_timeout_s: Longest time without a camera frame, and the span a starved
            vision is judged over [s] (the safety limits').
        camera_watch: Judges the vision's camera checks, or None (no checks).
    """

    def __init__(
        self,
        vision: VisionPipeline,
        clock: Clock,
        log: TickLog,
        settings: RunnerSettings,
        tag_lost_timeout_s: float,
        camera_watch: CameraMovedWatch | None = None,
    ):
        self.vision = vision
        self.clock = clock
        self.log = log
        self.settings = settings
        self.tag_lost_timeout_s = tag_lost_timeout_s
        self.camera_watch = camera_watch
        # (the pid is looked up when asked: the vision's worker starts with the walk)
        self.health = VisionHealth(settings.frame_check_s, settings.min_frame_share, settings.max_lost_tick_share, lambda: self.vision.pid)
        self.lead = CaptureLead(settings.capture_lead_s, 1.0 / settings.rate_hz)
        #: When a driven camera captures (None: before the walk, or a camera that runs itself).
        self.schedule: CaptureSchedule | None = None
        #: The recording played its last frame (set by :meth:`poll`).
        self.ended = False
        self._last_frame_ns: int | None = None  # the newest result's capture stamp [ns]
        self._lagging = False  # the worker's last result came while it was behind
        self._frames_base: tuple[int, int] = (0, 0)  # captured, processed before the walk

    # ------------------------------------------------------------------ before the walk
    def prime(self, world: WorldStateProvider | None) -> None:
        """A first frame before the clock starts: it takes long (a worker starting up, a
        scene being set up), and the first tick would overrun. It is not used."""
        if not self.vision.renders_world:
            return  # a recording's first frame is part of the trial
        self.capture(self.clock.now_ns(), world)
        self.vision.wait_idle()

    def start(self, start_ns: int, period_ns: int) -> None:
        """The walk starts at ``start_ns`` with ticks every ``period_ns``: the frames are
        counted from here (a primed frame is not the trial's), and a driven camera's captures
        are scheduled on the tick grid."""
        self._frames_base = (self.vision.frames_captured, self.vision.frames_processed)
        self.health.start(start_ns, *self._frames_base)
        if self.vision.driven:
            self.schedule = CaptureSchedule(start_ns, period_ns, self.vision.fps, self.lead.lead_ns)

    # ------------------------------------------------------------------ a driven camera
    def next_capture_ns(self) -> int | None:
        """The next capture instant [ns, the run's clock], by the lead as measured so far;
        None for a camera that captures by itself."""
        schedule = self.schedule
        if schedule is None:
            return None
        schedule.lead_ns = min(self.lead.lead_ns, schedule.period_ns - 1)
        return schedule.next_capture_ns()

    def take(self, capture_ns: int, world: WorldStateProvider | None) -> None:
        """The frame scheduled at ``capture_ns``, captured now (the loop slept until then)."""
        self.capture(self.clock.now_ns(), world)
        self.schedule.taken(capture_ns)

    def capture(self, now_ns: int, world: WorldStateProvider | None) -> None:
        """A driven camera captures now: the synthetic camera shows the world as it is.

        The frame is stamped on the run's clock when the state was asked for (a remote
        world's own stamp is that of the emulator's last cycle, up to a cycle older), never
        later than the instant shown.
        """
        state = None
        if self.vision.renders_world:
            if world is None:
                raise CameraError("the synthetic camera needs a world to show, and this robot publishes none")
            state = world.world_state()
        self.vision.capture(now_ns, state)

    # ------------------------------------------------------------------ each tick
    def poll(self, deadline_ns: int) -> VisionBatch:
        """The results finished since the last tick, looked for now; how long after the
        tick's deadline ``deadline_ns`` [ns] that is shortens the lead (a frame that comes
        meanwhile is still this tick's)."""
        polled_ns = self.clock.now_ns()
        schedule = self.schedule
        if schedule is not None and schedule.captured_for(deadline_ns) and self.vision.in_flight:
            # the frame captured for this tick (or the one the worker was still on, which held
            # it back) is late: waited for, briefly, with the lead it was captured by; its
            # lateness is this command's, not a whole period more
            wait_s = frame_wait_s(schedule.period_ns * 1e-9, schedule.lead_ns * 1e-9) - (polled_ns - deadline_ns) * 1e-9
            self.vision.wait_result(wait_s)
        batch = self.vision.poll()
        self.lead.polled(polled_ns - deadline_ns)
        self.ended = batch.ended
        return batch

    def arrived(self, result: VisionResult) -> None:
        """A result the tick uses: the camera was heard from at its capture, and its
        capture-to-result time moves the lead."""
        self._last_frame_ns = result.stamp_ns
        self.lead.observe(result.stamp_ns, result.ready_ns)
        self._lagging = result.roi_only

    def camera_checks(self, drifts: list[CameraDrift]) -> Abort | None:
        """The camera checks of this tick's frames: a warning event (once per episode of
        drift), its end, and the safe stop ``camera_moved`` when the watch confirms the move."""
        if self.camera_watch is None:
            return None
        for drift in drifts:
            first = not self.camera_watch.checks
            verdict = self.camera_watch.judge(drift)
            now_ns = self.clock.now_ns()
            if first:  # what this camera reads at rest, in the log: the margin to the warning
                self.log.event(now_ns, "INFO", f"camera check: {drift.describe()}", name=schemas.CAMERA_CHECK_EVENT)
            if verdict is None:
                continue
            if verdict.kind == "abort":
                return Abort("camera_moved", verdict.message, now_ns)
            level = "INFO" if verdict.kind == "clear" else "WARNING"  # a warning, or a calibration re-solved live
            self.log.event(now_ns, level, f"camera check: {verdict.message}", name=schemas.CAMERA_CHECK_EVENT)
        return None

    def frame_overdue(self, stamp_ns: int) -> Abort | None:
        """``camera_failed`` (or ``vision_starved``) once no frame has come for longer than
        the timeout, stamped ``stamp_ns`` (the tick's reading); None while frames come, or
        before the first."""
        timeout_s = self.tag_lost_timeout_s
        if self._last_frame_ns is not None and self.clock.now_ns() - self._last_frame_ns > timeout_s * 1e9:
            return self.unless_starved(Abort("camera_failed", f"no camera frame for more than {timeout_s} s: is the camera still connected?", stamp_ns))
        return None

    def unless_starved(self, abort: Abort) -> Abort:
        """A lost tag or a missing frame is ``vision_starved`` when vision went without the CPU."""
        why = self.health.starved(
            self.clock.now_ns(),
            self.vision.frames_captured,
            self.vision.frames_processed,
            self._lagging or self.lead.saturated,
            self.tag_lost_timeout_s,
        )
        return abort if why is None else Abort("vision_starved", why, abort.stamp_ns)

    def check_health(self, now_ns: int, ticks: int, lost_ticks: int) -> None:
        """At each window's end: the share of the camera's frames processed, and whether the
        trial runs degraded (said as an event when it starts and when it ends)."""
        was = self.health.reasons
        window = self.health.update(now_ns, self.vision.frames_captured, self.vision.frames_processed, ticks, lost_ticks)
        if window is None:
            return
        captured, processed = window
        if captured > 0 and processed < self.settings.min_frame_share * captured:
            self.log.event(
                now_ns,
                "WARNING",
                f"vision processed only {processed} of {captured} camera frames "
                f"({100 * processed / captured:.0f} %) in the last {self.settings.frame_check_s:.0f} s: "
                "the feedback is old; close other programs or lower trial.camera_fps",
            )
        if self.health.reasons and not was:
            self.log.event(now_ns, "WARNING", "degraded: " + "; ".join(self.health.reasons))
        elif was and not self.health.reasons:
            self.log.event(now_ns, "INFO", "no longer degraded")

    @property
    def frame_share(self) -> float | None:
        """The share of the camera's frames processed in the last full window (None: none yet)."""
        return self.health.frame_share

    @property
    def degraded_reasons(self) -> tuple[str, ...]:
        """Why the trial runs degraded now, and, while the camera check warns, its drift (the
        progress line and the dashboard's DEGRADED badge show them)."""
        reason = self.camera_watch.reason if self.camera_watch is not None else None
        return self.health.reasons + (() if reason is None else (reason,))

    # ------------------------------------------------------------------ the result
    @property
    def frames_captured(self) -> int:
        """The camera's frames since the walk started (all of them, before :meth:`start`)."""
        return int(self.vision.frames_captured - self._frames_base[0])

    @property
    def frames_processed(self) -> int:
        """The frames vision processed since the walk started."""
        return int(self.vision.frames_processed - self._frames_base[1])

    def figures(self) -> dict[str, Any]:
        """The vision's own keys of the trial's metrics: the capture lead at the end [ms] (a
        driven camera's, else None), the images the log or the dashboard dropped, and the
        camera checks' summary (None: no checks)."""
        return {
            "capture_lead_ms": 1e3 * self.lead.lead_s if self.vision.driven else None,
            "images_dropped": dict(getattr(self.vision, "images_dropped", {})),
            "camera_check": self.camera_watch.summary() if self.camera_watch is not None else None,
        }
