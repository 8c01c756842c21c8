"""The kinematic mock: first-order servos, speed limits, pinned stance, landings, seeded disturbances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_lab.clock import SimClock
from nao_lab.control.ik import bent_knee_joints
from nao_lab.errors import UnknownJointError
from nao_lab.math.rotations import planar_transform
from nao_lab.model.joints import joint_index
from nao_lab.model.nao_model import NaoModel
from nao_lab.robot.kinematic_mock import KinematicMockRobot, MockDisturbances


def _robot(disturbances=None, tau=0.03):
    clock = SimClock(start_ns=1_700_000_000_000_000_000)
    model = NaoModel()
    robot = KinematicMockRobot(model, clock, bent_knee_joints(model), "left", planar_transform(0.0, 0.05, 0.0),
                               servo_time_constant_s=tau, disturbances=disturbances or MockDisturbances.none())  # fmt: skip
    return robot, clock


def test_joint_follows_a_first_order_servo():
    robot, clock = _robot()
    start = robot.true_joint_positions()
    target = start.copy()
    i = joint_index("HeadPitch")
    target[i] += 0.05
    robot.send_joint_targets(robot.joint_names, target)
    clock.advance_ns(30_000_000)  # one time constant
    moved = robot.true_joint_positions()[i] - start[i]
    assert moved == pytest.approx(0.05 * (1 - math.exp(-1)), rel=0.02)


def test_large_steps_are_speed_limited():
    robot, clock = _robot()
    start = robot.true_joint_positions()
    target = start.copy()
    i = joint_index("HeadYaw")
    target[i] += 2.0
    robot.send_joint_targets(robot.joint_names, target)
    clock.advance_ns(50_000_000)
    moved = robot.true_joint_positions()[i] - start[i]
    assert moved == pytest.approx(robot.model.velocity_limit_rad_s[i] * 0.05, rel=0.01)


def test_targets_are_clamped_nan_safe_and_coupled():
    robot, clock = _robot()
    target = robot.true_joint_positions()
    target[joint_index("LKneePitch")] = 10.0
    target[joint_index("HeadYaw")] = np.nan
    target[joint_index("RHipYawPitch")] = -0.3
    robot.send_joint_targets(robot.joint_names, target)
    clock.advance_ns(2_000_000_000)
    q = robot.true_joint_positions()
    assert q[joint_index("LKneePitch")] <= robot.model.upper_rad[joint_index("LKneePitch")] + 1e-12
    assert np.all(np.isfinite(q))
    assert q[joint_index("RHipYawPitch")] == pytest.approx(q[joint_index("LHipYawPitch")])
    with pytest.raises(UnknownJointError):
        robot.send_joint_targets(("Knee",), np.zeros(1))


def test_stance_sole_stays_pinned_while_the_body_moves():
    robot, clock = _robot()
    before = robot.world_state()
    target = robot.true_joint_positions()
    target[joint_index("LHipRoll")] += 0.1
    robot.send_joint_targets(robot.joint_names, target)
    clock.advance_ns(200_000_000)
    after = robot.world_state()
    np.testing.assert_allclose(after.transform_left_sole_to_world, before.transform_left_sole_to_world, atol=1e-12)
    assert np.abs(after.transform_torso_to_world[:3, 3] - before.transform_torso_to_world[:3, 3]).max() > 0.005


def test_encoder_noise_is_seeded():
    a, _ = _robot(MockDisturbances(encoder_noise_sigma_rad=0.01, seed=3))
    b, _ = _robot(MockDisturbances(encoder_noise_sigma_rad=0.01, seed=3))
    np.testing.assert_array_equal(a.read_joint_state().positions_rad, b.read_joint_state().positions_rad)
    noise = a.read_joint_state().positions_rad - a.true_joint_positions()
    assert 0.003 < np.std(noise) < 0.03


def test_world_state_stamps_follow_the_clock():
    robot, clock = _robot()
    clock.advance_ns(123_000_000)
    assert robot.world_state().stamp_ns == clock.now_ns()
    assert robot.read_joint_state().stamp_ns == clock.now_ns()


def test_stand_from_mid_swing_sets_the_foot_down_and_centres_the_torso():
    from nao_lab.control.desired import desired_outputs
    from nao_lab.control.ik import StanceIK
    from nao_lab.gait.gait import load_gait
    from nao_lab.gait.trajectory import LinearXd

    gait = load_gait("configs/gaits/default.yaml")
    model = NaoModel()
    sole = planar_transform(0.3, 0.05, 0.0)
    theta = gait.theta_start_m + 0.5 * gait.step_length_m
    h, _ = desired_outputs(gait, LinearXd(), "left", 0.0, theta)
    h[0] = 0.3 + theta
    mid_swing = StanceIK(model).solve(h, "left", sole, bent_knee_joints(model))
    assert mid_swing.converged
    clock = SimClock(start_ns=1_700_000_000_000_000_000)
    robot = KinematicMockRobot(NaoModel(), clock, mid_swing.joint_positions_rad, "left", sole, disturbances=MockDisturbances.none())
    before = robot.world_state()
    assert before.transform_right_sole_to_world[2, 3] > 0.015  # the swing foot is up
    robot.stand()
    clock.advance_ns(1_500_000_000)
    after = robot.world_state()
    right, left = after.transform_right_sole_to_world, after.transform_left_sole_to_world
    assert right[2, 3] < 1e-3 and abs(right[2, 0]) < 1e-3  # down and flat
    middle = 0.5 * (left[:2, 3] + right[:2, 3])
    np.testing.assert_allclose(after.transform_torso_to_world[:2, 3], middle, atol=2e-3)
    np.testing.assert_allclose(after.transform_torso_to_world[2, :3], [0, 0, 1], atol=1e-3)  # upright
