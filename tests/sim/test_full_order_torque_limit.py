"""`simulate --model full-order --torque-limit`: Eq. (15) saturated at the physics NAO's
current limits. The clamp holds every torque of the run within its limit; the 1 cm transient
asks 10x LAnkleRoll's rated effort, so at the rated efforts the walk breaks off (exit 1,
named), and at the stall torques it saturates for a few samples and still meets condition B."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.config import load_config
from nao_lab.model.mjcf import ServoSettings
from nao_lab.model.params import robot_params
from nao_lab.sim.full_order import MOTOR_NAMES
from nao_lab.trial.full_order_simulation import motor_torque_limits_nm, run_full_order_simulation


def test_the_limits_are_the_physics_naos_servo_limits():
    params = robot_params("V6")
    rated = motor_torque_limits_nm(params, "rated", 0.7)
    stall = motor_torque_limits_nm(params, "stall", 0.7)
    ankle = MOTOR_NAMES.index("LAnkleRoll")
    assert rated[ankle] == pytest.approx(3.348) and stall[ankle] == pytest.approx(
        ServoSettings(torque_limit="stall").torque_limit_nm(params.joint("LAnkleRoll"))
    )
    assert np.all(stall >= rated) and np.array_equal(motor_torque_limits_nm(params, "none", 0.7), rated)


@pytest.fixture(scope="module")
def unsaturated():
    return run_full_order_simulation(load_config(), 0.5, analyse=False)


@pytest.fixture(scope="module")
def at_stall():
    return run_full_order_simulation(load_config(), 1.5, analyse=False, torque_limit="stall")


def test_the_clamp_holds_every_torque_within_its_limit(at_stall, unsaturated):
    torques = np.abs(np.array(at_stall.trace.torques_nm))
    assert np.all(torques <= at_stall.torque_limits_nm * (1 + 1e-12))
    # it acted: Eq. (15) asked for more, and motors sat at their limit
    assert at_stall.last_saturated_s is not None and np.max(at_stall.peak_demand_ratio) > 1.5
    assert at_stall.saturated_share[MOTOR_NAMES.index("LAnkleRoll")] > 0
    # the unsaturated law goes past the same limits
    assert np.any(np.abs(np.array(unsaturated.trace.torques_nm)) > at_stall.torque_limits_nm * 1.5)
    assert unsaturated.last_saturated_s is None and not unsaturated.saturated_share.any()


def test_at_the_stall_torques_the_walk_still_lands_and_tracks(at_stall):
    summary = at_stall.summary()
    assert summary["torque_limit"] == "stall" and summary["saturated"] and summary["last_saturated_s"] < 0.1
    assert at_stall.tracked and at_stall.condition_b_observed and not at_stall.failures
    assert len(at_stall.footholds) >= 1 and at_stall.post_impact_error_norms[0] < 1e-5  # the 1 cm at the first landing


def test_at_the_rated_efforts_the_transient_breaks_the_walk_off(capsys, tmp_path):
    code = main(
        ["simulate", "--model", "full-order", "--torque-limit", "rated", "--duration", "1", "--no-plot", "--json", "--log", str(tmp_path / "rated.mcap")]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    assert out["torque_limit"] == "rated" and out["saturated"] and not out["tracked"] and not out["conditions_hold"]
    assert out["broke_off_s"] is not None and out["broke_off_s"] < 0.5
    assert any("broke off" in failure for failure in out["failures"])
    assert max(out["peak_torques_nm"][name] / out["torque_limits_nm"][name] for name in MOTOR_NAMES) <= 1 + 1e-12


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--model", "full-order", "--torque-limit", "max"], "'max' is no torque limit: choose one of none, rated, stall"),
        (["--model", "full-order", "--torque-limit", ""], "is no torque limit"),
        (["--torque-limit", "rated"], "--torque-limit saturates the full-order model's torques"),
    ],
)
def test_a_bad_torque_limit_exits_2_in_one_line(capsys, argv, expected):
    assert main(["simulate", *argv, "--duration", "1", "--no-plot", "--no-log"]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_six_seconds_at_the_stall_torques_meet_condition_b_to_the_floor():
    result = run_full_order_simulation(load_config(), 6.0, torque_limit="stall")
    assert result.tracked and not result.failures and result.condition_b_observed
    assert abs(result.metrics["final_x_error_m"]) < 1e-12
