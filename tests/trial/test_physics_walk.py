"""The physics NAO walks the default experiment under the IK-adapted controller: the
acceptance of the MuJoCo step, shortened to 10 s (the ground-truth estimate, no camera)."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.config import load_config
from nao_lab.trial.simulate import run_simulation

pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def walks():
    loaded = load_config()
    return {open_loop: run_simulation(loaded, 10.0, open_loop=open_loop, robot_name="mujoco") for open_loop in (False, True)}


def test_the_physics_nao_walks_ten_seconds_and_tracks_x_d(walks):
    closed = walks[False]
    m = closed.metrics
    assert not m["fell"] and not m["aborted"]
    assert m["duration_s"] == pytest.approx(10.0)
    assert m["rms_x_error_m"] <= 0.010  # second half
    assert 12 <= m["steps"] <= 16  # 0.75 s steps: 13 in 10 s, a few landings early
    sides = [f.side for f in closed.footholds]
    assert all(a != b for a, b in zip(sides, sides[1:]))  # the feet alternate
    np.testing.assert_allclose(np.diff([f.x_m for f in closed.footholds])[2:], load_config().gait.step_length_m, atol=0.01)
    assert m["rms_estimate_error_m"] < 0.006  # the estimator on a body that is not its model


def test_without_feedback_the_physics_nao_falls_behind(walks):
    closed, open_loop = walks[False].metrics, walks[True].metrics
    assert not open_loop["fell"]
    assert abs(open_loop["final_x_error_m"]) >= 3 * abs(closed["final_x_error_m"])


def test_simulate_walks_the_physics_nao_from_the_command_line(capsys):
    import json

    from nao_lab.cli import main

    assert main(["simulate", "--robot", "mujoco", "--duration", "2", "--json", "--no-plot"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fell"] is False and out["steps"] >= 2 and out["rms_estimate_error_m"] is not None


# With the motors' model (the URDF's efforts as the current limits, a 0.7 gearbox) the fixed
# θ_start also recovers this push (rms x 5.1 mm; 0.6-1.3 N s and at_s 5.65-5.8 s too): the
# contrast was the old plant's (stall torques, lossless gearbox) and wants a new disturbance.
_FIXED_PHASE_RECOVERS = pytest.mark.xfail(strict=True, reason="on the motors' model the fixed θ_start recovers this push too")


@pytest.mark.parametrize("restart_phase", [True, pytest.param(False, marks=_FIXED_PHASE_RECOVERS)])
def test_a_sideways_push_just_after_a_landing_is_recovered_once_the_phase_restarts_at_the_landing(tmp_path, restart_phase):
    # 0.5 N s to the right just after the left foot lands: the weight stays on the foot about
    # to lift. With the paper's fixed θ_start the short steps' phase jumps at each switch and
    # the robot tips over (or staggers far off x_d); restarting the phase at the landing
    # recovers it.
    config = tmp_path / "push.yaml"
    config.write_text(f"mujoco:\n  push: {{impulse_n_s: 0.5, direction_deg: 270, at_s: 5.72}}\ncontroller:\n  restart_phase: {str(restart_phase).lower()}\n")
    m = run_simulation(load_config(config), 9.0, robot_name="mujoco").metrics
    if restart_phase:
        assert not m["fell"] and not m["aborted"] and m["rms_x_error_m"] <= 0.010
    else:
        assert m["fell"] or m["rms_x_error_m"] > 0.010
