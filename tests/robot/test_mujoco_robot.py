"""The MuJoCo NAO beyond the Robot contract: its servos, its ground truth, its falls."""

from __future__ import annotations

import itertools
import sys

import numpy as np
import pytest

from nao_lab.clock import SimClock
from nao_lab.config import load_config
from nao_lab.control.position_controller import start_posture
from nao_lab.errors import ConfigError, MissingDependencyError
from nao_lab.model.joints import JOINT_NAMES, joint_index
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import joint_motor, robot_params
from nao_lab.trial.factory import build_trial
from nao_lab.trial.mock_robot import double_support_stand

pytest.importorskip("mujoco")

from nao_lab.robot.mujoco_robot import MujocoRobot, Push, import_mujoco

PARAMS = robot_params("V6")


@pytest.fixture(scope="module")
def loaded():
    return load_config()


@pytest.fixture()
def clock():
    return SimClock()


@pytest.fixture()
def robot(loaded, clock):
    joints, stance_pose = start_posture(NaoModel(PARAMS), loaded.gait, loaded.xd, loaded.config.initial_error_m, loaded.gait.stance)
    return MujocoRobot(PARAMS, clock, joints, loaded.gait.stance, stance_pose, stand_planner=double_support_stand)


def _run(clock: SimClock, robot: MujocoRobot, duration_s: float) -> None:
    clock.advance_ns(int(duration_s * 1e9))
    robot.read()


def test_standing_the_feet_bear_the_robots_weight_and_the_zmp_lies_between_them(robot, clock, loaded):
    _run(clock, robot, 0.5)
    state = robot.read()
    assert sum(state.foot_weight_kg) == pytest.approx(robot.mass_kg, rel=0.01)
    assert min(state.foot_weight_kg) > 0.2 * robot.mass_kg  # standing on both feet
    world = robot.world_state()
    contacts = robot.sole_contacts()
    for side in ("left", "right"):
        sole = world.transform_sole_to_world(side)
        assert abs(sole[2, 3]) < 0.002  # on the floor
        assert abs(sole[2, 2]) > np.cos(np.radians(2.0))  # flat
    left, right = world.transform_left_sole_to_world[:2, 3], world.transform_right_sole_to_world[:2, 3]
    low, high = np.minimum(left, right) - (0.06, 0.05), np.maximum(left, right) + (0.1, 0.05)
    assert (low <= contacts.zmp_in_world).all() and (contacts.zmp_in_world <= high).all()
    assert world.stance == loaded.gait.stance  # on both feet, the stance stays the foot it was placed on
    assert abs(state.torso_angles_rad[0]) < 0.05 and abs(state.torso_angles_rad[1]) < 0.05
    assert not robot.events()


def test_the_true_stance_changes_once_a_step_where_the_heavier_foot_flickers(tmp_path):
    # a walk of the gait designed for 0.05 m/s: in each double support, each landing's bounce
    # and each brush of a swing foot the heavier foot changes back and forth; the true stance
    # changes once a step, soon after the controller's switch (or just before, when the
    # swing foot lands early), and the footholds alternate, a step length apart
    config = tmp_path / "walk.yaml"
    config.write_text("trajectory:\n  speed_m_s: 0.05\n")
    loaded = load_config(config)
    assert loaded.gait.name == "walk_0.05_m_s"
    switches: list[float] = []  # the controller's, by tick time
    heavier: list[str] = []  # the foot bearing more weight, each tick

    def on_tick(status):
        if status.step_index > len(switches):
            switches.append(status.t_s)
        contacts = parts.robot.sole_contacts()
        heavier.append("left" if contacts.normal_force_n("left") >= contacts.normal_force_n("right") else "right")

    parts = build_trial(loaded, robot_name="mujoco", duration_s=3.0, realtime=False, on_tick=on_tick)
    with parts.robot:
        result = parts.runner.run()
    assert result.metrics["abort_reason"] is None
    assert len(switches) == 4  # 0.7 s steps
    assert sum(a != b for a, b in itertools.pairwise(heavier)) > len(switches)  # what counting the heavier foot counts
    assert result.metrics["steps"] == len(switches)
    footholds = result.footholds
    assert [f.side for f in footholds] == ["right", "left", "right", "left"]
    for foothold, t_s in zip(footholds, switches):
        assert -0.05 <= foothold.t_s - t_s <= 0.2
    steps_m = np.diff([f.x_m for f in footholds])
    np.testing.assert_allclose(steps_m, loaded.gait.step_length_m, atol=0.005)


def test_a_saturated_servo_gives_its_current_limit_times_the_stiffness(robot, clock):
    arm = joint_index("LShoulderPitch")
    stall_nm = robot.options.servo.torque_limit_nm(robot.params.joint("LShoulderPitch"))
    for stiffness in (1.0, 0.5):
        robot.command(stiffness=stiffness, ramp_s=0.0)
        np.testing.assert_allclose(robot.torque_limits_nm()[arm], stiffness * stall_nm)
        here = robot.true_joint_positions()[arm]
        robot.command(("LShoulderPitch",), np.array([here - 1.5]))
        _run(clock, robot, 0.005)  # far from its target: saturated
        assert robot.actuator_torques_nm()[arm] == pytest.approx(-stiffness * stall_nm, rel=1e-6)
        robot.command(("LShoulderPitch",), np.array([here]))
        _run(clock, robot, 0.5)


def test_a_saturated_joint_runs_at_most_at_its_motors_no_load_speed(robot, clock):
    head = joint_index("HeadYaw")
    dof = robot.mj_model.joint("HeadYaw").dofadr[0]
    robot.command(("HeadYaw",), np.array([2.0]))
    speeds = []
    for _ in range(100):
        _run(clock, robot, 0.002)
        speeds.append(robot.mj_data.qvel[dof])
    no_load = joint_motor("HeadYaw").no_load_speed_rad_s
    assert max(speeds) == pytest.approx(no_load, rel=0.05)  # the motor's torque-speed line
    _run(clock, robot, 0.5)
    assert robot.true_joint_positions()[head] == pytest.approx(2.0, abs=0.01)


def test_the_servo_lags_its_target_by_its_time_constant(robot, clock):
    wrist = joint_index("LWristYaw")
    start = robot.true_joint_positions()[wrist]
    robot.command(("LWristYaw",), np.array([start + 0.05]))  # small: unsaturated
    _run(clock, robot, robot.options.servo.time_constant_s)
    moved = robot.true_joint_positions()[wrist] - start
    assert 0.4 < moved / 0.05 < 0.8  # a first-order lag: 63 % after its time constant


def test_dropping_the_stiffness_makes_it_fall_and_it_reports_fallen_once(robot, clock):
    robot.command(stiffness=0.0, ramp_s=0.1)
    _run(clock, robot, 2.0)
    events = robot.events()
    assert [event.kind for event in events] == ["fallen"]
    assert "tilted" in events[0].message
    assert robot.fallen
    _run(clock, robot, 0.5)
    assert robot.events() == []
    robot.stand()
    assert not robot.fallen and robot.events() == []
    state = robot.read()
    assert sum(state.foot_weight_kg) == pytest.approx(robot.mass_kg, rel=0.02)


def test_a_short_closed_loop_trial_runs_with_ground_truth(loaded):
    parts = build_trial(loaded, robot_name="mujoco", duration_s=1.0, realtime=False)
    with parts.robot:
        result = parts.runner.run()
    assert result.metrics["abort_reason"] is None
    assert result.metrics["ground_truth"] is True
    assert parts.robot.info().backend == "mujoco"


def test_without_mujoco_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # an import of it then fails
    with pytest.raises(MissingDependencyError, match=r"nao-lab\[mujoco\]"):
        import_mujoco()


def test_joint_state_reads_the_encoders_resolution(robot):
    state = robot.read()
    assert state.names == JOINT_NAMES
    steps = state.positions_rad / (2 * np.pi / 4096)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)


def _pushed_robot(loaded, clock, push: Push) -> MujocoRobot:
    joints, stance_pose = start_posture(NaoModel(PARAMS), loaded.gait, loaded.xd, loaded.config.initial_error_m, loaded.gait.stance)
    return MujocoRobot(PARAMS, clock, joints, loaded.gait.stance, stance_pose, stand_planner=double_support_stand, pushes=(push,))


def test_a_push_is_a_force_on_the_torso_for_its_duration_reported_once(loaded, clock):
    push = Push(at_s=0.2, impulse_n_s=0.5, direction_rad=np.pi / 2, duration_s=0.1)
    robot = _pushed_robot(loaded, clock, push)
    placed_ns = clock.now_ns()
    torso = robot.mj_model.body("torso").id
    _run(clock, robot, 0.19)
    assert not robot.mj_data.xfrc_applied[torso].any() and robot.events() == []
    y_before = robot.world_state().transform_torso_to_world[1, 3]
    _run(clock, robot, 0.05)  # inside the push
    np.testing.assert_allclose(robot.mj_data.xfrc_applied[torso, :3], (0.0, 5.0, 0.0), atol=1e-12)  # 0.5 N s over 0.1 s
    events = robot.events()
    assert [e.kind for e in events] == ["push"] and "0.5 N s at 90 deg" in events[0].message
    assert events[0].stamp_ns - placed_ns == pytest.approx(0.2e9, abs=1.1e6)  # on the physics step it begins
    _run(clock, robot, 0.1)
    assert not robot.mj_data.xfrc_applied[torso].any() and robot.events() == []
    sway_m = []
    for _ in range(50):
        _run(clock, robot, 0.01)
        sway_m.append(robot.world_state().transform_torso_to_world[1, 3] - y_before)
    assert max(sway_m) > 0.0004 and max(sway_m) > -5 * min(sway_m)  # shoved to its left (on two feet, by the legs' give)
    _run(clock, robot, 2.0)
    assert not robot.fallen  # 0.5 N s: a standing NAO sways and stays up


def test_a_hard_push_topples_the_robot(loaded, clock):
    robot = _pushed_robot(loaded, clock, Push(at_s=0.1, impulse_n_s=6.0, direction_rad=0.0, duration_s=0.1))
    _run(clock, robot, 2.0)
    assert [e.kind for e in robot.events()] == ["push", "fallen"]


def test_bad_pushes_are_refused():
    for bad in ({"at_s": -1.0, "impulse_n_s": 0.5}, {"at_s": 1.0, "impulse_n_s": 0.5, "duration_s": 0.0}, {"at_s": 1.0, "impulse_n_s": -0.5}):
        with pytest.raises(ConfigError, match="push"):
            Push(**bad)
