"""The trial runner: the only place that wires camera, vision, estimation, control and robot.

One tick, on a fixed time grid (50 Hz by default, ALMotion's cycle):

1. wait for the tick's deadline (the lateness of every tick is measured; a tick that overran
   its period runs late, is counted, and the grid skips ahead: it never bursts to catch up);
2. the vision results finished since the last tick: both feet's sole poses (the pipeline
   runs in its own process in live trials, see :mod:`nao_lab.vision.pipeline`). A driven
   camera (the synthetic one) captures between ticks, a measured lead before the tick that
   uses the frame, so that its feedback is fresh when the command leaves (what the loop asks
   of the vision is :mod:`nao_lab.trial.vision_feed`);
3. the joint readings; the base estimate p_b (stance sole from vision, FK from the joints);
4. the IK-adapted controller; q_d to the robot;
5. every message of the tick to the recorder; a status snapshot.

At the end, the run's counts become the trial's result (:mod:`nao_lab.trial.trial_result`).

The safety envelope is checked before the command is computed (the tick's state: tilt,
vision age, tracking error, joint limits, the age of the joint reading) and before it is
sent (the IK's failures); a broken limit never gets one more command.

The trial is a state machine (:mod:`nao_lab.trial.phases`): preflight, move to start, walk,
stop, stand, and done, refused or aborted. Whatever happens in the walk (an abort, Ctrl-C, a
dead robot link, a lost tag, a dead log writer or dashboard, a crash) the runner makes the
safe stop, and the stop runs to its end: signals are acknowledged, not obeyed
(:mod:`nao_lab.trial.stop_signals`), and logging never raises into it. The stop is reported
safe only when the robot's own sensors confirm it stands (:mod:`nao_lab.robot.standing`).
"""

from __future__ import annotations

import gc
import logging
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from nao_lab import status as messages
from nao_lab.clock import Clock
from nao_lab.control.position_controller import ControlOutput, PositionController
from nao_lab.control.start_transition import StartTransition
from nao_lab.errors import CameraError, NaoLabError, RecorderError, RobotConnectionError, RobotNotReadyError
from nao_lab.estimation.base_estimator import BaseEstimate, BaseEstimator, PlanarPose
from nao_lab.estimation.weight_shift import WeightShift
from nao_lab.log import schemas
from nao_lab.log.recorder import Recorder
from nao_lab.math.rotations import planar_pose
from nao_lab.priorities import GIL_SWITCH_INTERVAL_S, favour_companions, favour_this_thread, ordinary_this_thread, ordinary_threads
from nao_lab.robot.robot import JointState, Robot, RobotLink
from nao_lab.trial.checklist import CheckItem, ChecklistContext
from nao_lab.trial.disk import DEFAULT_LOG_BYTES_PER_S, DiskWatch
from nao_lab.trial.outcome import (
    LANDING_REFUSED_EVENT,
    START_EVENT_NAME,
    StopOutcome,
    TickStatus,
    TrialResult,
    hottest_joints,
)
from nao_lab.trial.phases import FINAL_STATES, PHASE_EVENT_NAME, PhaseChange, TrialPhases
from nao_lab.trial.preflight import Preflight
from nao_lab.trial.runner_settings import RunnerSettings
from nao_lab.trial.safe_stop import SafeStop
from nao_lab.trial.safety import Abort, SafetyEnvelope, StallWatchdog, UnmovedLandingWatch
from nao_lab.trial.stop_signals import StopSignals
from nao_lab.trial.tick_log import TickLog
from nao_lab.trial.tracking_record import TrackingRecord
from nao_lab.trial.trial_result import RunCounts, build_result, result_message
from nao_lab.trial.vision_feed import VisionFeed
from nao_lab.vision.camera_check import CameraMovedWatch
from nao_lab.vision.pipeline import TagSurvey, VisionBatch, VisionPipeline
from nao_lab.world import GroundTruth, WorldStateProvider

LOGGER = logging.getLogger(__name__)

#: How often the dashboard server's life is looked at [ticks].
DASHBOARD_CHECK_TICKS = 5


_NOT_PLANNED = object()  # start_up() was not called: run() plans the move itself


class _StartAborted(Exception):
    """The move into the start posture stopped (a fall, the e-stop): the trial never starts."""

    def __init__(self, abort: Abort):
        super().__init__(abort.message)
        self.abort = abort


def _pin_to_first_core() -> set[int] | None:
    """Keep the control loop on the first core while the vision worker keeps to the last one,
    so that neither preempts the other; the previous affinity, to restore, or None. (Only
    then, and only under real time (:attr:`PriorityPlan.loop_on_first_core`): in simulated
    time the loop never sleeps, and the recorder's feeder thread needs the core it would
    share with it.)"""
    try:
        cpus = os.sched_getaffinity(0)
        if len(cpus) >= 2:
            os.sched_setaffinity(0, {min(cpus)})
            return cpus
    except (AttributeError, OSError):
        pass
    return None


class TrialRunner:
    """Runs one trial with ready-made parts (STYLE: the runner receives them injected).

    Args:
        clock: The run's clock (MonotonicClock live, SimClock for simulated time).
        vision: The vision pipeline (camera and foot tracking).
        robot: The robot backend (connected by the caller, or by the runner's ``with``).
        estimator: Base estimator.
        controller: The IK-adapted controller.
        safety: The safety envelope.
        settings: Timing.
        recorder: Where every message goes (None: no log).
        ground_truth: The optional ground-truth provider (simulated robots and the emulator),
            for the synthetic camera and for scoring; the controller never sees it.
        stop_event: Set from elsewhere (the dashboard's e-stop) to stop the trial.
        on_tick: Called with a :class:`TickStatus` every tick (must be quick).
        dashboard: Where the ticks, frames and states go for the browser (a
            :class:`nao_lab.dashboard.feed.DashboardFeed`: it never blocks), or None.
        project_px: World points (N, 3) [m] to image pixels (N, 2), for the overlays.
        marker_corners_px: (id, 4x2 corners [px]) of the floor markers, for the overlays.
        checklist_context: What the pre-trial checklist compares with (None: no checklist).
        camera_watch: Judges the vision's camera checks (a warning, or the safe stop
            ``camera_moved``; see :mod:`nao_lab.vision.camera_check`), or None.
    """

    def __init__(
        self,
        clock: Clock,
        vision: VisionPipeline,
        robot: Robot,
        estimator: BaseEstimator,
        controller: PositionController,
        safety: SafetyEnvelope,
        settings: RunnerSettings,
        recorder: Recorder | None = None,
        ground_truth: GroundTruth | None = None,
        stop_event: threading.Event | None = None,
        on_tick: Callable[[TickStatus], None] | None = None,
        dashboard: Any = None,
        project_px: Callable[[np.ndarray], np.ndarray] | None = None,
        marker_corners_px: Sequence[tuple[int, np.ndarray]] = (),
        checklist_context: ChecklistContext | None = None,
        min_battery_percent: float = 0.0,
        camera_watch: CameraMovedWatch | None = None,
    ):
        self.clock = clock
        self.robot = robot
        self.estimator = estimator
        self.controller = controller
        self.safety = safety
        self.settings = settings
        #: What the trial writes, tick by tick (its recorder and live view: :attr:`recorder`, :attr:`foxglove`).
        self.log = TickLog(robot.joint_names)
        self.log.recorder = recorder
        self.ground_truth = ground_truth or GroundTruth.none()
        # the truth's provider, looked up when the trial starts (an emulator's needs the link)
        self.world: WorldStateProvider | None = None
        self.stop_event = stop_event or threading.Event()
        self.on_tick = on_tick
        self.dashboard = dashboard
        self.project_px = project_px
        self._marker_corners_px = list(marker_corners_px)
        self._joint_names = robot.joint_names
        #: The camera side of the loop: captures, the results of each tick, the vision's health.
        self.feed = VisionFeed(vision, clock, self.log, settings, safety.limits.tag_lost_timeout_s, camera_watch)
        self._record = TrackingRecord(settings.nominal_foot_y_m)
        self._frame_to_command_ms: list[float] = []
        self._lateness_ms: list[float] = []
        self._lost_ticks = 0
        #: What the loop's thread got of the trial's priorities, in words.
        self.loop_priority = "unchanged (simulated time)"
        self._weight_shift = WeightShift(settings.fsr_contact_kg, settings.fsr_release_kg, settings.fsr_min_total_kg)
        self._unmoved = UnmovedLandingWatch(settings.max_unmoved_landing_s)
        self._transition: StartTransition | None | object = _NOT_PLANNED
        #: The robot's own start report (its checks: temperatures, battery, fall manager).
        self.start_report: list[str] = []
        #: The pre-trial checklist, made by :meth:`start_up`.
        self.checklist: list[CheckItem] = []
        #: the robot's link (NAOqi), whose reads are started early and whose calls are logged
        self._link = robot if isinstance(robot, RobotLink) else None
        self._link_latency_ms: float | None = None
        #: Ctrl-C and SIGTERM: they ask for the stop, and never interrupt it.
        self.signals = StopSignals()
        #: The stand at either end of the walk, confirmed by the robot's sensors.
        self._stand = SafeStop(robot, self.controller.model, self.clock, self.log, self.signals, self.settings.settle_s, self.settings.rate_hz)
        self._preflight = Preflight(robot, self._stand, controller, settings, self._start_event, checklist_context, min_battery_percent)
        #: The trial's phase (see nao_lab.trial.phases).
        self.phases = TrialPhases(self._phase_changed)
        #: Whether the trial's dashboard server still runs (None: no dashboard to watch).
        self.dashboard_alive: Callable[[], bool] | None = None
        #: The log's growth rate the start was judged at [bytes/s] (None: the default).
        self.log_rate_bytes_s: float | None = None
        self._disk: DiskWatch | None = None
        self._watchdog: StallWatchdog | None = None
        self._stale_in_a_row = 0
        self._stale_ticks = 0
        self._held_batch: VisionBatch | None = None  # the frames of ticks that held their target
        self._stop: StopOutcome | None = None

    # ------------------------------------------------------------------ public
    @property
    def vision(self) -> VisionPipeline:
        """The vision pipeline (the feed's: a pipeline put in its place is the one each tick polls)."""
        return self.feed.vision

    @vision.setter
    def vision(self, vision: VisionPipeline) -> None:
        self.feed.vision = vision

    @property
    def camera_watch(self) -> CameraMovedWatch | None:
        """What judges the vision's camera checks (the feed's), or None."""
        return self.feed.camera_watch

    @camera_watch.setter
    def camera_watch(self, camera_watch: CameraMovedWatch | None) -> None:
        self.feed.camera_watch = camera_watch

    @property
    def recorder(self) -> Recorder | None:
        """The trial's log (set by the caller, who owns it; None: nothing is written)."""
        return self.log.recorder

    @recorder.setter
    def recorder(self, recorder: Recorder | None) -> None:
        self.log.recorder = recorder

    @property
    def foxglove(self) -> Any:
        """Where every logged message also goes live (a :class:`nao_lab.trial.foxglove_live.FoxgloveLive`:
        it never blocks), or None."""
        return self.log.foxglove

    @foxglove.setter
    def foxglove(self, foxglove: Any) -> None:
        self.log.foxglove = foxglove

    def start_up(self) -> None:
        """The robot's own start (its checks, stiffness on, standing), then the plan of the
        move into the controller's start posture, all logged as the start.

        Call it with the log open and before :meth:`run`. Nothing has moved when it refuses
        (a hot joint, a low battery, the fall manager off, a posture the move cannot start
        from): the error says what to do.
        """
        self.phases.enter("preflight", self.clock.now_ns())
        self._start_event("INFO", "start: checks and wake-up")
        try:
            self.start_report = self._preflight.robot_start()
            self._preflight.stand_on_both_feet()
            self.checklist = self._preflight.checklist(self._survey)
            if self.checklist and self.dashboard is not None:
                self.dashboard.publish(messages.checklist([(item.name, item.ok, item.detail) for item in self.checklist]))
            self._transition = self._preflight.plan_start()
            if self.signals.requested.is_set():
                raise RobotNotReadyError("interrupted before the trial started: nothing was commanded")
        except NaoLabError as error:
            self._start_event("ERROR", f"start refused: {error}")
            self.phases.enter("refused", self.clock.now_ns(), "refused", str(error))
            raise

    def _survey(self) -> TagSurvey:
        """The tags the camera sees now (of the world as it is, for a camera that renders it)."""
        state = None
        if self.vision.renders_world:
            world = self.ground_truth.provider()
            state = world.world_state() if world is not None else None
        return self.vision.survey(state)

    def _move_to_start(self) -> Abort | None:
        """The planned move into the start posture, at the control rate, every message
        logged; the soles never slide (see
        :func:`nao_lab.control.start_transition.plan_start_transition`). An Abort when the
        robot falls or the user stops it on the way."""
        if self._transition is _NOT_PLANNED:
            self._transition = self._preflight.plan_start()
        transition, self._transition = self._transition, None
        if transition is None:
            return None
        period_ns = int(round(1e9 / self.settings.rate_hz))
        lead_ns = int(self.settings.robot_read_lead_s * 1e9)
        phase = None
        t0_ns = self.clock.now_ns() + period_ns
        for k, (t_s, joints_rad) in enumerate(zip(transition.times_s, transition.joints_rad)):
            deadline_ns = t0_ns + k * period_ns
            if lead_ns and self._link is not None:
                self.clock.sleep_until_ns(deadline_ns - lead_ns)
                self._link.request_state()
            self.clock.sleep_until_ns(deadline_ns)
            if transition.phase_at(t_s) != phase:
                phase = transition.phase_at(t_s)
                self._start_event("INFO", f"start: {phase}")
            abort = self._outside_abort(k, " during the move into the start posture")
            if abort is not None:
                return abort
            joint_state = self.robot.read()
            abort = self._robot_abort() or self.safety.check_tilt(joint_state.stamp_ns, joint_state.torso_angles_rad)
            if abort is not None:
                return abort
            self.robot.command(self._joint_names, joints_rad)
            if self.recorder is not None:
                stamp = joint_state.stamp_ns
                self.log.record("/robot/joint_targets", stamp, schemas.joint_targets(stamp, self._joint_names, joints_rad))
                self.log.robot(joint_state, self.world.world_state() if self.world is not None else None)
        self._start_event("INFO", "start: in the start posture")
        return None

    def run(self) -> TrialResult:
        """Run the trial to its end or to an abort; always ends with the safe stop and a log.

        The stop runs to its end whatever fails; :attr:`TrialResult.stop` says whether the
        robot's own sensors confirm it stands.
        """
        self.signals.install()
        try:
            return self._run()
        finally:
            self.signals.uninstall()

    def _run(self) -> TrialResult:
        settings = self.settings
        period_ns = int(round(1e9 / settings.rate_hz))
        ticks_total = int(math.floor(settings.duration_s * settings.rate_hz)) + 1
        if self.phases.current == "idle":  # run without start_up(): the checks are the caller's
            self.phases.enter("preflight", self.clock.now_ns())
        # a full garbage collection mid-trial would stall a tick: freeze what exists, and
        # collect only after the trial (reference counting frees the per-tick garbage)
        gc.collect()
        gc.freeze()
        gc.disable()
        # the loop must get the GIL back quickly when it wakes: the recorder's feeder thread
        # holds it at most this long (CPython's default, 5 ms, is a whole quarter tick)
        switch_interval = sys.getswitchinterval()
        if self.clock.realtime:  # (simulated time has no wake-ups to hurry)
            sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        affinity = _pin_to_first_core() if self.vision.worker_core and settings.priorities.loop_on_first_core else None
        if self.clock.realtime:  # the loop first on the machine (simulated time waits for no one)
            self.loop_priority = favour_this_thread(settings.priorities, "loop")
            companions = favour_companions(settings.priorities)  # the threads that share its GIL
        if self.recorder is not None and not self.clock.realtime:
            self.recorder.wait_when_full = True  # simulated time waits for the log, never drops
        abort: Abort | None = None
        camera_ended = False
        overruns = 0
        tick = 0
        ticks_run = 0
        wall_began = time.perf_counter()
        start_ns = self.clock.now_ns()
        try:
            # every fault from here on, even before the first tick, ends as an abort
            self.phases.enter("move_to_start", self.clock.now_ns())
            self.world = self.ground_truth.provider()
            abort = self._move_to_start()
            if abort is not None:
                raise _StartAborted(abort)
            self.feed.prime(self.world)
            self.vision.start()
            start_ns = self.clock.now_ns()
            wall_began = time.perf_counter()
            self.feed.start(start_ns, period_ns)  # the primed frame is not the trial's: count from here
            self.estimator.restart(start_ns)
            if self.recorder is not None and settings.disk_reserve_s is not None:
                self._disk = DiskWatch(self.recorder.path, self.log_rate_bytes_s or DEFAULT_LOG_BYTES_PER_S, settings.disk_reserve_s, start_ns)
            if settings.max_step_gap_s is not None:
                self._watchdog = StallWatchdog(settings.max_step_gap_s)
            self.phases.enter("walk", start_ns)
            self.log.event(start_ns, "INFO", f"trial started: {settings.duration_s:.1f} s at {settings.rate_hz:.0f} Hz")
            if self.clock.realtime:
                self.log.event(start_ns, "INFO", f"priorities: loop {self.loop_priority}, vision {self.vision.priority} ({settings.priorities.detail})")
            read_lead_ns = int(settings.robot_read_lead_s * 1e9)
            requested_tick = -1
            while tick < ticks_total:
                deadline_ns = start_ns + tick * period_ns
                capture_ns = self.feed.next_capture_ns()  # (a driven camera's, by the lead measured so far)
                if capture_ns is not None and capture_ns < deadline_ns:
                    self.clock.sleep_until_ns(capture_ns)
                    self.feed.take(capture_ns, self.world)
                    continue
                if read_lead_ns and self._link is not None and requested_tick != tick:
                    # the sensors' reply arrives while the loop waits for the tick
                    self.clock.sleep_until_ns(deadline_ns - read_lead_ns)
                    self._link.request_state()
                    requested_tick = tick
                    continue  # a frame may be due before the tick
                self._wait_for_tick(deadline_ns)
                woke_ns = self.clock.now_ns()
                lateness_ns = woke_ns - deadline_ns
                self._lateness_ms.append(lateness_ns / 1e6)
                if lateness_ns >= period_ns:
                    # overran: this tick runs now, late (and counts), and the grid rejoins at
                    # the next free slot: it never bursts to catch up
                    overruns += 1
                abort = self._outside_abort(tick)
                if abort is not None:
                    break
                stale_before = self._stale_ticks
                abort = self._tick(tick, (deadline_ns - start_ns) * 1e-9, deadline_ns, lateness_ns, overruns)
                ticks_run += self._stale_ticks == stale_before  # a tick that held its target ran no controller
                if abort is not None:
                    break
                if self.feed.ended:
                    camera_ended = True
                    self.log.event(
                        self.clock.now_ns(), "WARNING", "camera ended: the recording has no more frames; the trial stops here", name=schemas.CAMERA_ENDED_EVENT
                    )
                    break
                tick = max(tick + 1, int((self.clock.now_ns() - start_ns) // period_ns) + 1) if lateness_ns >= period_ns else tick + 1
        except _StartAborted as stopped:
            abort = stopped.abort
        except KeyboardInterrupt:  # (only where the handlers could not be installed: not the main thread)
            abort = Abort("interrupted", "interrupted by the user (Ctrl-C or SIGTERM)", self.clock.now_ns())
        except RobotConnectionError as error:
            abort = Abort("robot_link_lost", f"robot link lost: {error}", self.clock.now_ns())
        except CameraError as error:
            abort = Abort("camera_failed", f"camera failed: {error}", self.clock.now_ns())
        except RecorderError as error:
            abort = Abort("log_failed", f"the trial log failed: {error}", self.clock.now_ns())
        except NaoLabError as error:
            abort = Abort("internal_error", str(error), self.clock.now_ns())
        except Exception as error:  # a crash still ends with a safe stop and a valid log
            LOGGER.exception("trial crashed")
            abort = Abort("internal_error", f"{type(error).__name__}: {error}", self.clock.now_ns())
        finally:
            sys.setswitchinterval(switch_interval)
            if affinity is not None:
                os.sched_setaffinity(0, affinity)
            gc.enable()
            gc.unfreeze()
        run_ns = self.clock.now_ns() - start_ns
        wall_s = time.perf_counter() - wall_began
        self._stop = self._stand.stop(abort, self.phases)
        if self.clock.realtime:
            ordinary_threads(companions)
            ordinary_this_thread()
        end_ns = self.clock.now_ns()
        ended = "done" if abort is None and self._stop.standing else "aborted"
        self.phases.enter(ended, end_ns, abort.reason if abort else None, abort.message if abort else self._stop.summary)
        self.log.event(end_ns, "INFO", "trial ended" + (f" early: {abort.reason}" if abort else (" early: camera ended" if camera_ended else "")))
        return self._result(abort, ticks_run, overruns, camera_ended, run_ns * 1e-9 / wall_s if wall_s > 0 else None)

    def _wait_for_tick(self, deadline_ns: int) -> None:
        """Until the tick's deadline; live without real-time priority, the last
        ``priorities.wake_spin_s`` on the CPU (see :data:`nao_lab.priorities.WAKE_SPIN_S`)."""
        spin_ns = int(self.settings.priorities.wake_spin_s * 1e9) if self.clock.realtime else 0
        self.clock.sleep_until_ns(deadline_ns - spin_ns)
        while spin_ns and self.clock.now_ns() < deadline_ns:
            pass  # the loop is running when the tick comes: no browser's time slice to wait out

    def _outside_abort(self, tick: int, where: str = "") -> Abort | None:
        """What stops the trial from outside the control loop's own state: the e-stop, a
        signal, a failed log, a disk filling up, the dashboard server gone."""
        now_ns = self.clock.now_ns()
        if self.stop_event.is_set():
            return Abort("e-stop", "e-stop pressed" + where, now_ns)
        if self.signals.requested.is_set():
            return Abort("interrupted", f"interrupted by the user ({self.signals.received[0] if self.signals.received else 'a signal'})" + where, now_ns)
        if self.log.failure is not None:
            return Abort("log_failed", f"the trial log failed: {self.log.failure}" + where, now_ns)
        if self._disk is not None:
            abort = self._disk.check(now_ns)
            if abort is not None:
                return abort
        if self.dashboard_alive is not None and tick % DASHBOARD_CHECK_TICKS == 0 and not self.dashboard_alive():
            return Abort(
                "dashboard_lost",
                "the dashboard server stopped: the remote e-stop is gone" + where + "; start again (or run with --no-dashboard to walk without it)",
                now_ns,
            )
        return None

    # ------------------------------------------------------------------ one tick
    def _tick(self, tick: int, t_s: float, deadline_ns: int, lateness_ns: int, overruns: int) -> Abort | None:
        began = time.perf_counter()
        abort = self._robot_abort()
        if abort is not None:
            return abort
        joint_state = self.robot.read()
        # the frames after the joints: what only the robot's reading needs is done, and a
        # frame that comes meanwhile is used now (the capture lead counts on it)
        batch = self.feed.poll(deadline_ns)
        abort, stale = self._reading_age(joint_state)
        if abort is not None or stale:
            # an old reading is no state to command from: the previous target holds, and the
            # frames wait for the next tick that runs (which logs them, for a re-run)
            self._held_batch = batch if self._held_batch is None else self._held_batch.joined(batch)
            return abort
        if self._held_batch is not None:
            batch, self._held_batch = self._held_batch.joined(batch), None
        for result in batch.results:
            stance_obs = result.observations.get(self.estimator.stance)
            if stance_obs is not None and stance_obs.detected:
                self.estimator.observe(PlanarPose(stance_obs.x_m, stance_obs.y_m, stance_obs.yaw_rad), result.stamp_ns)
            self.feed.arrived(result)
        abort = self.feed.camera_checks(batch.drifts)
        if abort is not None:  # a moved camera's feet are off by the move: no command from them
            return abort
        estimate = self.estimator.update(joint_state.stamp_ns, joint_state.positions_rad, torso_angles_rad=joint_state.torso_angles_rad)
        if estimate.mode == "lost":
            self._lost_ticks += 1
        abort = self.feed.frame_overdue(joint_state.stamp_ns)
        if abort is not None:
            return abort
        x_base = float(estimate.position_base_in_world[0])
        # the state's limits, before a command is computed from it
        # (an abort is stamped when it is decided: a reading's stamp is earlier)
        abort = self.safety.check_state(
            self.clock.now_ns(),
            x_base - self.controller.xd.position(t_s),
            estimate.vision_age_ns * 1e-9,
            joint_state.positions_rad,
            estimate.transform_torso_to_world,
            joint_state.torso_angles_rad,
        )
        if abort is not None:
            if self.recorder is not None:  # the reading that broke the limit is in the log
                self.log.robot(joint_state, self.world.world_state() if self.world is not None else None)
            return self.feed.unless_starved(abort) if abort.reason == "tags_lost" else abort
        # FSR totals that do not add up to a standing robot are no reading to land on
        pressure = self._weight_shift.update(self.controller.stance, joint_state.foot_weight_kg)
        output = self.controller.step(
            t_s,
            joint_state.positions_rad,
            estimate.transform_stance_sole_to_world,
            x_base if estimate.usable else None,
            pressure.swing_loaded if self.settings.fsr_landing else None,
            estimate.transform_tipped_sole_to_world if estimate.usable else None,
            pressure.weight_moved if self.settings.landing_needs_weight_shift else None,
        )
        refused, abort = self._unmoved.check(t_s, output.step_index, output.stance, output.landing_refused, pressure.foot_weight_kg, joint_state.stamp_ns)
        if refused is not None:
            self.log.event(joint_state.stamp_ns, "WARNING", refused, name=LANDING_REFUSED_EVENT)
        failed = self.safety.check_command(self.clock.now_ns(), output.ik_failed)
        if failed is not None:
            return self._unmoved.explain(failed)  # a stalled weight shift is why the IK failed
        if output.switched:
            self._weight_shift.landed()
            self.estimator.switch_stance(output.stance, joint_state.stamp_ns)
            self.log.event(
                joint_state.stamp_ns,
                "INFO",
                schemas.step_event_text(output.step_index, output.stance),
                name=schemas.step_event_name(output.step_index, output.stance),
            )
        self.robot.command(self._joint_names, output.joint_targets_rad)
        sent_ns = self.clock.now_ns()
        frame_to_command_ms = [(sent_ns - result.stamp_ns) / 1e6 for result in batch.results]
        self._frame_to_command_ms += frame_to_command_ms
        for result in batch.results:
            self.log.frame(result, tick)  # after the command: logging never delays the feedback
        if self.recorder is not None:
            for stamp_ns, jpeg in batch.images:
                self.log.record_image(stamp_ns, jpeg)
        truth = self.world.world_state() if self.world is not None else None
        self._record.add(t_s, estimate, output, truth)
        self.feed.check_health(sent_ns, tick + 1, self._lost_ticks)
        if self.recorder is not None:
            self.log.tick(
                tick, deadline_ns, lateness_ns, joint_state, estimate, output, truth, overruns, (time.perf_counter() - began) * 1e3, frame_to_command_ms
            )
            calls = self._link.drain_call_records() if self._link is not None else None
            if calls:
                self.log.record("/robot/calls", deadline_ns, schemas.robot_calls(deadline_ns, calls))
                self._link_latency_ms = 1e3 * max(call.latency_s for call in calls)
        if self._watchdog is not None and abort is None:
            abort = self._watchdog.check(t_s, output.step_index, output.s, joint_state.stamp_ns)
        if self.on_tick is not None or self.dashboard is not None:
            status = TickStatus(
                t_s,
                self.settings.duration_s,
                x_base,
                output.h_desired[0],
                float(estimate.position_base_in_world[1]),
                output.stance,
                output.step_index,
                output.s,
                output.theta_source,
                estimate.mode,
                overruns,
                lateness_ns / 1e6,
                self.feed.frame_share,
                self._lost_ticks,
                float(output.h_desired[1]),
                self.feed.degraded_reasons,
                self._unmoved.refused_steps,
                hottest_joints(joint_state),
            )
            if self.on_tick is not None:
                self.on_tick(status)
            if self.dashboard is not None:
                self._publish_tick(status, batch, estimate, output, abort)
        return abort

    def _reading_age(self, joint_state: JointState) -> tuple[Abort | None, bool]:
        """Whether the joint reading is too old to command from (a NAOqi reply that is late
        leaves the previous one in place), and the abort once that has lasted too long."""
        settings = self.settings
        max_age_s = settings.max_reading_age_s if settings.max_reading_age_s is not None else 2.0 / settings.rate_hz
        now_ns = self.clock.now_ns()
        age_s = (now_ns - joint_state.stamp_ns) * 1e-9
        if age_s <= max_age_s:
            self._stale_in_a_row = 0
            return None, False
        self._stale_in_a_row += 1
        self._stale_ticks += 1
        if self._stale_in_a_row >= settings.max_stale_ticks:
            return Abort(
                "robot_link_lost",
                f"the joint readings have been older than {1e3 * max_age_s:.0f} ms for {self._stale_in_a_row} "
                f"ticks in a row (the newest is {1e3 * age_s:.0f} ms old): the robot does not answer in time",
                now_ns,
            ), True
        return None, True

    def _publish_tick(self, status: TickStatus, batch: VisionBatch, estimate: BaseEstimate, output: ControlOutput, abort: Abort | None) -> None:
        """The tick, the frames and the footholds to the dashboard (never blocks: it drops)."""
        dashboard = self.dashboard
        if self._link is None:
            link, latency_ms = "n/a", None
        else:
            link = "ok" if abort is None or abort.reason != "robot_link_lost" else "lost"
            latency_ms = self._link_latency_ms
        dashboard.publish(messages.tick(status, status.y_desired_m, link, latency_ms, "ok" if abort is None else abort.reason, self.stop_event.is_set()))
        if output.switched:
            x, y, _ = planar_pose(output.transform_stance_sole_to_world)
            dashboard.publish(messages.foothold(output.stance, x, y, self.settings.nominal_foot_y_m[output.stance], status.t_s))
        for stamp_ns, jpeg in batch.previews if self.vision.preview_rate_hz > 0 else batch.images:
            dashboard.publish_image(stamp_ns, jpeg)
        if batch.results:
            result = batch.results[-1]
            feet = [(o.side, o.tag_id, o.corners_px) for o in result.observations.values() if o.corners_px is not None]
            base_px = None
            if self.project_px is not None:
                base_px = self.project_px(np.asarray(estimate.position_base_in_world, dtype=float).reshape(1, 3) * [1.0, 1.0, 0.0])[0]
            dashboard.publish(messages.detections(result.stamp_ns, self._marker_corners_px, feet, base_px))

    def _robot_abort(self) -> Abort | None:
        """The robot's own events: a fall or a lost link abort; the others are logged."""
        for event in self.robot.events():
            if event.kind in ("falling", "fallen"):
                return Abort("fell", f"the robot reports: {event.message}", event.stamp_ns)
            if event.kind == "link_lost":
                return Abort("robot_link_lost", event.message, event.stamp_ns)
            # NAO lowers a hot joint's stiffness itself; the log says so, the trial goes on
            self.log.event(event.stamp_ns, "WARNING", f"robot: {event.kind}: {event.message}")
        return None

    # ------------------------------------------------------------------ logging
    def publish_ending(self, exit_code: int) -> None:
        """The ended trial's state again, with the command's exit code, for the dashboard."""
        last = self.phases.history[-1] if self.phases.history else None
        if last is not None and last.phase in FINAL_STATES:
            self._publish_phase(last, exit_code)

    def _publish_phase(self, change: PhaseChange, exit_code: int | None = None) -> None:
        """A phase to the dashboard; a final one with how the stop ended and the log's name."""
        if self.dashboard is None:
            return
        ended = change.phase in FINAL_STATES
        standing = self._stop.standing if ended and self._stop is not None else None
        log = self.recorder.path.name if ended and self.recorder is not None else None
        self.dashboard.publish(messages.state(change.phase, change.reason, change.message, standing, log, exit_code))

    def _phase_changed(self, change: PhaseChange) -> None:
        """A phase transition: an event on /trial/events, and the dashboard's state."""
        detail = f" ({change.reason}: {change.message})" if change.reason else (f" ({change.message})" if change.message else "")
        self.log.event(change.stamp_ns, "INFO", f"phase: {change.phase}{detail}", name=PHASE_EVENT_NAME)
        self._publish_phase(change)

    def _start_event(self, level: str, message: str) -> None:
        """An event of the start phase (its own name on /trial/events)."""
        self.log.event(self.clock.now_ns(), level, message, name=START_EVENT_NAME)

    # ------------------------------------------------------------------ end
    def _result(self, abort: Abort | None, ticks: int, overruns: int, camera_ended: bool, realtime_factor: float | None) -> TrialResult:
        """The trial's result from the run's counts (and, with a log, its /trial/result)."""
        counts = RunCounts(
            ticks,
            overruns,
            self._lost_ticks,
            self._stale_ticks,
            self._lateness_ms,
            self._frame_to_command_ms,
            self.feed.frames_captured,
            self.feed.frames_processed,
            camera_ended,
            realtime_factor,
        )
        priorities = {"mode": self.settings.priorities.mode, "loop": self.loop_priority, "vision": self.vision.priority}
        result = build_result(abort, counts, self._record, self.settings, self._stop, self.world is not None, priorities, self.feed.figures())
        if self.recorder is not None:  # what no tick's message holds, for a replay's metrics
            stamp_ns = self.clock.now_ns()
            self.log.record(schemas.RESULT_TOPIC, stamp_ns, result_message(stamp_ns, counts, abort))
        return result
