"""NAO's joint motors: the torque-speed line through the gearbox, the current limit that
stiffness scales, the winding's heating, and a hot motor's torque."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_lab.model.motor_model import (
    MotorThermals,
    current_ratio,
    hot_current_share,
    joint_torque_limit_nm,
    temperature_state,
    torque_speed_limit_nm,
)
from nao_lab.model.params import (
    AMBIENT_TEMPERATURE_C,
    GEARBOX_EFFICIENCY,
    HOT_TEMPERATURES_C,
    MOTOR_THERMAL_TIME_CONSTANT_S,
    WINDING_RISE_AT_CONTINUOUS_TORQUE_K,
    joint_motor,
    robot_params,
)

HIP_ROLL = joint_motor("LHipRoll")  # A ratio, 201.3:1
KNEE = joint_motor("LKneePitch")  # B ratio, 130.85:1


@pytest.mark.parametrize("motor", [HIP_ROLL, KNEE])
def test_the_torque_speed_line_runs_from_stall_to_no_load_times_the_efficiency(motor):
    stall_nm = GEARBOX_EFFICIENCY * motor.stall_torque_nm
    assert torque_speed_limit_nm(motor, 0.0) == pytest.approx(stall_nm)
    assert torque_speed_limit_nm(motor, motor.no_load_speed_rad_s) == pytest.approx(0.0, abs=1e-12)
    assert torque_speed_limit_nm(motor, 2.0 * motor.no_load_speed_rad_s) == 0.0
    assert torque_speed_limit_nm(motor, -0.5 * motor.no_load_speed_rad_s) == pytest.approx(0.5 * stall_nm)
    assert torque_speed_limit_nm(motor, 0.0, efficiency=1.0) == pytest.approx(motor.stall_torque_nm)


def test_the_leg_stall_torques_through_the_gearbox_exceed_the_urdf_efforts():
    params = robot_params("V6")
    assert params.joint("LHipRoll").effort_limit_nm == 3.348 and params.joint("LKneePitch").effort_limit_nm == 3.023
    assert torque_speed_limit_nm(HIP_ROLL, 0.0) == pytest.approx(0.7 * 13.0845, abs=1e-3)
    assert torque_speed_limit_nm(KNEE, 0.0) == pytest.approx(0.7 * 8.5053, abs=1e-3)


def test_stiffness_scales_the_current_limit_and_the_line_caps_it():
    stall_nm = GEARBOX_EFFICIENCY * HIP_ROLL.stall_torque_nm
    share = 3.348 / stall_nm  # the rated effort's current
    for stiffness in (1.0, 0.6, 0.0):
        assert joint_torque_limit_nm(HIP_ROLL, share, stiffness) == pytest.approx(stiffness * 3.348)
    # fast enough, the voltage runs out before the current limit
    fast_rad_s = 0.9 * HIP_ROLL.no_load_speed_rad_s
    assert joint_torque_limit_nm(HIP_ROLL, share, 1.0, fast_rad_s) == pytest.approx(0.1 * stall_nm)
    assert joint_torque_limit_nm(HIP_ROLL, 1.0, 1.0) == pytest.approx(stall_nm)


def test_a_held_load_heats_the_motor_which_cools_after():
    thermals = MotorThermals([KNEE, HIP_ROLL])
    continuous_nm = np.array([KNEE.continuous_torque_nm, HIP_ROLL.continuous_torque_nm]) * GEARBOX_EFFICIENCY
    assert current_ratio(KNEE, continuous_nm[0]) == pytest.approx(1.0)
    np.testing.assert_allclose(thermals.temperatures_c, AMBIENT_TEMPERATURE_C)
    # the knee at its continuous torque, the hip at none
    torques_nm = np.array([continuous_nm[0], 0.0])
    for _ in range(100):
        thermals.step(torques_nm, MOTOR_THERMAL_TIME_CONSTANT_S / 100)
    rise_k = WINDING_RISE_AT_CONTINUOUS_TORQUE_K * (1.0 - math.exp(-1.0))  # one time constant
    np.testing.assert_allclose(thermals.temperatures_c, [AMBIENT_TEMPERATURE_C + rise_k, AMBIENT_TEMPERATURE_C], atol=1e-9)
    for _ in range(20):
        thermals.step(torques_nm, MOTOR_THERMAL_TIME_CONSTANT_S)
    assert thermals.temperatures_c[0] == pytest.approx(AMBIENT_TEMPERATURE_C + WINDING_RISE_AT_CONTINUOUS_TORQUE_K, abs=1e-6)
    hot_c = thermals.temperatures_c[0]
    thermals.step(np.zeros(2), MOTOR_THERMAL_TIME_CONSTANT_S)
    assert thermals.temperatures_c[0] == pytest.approx(AMBIENT_TEMPERATURE_C + (hot_c - AMBIENT_TEMPERATURE_C) * math.exp(-1.0))


def test_a_motor_held_at_its_stall_current_turns_hot_within_seconds():
    thermals = MotorThermals([HIP_ROLL])
    stall_nm = GEARBOX_EFFICIENCY * HIP_ROLL.stall_torque_nm
    seconds = 0
    while thermals.states()[0] == 0:
        thermals.step(np.array([stall_nm]), 1.0)
        seconds += 1
    assert 5 <= seconds <= 30


def test_a_hot_motor_keeps_a_falling_share_of_its_current_limit():
    hot_c, very_hot_c, critical_c = HOT_TEMPERATURES_C
    assert [temperature_state(t) for t in (30.0, hot_c - 0.1, hot_c, very_hot_c, critical_c + 5.0)] == [0, 0, 1, 2, 3]
    assert hot_current_share(50.0) == 1.0 and hot_current_share(hot_c) == 1.0
    assert hot_current_share(very_hot_c) == pytest.approx(0.7)  # NAOqi: 'very hot', stiffness reduced over 30 %
    assert hot_current_share(critical_c) == 0.0  # 'critically hot': stiffness 0
    thermals = MotorThermals([KNEE, KNEE], initial_c=0.5 * (hot_c + very_hot_c))
    np.testing.assert_allclose(thermals.current_shares(), 0.85)
