"""`nao-lab simulate` end to end: feedback closes the gap that the open loop leaves, on the
non-ideal mock (a NAO as built) and, where the numbers are exact, on the ideal one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.clock import SimClock
from nao_lab.config import LoadedConfig
from nao_lab.trial.mock_robot import kinematic_mock_at_start
from nao_lab.trial.simulate import DelayedFootCamera, NoisyTruthFootObserver, run_simulation


@pytest.fixture(scope="module")
def closed(default_config):
    return run_simulation(default_config, duration_s=30.0)


@pytest.fixture(scope="module")
def open_loop(default_config):
    return run_simulation(default_config, duration_s=30.0, open_loop=True)


@pytest.fixture(scope="module")
def ideal_config(default_config):
    mock = default_config.config.mock.model_copy(update={"ideal": True})
    return LoadedConfig(default_config.path, default_config.config.model_copy(update={"mock": mock}), default_config.gait, default_config.xd)


@pytest.fixture(scope="module")
def ideal_open_loop(ideal_config):
    return run_simulation(ideal_config, duration_s=30.0, open_loop=True)


def test_starts_from_the_papers_initial_error(closed, ideal_config):
    ideal = run_simulation(ideal_config, duration_s=0.1)
    assert ideal.x_base_m[0] - ideal.x_desired_m[0] == pytest.approx(0.01, abs=1e-6)
    # the start posture is the nominal model's: the robot as built stands a little off it
    assert closed.x_base_m[0] - closed.x_desired_m[0] == pytest.approx(0.01, abs=0.002)
    assert closed.x_base_estimate_m[0] - closed.x_desired_m[0] == pytest.approx(0.01, abs=0.001)


def test_closed_loop_tracks_x_d(closed):
    m = closed.metrics
    assert m["rms_x_error_m"] <= 0.003
    assert m["max_abs_foot_y_error_m"] <= 0.010
    assert not m["fell"] and not m["aborted"]
    assert 40 <= m["steps"] <= 55  # 15 % short steps need ~47 for 1.2 m


def test_open_loop_drifts_by_the_shortfall_on_the_ideal_robot(ideal_open_loop):
    m = ideal_open_loop.metrics
    # each planned 3 cm step loses exactly 15 %, plus zero-mean landing slip: steps x 4.5 mm
    assert m["final_x_error_m"] == pytest.approx(-0.15 * 0.03 * m["steps"], rel=0.06)


def test_open_loop_drifts_at_least_by_the_shortfall_on_the_robot_as_built(open_loop):
    m = open_loop.metrics
    assert abs(m["final_x_error_m"]) >= 0.100
    # the drawn shortfalls average 15 %; unequal legs and lags only add to the drift
    assert m["final_x_error_m"] <= -0.8 * 0.15 * 0.03 * m["steps"]


@pytest.mark.parametrize("which", ["open_loop", "ideal_open_loop"])
def test_every_landing_falls_short_by_the_configured_fraction(which, request):
    x = np.array([f.x_m for f in request.getfixturevalue(which).footholds])
    advances = x[2:] - x[:-2]  # same foot, two steps apart: planned 2 x 3 cm
    assert np.median(advances) == pytest.approx(2 * 0.85 * 0.03, rel=0.06)


def test_same_seed_same_walk_other_seed_other_walk(default_config):
    a = run_simulation(default_config, duration_s=4.0, seed=5).metrics
    b = run_simulation(default_config, duration_s=4.0, seed=5).metrics
    c = run_simulation(default_config, duration_s=4.0, seed=6).metrics
    assert a == b
    assert a["rms_x_error_m"] != c["rms_x_error_m"]


def test_estimate_stays_close_to_truth(closed):
    error_x = closed.x_base_estimate_m - closed.x_base_m
    assert np.sqrt(np.mean(error_x**2)) < 0.003
    # sideways the nominal model's hip width (2 % off) and a landing foot's tilt add their share
    error = np.hypot(error_x, closed.y_base_estimate_m - closed.y_base_m)
    assert np.sqrt(np.mean(error**2)) < 0.0045


def test_joint_targets_are_always_within_limits_and_finite(closed, model):
    targets = np.array([o.joint_targets_rad for o in closed.outputs])
    assert np.all(np.isfinite(targets))
    assert np.all(targets >= model.lower_rad - 1e-12) and np.all(targets <= model.upper_rad + 1e-12)
    assert not any(o.ik_failed for o in closed.outputs)


def test_cli_json_has_the_metric_names(capsys, tmp_path):
    code = main(["simulate", "--duration", "3", "--json", "--plot", str(tmp_path / "fig.png")])
    assert code == 0
    payload = json.loads(capsys.readouterr().out)
    for key in ("duration_s", "steps", "rms_x_error_m", "max_abs_x_error_m", "final_x_error_m", "rms_y_error_m", "max_abs_foot_y_error_m", "fell", "aborted"):
        assert key in payload
    assert (tmp_path / "fig.png").stat().st_size > 10_000
    assert payload["plot_path"] == str(tmp_path / "fig.png")


def test_cli_summary_table(capsys, tmp_path):
    assert main(["simulate", "--duration", "2", "--open-loop", "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert "open loop" in out and "rms x error" in out


def test_the_camera_stand_in_sees_both_feet_at_its_rate_and_delivers_late(default_config):
    clock = SimClock(start_ns=1_000_000_000)
    robot = kinematic_mock_at_start(default_config, clock, seed=0)
    camera = DelayedFootCamera(robot, NoisyTruthFootObserver(0.0, 0.0, seed=1), frame_period_ns=33_333_333, delay_ns=50_000_000, start_ns=clock.now_ns())
    start_ns = clock.now_ns()
    camera.run_until(clock, start_ns + 40_000_000)
    assert clock.now_ns() == start_ns + 40_000_000
    assert camera.newest_ready(clock.now_ns()) is None  # captured at 0 and 33 ms, neither 50 ms old
    camera.run_until(clock, start_ns + 90_000_000)
    frame = camera.newest_ready(clock.now_ns())
    assert frame.stamp_ns == start_ns + 33_333_333  # the newest ready; the one at 0 is dropped
    assert camera.newest_ready(clock.now_ns()) is None
    # each frame shows both soles as they were at its capture
    assert set(frame.feet) == {"left", "right"}
    truth = robot.world_state()
    assert frame.feet[truth.stance].x_m == pytest.approx(truth.transform_sole_to_world(truth.stance)[0, 3], abs=1e-3)
