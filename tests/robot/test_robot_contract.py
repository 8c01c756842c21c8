"""The Robot contract, run on every backend: the kinematic mock, MuJoCo physics and NAOqi (against fake-naoqi).

Each backend runs in real time on a monotonic clock here, so that the same waits apply to all.
Add a backend by adding a case to ``BACKENDS``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from nao_lab.clock import MonotonicClock
from nao_lab.config import load_config
from nao_lab.control.position_controller import start_posture
from nao_lab.errors import UnknownJointError
from nao_lab.model.joints import JOINT_NAMES
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import robot_params
from nao_lab.naoqi.names import BODY_NAMES
from nao_lab.robot.robot import Capabilities, JointState, Robot, RobotEvent, RobotInfo, RobotLink
from nao_lab.robot.standing import check_standing
from nao_lab.trial.mock_robot import double_support_stand, kinematic_mock_at_start

BACKENDS = ("kinematic", "mujoco", "naoqi")
PARAMS = robot_params("V6")
UPPER = {j.name: j.upper_rad for j in PARAMS.joints}
#: Reading tolerance: the mock's encoder noise is 0.1 deg (sigma).
READ_TOL_RAD = 0.01


@pytest.fixture(scope="module")
def naoqi_url():
    pytest.importorskip("qi")
    from nao_lab.naoqi.emulator_process import FakeNaoqiProcess

    with FakeNaoqiProcess() as process:
        yield process.url


@pytest.fixture(params=BACKENDS)
def make_robot(request):
    """A factory of unconnected robots of one backend."""
    if request.param == "kinematic":
        loaded = load_config()
        yield lambda: kinematic_mock_at_start(loaded, MonotonicClock())
    elif request.param == "mujoco":
        pytest.importorskip("mujoco")
        from nao_lab.robot.mujoco_robot import MujocoRobot

        loaded = load_config()
        joints, stance_pose = start_posture(NaoModel(PARAMS), loaded.gait, loaded.xd, loaded.config.initial_error_m, loaded.gait.stance)
        yield lambda: MujocoRobot(PARAMS, MonotonicClock(), joints, loaded.gait.stance, stance_pose, stand_planner=double_support_stand)
    else:
        from nao_lab.naoqi.backend import NaoqiRobot

        url = request.getfixturevalue("naoqi_url")
        # a generous deadline: the suites share two cores; the deadline has its own tests
        yield lambda: NaoqiRobot(url, call_deadline_s=0.5)


@pytest.fixture()
def robot(make_robot):
    with make_robot() as backend:
        backend.command(stiffness=1.0, ramp_s=0.05)
        backend.stand()
        yield backend


def wait_until(condition, timeout_s: float = 1.5) -> bool:
    deadline_s = time.monotonic() + timeout_s
    while time.monotonic() < deadline_s:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def test_joint_names_are_naoqi_names(robot: Robot):
    assert set(JOINT_NAMES) <= set(robot.joint_names) <= set(BODY_NAMES)
    assert len(set(robot.joint_names)) == len(robot.joint_names)


def test_joint_state_is_complete_finite_and_stamped(robot: Robot):
    first = robot.read()
    time.sleep(0.03)
    second = robot.read()
    for state in (first, second):
        assert isinstance(state, JointState)
        assert state.names == robot.joint_names
        assert state.positions_rad.shape == (len(robot.joint_names),)
        assert np.isfinite(state.positions_rad).all()
        # stamps are on a UTC-based run clock
        assert abs(state.stamp_ns - time.time_ns()) < 5e9
    assert 0.02e9 < second.stamp_ns - first.stamp_ns < 1e9


def test_a_target_is_reached(robot: Robot):
    q0 = robot.read().positions_rad
    head = robot.joint_names.index("HeadYaw")
    target = q0[head] + 0.3
    robot.command(("HeadYaw",), np.array([target]))
    assert wait_until(lambda: abs(robot.read().positions_rad[head] - target) < READ_TOL_RAD)
    # the other joints held still
    others = np.arange(len(q0)) != head
    np.testing.assert_allclose(robot.read().positions_rad[others], q0[others], atol=READ_TOL_RAD)
    robot.command(("HeadYaw",), np.array([q0[head]]))


def test_hip_yaw_pitch_joints_move_as_one_left_wins(robot: Robot):
    names = robot.joint_names
    left, right = names.index("LHipYawPitch"), names.index("RHipYawPitch")
    q0 = robot.read().positions_rad
    robot.command(("LHipYawPitch", "RHipYawPitch"), np.array([q0[left] - 0.05, q0[right] + 0.1]))
    assert wait_until(lambda: abs(robot.read().positions_rad[left] - (q0[left] - 0.05)) < READ_TOL_RAD)
    state = robot.read().positions_rad
    assert state[right] == pytest.approx(state[left], abs=3 * READ_TOL_RAD)
    robot.command(("LHipYawPitch",), np.array([q0[left]]))


def test_targets_beyond_limits_and_nan_targets_are_harmless(robot: Robot):
    names = robot.joint_names
    # an arm joint: bending a stance leg that far would tilt the torso into a fall
    arm, head = names.index("LShoulderRoll"), names.index("HeadPitch")
    q0 = robot.read().positions_rad
    robot.command(("LShoulderRoll", "HeadPitch"), np.array([5.0, math.nan]))
    assert wait_until(lambda: robot.read().positions_rad[arm] > UPPER["LShoulderRoll"] - 0.05)
    time.sleep(0.2)
    state = robot.read().positions_rad
    assert np.isfinite(state).all()
    assert state[arm] <= UPPER["LShoulderRoll"] + READ_TOL_RAD
    assert state[head] == pytest.approx(q0[head], abs=READ_TOL_RAD)
    robot.command(("LShoulderRoll",), np.array([q0[arm]]))
    assert wait_until(lambda: abs(robot.read().positions_rad[arm] - q0[arm]) < READ_TOL_RAD)


def test_unknown_joint_names_are_refused(robot: Robot):
    with pytest.raises(UnknownJointError, match="NoSuchJoint"):
        robot.command(("HeadYaw", "NoSuchJoint"), np.zeros(2))


def test_info_and_events(robot: Robot):
    info = robot.info()
    assert isinstance(info, RobotInfo)
    assert info.backend in BACKENDS
    assert info.body_id and info.version
    events = robot.events()
    assert isinstance(events, list) and all(isinstance(e, RobotEvent) for e in events)


def test_close_is_idempotent_and_reconnect_works(make_robot):
    robot = make_robot()
    with robot:
        robot.command(stiffness=1.0, ramp_s=0.05)
        robot.stand()
        robot.read()
    robot.close()
    with robot:
        assert np.isfinite(robot.read().positions_rad).all()


def test_the_seam_is_seven_methods_and_the_link_two_more():
    assert Robot.__abstractmethods__ == {"connect", "close", "read", "command", "stand", "info", "events"}
    assert RobotLink.__abstractmethods__ == {"request_state", "drain_call_records"}


def test_readings_carry_the_declared_sensors(robot: Robot):
    capabilities = robot.capabilities
    assert isinstance(capabilities, Capabilities)
    state = robot.read()
    if capabilities.inertial_unit:
        assert state.torso_angles_rad is not None and np.isfinite(state.torso_angles_rad).all()
    assert state.foot_weight_kg is not None and min(state.foot_weight_kg) >= 0.0
    assert robot.info().landing == capabilities.landing
    # a robot over a link, and only such a robot, offers the link's calls
    assert isinstance(robot, RobotLink) == (robot.info().backend == "naoqi")


def test_the_stiffness_reads_back_as_commanded(robot: Robot):
    assert robot.read().stiffness is None or robot.read().stiffness == pytest.approx(1.0, abs=0.01)
    stiffness = robot.read(stiffness=True).stiffness
    assert stiffness == pytest.approx(1.0, abs=0.01)


def test_the_start_says_what_it_did_and_leaves_the_robot_standing(robot: Robot):
    report = robot.stand(start=True)
    assert report and all(isinstance(line, str) and line for line in report)
    model = NaoModel(PARAMS)
    assert wait_until(lambda: check_standing(model, robot.read(stiffness=True)).standing is True, timeout_s=3.0)


def test_the_safe_stand_says_what_it_did_and_ends_standing(robot: Robot):
    report = robot.stand()
    assert report and all(isinstance(line, str) and line for line in report)
    found = check_standing(NaoModel(PARAMS), robot.read(stiffness=True))
    assert found.standing is True, found.detail
