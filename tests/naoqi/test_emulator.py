"""The NAOqi emulator as a NAO that has just booted, over the real qi protocol on loopback: its
start in StandInit, the body sensors in ALMemory, the fall manager on the inertial unit, slow
replies and a stalled link, one world per client, and what `nao-lab fake-naoqi` prints.

The emulators run as `nao-lab fake-naoqi` child processes (libqi 3.1 can abort a process that
served clients when its interpreter tears down), backed by the as-built kinematic mock with
noise-free encoders, so that a reading is the commanded angle exactly.
"""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytest.importorskip("qi")

import qi

from nao_lab.config import load_config
from nao_lab.model.joints import JOINT_NAMES
from nao_lab.model.params import robot_params
from nao_lab.model.postures import stand_init_joints
from nao_lab.naoqi import names
from nao_lab.naoqi.emulator_clients import established_clients
from nao_lab.naoqi.emulator_process import FakeNaoqiControl, FakeNaoqiProcess
from nao_lab.naoqi.services import CONTROL_SERVICE

MASS_KG = robot_params("V6").total_mass_kg
STAND_INIT = stand_init_joints()
#: StandInit leans the torso forward by the sum of the leg pitch joints.
STAND_INIT_PITCH_RAD = -(
    STAND_INIT[JOINT_NAMES.index("LHipPitch")] + STAND_INIT[JOINT_NAMES.index("LKneePitch")] + STAND_INIT[JOINT_NAMES.index("LAnklePitch")]
)
BODY_KEYS = [*names.TORSO_ANGLE_KEYS, *names.FOOT_WEIGHT_KEYS, names.BATTERY_CHARGE_KEY]
JOINT_KEYS = [names.joint_position_sensor_key(n) for n in JOINT_NAMES]


@pytest.fixture(scope="module")
def config_args(tmp_path_factory):
    """`fake-naoqi` arguments for the default robot as built, its encoders without noise."""
    config = tmp_path_factory.mktemp("emulator") / "exact_encoders.yaml"
    config.write_text(f"gait: {load_config().gait.source}\nmock:\n  encoder_noise_sigma_deg: 0.0\n")
    return ("--config", str(config))


@pytest.fixture(scope="module")
def emulator(config_args):
    with FakeNaoqiProcess(extra_args=config_args) as process:
        yield process


class Clients:
    """qi sessions of one test; closing waits until the emulator has seen every client leave
    (and so has reset its world, if they used it)."""

    def __init__(self, emulator: FakeNaoqiProcess):
        self.emulator = emulator
        self._sessions: list = []
        self._controls: list[FakeNaoqiControl] = []

    def session(self):
        session = qi.Session()
        session.connect(self.emulator.url)
        self._sessions.append(session)
        return session

    def control(self) -> FakeNaoqiControl:
        control = FakeNaoqiControl(self.emulator.url)
        self._controls.append(control)
        return control

    def close(self) -> None:
        for session in self._sessions:
            session.close()
        for control in self._controls:
            control.close()
        self._sessions, self._controls = [], []
        assert wait_until(lambda: self.emulator.output.count("client connected") == self.emulator.output.count("client disconnected"))


@pytest.fixture()
def clients(emulator):
    group = Clients(emulator)
    yield group
    group.close()


def wait_until(condition, timeout_s: float = 5.0, period_s: float = 0.02) -> bool:
    deadline_s = time.monotonic() + timeout_s
    while time.monotonic() < deadline_s:
        if condition():
            return True
        time.sleep(period_s)
    return bool(condition())


# ------------------------------------------------------------------ the boot


def test_it_boots_like_a_nao_in_stand_init(clients):
    session = clients.session()
    motion, memory = session.service("ALMotion"), session.service("ALMemory")
    posture, life = session.service("ALRobotPosture"), session.service("ALAutonomousLife")
    np.testing.assert_allclose(motion.getAngles(list(JOINT_NAMES), True), STAND_INIT, atol=1e-3)
    np.testing.assert_allclose(motion.getAngles(list(JOINT_NAMES), False), STAND_INIT, atol=1e-3)
    assert max(motion.getStiffnesses("Body")) == 0.0 and not motion.robotIsWakeUp()  # NAO boots free
    assert motion.getFallManagerEnabled() is True
    assert life.getState() == "solitary"
    assert (posture.getPosture(), posture.getPostureFamily()) == ("StandInit", "Standing")
    # ALMemory has every sensor, in one call
    values = memory.getListData(JOINT_KEYS + BODY_KEYS)
    np.testing.assert_allclose(values[: len(JOINT_KEYS)], STAND_INIT, atol=1e-3)
    angle_x, angle_y, left_kg, right_kg, battery = values[len(JOINT_KEYS) :]
    # the robot as built leans a little on its shorter leg, so that both soles touch the floor
    assert abs(angle_x) < math.radians(4.0) and angle_y == pytest.approx(STAND_INIT_PITCH_RAD, abs=math.radians(1.5))
    assert left_kg > 1.0 and right_kg > 1.0 and left_kg + right_kg == pytest.approx(MASS_KG, rel=0.05)
    assert battery == 1.0
    assert memory.getData(names.TORSO_ANGLE_KEYS[1]) == pytest.approx(angle_y, abs=1e-6)
    # both soles flat on the floor, side by side at hip width
    world = session.service("NaoLabWorld").worldState()
    for sole in (world["left_sole"], world["right_sole"]):
        pose = np.array(sole).reshape(4, 4)
        assert abs(pose[2, 3]) < 1e-6 and pose[2, 2] > math.cos(math.radians(4.0))
    assert np.array(world["left_sole"]).reshape(4, 4)[1, 3] - np.array(world["right_sole"]).reshape(4, 4)[1, 3] == pytest.approx(0.1, abs=0.005)


def test_wake_up_and_the_stand_init_posture(clients):
    session = clients.session()
    motion, posture, life = session.service("ALMotion"), session.service("ALRobotPosture"), session.service("ALAutonomousLife")
    life.setState("disabled")
    assert life.getState() == "disabled"
    motion.wakeUp()
    assert min(motion.getStiffnesses(list(JOINT_NAMES))) == 1.0 and motion.robotIsWakeUp()
    motion.setAngles("HeadYaw", 0.5, 1.0)
    assert wait_until(lambda: motion.getAngles("HeadYaw", True)[0] > 0.49)
    assert (posture.getPosture(), posture.getPostureFamily()) == ("Unknown", "Standing")  # standing, not in StandInit
    assert posture.goToPosture("StandInit", 1.0) is True
    np.testing.assert_allclose(motion.getAngles(list(JOINT_NAMES), True), STAND_INIT, atol=0.01)
    assert posture.getPosture() == "StandInit"
    assert posture.goToPosture("Stand", 0.5) is True  # the emulator's Stand is StandInit
    assert posture.goToPosture("Crouch", 0.5) is False


# ------------------------------------------------------------------ falls


def test_the_inertial_unit_follows_a_tip_over_and_the_fall_manager_reacts(clients):
    session = clients.session()
    motion, memory, posture = session.service("ALMotion"), session.service("ALMemory"), session.service("ALRobotPosture")
    falls: list[float] = []
    subscriber = memory.subscriber("robotHasFallen")
    link = subscriber.signal.connect(lambda value: falls.append(value))
    try:
        motion.wakeUp()
        clients.control().tip_over(1.0)  # rad/s, forward about the stance sole's toe
        pitches = []
        began_s = time.monotonic()
        while time.monotonic() - began_s < 2.0 and (not pitches or pitches[-1] < math.radians(60.0)):
            pitches.append(memory.getListData(BODY_KEYS)[1])
            time.sleep(0.05)
        assert pitches[-1] > math.radians(60.0) and time.monotonic() - began_s < 1.5
        assert np.all(np.diff(pitches) >= 0.0)
        # the fall manager saw the tilt pass its 50 deg: the event, and the joints freed
        assert wait_until(lambda: 1.0 in falls, 1.0)
        assert memory.getData("robotHasFallen") == 1.0
        assert max(motion.getStiffnesses(list(JOINT_NAMES))) == 0.0
        assert (posture.getPosture(), posture.getPostureFamily()) == ("Unknown", "Unknown")
        # the ground truth shows it
        torso = np.array(session.service("NaoLabWorld").worldState()["torso"]).reshape(4, 4)
        assert math.degrees(math.acos(torso[2, 2])) > 60.0
    finally:
        subscriber.signal.disconnect(link)


def test_a_fall_manager_turned_off_does_not_react(clients):
    session = clients.session()
    motion, memory = session.service("ALMotion"), session.service("ALMemory")
    motion.wakeUp()
    motion.setFallManagerEnabled(False)
    assert motion.getFallManagerEnabled() is False
    clients.control().tip_over(2.0)
    assert wait_until(lambda: memory.getData(names.TORSO_ANGLE_KEYS[1]) > math.radians(70.0), 2.0)
    time.sleep(0.1)
    assert memory.getData("robotHasFallen") == 0.0
    assert min(motion.getStiffnesses(list(JOINT_NAMES))) == 1.0


# ------------------------------------------------------------------ a slow link


def test_one_delayed_reply_holds_back_no_other_call(clients):
    # qi answers a reply the emulator delays later, while the other calls of this session and
    # of another are answered at once: the delay holds no qi thread (see the services module)
    first, second = clients.session(), clients.session()
    motion, memory, other_memory = first.service("ALMotion"), first.service("ALMemory"), second.service("ALMemory")
    clients.control().delay_next_replies(0.3, 1)
    began_s = time.perf_counter()
    slow = motion.getAngles(list(JOINT_NAMES), True, _async=True)
    fast_s = []
    for service in (memory, other_memory, memory, other_memory, memory):
        start_s = time.perf_counter()
        service.getListData(BODY_KEYS)
        fast_s.append(time.perf_counter() - start_s)
    assert max(fast_s) < 0.1 and not slow.isFinished()
    np.testing.assert_allclose(slow.value(), STAND_INIT, atol=1e-3)
    assert 0.29 < time.perf_counter() - began_s < 0.6
    start_s = time.perf_counter()
    motion.getAngles("HeadYaw", True)  # only the next reply was delayed
    assert time.perf_counter() - start_s < 0.1


def test_a_stalled_link_answers_nothing_until_the_stall_ends(clients):
    session = clients.session()
    motion, memory = session.service("ALMotion"), session.service("ALMemory")
    control = clients.control()
    control.stall(0.5)
    began_s = time.perf_counter()
    calls = [memory.getListData(BODY_KEYS, _async=True), motion.setAngles("HeadYaw", 0.0, 0.1, _async=True), motion.getAngles("HeadYaw", True, _async=True)]
    time.sleep(0.3)
    assert not any(call.isFinished() for call in calls)
    assert control.stiffnesses()  # the control service is not part of the link
    for call in calls:
        call.value(2000)
    assert 0.45 < time.perf_counter() - began_s < 0.9
    start_s = time.perf_counter()
    memory.getListData(BODY_KEYS)
    assert time.perf_counter() - start_s < 0.1


# ------------------------------------------------------------------ one world per client


def _move_the_head(session) -> None:
    motion = session.service("ALMotion")
    session.service("ALAutonomousLife").setState("disabled")
    motion.wakeUp()
    motion.setAngles("HeadYaw", 0.5, 1.0)
    assert wait_until(lambda: motion.getAngles("HeadYaw", True)[0] > 0.49)


def test_the_world_is_reset_to_stand_init_when_the_last_client_leaves(emulator, clients):
    resets = emulator.output.count("world reset to StandInit")
    _move_the_head(clients.session())
    clients.close()
    assert emulator.output.count("world reset to StandInit") == resets + 1
    session = clients.session()
    motion = session.service("ALMotion")
    np.testing.assert_allclose(motion.getAngles(list(JOINT_NAMES), True), STAND_INIT, atol=1e-3)
    assert max(motion.getStiffnesses("Body")) == 0.0 and motion.getFallManagerEnabled() is True
    assert session.service("ALAutonomousLife").getState() == "solitary"
    # a client that only looks leaves the world as it is
    clients.close()
    assert emulator.output.count("world reset to StandInit") == resets + 1


def test_keep_world_keeps_the_robot_as_the_last_client_left_it(config_args):
    with FakeNaoqiProcess(extra_args=config_args, keep_world=True) as emulator:
        assert "in StandInit; the world is kept between clients" in emulator.output
        clients = Clients(emulator)
        _move_the_head(clients.session())
        clients.close()
        assert "world kept (--keep-world)" in emulator.output and "world reset" not in emulator.output
        motion = clients.session().service("ALMotion")
        assert motion.getAngles("HeadYaw", True)[0] > 0.49 and min(motion.getStiffnesses(list(JOINT_NAMES))) == 1.0
        clients.close()


def test_an_emulator_whose_starter_is_killed_ends_with_it():
    # A test run killed at once (SIGKILL: no finalizer runs) must leave no emulator behind
    # using the CPU of the runs after it.
    starter = textwrap.dedent(
        """
        import time
        from nao_lab.naoqi.emulator_process import FakeNaoqiProcess
        process = FakeNaoqiProcess(keep_world=True)
        process.start()
        print(process.pid, flush=True)
        time.sleep(600)
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", starter], stdout=subprocess.PIPE, text=True)
    try:
        emulator_pid = int(parent.stdout.readline())
        assert _alive(emulator_pid)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        assert wait_until(lambda: not _alive(emulator_pid), timeout_s=10.0), "the emulator outlived its starter"
    finally:
        parent.kill()


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, ended but not yet reaped by init, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_fake_naoqi_prints_its_start_and_every_client(emulator, clients):
    port = emulator.url.rsplit(":", 1)[1]
    assert f"fake NAOqi listening on tcp://127.0.0.1:{port} (kinematic mock robot in StandInit; Ctrl-C stops)" in emulator.output
    before = emulator.output.count("client connected")
    session = clients.session()
    local_port = _client_port(emulator, before)
    session.service("ALMotion").getAngles("HeadYaw", True)  # a look, no command
    clients.close()
    assert f"client connected from 127.0.0.1:{local_port}\n" in emulator.output
    assert f"client disconnected from 127.0.0.1:{local_port}\n" in emulator.output  # no command: no reset
    before = emulator.output.count("client connected")
    session = clients.session()
    local_port = _client_port(emulator, before)
    session.service("ALMotion").setAngles("HeadYaw", 0.1, 0.5)
    clients.close()
    assert f"client disconnected from 127.0.0.1:{local_port}; world reset to StandInit\n" in emulator.output


def _client_port(emulator: FakeNaoqiProcess, before: int) -> int:
    """The port of the client that made the emulator's connection number ``before + 1``."""
    assert wait_until(lambda: emulator.output.count("client connected") > before)
    lines = [line for line in emulator.output.splitlines() if line.startswith("client connected from ")]
    return int(lines[before].rsplit(":", 1)[1])


def test_established_clients_are_the_connections_to_the_port():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        assert established_clients(port) == set()
        with socket.create_connection(("127.0.0.1", port)) as client:
            accepted, _ = server.accept()
            with accepted:
                assert established_clients(port) == {f"127.0.0.1:{client.getsockname()[1]}"}
    assert CONTROL_SERVICE == "NaoLabEmulator"
