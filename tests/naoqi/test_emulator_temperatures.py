"""The emulator over the physics NAO publishes its motors' temperatures as NAO does, and the
NAOqi backend refuses a trial on a hot one."""

from __future__ import annotations

import pytest

from nao_lab.clock import MonotonicClock
from nao_lab.config import load_config
from nao_lab.errors import HotJointError
from nao_lab.model.joints import JOINT_NAMES
from nao_lab.naoqi import names
from nao_lab.naoqi.backend import NaoqiRobot
from nao_lab.naoqi.emulator import FakeNaoqi
from nao_lab.trial.mock_robot import stand_init_placement

qi = pytest.importorskip("qi")
pytest.importorskip("mujoco")

from nao_lab.trial.physics_robot import physics_robot  # noqa: E402 - imports mujoco


@pytest.fixture()
def hot_emulator(tmp_path):
    path = tmp_path / "hot.yaml"
    path.write_text("mujoco:\n  motor_initial_c: 75.0\n")
    loaded = load_config(path)
    clock = MonotonicClock()
    joints_rad, stance_pose = stand_init_placement(loaded)
    robot = physics_robot(loaded, clock, 0, joints_rad, loaded.gait.stance, stance_pose)
    emulator = FakeNaoqi(robot, robot, port=0, clock=clock, boot_awake=True)
    emulator.start()
    yield emulator
    emulator.stop()


def test_the_physics_robots_temperatures_are_in_almemory_and_refuse_a_trial(hot_emulator):
    session = qi.Session()
    session.connect(hot_emulator.url)
    try:
        memory = session.service("ALMemory")
        values = memory.getListData([names.joint_temperature_key(n) for n in JOINT_NAMES] + [names.joint_temperature_state_key(n) for n in JOINT_NAMES])
    finally:
        session.close()
    temperatures_c, states = values[: len(JOINT_NAMES)], values[len(JOINT_NAMES) :]
    assert all(70.0 < t < 76.0 for t in temperatures_c), temperatures_c
    assert set(states) == {1}
    # an injected temperature stands in place of the robot's
    hot_emulator.set_joint_temperature("LKneePitch", 40.0, 0)
    robot = NaoqiRobot(hot_emulator.url)
    with robot:
        read_c, read_states = robot.read_temperatures()
        assert read_c["LKneePitch"] == 40.0 and read_states["LKneePitch"] == 0 and read_states["RKneePitch"] == 1
        with pytest.raises(HotJointError, match=r"is hot \(7\d deg C, state 1\)"):
            robot.check_temperatures()
