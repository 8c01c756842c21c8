"""The kinematic mock: servos, speed limits, stance, landings, and how its body departs from
the nominal NAO (links, encoders, servo lags, slip during the stance), all seeded."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from nao_lab.clock import SimClock
from nao_lab.config import load_config
from nao_lab.control.ik import bent_knee_joints
from nao_lab.control.position_controller import PositionController, start_posture
from nao_lab.errors import ConfigError, NaoLabError, UnknownJointError
from nao_lab.math.rotations import planar_pose, planar_transform
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES, LEG_JOINTS, joint_index
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import robot_params
from nao_lab.model.postures import stand_init_joints
from nao_lab.robot.kinematic_mock import KinematicMockRobot
from nao_lab.robot.mock_disturbances import MockDisturbances
from nao_lab.robot.standing import check_standing
from nao_lab.trial.mock_robot import double_support_stand

PARAMS = robot_params("V6")
START_NS = 1_700_000_000_000_000_000


def _robot(disturbances=None, tau=0.03, stand_planner=None):
    clock = SimClock(start_ns=START_NS)
    joints = bent_knee_joints(NaoModel(PARAMS))
    robot = KinematicMockRobot(
        PARAMS, clock, joints, "left", planar_transform(0.0, 0.05, 0.0), disturbances=disturbances or MockDisturbances.none(tau), stand_planner=stand_planner
    )
    return robot, clock


def _measured_time_constants(robot, clock, step_rad=0.01, resolution_ns=500_000, horizon_s=0.2):
    """Each joint's time to 63.2 % of a small step of its target [s] (speeds stay far below the limits)."""
    start = robot.true_joint_positions()
    command = start + robot.encoder_offsets_rad + step_rad  # the servos close on the encoders
    robot.command(robot.joint_names, command)
    t0 = clock.now_ns()
    reached = np.full(len(start), np.nan)
    while clock.now_ns() - t0 < horizon_s * 1e9 and np.isnan(reached).any():
        clock.advance_ns(resolution_ns)
        moved = robot.true_joint_positions() - start
        newly = np.isnan(reached) & (moved >= step_rad * (1 - math.exp(-1)))
        reached[newly] = (clock.now_ns() - t0) * 1e-9
    return reached


# ---------------------------------------------------------------------- the ideal robot
def test_joint_follows_a_first_order_servo():
    robot, clock = _robot()
    start = robot.true_joint_positions()
    target = start.copy()
    i = joint_index("HeadPitch")
    target[i] += 0.05
    robot.command(robot.joint_names, target)
    clock.advance_ns(30_000_000)  # one time constant
    moved = robot.true_joint_positions()[i] - start[i]
    assert moved == pytest.approx(0.05 * (1 - math.exp(-1)), rel=0.02)


def test_large_steps_are_speed_limited():
    robot, clock = _robot()
    start = robot.true_joint_positions()
    target = start.copy()
    i = joint_index("HeadYaw")
    target[i] += 2.0
    robot.command(robot.joint_names, target)
    clock.advance_ns(50_000_000)
    moved = robot.true_joint_positions()[i] - start[i]
    assert moved == pytest.approx(robot.model.velocity_limit_rad_s[i] * 0.05, rel=0.01)


def test_targets_are_clamped_nan_safe_and_coupled():
    robot, clock = _robot()
    target = robot.true_joint_positions()
    target[joint_index("LKneePitch")] = 10.0
    target[joint_index("HeadYaw")] = np.nan
    target[joint_index("RHipYawPitch")] = -0.3
    robot.command(robot.joint_names, target)
    clock.advance_ns(2_000_000_000)
    q = robot.true_joint_positions()
    assert q[joint_index("LKneePitch")] <= robot.model.upper_rad[joint_index("LKneePitch")] + 1e-12
    assert np.all(np.isfinite(q))
    assert q[joint_index("RHipYawPitch")] == pytest.approx(q[joint_index("LHipYawPitch")])
    with pytest.raises(UnknownJointError):
        robot.command(("Knee",), np.zeros(1))


def test_stance_sole_stays_pinned_while_the_body_moves():
    robot, clock = _robot()
    before = robot.world_state()
    target = robot.true_joint_positions()
    target[joint_index("LHipRoll")] += 0.1
    robot.command(robot.joint_names, target)
    clock.advance_ns(200_000_000)
    after = robot.world_state()
    np.testing.assert_allclose(after.transform_left_sole_to_world, before.transform_left_sole_to_world, atol=1e-12)
    assert np.abs(after.transform_torso_to_world[:3, 3] - before.transform_torso_to_world[:3, 3]).max() > 0.005


def test_encoder_noise_is_seeded():
    a, _ = _robot(replace(MockDisturbances.none(), encoder_noise_sigma_rad=0.01, seed=3))
    b, _ = _robot(replace(MockDisturbances.none(), encoder_noise_sigma_rad=0.01, seed=3))
    np.testing.assert_array_equal(a.read().positions_rad, b.read().positions_rad)
    noise = a.read().positions_rad - a.true_joint_positions()
    assert 0.003 < np.std(noise) < 0.03


def test_world_state_stamps_follow_the_clock():
    robot, clock = _robot()
    clock.advance_ns(123_000_000)
    assert robot.world_state().stamp_ns == clock.now_ns()
    assert robot.read().stamp_ns == clock.now_ns()


def test_the_ideal_robot_is_the_nominal_model():
    robot, _ = _robot(MockDisturbances(ideal=True, servo_time_constant_s=0.04))
    assert robot.model.params == PARAMS
    np.testing.assert_array_equal(robot.encoder_offsets_rad, 0.0)
    np.testing.assert_array_equal(robot.servo_time_constants_s, 0.04)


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
    clock = SimClock(start_ns=START_NS)
    robot = KinematicMockRobot(
        PARAMS, clock, mid_swing.joint_positions_rad, "left", sole, disturbances=MockDisturbances.none(), stand_planner=double_support_stand
    )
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


def test_without_a_stand_planner_stand_holds_still():
    robot, clock = _robot(MockDisturbances(seed=4))
    before = robot.true_joint_positions()
    robot.stand()
    clock.advance_ns(500_000_000)
    np.testing.assert_allclose(robot.true_joint_positions(), before, atol=1e-12)


# ---------------------------------------------------------------------- a NAO as built
def test_the_body_differs_from_the_nominal_by_link_scaling_within_2_percent():
    robot, _ = _robot(MockDisturbances(seed=1))
    nominal = NaoModel(PARAMS)
    joints = bent_knee_joints(nominal)
    for side in ("left", "right"):
        true_sole = robot.model.transform_sole_to_torso(side, joints)
        nominal_sole = nominal.transform_sole_to_torso(side, joints)
        # orientation depends on the angles only; the position moves by at most 2 % of each
        # length of the chain from the torso to the sole
        np.testing.assert_allclose(true_sole[:3, :3], nominal_sole[:3, :3], atol=1e-12)
        chain_m = sum(np.linalg.norm(PARAMS.joint(n).origin_xyz_m) for n in LEG_JOINTS[side]) + PARAMS.sole_below_ankle_m
        error_m = np.linalg.norm(true_sole[:3, 3] - nominal_sole[:3, 3])
        assert 1e-4 < error_m <= 0.02 * chain_m


def test_encoder_offsets_are_fixed_and_the_servos_close_on_the_encoders():
    robot, clock = _robot(MockDisturbances(seed=2))
    offsets = robot.encoder_offsets_rad
    assert 0.02 < math.degrees(np.std(offsets)) < 0.3  # sigma 0.1 deg
    truth = robot.true_joint_positions()
    reads = np.array([robot.read().positions_rad for _ in range(400)])
    noise_sigma = robot.disturbances.encoder_noise_sigma_rad
    np.testing.assert_allclose(reads.mean(axis=0) - truth, offsets, atol=5 * noise_sigma / math.sqrt(400))
    assert np.std(reads[:, 0]) > 0.5 * noise_sigma  # and white noise on top
    # a joint settles where its encoder reads the target, off by the offset from the truth
    target = truth + 0.02
    target[joint_index(HIP_COUPLING[1])] = target[joint_index(HIP_COUPLING[0])]
    robot.command(robot.joint_names, target)
    clock.advance_ns(1_000_000_000)
    np.testing.assert_allclose(robot.true_joint_positions(), target - offsets, atol=1e-9)


def test_servo_time_constants_differ_per_joint_within_20_to_50_ms():
    robot, clock = _robot(MockDisturbances(seed=3, encoder_noise_sigma_rad=0.0))
    measured = _measured_time_constants(robot, clock)
    resolution_s = 0.0005
    assert np.all(measured >= 0.02 - resolution_s) and np.all(measured <= 0.05 + resolution_s)
    assert measured.max() - measured.min() > 0.015  # not one lag for all
    left, right = (joint_index(n) for n in HIP_COUPLING)
    assert measured[left] == measured[right]  # one motor
    np.testing.assert_allclose(measured, robot.servo_time_constants_s, atol=resolution_s + 1e-6)


def test_the_ideal_robot_has_one_time_constant():
    robot, clock = _robot(MockDisturbances.none(0.03))
    measured = _measured_time_constants(robot, clock)
    np.testing.assert_allclose(measured, 0.03, atol=0.0006)


def test_same_seed_same_robot_other_seed_other_robot():
    a, _ = _robot(MockDisturbances(seed=7))
    b, _ = _robot(MockDisturbances(seed=7))
    c, _ = _robot(MockDisturbances(seed=8))
    assert a.model.params == b.model.params and a.model.params != c.model.params
    np.testing.assert_array_equal(a.encoder_offsets_rad, b.encoder_offsets_rad)
    np.testing.assert_array_equal(a.servo_time_constants_s, b.servo_time_constants_s)
    assert not np.array_equal(a.encoder_offsets_rad, c.encoder_offsets_rad)
    assert not np.array_equal(a.servo_time_constants_s, c.servo_time_constants_s)
    np.testing.assert_array_equal(a.read().positions_rad, b.read().positions_rad)


# ---------------------------------------------------------------------- walking: slip and landings
@pytest.fixture(scope="module")
def default_loaded():
    return load_config()


def _walk(loaded, disturbances: MockDisturbances, duration_s: float = 8.0):
    """Walk the mock under the controller, fed the true stance sole and base: the plant's own
    behaviour, without the estimator in between. Returns (robot, world states per tick)."""
    gait, xd = loaded.gait, loaded.xd
    nominal = NaoModel(PARAMS)
    joints0, stance_pose0 = start_posture(nominal, gait, xd, loaded.config.initial_error_m, gait.stance)
    clock = SimClock(start_ns=START_NS)
    robot = KinematicMockRobot(PARAMS, clock, joints0, gait.stance, stance_pose0, disturbances=disturbances)
    controller = PositionController(nominal, gait, xd, loaded.controller_config(), gait.stance, stance_pose0, joints0)
    period_ns = 20_000_000
    worlds = []
    for k in range(int(duration_s / 0.02)):
        joint_state = robot.read()
        world = robot.world_state()
        worlds.append(world)
        sole = planar_transform(*planar_pose(world.transform_sole_to_world(controller.stance)))
        output = controller.step(k * 0.02, joint_state.positions_rad, sole, float(world.transform_torso_to_world[0, 3]))
        robot.command(robot.joint_names, output.joint_targets_rad)
        clock.advance_ns(period_ns)
    return robot, worlds


def _stances(robot, worlds):
    """(landing, ticks of that stance) for every stance that ended within the walk."""
    ticks = np.array([w.stamp_ns for w in worlds])
    spans = []
    for landing, following in zip(robot.landings, robot.landings[1:]):
        inside = np.flatnonzero((ticks > landing.stamp_ns) & (ticks <= following.stamp_ns))
        spans.append((landing, inside))
    return spans


def test_the_stance_foot_slides_back_during_the_stance_by_its_drawn_shortfall(default_loaded):
    disturbances = MockDisturbances(seed=0, landing_slip_sigma_m=0.0, landing_slip_yaw_sigma_rad=0.0)
    robot, worlds = _walk(default_loaded, disturbances)
    spans = _stances(robot, worlds)
    assert len(spans) >= 8
    slips, shortfalls = [], []
    for landing, ticks in spans:
        x = np.array([worlds[i].transform_sole_to_world(landing.side)[0, 3] for i in ticks])
        assert np.all(np.diff(x) <= 1e-12)  # backward only, never forward
        torso_in_sole = [np.linalg.inv(worlds[i].transform_sole_to_world(landing.side)) @ worlds[i].transform_torso_to_world for i in ticks]
        advance_m = torso_in_sole[-1][0, 3] - torso_in_sole[0][0, 3]
        slip_m = x[0] - x[-1]
        assert slip_m > 0.0
        assert slip_m == pytest.approx(landing.shortfall * advance_m, rel=0.15)
        slips.append(slip_m)
        shortfalls.append(landing.shortfall)
    slips, shortfalls = np.array(slips), np.array(shortfalls)
    step_m = default_loaded.gait.step_length_m
    assert np.mean(slips) == pytest.approx(np.mean(shortfalls) * step_m, rel=0.3)
    assert 0.01 < np.std(shortfalls) < 0.1  # drawn per step around 15 % +- 5 %
    assert 0.08 < np.mean(shortfalls) < 0.22
    assert np.corrcoef(slips, shortfalls)[0, 1] > 0.8  # the spread is the draws'


def test_nothing_jumps_at_a_landing(default_loaded):
    robot, worlds = _walk(default_loaded, MockDisturbances(seed=0))
    stamps = np.array([w.stamp_ns for w in worlds])
    torso_x = np.array([w.transform_torso_to_world[0, 3] for w in worlds])
    steps = np.abs(np.diff(torso_x))
    landing_ticks = [int(np.searchsorted(stamps, landing.stamp_ns)) for landing in robot.landings]
    landing_ticks = [k for k in landing_ticks if 0 < k < len(worlds)]
    assert len(landing_ticks) >= 8
    ordinary = np.delete(steps, [k - 1 for k in landing_ticks])
    for k in landing_ticks:
        side = robot.landings[landing_ticks.index(k)].side
        before, after = worlds[k - 1].transform_sole_to_world(side), worlds[k].transform_sole_to_world(side)
        assert abs(after[0, 3] - before[0, 3]) < 1.5e-3  # the foot comes down where it is
        assert steps[k - 1] <= 1.5 * ordinary.max()  # the body moves on as in any tick


def test_the_ideal_robot_lands_short_at_once_and_keeps_its_stance_foot_still(default_loaded):
    ideal = MockDisturbances(ideal=True, step_shortfall=0.15, landing_slip_sigma_m=0.0, landing_slip_yaw_sigma_rad=0.0, seed=0)
    robot, worlds = _walk(default_loaded, ideal)
    stamps = np.array([w.stamp_ns for w in worlds])
    for landing, ticks in _stances(robot, worlds):
        x = np.array([worlds[i].transform_sole_to_world(landing.side)[0, 3] for i in ticks])
        np.testing.assert_allclose(x, x[0], atol=1e-12)  # pinned
        assert landing.shortfall == 0.0
    jumps = []
    for landing in robot.landings[1:]:
        k = int(np.searchsorted(stamps, landing.stamp_ns))
        if 0 < k < len(worlds):
            before = worlds[k - 1].transform_sole_to_world(landing.side)[0, 3]
            other = worlds[k - 1].transform_sole_to_world("left" if landing.side == "right" else "right")[0, 3]
            jumps.append((before - landing.x_m) / (before - other))
    # the landing foot is set back by 15 % of its advance over the old stance foot
    assert np.median(jumps) == pytest.approx(0.15, abs=0.03)


# ---------------------------------------------------------------------- config
def test_the_config_gives_the_non_ideal_robot_by_default_and_the_ideal_on_request(tmp_path, default_loaded):
    from nao_lab.trial.mock_robot import kinematic_mock_at_start

    robot = kinematic_mock_at_start(default_loaded, SimClock(start_ns=START_NS), seed=0)
    assert not robot.disturbances.ideal and robot.model.params != PARAMS
    assert robot.disturbances.servo_time_constant_range_s == (0.02, 0.05)
    config = tmp_path / "ideal.yaml"
    config.write_text(f"gait: {default_loaded.gait.source}\nmock:\n  ideal: true\n")
    ideal = kinematic_mock_at_start(load_config(config), SimClock(start_ns=START_NS), seed=0)
    assert ideal.disturbances.ideal and ideal.model.params == PARAMS
    np.testing.assert_array_equal(ideal.servo_time_constants_s, 0.03)


def test_the_config_refuses_an_unordered_servo_range(tmp_path, default_loaded):
    config = tmp_path / "bad.yaml"
    config.write_text(f"gait: {default_loaded.gait.source}\nmock:\n  servo_time_constant_min_s: 0.06\n")
    with pytest.raises(ConfigError):
        load_config(config)


# ---------------------------------------------------------------------- body sensors, double support, toppling
def _stand_init_robot(disturbances=None):
    """The mock in StandInit, both soles on the floor, the left one pinned."""
    from nao_lab.model.postures import stand_init_joints

    clock = SimClock(start_ns=START_NS)
    robot = KinematicMockRobot(
        PARAMS, clock, stand_init_joints(), "left", planar_transform(0.1, 0.05, 0.0), disturbances=disturbances or MockDisturbances.none(), double_support=True
    )
    return robot, clock


def _shift_targets(robot, lateral_rad: float = 0.0, lift_left_rad: float = 0.0) -> np.ndarray:
    """Targets that sway the body sideways with both soles kept parallel to the floor (hip and
    ankle rolls, a parallelogram: positive sways it to the right, over the right foot), and
    lift the left foot by bending its knee."""
    target = robot.read().positions_rad.copy()
    for side in ("L", "R"):
        target[joint_index(f"{side}HipRoll")] += lateral_rad
        target[joint_index(f"{side}AnkleRoll")] -= lateral_rad
    target[joint_index("LKneePitch")] += lift_left_rad
    target[joint_index("LHipPitch")] -= 0.5 * lift_left_rad
    target[joint_index("LAnklePitch")] -= 0.5 * lift_left_rad
    return target


def test_the_feet_bear_the_whole_mass_split_between_them_in_double_support():
    robot, clock = _stand_init_robot()
    assert robot.mass_kg == pytest.approx(PARAMS.total_mass_kg) and 5.0 < robot.mass_kg < 5.6
    left, right = robot.read().foot_weight_kg
    assert left + right == pytest.approx(robot.mass_kg, rel=1e-12)
    assert left == pytest.approx(right, rel=0.1)  # StandInit: the CoM is about midway
    # sway toward the left foot: it bears more, the sum stays
    robot.command(robot.joint_names, _shift_targets(robot, lateral_rad=-0.06))
    clock.advance_ns(500_000_000)
    left, right = robot.foot_weights_kg()
    assert left > right + 0.5 and right > 1.0
    assert left + right == pytest.approx(robot.mass_kg, rel=1e-12)


def test_in_single_support_the_stance_foot_bears_everything():
    robot, clock = _robot()  # bent knees, both soles on the floor, the left pinned
    robot.command(robot.joint_names, _shift_targets(robot, lateral_rad=-0.08))
    clock.advance_ns(500_000_000)
    target = robot.read().positions_rad
    target[joint_index("RKneePitch")] += 0.3  # lift the right foot
    target[joint_index("RHipPitch")] -= 0.15
    target[joint_index("RAnklePitch")] -= 0.15
    robot.command(robot.joint_names, target)
    clock.advance_ns(500_000_000)
    assert robot.world_state().transform_right_sole_to_world[2, 3] > 0.005
    assert robot.read().foot_weight_kg == (pytest.approx(robot.mass_kg), 0.0)


def test_torso_angles_are_the_true_torso_roll_and_pitch():
    from nao_lab.math.rotations import rpy_from_matrix

    for disturbances in (MockDisturbances.none(), MockDisturbances(seed=2, encoder_noise_sigma_rad=0.0)):
        robot, clock = _stand_init_robot(disturbances)
        robot.command(robot.joint_names, _shift_targets(robot, lateral_rad=0.05))
        for _ in range(5):
            clock.advance_ns(100_000_000)
            angles = robot.read().torso_angles_rad
            truth = rpy_from_matrix(robot.world_state().transform_torso_to_world[:3, :3])
            np.testing.assert_allclose(angles, truth[:2], atol=1e-12)
    # StandInit leans the torso forward by the sum of the leg pitch joints (0.1 rad)
    robot, _ = _stand_init_robot()
    roll, pitch = robot.torso_angles_rad()
    assert abs(roll) < 1e-9 and pitch == pytest.approx(0.1, abs=1e-6)


def test_stand_init_as_built_leans_on_its_shorter_leg_until_both_soles_touch():
    # seed 2: the legs differ by about 6 mm
    robot, _ = _stand_init_robot(MockDisturbances(seed=2, encoder_noise_sigma_rad=0.0))
    world = robot.world_state()
    for side in ("left", "right"):
        assert abs(world.transform_sole_to_world(side)[2, 3]) < 1e-9
        assert abs(world.transform_sole_to_world(side)[2, 2]) > math.cos(math.radians(5.0))  # about flat
    np.testing.assert_allclose(world.transform_left_sole_to_world[:2, 3], [0.1, 0.05], atol=1e-12)
    assert min(robot.foot_weights_kg()) > 1.0


def _move_slowly(robot, clock, target: np.ndarray, duration_s: float = 1.5) -> None:
    """Ramp the targets to ``target`` at 50 Hz, as a posture move would (not a step: the
    servos' unequal lags would break a sway that keeps both soles down)."""
    start = robot.read().positions_rad
    ticks = int(duration_s / 0.02)
    for k in range(1, ticks + 1):
        robot.command(robot.joint_names, start + (target - start) * k / ticks)
        clock.advance_ns(20_000_000)
    clock.advance_ns(300_000_000)


def test_standing_on_both_feet_neither_slides_and_the_loaded_one_is_the_stance():
    for disturbances in (MockDisturbances.none(), MockDisturbances(seed=2)):
        robot, clock = _stand_init_robot(disturbances)
        before = robot.world_state()
        # sway over the right foot (as built, the sway is not quite a parallelogram for its
        # legs, yet the floor holds both soles); once the right bears clearly more, it is the
        # stance, and the torso moves on smoothly
        start = robot.read().positions_rad
        target = _shift_targets(robot, lateral_rad=0.3)
        torso = before.transform_torso_to_world
        for k in range(1, 76):
            robot.command(robot.joint_names, start + (target - start) * k / 75)
            clock.advance_ns(20_000_000)
            world = robot.world_state()
            assert np.abs(world.transform_torso_to_world[:3, 3] - torso[:3, 3]).max() < 1e-3  # no jump
            torso = world.transform_torso_to_world
            for side in ("left", "right"):
                np.testing.assert_allclose(world.transform_sole_to_world(side), before.transform_sole_to_world(side), atol=1e-12)
        assert world.stance == "right" and robot.foot_weights_kg()[1] > 0.7 * robot.mass_kg
        # lift the left foot: the loaded right foot stays where it stands
        loaded = world.transform_right_sole_to_world
        _move_slowly(robot, clock, _shift_targets(robot, lift_left_rad=0.4))
        world = robot.world_state()
        assert world.stance == "right" and world.transform_left_sole_to_world[2, 3] > 0.01
        right = world.transform_right_sole_to_world
        # (as built, the sole the robot leaned on rolls flat once it stands alone: a screw
        # motion about its origin that shifts it by some 0.05 mm)
        np.testing.assert_allclose(right[:2, 3], loaded[:2, 3], atol=1e-9 if disturbances.ideal else 1e-4)
        assert abs(right[2, 3]) < 1e-4 and right[2, 2] > math.cos(math.radians(5.0))  # on the floor, settled flat
        assert robot.foot_weights_kg() == (0.0, pytest.approx(robot.mass_kg))
        if not disturbances.ideal:
            # (standing flat on its longer leg, the shorter one does not reach the floor again
            # from where it was lifted)
            assert not robot.landings
            continue
        # put it down again, the weight still over the right foot: set down, held, no landing
        _move_slowly(robot, clock, _shift_targets(robot, lift_left_rad=-0.4))
        world = robot.world_state()
        assert world.stance == "right" and abs(world.transform_left_sole_to_world[2, 3]) < 1e-9
        set_down = world.transform_left_sole_to_world
        assert robot.foot_weights_kg()[0] > 0.0
        # and sway back over both: nothing slides
        _move_slowly(robot, clock, _shift_targets(robot, lateral_rad=-0.3))
        world = robot.world_state()
        np.testing.assert_allclose(world.transform_left_sole_to_world, set_down, atol=1e-12)
        np.testing.assert_allclose(world.transform_right_sole_to_world, right, atol=1e-12)
        assert not robot.landings  # no step was taken


def test_tip_over_topples_the_robot_about_the_front_edge_of_its_stance_sole():
    robot, clock = _stand_init_robot()
    front_m = max(x for x, _ in PARAMS.left_sole_outline_m)
    edge_before = robot.world_state().transform_left_sole_to_world @ np.array([front_m, 0.0, 0.0, 1.0])
    robot.tip_over(1.0)
    pitches = []
    for _ in range(10):
        clock.advance_ns(100_000_000)
        pitches.append(robot.read().torso_angles_rad[1])
    assert np.all(np.diff(pitches) > 0.09) and pitches[-1] > math.radians(40.0)
    world = robot.world_state()
    tilt = math.degrees(math.acos(world.transform_torso_to_world[2, 2]))
    assert tilt == pytest.approx(math.degrees(pitches[-1]), abs=1.0)  # the ground truth shows it
    edge = world.transform_left_sole_to_world @ np.array([front_m, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(edge, edge_before, atol=1e-9)  # it turns about the toe
    # the joints keep following their targets
    head = joint_index("HeadYaw")
    target = robot.read().positions_rad
    target[head] += 0.3
    robot.command(robot.joint_names, target)
    clock.advance_ns(300_000_000)
    assert robot.true_joint_positions()[head] == pytest.approx(target[head], abs=1e-3)
    # it ends lying on the floor, the feet bearing nothing; stand() gets it up where it was
    clock.advance_ns(1_500_000_000)
    assert robot.foot_weights_kg() == (0.0, 0.0)
    robot.stand()
    assert not robot.tipping and robot.torso_angles_rad()[1] == pytest.approx(0.1, abs=1e-6)
    with pytest.raises(NaoLabError):
        robot.tip_over(1.0, axis="yaw")


def test_tip_over_sideways_rolls_about_the_outer_edge():
    robot, clock = _stand_init_robot()
    robot.tip_over(1.0, axis="roll")
    clock.advance_ns(1_000_000_000)
    roll, _ = robot.torso_angles_rad()
    assert roll < -math.radians(40.0)  # the left stance foot: it falls to the left


def test_walking_switches_support_only_at_landings(default_loaded):
    # the start posture has the swing sole on the floor behind, and a landing foot has the old
    # stance foot beside it for a moment: neither double support moves the load by weight
    robot, worlds = _walk(default_loaded, MockDisturbances(seed=0), duration_s=3.0)
    assert len(robot.landings) >= 3
    for world in worlds:
        before = [landing.side for landing in robot.landings if landing.stamp_ns <= world.stamp_ns]
        assert world.stance == (before[-1] if before else worlds[0].stance)


def test_a_stand_out_of_reach_goes_to_stand_init_and_ends_on_both_feet():
    model = NaoModel()
    wide = stand_init_joints()
    wide[JOINT_NAMES.index("RHipRoll")] = -0.7  # the right foot far out to the side: no stand where it is
    sole = planar_transform(0.3, 0.05, 0.0)
    assert np.array_equal(double_support_stand(model)("left", sole, wide), stand_init_joints())
    clock = SimClock(start_ns=START_NS)
    robot = KinematicMockRobot(PARAMS, clock, wide, "left", sole, disturbances=MockDisturbances.none(), stand_planner=double_support_stand)
    robot.stand()
    clock.advance_ns(2_000_000_000)
    found = check_standing(model, robot.read(stiffness=True))
    assert found.standing, found.detail
