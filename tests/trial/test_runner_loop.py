"""The runner's loop: timing figures that include the bad ticks, and feedback that really is vision."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from nao_lab.config import load_config
from nao_lab.trial.factory import build_trial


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
    # the grid skips ahead instead of bursting: two or three slots fewer, never a catch-up run
    assert 150 - 4 <= result.ticks <= 150
    assert np.sum(result.lateness_ms > 20.0) <= 2


class _BiasedVision:
    """The real pipeline, with every foot seen ``bias_m`` further along X_W (a mis-set calibration)."""

    def __init__(self, vision, bias_m: float):
        self.vision, self.bias_m = vision, bias_m

    def __getattr__(self, name):
        return getattr(self.vision, name)

    def poll(self):
        batch = self.vision.poll()
        batch.results = [dataclasses.replace(r, observations={side: dataclasses.replace(o, x_m=o.x_m + self.bias_m) for side, o in r.observations.items()})
                         for r in batch.results]  # fmt: skip
        return batch


def _mean_true_lag_m(bias_m: float) -> float:
    parts = build_trial(load_config(), duration_s=14.0, realtime=False, seed=3)
    parts.runner.vision = _BiasedVision(parts.vision, bias_m)
    with parts.robot, parts.vision:
        result = parts.runner.run()
    assert result.abort is None, result.abort
    late = result.times_s >= 8.0
    return float(np.mean(result.x_base_m[late] - result.x_desired_m[late]))


def test_the_loop_runs_on_vision_a_vision_bias_moves_the_robot_by_as_much():
    shift_m = _mean_true_lag_m(0.020) - _mean_true_lag_m(0.0)
    # vision says +20 mm: the controller holds the estimate on x_d, so the true base sits 20 mm behind
    assert abs(shift_m + 0.020) <= 0.002, shift_m
