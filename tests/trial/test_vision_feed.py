"""The camera side of the loop on its own (the vision feed), and the result built from a run's counts."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from nao_lab.clock import SimClock
from nao_lab.config import load_config
from nao_lab.errors import CameraError
from nao_lab.trial import vision_health
from nao_lab.trial.capture_lead import FRAME_WAIT_SHARE, MARGIN_S, MIN_FRAMES, TICK_RESERVE_S, frame_wait_s
from nao_lab.trial.factory import build_trial
from nao_lab.trial.metrics import Foothold
from nao_lab.trial.outcome import StopOutcome
from nao_lab.trial.runner_settings import RunnerSettings
from nao_lab.trial.safety import Abort
from nao_lab.trial.tracking_record import TrackingRecord
from nao_lab.trial.trial_result import RunCounts, build_result, result_message
from nao_lab.trial.vision_feed import CaptureSchedule, VisionFeed
from nao_lab.vision.camera_check import CameraDrift, CameraMovedWatch
from nao_lab.vision.pipeline import VisionBatch

PERIOD_NS = 20_000_000  # 50 Hz
TIMEOUT_S = 2.0


class _Vision:
    """A driven camera's pipeline as the feed sees it: it counts the captures, and hands out
    the results it is given."""

    def __init__(self, renders_world: bool = True, driven: bool = True):
        self.renders_world = renders_world
        self.driven = driven
        self.fps = 30.0
        self.pid = 4321
        self.frames_captured = 0
        self.frames_processed = 0
        self.captures: list[tuple[int, object]] = []
        self.idle_waits = 0
        self.pending = VisionBatch()
        self.in_flight = False
        self.result_waits: list[float] = []

    def wait_result(self, timeout_s):
        self.result_waits.append(timeout_s)
        return False

    def capture(self, now_ns, state):
        self.captures.append((now_ns, state))
        self.frames_captured += 1

    def wait_idle(self):
        self.idle_waits += 1

    def poll(self):
        batch, self.pending = self.pending, VisionBatch()
        self.frames_processed += len(batch.results)
        return batch


class _Log:
    def __init__(self):
        self.events: list[tuple[int, str, str]] = []

    def event(self, stamp_ns, level, message, name=None):
        self.events.append((stamp_ns, level, message))


def _feed(vision=None, camera_watch=None, **settings) -> tuple[VisionFeed, SimClock, _Log]:
    clock = SimClock(start_ns=0)
    log = _Log()
    feed = VisionFeed(vision or _Vision(), clock, log, RunnerSettings(**settings), TIMEOUT_S, camera_watch)
    return feed, clock, log


def _result(stamp_ns: int, ready_after_ms: float | None = None, roi_only: bool = False):
    ready_ns = None if ready_after_ms is None else stamp_ns + int(ready_after_ms * 1e6)
    return SimpleNamespace(stamp_ns=stamp_ns, ready_ns=ready_ns, roi_only=roi_only)


# ---------------------------------------------------------------------- a late frame
def test_a_tick_waits_briefly_for_the_frame_captured_for_it_and_only_for_that():
    vision = _Vision()
    feed, clock, _ = _feed(vision)
    feed.start(0, PERIOD_NS)
    capture_ns = feed.next_capture_ns()
    clock.sleep_until_ns(capture_ns)
    feed.take(capture_ns, SimpleNamespace(world_state=lambda: "world"))
    deadline_ns = (capture_ns // PERIOD_NS + 1) * PERIOD_NS  # the tick the frame was captured for
    clock.sleep_until_ns(deadline_ns + 1_500_000)  # the tick looks 1.5 ms after its deadline
    feed.poll(deadline_ns)
    assert vision.result_waits == []  # the frame is in: no wait
    vision.in_flight = True
    feed.poll(deadline_ns)
    # late: waited for, up to the share of the period less what the tick spent before it looked
    assert vision.result_waits == [pytest.approx(FRAME_WAIT_SHARE * PERIOD_NS * 1e-9 - 0.0015)]
    # a frame still in flight from an earlier tick (the vision is behind): the next tick does not wait
    clock.sleep_until_ns(deadline_ns + PERIOD_NS + 1_000_000)
    feed.poll(deadline_ns + PERIOD_NS)
    assert len(vision.result_waits) == 1


@pytest.mark.parametrize(
    ("lead_s", "wait_s"),
    [
        (0.011, FRAME_WAIT_SHARE * PERIOD_NS * 1e-9),  # a long lead: the share of the period
        (0.005, PERIOD_NS * 1e-9 - 0.005 - TICK_RESERVE_S),  # a short one: up to the reserve before the next capture
    ],
)
def test_the_wait_for_a_late_frame_ends_before_the_next_capture_and_is_never_shorter_than_its_share(lead_s, wait_s):
    assert frame_wait_s(PERIOD_NS * 1e-9, lead_s) == pytest.approx(wait_s)
    vision = _Vision()
    feed, clock, _ = _feed(vision, capture_lead_s=lead_s)
    feed.start(0, PERIOD_NS)
    capture_ns = feed.next_capture_ns()
    clock.sleep_until_ns(capture_ns)
    feed.take(capture_ns, SimpleNamespace(world_state=lambda: "world"))
    deadline_ns = capture_ns + int(round(lead_s * 1e9))  # the tick the frame was captured for
    assert deadline_ns % PERIOD_NS == 0
    clock.sleep_until_ns(deadline_ns + 1_000_000)
    vision.in_flight = True
    feed.poll(deadline_ns)
    assert vision.result_waits == [pytest.approx(wait_s - 0.001)]  # less what the tick spent before it looked


# ---------------------------------------------------------------------- the capture schedule
def test_each_frame_is_captured_the_lead_before_one_tick_of_its_own_never_before_it_is_due():
    lead_ns = 11_000_000
    schedule = CaptureSchedule(0, PERIOD_NS, 30.0, lead_ns)
    ticks = []
    for _ in range(30):  # one second of frames
        capture_ns = schedule.next_capture_ns()
        tick_ns = capture_ns + lead_ns
        assert tick_ns % PERIOD_NS == 0  # processed in time for a tick of the grid
        assert tick_ns >= (len(ticks) * 1e9 / 30.0)  # that tick comes after the frame is due
        ticks.append(tick_ns // PERIOD_NS)
        schedule.taken(capture_ns)
    assert len(set(ticks)) == 30 and ticks == sorted(ticks)  # at most one frame per tick
    assert ticks[-1] <= 50  # 30 frames in one second of 50 ticks: none skipped


def test_a_lead_as_long_as_the_period_stays_inside_it():
    schedule = CaptureSchedule(0, PERIOD_NS, 30.0, 3 * PERIOD_NS)
    assert schedule.lead_ns == PERIOD_NS - 1
    assert schedule.next_capture_ns() + schedule.lead_ns == PERIOD_NS  # still the first tick's frame


def test_a_capture_that_came_late_skips_the_frames_whose_turn_passed():
    schedule = CaptureSchedule(0, PERIOD_NS, 30.0, 5_000_000)
    schedule.taken(200_000_000)  # a capture 200 ms in (frames 0-6 were due by then)
    assert schedule.next_capture_ns() >= 7 * 1e9 / 30.0 - 5_000_000


# ---------------------------------------------------------------------- the adaptive lead
def _lead_after(feed: VisionFeed, clock: SimClock, ready_after_ms: float | None, frames: int = 60, poll_after_ms: float = 0.0) -> int:
    """The capture lead the feed's schedule uses after ``frames`` results, each ready
    ``ready_after_ms`` after its capture, polled ``poll_after_ms`` after the tick's deadline [ns]."""
    for k in range(frames):
        deadline_ns = (k + 1) * PERIOD_NS
        feed.vision.pending = VisionBatch(results=[_result(deadline_ns - 11_000_000, ready_after_ms)])
        clock.sleep_until_ns(deadline_ns + int(poll_after_ms * 1e6))
        for result in feed.poll(deadline_ns).results:
            feed.arrived(result)
    capture_ns = feed.next_capture_ns()
    tick_ns = math.ceil(capture_ns / PERIOD_NS) * PERIOD_NS
    return tick_ns - capture_ns


def test_the_schedule_follows_the_measured_capture_to_result_time_plus_the_margin():
    feed, clock, _ = _feed()
    feed.start(0, PERIOD_NS)
    assert feed.next_capture_ns() == PERIOD_NS - 11_000_000  # the configured lead, before frames are measured
    lead_ns = _lead_after(feed, clock, 7.0)
    assert lead_ns == pytest.approx(7e6 + MARGIN_S * 1e9, abs=1)
    assert feed.figures()["capture_lead_ms"] == pytest.approx(7.0 + 1e3 * MARGIN_S)


def test_the_time_a_tick_takes_before_it_polls_counts_for_the_frame():
    feed, clock, _ = _feed()
    feed.start(0, PERIOD_NS)
    assert _lead_after(feed, clock, 8.0, poll_after_ms=1.5) == pytest.approx(8e6 + MARGIN_S * 1e9 - 1.5e6, abs=1)


def test_the_lead_never_passes_its_cap_and_a_vision_slower_than_it_is_saturated():
    feed, clock, _ = _feed()
    feed.start(0, PERIOD_NS)
    lead_ns = _lead_after(feed, clock, 40.0)  # slower than the tick
    assert lead_ns == pytest.approx(PERIOD_NS - TICK_RESERVE_S * 1e9, abs=1)
    assert feed.lead.saturated


def test_in_simulated_time_the_lead_stays_as_set():
    feed, clock, _ = _feed(capture_lead_s=0.009)
    feed.start(0, PERIOD_NS)
    assert _lead_after(feed, clock, None, frames=2 * MIN_FRAMES) == 9_000_000


def test_a_camera_that_captures_by_itself_has_no_schedule_and_no_lead_to_report():
    feed, _, _ = _feed(_Vision(renders_world=False, driven=False))
    feed.start(0, PERIOD_NS)
    assert feed.next_capture_ns() is None and feed.figures()["capture_lead_ms"] is None


# ---------------------------------------------------------------------- priming and capture
def test_the_primed_frame_is_shown_the_world_and_is_not_the_trials():
    feed, clock, _ = _feed()
    world = SimpleNamespace(world_state=lambda: "the world now")
    clock.advance_ns(5)
    feed.prime(world)
    assert feed.vision.captures == [(5, "the world now")] and feed.vision.idle_waits == 1
    feed.start(10, PERIOD_NS)
    feed.take(feed.next_capture_ns(), world)
    assert feed.frames_captured == 1  # the primed frame is not counted


def test_a_recording_is_not_primed_and_a_synthetic_camera_without_a_world_fails():
    recording, _, _ = _feed(_Vision(renders_world=False, driven=False))
    recording.prime(None)
    assert recording.vision.captures == []
    feed, _, _ = _feed()
    with pytest.raises(CameraError, match="needs a world"):
        feed.prime(None)


def test_polling_says_when_the_recording_ended():
    feed, _, _ = _feed(_Vision(renders_world=False, driven=False))
    feed.vision.pending = VisionBatch(ended=True)
    feed.poll(0)
    assert feed.ended


# ---------------------------------------------------------------------- health and starvation
class _Machine:
    """What /proc says: the vision worker's CPU time so far [s], and its cores' busy share."""

    def __init__(self, monkeypatch, vision_cpu_s: float, busy_share: float):
        self.vision_cpu_s, self.busy_share = vision_cpu_s, busy_share
        self._jiffies = (0, 0)
        monkeypatch.setattr(vision_health, "process_cpu_s", lambda pid: self.vision_cpu_s)
        monkeypatch.setattr(vision_health, "read_cpu", self._read_cpu)

    def _read_cpu(self, cores=None):
        busy, total = self._jiffies
        self._jiffies = (busy + round(1000 * self.busy_share), total + 1000)
        return vision_health.CpuSample(*self._jiffies)


def _silent_camera(monkeypatch, vision_cpu_s: float, busy_share: float) -> Abort | None:
    """A feed whose frames stop after the first: frames are captured, few processed; the
    overdue check 3 s later, with the machine as given."""
    machine = _Machine(monkeypatch, 0.0, busy_share)
    feed, clock, _ = _feed()
    feed.start(0, PERIOD_NS)
    feed.vision.pending = VisionBatch(results=[_result(0)])
    feed.arrived(feed.poll(0).results[0])
    assert feed.frame_overdue(0) is None  # a frame just came
    feed.vision.frames_captured, feed.vision.frames_processed = 90, 10
    machine.vision_cpu_s = vision_cpu_s
    clock.sleep_until_ns(3_000_000_000)
    return feed.frame_overdue(2_999_000_000)


def test_a_silent_camera_while_vision_went_without_the_cpu_is_vision_starved(monkeypatch):
    abort = _silent_camera(monkeypatch, vision_cpu_s=0.3, busy_share=0.97)
    assert abort.reason == "vision_starved" and abort.stamp_ns == 2_999_000_000
    assert "vision starved of the CPU: it processed 10 of 90 camera frames (11 %) in the last 3.0 s" in abort.message


def test_a_silent_camera_with_the_cpu_free_is_a_camera_failure(monkeypatch):
    abort = _silent_camera(monkeypatch, vision_cpu_s=2.9, busy_share=0.3)
    assert abort.reason == "camera_failed" and f"no camera frame for more than {TIMEOUT_S} s" in abort.message


def test_no_frame_yet_is_not_overdue():
    feed, clock, _ = _feed()
    clock.sleep_until_ns(10_000_000_000)
    assert feed.frame_overdue(0) is None


def test_a_lost_tag_is_left_as_it_is_when_vision_had_the_cpu(monkeypatch):
    _Machine(monkeypatch, 2.9, 0.3)
    feed, clock, _ = _feed()
    feed.start(0, PERIOD_NS)
    feed.vision.frames_captured, feed.vision.frames_processed = 90, 88
    clock.sleep_until_ns(3_000_000_000)
    tags_lost = Abort("tags_lost", "the stance foot's tag has not been seen", 1)
    assert feed.unless_starved(tags_lost) is tags_lost


def test_degraded_is_said_once_when_it_starts_and_once_when_it_ends(monkeypatch):
    _Machine(monkeypatch, 1.0, 0.2)
    feed, _, log = _feed(frame_check_s=1.0, min_frame_share=0.9)
    feed.start(0, PERIOD_NS)
    counts = [(30, 30), (60, 40), (90, 50), (120, 80), (150, 110)]  # (captured, processed) at each second
    for second, (captured, processed) in enumerate(counts, start=1):
        feed.vision.frames_captured, feed.vision.frames_processed = captured, processed
        feed.check_health(second * 1_000_000_000, 50 * second, 0)
        if second == 2:
            assert feed.frame_share == pytest.approx(10 / 30) and feed.degraded_reasons[0].startswith("frames 33 % processed")
    messages = [message for _, _, message in log.events]
    assert sum(m.startswith("degraded: frames") for m in messages) == 1
    assert messages.count("no longer degraded") == 1 and feed.degraded_reasons == ()
    assert sum(m.startswith("vision processed only") for m in messages) == 2  # the two short windows


# ---------------------------------------------------------------------- camera checks
def _drift(stamp_ns: int, drift_px: float, drift_mm: float) -> CameraDrift:
    return CameraDrift(stamp_ns, (1, 2, 3, 4), 4, drift_px, drift_mm, (0.0, 0.0), 1.0)


def test_a_camera_that_moved_warns_says_so_in_the_degraded_reasons_then_stops_the_trial():
    feed, _, log = _feed(camera_watch=CameraMovedWatch(warn_px=1.5, abort_mm=3.0))
    assert feed.camera_checks([_drift(1, 0.1, 0.1)]) is None
    assert log.events[-1][1:] == ("INFO", f"camera check: {_drift(1, 0.1, 0.1).describe()}")  # the camera at rest
    assert feed.camera_checks([_drift(2, 2.0, 2.0)]) is None
    assert log.events[-1][1] == "WARNING" and "may have moved" in log.events[-1][2]
    assert feed.degraded_reasons == ("camera moved? 2.0 px (2.0 mm)",)
    abort = feed.camera_checks([_drift(3, 4.0, 5.0), _drift(4, 4.0, 5.0)])
    assert abort.reason == "camera_moved" and "limit 3.0 mm" in abort.message
    assert feed.figures()["camera_check"]["checks"] == 4


def test_without_a_watch_the_checks_say_nothing():
    feed, _, log = _feed()
    assert feed.camera_checks([_drift(1, 9.0, 9.0)]) is None and log.events == [] and feed.figures()["camera_check"] is None


def test_the_runners_vision_is_the_feeds():
    parts = build_trial(load_config(), duration_s=1.0, realtime=False)
    stand_in = _Vision()
    parts.runner.vision = stand_in
    assert parts.runner.feed.vision is stand_in and parts.runner.vision is stand_in
    assert parts.runner.camera_watch is parts.runner.feed.camera_watch


# ---------------------------------------------------------------------- the result
def _record(ticks: int) -> TrackingRecord:
    record = TrackingRecord({"left": 0.05, "right": -0.05})
    record.t_s = [0.02 * k for k in range(ticks)]
    record.x_desired_m = [0.001 * k for k in range(ticks)]
    record.x_base_m = [x + 0.002 for x in record.x_desired_m]
    record.y_base_m = [0.0] * ticks
    record.y_desired_m = [0.0] * ticks
    record.footholds = [Foothold(0.5, "left", 0.01, 0.05, 0.0, 0.05)]
    return record


def _counts(**overrides) -> RunCounts:
    counts = {
        "ticks": 100,
        "overruns": 2,
        "lost_ticks": 3,
        "stale_readings": 1,
        "lateness_ms": [0.1] * 101,
        "frame_to_command_ms": [9.0, 11.0, 13.0],
        "frames_captured": 60,
        "frames_processed": 58,
        "camera_ended": False,
        "realtime_factor": 1.5,
    }
    return RunCounts(**{**counts, **overrides})


def test_the_results_counters_are_the_runs():
    counts = _counts()
    stop = StopOutcome(True, "the robot stopped safely")
    priorities = {"mode": "normal", "loop": "unchanged", "vision": "its own"}
    result = build_result(None, counts, _record(100), RunnerSettings(duration_s=2.0), stop, True, priorities, {"capture_lead_ms": 7.5})
    m = result.metrics
    assert (m["ticks"], m["overruns"], m["lost_ticks"], m["stale_readings"]) == (100, 2, 3, 1) == (result.ticks, result.overruns, 3, 1)
    assert (m["frames_captured"], m["frames_processed"], m["realtime_factor"]) == (60, 58, 1.5)
    assert m["frame_to_command_p50_ms"] == pytest.approx(11.0) and len(result.lateness_ms) == 101
    assert m["rms_x_error_m"] == pytest.approx(0.002) and len(result.times_s) == 100 and result.footholds[0].side == "left"
    assert (m["stop_confirmed"], m["stop_summary"], result.stop) == (True, "the robot stopped safely", stop)
    assert m["priorities"] == priorities and m["capture_lead_ms"] == 7.5
    assert not m["aborted"] and m["abort_reason"] is None
    # the frames kept are enough (58 of 60); the lost ticks are not (3 of 100, max 1 %)
    assert m["degraded"] and list(m["degraded_reasons"]) == ["lost ticks 3.0 % (3 of 100; max 1 %)"]
    message = result_message(123, counts, None)
    assert (message["ticks"], message["overruns"], message["lost_ticks"], message["frames_captured"], message["frames_processed"]) == (100, 2, 3, 60, 58)


def test_an_aborted_run_with_too_few_frames_is_degraded_and_says_why():
    counts = _counts(frames_processed=20, camera_ended=True)
    abort = Abort("vision_starved", "vision starved of the CPU", 5)
    result = build_result(abort, counts, _record(100), RunnerSettings(duration_s=2.0), None, False, {}, {})
    m = result.metrics
    assert m["degraded"] and any(reason.startswith("frames 33 % processed") for reason in m["degraded_reasons"])
    assert m["aborted"] and m["abort_reason"] == "vision_starved" and result.abort is abort
    assert result.camera_ended and m["camera_ended"] and m["stop_confirmed"] is None
    message = result_message(5, counts, abort)
    assert message["abort_reason"] == "vision_starved" and message["camera_ended"]


def test_a_run_without_a_tick_is_the_truths_only_with_a_world():
    empty = TrackingRecord({"left": 0.05, "right": -0.05})
    settings = RunnerSettings(duration_s=2.0)
    assert build_result(None, _counts(ticks=0), empty, settings, None, True, {}, {}).ground_truth
    without = build_result(None, _counts(ticks=0), empty, settings, None, False, {}, {})
    assert not without.ground_truth and without.metrics["aborted"] and np.array_equal(without.times_s, np.zeros(0))


# ---------------------------------------------------------------------- the worker's side of the wait
def test_the_vision_worker_s_wait_returns_with_the_frame_and_never_waits_for_nothing():
    """The real worker process: a wait with no frame in flight returns at once, a wait for a
    frame in flight returns once its result is there (well before a long timeout), and the
    result is the next poll's."""
    parts = build_trial(load_config(), duration_s=1.0, realtime=True)
    with parts.robot, parts.vision:
        vision = parts.vision
        assert vision.driven and not vision.in_flight
        began = time.monotonic()
        assert vision.wait_result(2.0) is False
        assert time.monotonic() - began < 0.5  # nothing in flight: no wait
        vision.capture(parts.runner.clock.now_ns(), parts.robot.world_state())
        assert vision.in_flight
        began = time.monotonic()
        assert vision.wait_result(30.0) is True  # (a first frame sets up the scene: it is slow)
        assert time.monotonic() - began < 25.0  # back with the frame, not at the timeout
        batch = vision.poll()
        assert len(batch.results) == 1 and not vision.in_flight


def test_in_simulated_time_the_live_view_is_encoded_at_its_rate_of_the_wall_clock_and_the_log_at_the_trials():
    # a simulated trial runs faster than the wall clock: previews at the frames' rate would be
    # encoded for a page that shows a few of them; the logged frames keep the trial's time
    loaded = load_config()
    trial = loaded.config.trial
    parts = build_trial(loaded, duration_s=1.0, realtime=False, live_view=True)
    with parts.robot, parts.vision:
        state = parts.robot.world_state()
        frames = 20  # one a second of the trial's time: each is due for the log
        began = time.monotonic()
        for index in range(frames):
            parts.vision.capture(index * 1_000_000_000, state)
        batch = parts.vision.wait_idle()
        wall_s = time.monotonic() - began
    assert wall_s < 0.1 * frames  # (a 20 s trial in well under 2 s: else the test proves nothing)
    logged, previews = len(batch.images), len(batch.previews)
    assert logged == frames
    assert 1 <= previews <= math.floor(wall_s * trial.live_view_fps) + 1
