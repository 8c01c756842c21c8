"""Leg motor torques of a gait from full-model inverse dynamics, against NAO's ratings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.commands import check_gait as check_gait_command
from nao_lab.control.feasibility import check_gait, contact_wrench, sample_step
from nao_lab.control.gait_optimisation import GaitProblem, plan_gait
from nao_lab.control.joint_torques import CONTINUOUS_TORQUE_FRACTION, LEG_MOTOR_NAMES, stance_motor_torques
from nao_lab.gait.gait import load_gait
from nao_lab.model.joints import joint_index
from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel
from nao_lab.model.params import joint_motor, mass_scaled_params, robot_params
from nao_lab.model.pin import pin

DEFAULT_GAIT = "configs/gaits/default.yaml"


def _heavier(scale: float) -> NaoModel:
    return NaoModel(mass_scaled_params(robot_params(), None, mass_scale=scale))


def test_the_rated_efforts_are_aldebarans_and_the_continuous_rating_is_under_the_datasheets(model):
    for name in LEG_MOTOR_NAMES:
        rated = model.effort_limit_nm[joint_index(name)]
        expected = 3.348 if name.endswith(("HipYawPitch", "HipRoll", "AnkleRoll")) else 3.023
        assert rated == pytest.approx(expected, abs=1e-3)
        # the continuous rating never exceeds the motor's datasheet continuous torque at the joint
        assert CONTINUOUS_TORQUE_FRACTION * rated <= joint_motor(name).continuous_torque_nm


def test_static_torques_equal_rnea_with_the_floor_wrench_on_the_stance_sole(model):
    # a standing posture of the step, at rest: the torques hold the robot against gravity alone
    q = sample_step(model, load_gait(DEFAULT_GAIT), 0.04, samples=12).q[5]
    zero = np.zeros(model.nv)
    tau = pin.rnea(model.model, model.data, q, zero, zero).copy()
    np.testing.assert_allclose(tau, pin.computeGeneralizedGravity(model.model, model.data, q), atol=1e-12)
    ours = stance_motor_torques(model, q, tau, "left")

    # the hand check: apply the floor's wrench on the sole's joint and run RNEA again
    wrench = contact_wrench(model, q, zero, zero)
    assert wrench.linear[2] == pytest.approx(model.mass_kg * 9.81, rel=1e-6)
    model.forward_kinematics(q)
    frame = model.model.frames[model.frame_id(SOLE_FRAMES["left"])]
    joint_pose = model.data.oMi[frame.parentJoint]
    # contact_wrench is about the world origin in world axes; fext wants the joint's local frame
    external = [pin.Force.Zero() for _ in range(model.model.njoints)]
    external[frame.parentJoint] = joint_pose.actInv(pin.Force(wrench.linear.copy(), wrench.angular.copy()))
    supported = pin.rnea(model.model, model.data, q, zero, zero, external).copy()
    np.testing.assert_allclose(supported[:6], 0.0, atol=1e-9)  # the floor carries the whole robot
    joints = supported[model.v_index]
    left, right = model.hip_coupling_index
    joints[left] += joints[right]
    np.testing.assert_allclose(ours, joints[[joint_index(n) for n in LEG_MOTOR_NAMES]], atol=1e-9)


def test_a_gaits_peak_and_rms_are_those_of_its_samples(model):
    gait = load_gait(DEFAULT_GAIT)
    report = check_gait(model, gait, 0.04, samples=30)
    motion = sample_step(model, gait, 0.04, samples=30)
    samples = np.array(
        [stance_motor_torques(model, q, pin.rnea(model.model, model.data, q, v, a).copy(), "left") for q, v, a in zip(motion.q, motion.v, motion.a)]
    )
    by_name = {torque.joint: torque for torque in report.joint_torques}
    assert list(by_name) == list(LEG_MOTOR_NAMES)
    for column, name in enumerate(LEG_MOTOR_NAMES):
        assert by_name[name].peak_nm == pytest.approx(np.abs(samples[:, column]).max(), rel=1e-12)
        assert by_name[name].rms_nm == pytest.approx(np.sqrt(np.mean(samples[:, column] ** 2)), rel=1e-12)
    # a stride: each joint stands one step and swings the next, as its mirror joint here
    hip = LEG_MOTOR_NAMES.index("LHipRoll"), LEG_MOTOR_NAMES.index("RHipRoll")
    stride = np.sqrt(np.mean(np.concatenate([samples[:, hip[0]], samples[:, hip[1]]]) ** 2))
    assert by_name["LHipRoll"].stride_rms_nm == pytest.approx(stride) == by_name["RHipRoll"].stride_rms_nm
    worst = max(report.joint_torques, key=lambda torque: torque.peak_ratio)
    assert report.torque_peak_worst_joint == worst.joint == "LHipRoll"
    assert report.torque_peak_ratio == pytest.approx(worst.peak_nm / worst.rated_nm)
    assert 0.7 < report.torque_peak_ratio < 1.0 and report.feasible


def test_a_heavier_robot_overloads_the_stance_hip_roll(model):
    report = check_gait(_heavier(1.5), load_gait(DEFAULT_GAIT), 0.04, samples=30)
    assert not report.feasible
    assert report.torque_peak_ratio > 1.0 and report.torque_rms_ratio > 1.0
    assert any(f.startswith("LHipRoll torque peaks") for f in report.failures)
    assert any(f.startswith("LHipRoll torque RMS") for f in report.failures)


def test_check_gait_exits_1_naming_the_overloaded_joint(monkeypatch, capsys):
    monkeypatch.setattr(check_gait_command, "robot_params", lambda version: mass_scaled_params(robot_params(version), None, mass_scale=1.5))
    assert main(["check-gait", "default"]) == 1
    out = capsys.readouterr().out
    assert "fails: LHipRoll torque peaks at" in out and "torque LHipRoll" in out and "INFEASIBLE" in out


def test_check_gait_json_carries_every_leg_motors_torques(capsys):
    assert main(["check-gait", "default", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [t["joint"] for t in out["joint_torques"]] == list(LEG_MOTOR_NAMES)
    hip = next(t for t in out["joint_torques"] if t["joint"] == "LHipRoll")
    assert hip["peak_ratio"] == pytest.approx(hip["peak_nm"] / hip["rated_nm"])
    assert hip["continuous_nm"] == pytest.approx(CONTINUOUS_TORQUE_FRACTION * hip["rated_nm"])
    assert out["torque_peak_worst_joint"] == "LHipRoll" and out["feasible"]


def test_plan_gaits_result_keeps_the_torque_margin():
    # 15 % heavier, the default step asks 0.92 of LHipRoll's rated effort: the margin binds
    heavy = _heavier(1.15)
    assert check_gait(heavy, load_gait(DEFAULT_GAIT), 0.04, samples=30).torque_peak_ratio > 0.9
    plan = plan_gait(heavy, GaitProblem(step_length_m=0.025, step_time_s=0.8, clearance_m=0.03, samples=20), "heavy")
    assert plan.feasible, plan.report.failures
    assert plan.report.thresholds.torque_peak_ratio == plan.report.thresholds.torque_rms_ratio == pytest.approx(0.9)
    for torque in plan.report.joint_torques:
        assert torque.peak_nm <= 0.9 * torque.rated_nm and torque.stride_rms_nm <= 0.9 * torque.continuous_nm


def test_plan_gait_refuses_a_torque_margin_out_of_range(capsys):
    assert main(["plan-gait", "--torque-margin", "0.6"]) == 2
    assert "torque margin must be in [0, 0.5)" in capsys.readouterr().err
