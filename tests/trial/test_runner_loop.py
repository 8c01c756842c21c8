"""The runner's loop: timing figures that include the bad ticks, and feedback that really is vision."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from nao_lab.config import load_config
from nao_lab.trial.factory import build_trial


@pytest.mark.slow
def test_an_overrun_tick_counts_in_the_lateness_figures():
    stalled: list[float] = []

    def stall_once(status):
        if status.t_s >= 1.0 and not stalled:
            stalled.append(status.t_s)
            time.sleep(0.065)  # a VM stall inside a tick: the next wake-up is over three periods late

    parts = build_trial(load_config(), duration_s=3.0, realtime=True, on_tick=stall_once)
    with parts.robot, parts.vision:
        result = parts.runner.run()
    assert result.abort is None
    assert result.overruns >= 1
    assert result.lateness_ms.max() >= 40.0  # the late tick itself is measured
    assert result.metrics["loop_lateness_max_ms"] == result.lateness_ms.max()
    # the grid skips ahead instead of bursting: never more ticks than slots, and no slot lost
    # beyond those a late tick's lateness covers (a busy machine adds late ticks of its own)
    period_ms = 20.0
    late_ms = result.lateness_ms[result.lateness_ms >= period_ms]
    assert 150 - int(np.sum(np.floor(late_ms / period_ms) + 1)) <= result.ticks <= 150
    stall = int(np.argmax(result.lateness_ms))
    assert result.lateness_ms[stall + 1] < period_ms  # the tick after it is on its slot, not catching up


class _BiasedVision:
    """The real pipeline, with every foot seen ``bias_m`` further along X_W (a mis-set calibration)."""

    def __init__(self, vision, bias_m: float):
        self.vision, self.bias_m = vision, bias_m

    def __getattr__(self, name):
        return getattr(self.vision, name)

    def poll(self):
        batch = self.vision.poll()
        batch.results = [
            dataclasses.replace(r, observations={side: dataclasses.replace(o, x_m=o.x_m + self.bias_m) for side, o in r.observations.items()})
            for r in batch.results
        ]
        return batch


def _mean_true_lag_m(bias_m: float) -> float:
    parts = build_trial(load_config(), duration_s=14.0, realtime=False, seed=3)
    parts.runner.vision = _BiasedVision(parts.vision, bias_m)
    with parts.robot, parts.vision:
        result = parts.runner.run()
    assert result.abort is None, result.abort
    late = result.times_s >= 8.0
    return float(np.mean(result.x_base_m[late] - result.x_desired_m[late]))


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
def test_the_loop_runs_on_vision_a_vision_bias_moves_the_robot_by_as_much():
    shift_m = _mean_true_lag_m(0.020) - _mean_true_lag_m(0.0)
    # vision says +20 mm: the controller holds the estimate on x_d, so the true base sits 20 mm behind
    assert abs(shift_m + 0.020) <= 0.002, shift_m


def test_the_run_moves_the_robot_from_another_posture_into_the_start_posture_slowly():
    parts = build_trial(load_config(), duration_s=0.5, realtime=False)
    robot, runner, clock = parts.robot, parts.runner, parts.runner.clock
    target = runner.controller.initial_joints_rad
    limits = runner.controller.model.velocity_limit_rad_s
    with robot, parts.vision:
        crouch = target.copy()  # a deeper crouch, feet flat: another posture than the gait's start
        for side in "LR":
            for joint, delta in (("HipPitch", -0.12), ("KneePitch", 0.24), ("AnklePitch", -0.12)):
                crouch[robot.joint_names.index(side + joint)] += delta
        robot.command(robot.joint_names, crouch)
        clock.sleep_until_ns(clock.now_ns() + 2_000_000_000)
        before = robot.read().positions_rad
        assert np.max(np.abs(before - target)) > np.radians(3.0)
        sent = []
        send = robot.command
        robot.command = lambda names=(), q=(), **stiffness: (len(names) and sent.append(np.array(q)), send(names, q, **stiffness))
        runner.start_up()
        result = runner.run()
    assert result.abort is None, result.abort
    reached = next(k for k, q in enumerate(sent) if np.allclose(q, target, atol=1e-9))  # the move ends exactly on the start posture
    move = np.array(sent[: reached + 1])
    np.testing.assert_allclose(move[0], before, atol=np.radians(0.5))  # from where the robot was (a later, noisy reading)
    speeds = np.abs(np.diff(move, axis=0)) * 50.0  # commanded joint speeds [rad/s]
    assert np.all(speeds <= runner.settings.transition_speed_fraction * limits + 1e-9)
    assert speeds[0].max() < 0.1 * speeds.max() and speeds[-1].max() < 0.1 * speeds.max()  # from rest, to rest
    assert len(sent) > reached + 20  # and then the trial ran


class _SlowVision:
    """The real pipeline on a machine too busy for it: two frames of three are dropped."""

    def __init__(self, vision):
        self.vision = vision
        self.frames_captured = 0

    def __getattr__(self, name):
        return getattr(self.vision, name)

    @property
    def frames_processed(self):
        return self.vision.frames_processed

    def capture(self, stamp_ns, state=None):
        self.frames_captured += 1
        return self.vision.capture(stamp_ns, state) if self.frames_captured % 3 == 1 else False


@pytest.mark.slow
def test_a_trial_that_processes_too_few_frames_warns_and_says_it_ran_degraded(tmp_path):
    from nao_lab.log.reader import read_log
    from nao_lab.log.recorder import Recorder

    statuses = []
    parts = build_trial(load_config(), duration_s=11.0, realtime=False, on_tick=statuses.append)
    parts.runner.vision = _SlowVision(parts.vision)
    with parts.robot, parts.vision, Recorder(tmp_path / "slow.mcap") as recorder:
        parts.runner.recorder = recorder
        result = parts.runner.run()
    m = result.metrics
    assert m["frames_processed"] == pytest.approx(m["frames_captured"] / 3, abs=1)
    warnings = [e.message["message"] for e in read_log(tmp_path / "slow.mcap").messages if e.topic == "/trial/events" and e.message["level"] == 3]
    shares = [w for w in warnings if "processed only" in w]
    assert len(shares) == 2 and all("(33 %)" in w for w in shares)  # one per 5 s window
    # the trial runs degraded from the first window on, and says it once
    assert [w for w in warnings if w not in shares] == ["degraded: frames 33 % processed (50 of 150; min 90 %)"]
    assert statuses[-1].frame_share == pytest.approx(1 / 3, abs=0.02)
    assert statuses[-1].degraded == ("frames 33 % processed (50 of 150; min 90 %)",)
    assert statuses[0].degraded == ()  # nothing to say before the first window
    # ... and so does its summary: the whole trial's share, against trial.min_frame_share
    assert m["degraded"] is True and m["abort_reason"] is None
    assert m["degraded_reasons"] == [f"frames 33 % processed ({m['frames_processed']} of {m['frames_captured']}; min 90 %)"]


@pytest.mark.slow
def test_the_synthetic_camera_captures_at_its_rate_a_lead_before_the_tick_that_uses_it(tmp_path):
    from nao_lab.log import schemas
    from nao_lab.log.reader import read_log
    from nao_lab.log.recorder import Recorder

    parts = build_trial(load_config(), duration_s=4.0, realtime=False)
    lead_ns = int(parts.runner.settings.capture_lead_s * 1e9)
    with parts.robot, parts.vision, Recorder(tmp_path / "schedule.mcap") as recorder:
        parts.runner.recorder = recorder
        result = parts.runner.run()
    log = read_log(tmp_path / "schedule.mcap")
    captures = np.array([schemas.stamp_ns_from_timestamp(m.message["timestamp"]) for m in log.messages if m.topic == "/vision/detections"])
    ticks = np.array([m.stamp_ns for m in log.messages if m.topic == "/control/status"])
    assert len(captures) == result.metrics["frames_captured"] == 4 * 30  # 30 fps, none dropped
    assert np.all(np.isin(captures + lead_ns, ticks))  # each captured lead_ns before a tick...
    assert len(np.unique(captures)) == len(captures)  # ...at most one per tick
    assert np.diff(captures).min() >= 20_000_000 and np.diff(captures).max() <= 40_000_000  # 33 ms on a 20 ms grid
    assert np.allclose(result.frame_to_command_ms, lead_ns / 1e6)  # simulated time: the lead is the latency
