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
from nao_lab.robot.robot import JointState, Robot, RobotEvent, RobotInfo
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
        backend.set_stiffness(1.0, 0.05)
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
    first = robot.read_joint_state()
    time.sleep(0.03)
    second = robot.read_joint_state()
    for state in (first, second):
        assert isinstance(state, JointState)
        assert state.names == robot.joint_names
        assert state.positions_rad.shape == (len(robot.joint_names),)
        assert np.isfinite(state.positions_rad).all()
        # stamps are on a UTC-based run clock
        assert abs(state.stamp_ns - time.time_ns()) < 5e9
    assert 0.02e9 < second.stamp_ns - first.stamp_ns < 1e9


def test_a_target_is_reached(robot: Robot):
    q0 = robot.read_joint_state().positions_rad
    head = robot.joint_names.index("HeadYaw")
    target = q0[head] + 0.3
    robot.send_joint_targets(("HeadYaw",), np.array([target]))
    assert wait_until(lambda: abs(robot.read_joint_state().positions_rad[head] - target) < READ_TOL_RAD)
    # the other joints held still
    others = np.arange(len(q0)) != head
    np.testing.assert_allclose(robot.read_joint_state().positions_rad[others], q0[others], atol=READ_TOL_RAD)
    robot.send_joint_targets(("HeadYaw",), np.array([q0[head]]))


def test_hip_yaw_pitch_joints_move_as_one_left_wins(robot: Robot):
    names = robot.joint_names
    left, right = names.index("LHipYawPitch"), names.index("RHipYawPitch")
    q0 = robot.read_joint_state().positions_rad
    robot.send_joint_targets(("LHipYawPitch", "RHipYawPitch"), np.array([q0[left] - 0.05, q0[right] + 0.1]))
    assert wait_until(lambda: abs(robot.read_joint_state().positions_rad[left] - (q0[left] - 0.05)) < READ_TOL_RAD)
    state = robot.read_joint_state().positions_rad
    assert state[right] == pytest.approx(state[left], abs=3 * READ_TOL_RAD)
    robot.send_joint_targets(("LHipYawPitch",), np.array([q0[left]]))


def test_targets_beyond_limits_and_nan_targets_are_harmless(robot: Robot):
    names = robot.joint_names
    # an arm joint: bending a stance leg that far would tilt the torso into a fall
    arm, head = names.index("LShoulderRoll"), names.index("HeadPitch")
    q0 = robot.read_joint_state().positions_rad
    robot.send_joint_targets(("LShoulderRoll", "HeadPitch"), np.array([5.0, math.nan]))
    assert wait_until(lambda: robot.read_joint_state().positions_rad[arm] > UPPER["LShoulderRoll"] - 0.05)
    time.sleep(0.2)
    state = robot.read_joint_state().positions_rad
    assert np.isfinite(state).all()
    assert state[arm] <= UPPER["LShoulderRoll"] + READ_TOL_RAD
    assert state[head] == pytest.approx(q0[head], abs=READ_TOL_RAD)
    robot.send_joint_targets(("LShoulderRoll",), np.array([q0[arm]]))
    assert wait_until(lambda: abs(robot.read_joint_state().positions_rad[arm] - q0[arm]) < READ_TOL_RAD)


def test_unknown_joint_names_are_refused(robot: Robot):
    with pytest.raises(UnknownJointError, match="NoSuchJoint"):
        robot.send_joint_targets(("HeadYaw", "NoSuchJoint"), np.zeros(2))


def test_info_and_events(robot: Robot):
    info = robot.info()
    assert isinstance(info, RobotInfo)
    assert info.backend in BACKENDS
    assert info.body_id and info.version
    events = robot.poll_events()
    assert isinstance(events, list) and all(isinstance(e, RobotEvent) for e in events)


def test_close_is_idempotent_and_reconnect_works(make_robot):
    robot = make_robot()
    with robot:
        robot.set_stiffness(1.0, 0.05)
        robot.stand()
        robot.read_joint_state()
    robot.close()
    with robot:
        assert np.isfinite(robot.read_joint_state().positions_rad).all()
