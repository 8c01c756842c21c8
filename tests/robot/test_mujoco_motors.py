"""The physics NAO's motors: the config's current limit at the MuJoCo joints, the motors'
temperatures, a hot motor's torque and a hot robot's refused start."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.clock import SimClock
from nao_lab.config import load_config
from nao_lab.control.position_controller import start_posture
from nao_lab.errors import HotJointError
from nao_lab.log import schemas
from nao_lab.model.joints import JOINT_NAMES, joint_index
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import AMBIENT_TEMPERATURE_C, joint_motor, robot_params
from nao_lab.trial.factory import build_trial

pytest.importorskip("mujoco")

from nao_lab.trial.physics_robot import physics_robot

NOMINAL = robot_params("V6")
LEGS = {"LHipRoll": (13.0845, 3.348), "LAnkleRoll": (13.0845, 3.348), "RKneePitch": (8.5053, 3.0226), "LHipPitch": (8.5053, 3.023)}


def _loaded(tmp_path, text: str):
    path = tmp_path / "motors.yaml"
    path.write_text(text)
    return load_config(path)


def _robot(loaded):
    joints, stance_pose = start_posture(NaoModel(NOMINAL), loaded.gait, loaded.xd, loaded.config.initial_error_m, loaded.gait.stance)
    clock = SimClock()
    return physics_robot(loaded, clock, 0, joints, loaded.gait.stance, stance_pose), clock


def _run(clock, robot, seconds: float) -> None:
    clock.sleep_until_ns(clock.now_ns() + int(seconds * 1e9))
    robot.read()


def test_the_default_current_limits_are_the_urdf_efforts(tmp_path):
    assert load_config().config.mujoco.servo_torque_limit == "rated"
    robot, _ = _robot(_loaded(tmp_path, "mujoco:\n  servo_torque_limit: rated\n"))
    limits = robot.torque_limits_nm()
    for joint, (_stall_nm, rated_nm) in LEGS.items():
        assert limits[joint_index(joint)] == pytest.approx(rated_nm)
        assert robot.mj_model.jnt_actfrcrange[robot.mj_model.joint(joint).id, 1] == pytest.approx(rated_nm)


@pytest.mark.parametrize("efficiency", [0.7, 0.8])
def test_stall_limits_are_the_stall_torques_through_the_gearbox(tmp_path, efficiency):
    robot, _ = _robot(_loaded(tmp_path, f"mujoco:\n  servo_torque_limit: stall\n  gearbox_efficiency: {efficiency}\n"))
    limits = robot.torque_limits_nm()
    for joint, (stall_nm, _rated_nm) in LEGS.items():
        assert limits[joint_index(joint)] == pytest.approx(efficiency * stall_nm, abs=1e-3)
        # the servo saturates at the full voltage's stall torque, the back-EMF damper is its line
        servo = robot.mj_model.actuator(joint)
        assert servo.forcerange[1] == pytest.approx(efficiency * stall_nm, abs=1e-3)
        damper = robot.mj_model.actuator(joint + "_back_emf")
        assert -damper.gainprm[2] == pytest.approx(efficiency * stall_nm / joint_motor(joint).no_load_speed_rad_s, rel=1e-4)


def test_a_saturated_motor_heats_and_cools_when_its_driver_is_off(tmp_path):
    robot, clock = _robot(_loaded(tmp_path, "{}\n"))
    arm, head = joint_index("LShoulderPitch"), joint_index("HeadYaw")
    state = robot.read()
    np.testing.assert_allclose(state.temperatures_c, AMBIENT_TEMPERATURE_C, atol=0.5)
    here = robot.true_joint_positions()[arm]
    # a stop just below the arm, and a target beyond it: the motor pushes at its current limit
    robot.mj_model.jnt_range[robot.mj_model.joint("LShoulderPitch").id] = (here - 0.05, here + 0.05)
    robot.command(("LShoulderPitch",), np.array([here - 1.0]))
    _run(clock, robot, 2.0)
    limit_nm = robot.torque_limits_nm()[arm]
    assert abs(robot.actuator_torques_nm()[arm]) == pytest.approx(limit_nm, rel=1e-3)
    heated = np.array(robot.read().temperatures_c)
    assert heated[arm] > AMBIENT_TEMPERATURE_C + 5.0 and heated[head] < AMBIENT_TEMPERATURE_C + 0.5
    temperatures_c, states = robot.joint_temperatures()
    assert temperatures_c["LShoulderPitch"] == pytest.approx(heated[arm]) and states["LShoulderPitch"] == 0
    assert temperatures_c["RHipYawPitch"] == temperatures_c["LHipYawPitch"]  # one motor
    robot.command(stiffness=0.0, ramp_s=0.0)
    _run(clock, robot, 2.0)
    assert AMBIENT_TEMPERATURE_C < robot.read().temperatures_c[arm] < heated[arm]
    # the log carries them
    message = schemas.joint_states(robot.read())
    assert len(message["temperatures_c"]) == len(JOINT_NAMES)


def test_a_hot_robot_has_weaker_joints_reports_them_and_refuses_to_start(tmp_path):
    loaded = _loaded(tmp_path, "mujoco:\n  motor_initial_c: 75.0\n")
    robot, _ = _robot(loaded)
    # 'hot': the current limit falls from 1 at 70 deg C to 0.7 at 80
    assert robot.torque_limits_nm()[joint_index("LHipRoll")] == pytest.approx(0.85 * 3.348, rel=1e-3)
    events = [e for e in robot.events() if e.kind == "hot_joint"]
    assert any(e.message.startswith("joint LHipRoll is hot (75 deg C") for e in events)
    _temperatures, states = robot.joint_temperatures()
    assert set(states.values()) == {1}
    with pytest.raises(HotJointError, match=r"is hot \(75 deg C, state 1\); let the robot rest"):
        robot.stand(start=True)
    assert robot.info().temperature_states["LKneePitch"] == 1
    # cooled down, it starts with its full current limits
    robot.set_motor_temperatures(40.0)
    assert robot.stand(start=True)[0] == "joint temperatures: all regular (hottest HeadYaw 40 deg C)"
    assert robot.torque_limits_nm()[joint_index("LHipRoll")] == pytest.approx(3.348)


def test_run_trial_refuses_a_hot_physics_robot(tmp_path):
    parts = build_trial(_loaded(tmp_path, "mujoco:\n  motor_initial_c: 85.0\n"), robot_name="mujoco", duration_s=1.0, realtime=False)
    with parts.robot, parts.vision:
        with pytest.raises(HotJointError, match="very hot"):
            parts.runner.start_up()
        assert parts.runner.phases.current == "refused"
