"""The idealised mock's tracking accuracy under `nao-lab simulate`'s delayed camera.

Simulate runs in simulated time, so these figures are exact and a busy machine does not move
them. Measured (seed 0, 12 s, rms x error over the second half): 1.34 mm with the
estimator's landing prediction, 2.11 mm without it (the kinematic landing pose alone, every
frame after the judged landing taken as the new stance sole). The bound sits 20 % above the
first and well below the second.
"""

from __future__ import annotations

import pytest

from nao_lab.config import LoadedConfig
from nao_lab.trial import simulate

DURATION_S = 12.0
RMS_X_BOUND_M = 0.0016


@pytest.fixture(scope="module")
def ideal_config(default_config):
    mock = default_config.config.mock.model_copy(update={"ideal": True})
    return LoadedConfig(default_config.path, default_config.config.model_copy(update={"mock": mock}), default_config.gait, default_config.xd)


def test_the_ideal_mock_tracks_x_d_within_the_bound(ideal_config):
    m = simulate.run_simulation(ideal_config, DURATION_S, seed=0).metrics
    assert not m["fell"] and not m["aborted"]
    assert m["rms_x_error_m"] <= RMS_X_BOUND_M


def test_without_the_landing_prediction_the_delayed_camera_costs_the_bound(ideal_config):
    # the camera shows where a step really ended 50-80 ms after its landing: without the
    # learned landing offset the robot walks by the kinematics' error for 3-4 ticks a step
    trial = ideal_config.config.trial.model_copy(update={"landing_offset_steps": 0, "landing_settle_s": 0.0})
    plain = LoadedConfig(ideal_config.path, ideal_config.config.model_copy(update={"trial": trial}), ideal_config.gait, ideal_config.xd)
    m = simulate.run_simulation(plain, DURATION_S, seed=0).metrics
    assert m["rms_x_error_m"] > RMS_X_BOUND_M
