"""A tick's ground truth in the log: a world on another clock than the robot's readings (the
NAOqi emulator's) stamps a tick's truth before the tick's reading; the log still holds every
tick with its own truth."""

from __future__ import annotations

import dataclasses

from nao_lab.config import load_config
from nao_lab.log.recorder import Recorder
from nao_lab.log.trial_log import read_trial_log
from nao_lab.trial.factory import build_trial

#: How far the world's clock lags the readings' [ns]: less than a control period.
WORLD_CLOCK_LAG_NS = 5_000_000


def test_a_world_whose_stamps_lag_the_readings_leaves_no_tick_out(tmp_path):
    parts = build_trial(load_config(), duration_s=1.0, realtime=False)
    true_world_state = parts.robot.world_state
    parts.robot.world_state = lambda: dataclasses.replace(true_world_state(), stamp_ns=true_world_state().stamp_ns - WORLD_CLOCK_LAG_NS)
    path = tmp_path / "trial.mcap"
    with parts.robot, parts.vision:
        with Recorder(path, metadata=parts.metadata, attachments=parts.attachments) as recorder:
            parts.runner.recorder = recorder
            result = parts.runner.run()
    log = read_trial_log(path)
    assert result.abort is None and result.metrics["ticks"] == len(log.ticks) > 40
    assert log.truth is not None and len(log.truth.torso_xy_m) == len(log.ticks)
    # each tick's truth is its own: the torso moves on, tick by tick, from where it stood
    assert log.truth.torso_xy_m[-1, 0] > log.truth.torso_xy_m[0, 0]
