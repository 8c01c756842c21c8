"""The NAOqi backend over the real qi protocol: against `nao-lab fake-naoqi` and another peer."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("qi")

from nao_lab.cli import main
from nao_lab.errors import ConfigError, HotJointError, RobotConnectionError, UnknownJointError
from nao_lab.model.joints import JOINT_NAMES
from nao_lab.model.params import robot_params
from nao_lab.naoqi.backend import NaoqiRobot, make_naoqi_robot
from nao_lab.naoqi.emulator_process import FakeNaoqiControl, FakeNaoqiProcess
from nao_lab.naoqi.services import ReceivedCommand
from nao_lab.naoqi.session import SLOW_CALL_DEADLINE_S
from tests.conftest import naoqi_peer

RATE_HZ = 50.0
PERIOD_S = 1.0 / RATE_HZ
PARAMS = robot_params("V6")
LOWER = {j.name: j.lower_rad for j in PARAMS.joints}
UPPER = {j.name: j.upper_rad for j in PARAMS.joints}
PEER_SCRIPT = Path(__file__).with_name("minimal_almotion_peer.py")


@pytest.fixture(scope="module")
def emulator():
    """One emulator process shared by the tests that leave it standing and cool."""
    with FakeNaoqiProcess() as process:
        yield process


@pytest.fixture()
def control(emulator):
    with FakeNaoqiControl(emulator.url) as client:
        yield client


@pytest.fixture()
def robot(emulator):
    # A generous deadline: these tests share two cores with other suites; the 100 ms default
    # is exercised by the streaming and the deadline tests.
    backend = NaoqiRobot(emulator.url, call_deadline_s=0.5)
    backend.connect()
    yield backend
    backend.close()


def stream(robot: NaoqiRobot, ticks: int, on_tick=None) -> np.ndarray:
    """A trial-like loop: read, compute targets, send, on absolute 50 Hz deadlines.

    The targets wave every joint around the first reading, and every fifth tick carry a
    knee target beyond its limit, a NaN head pitch and unequal HipYawPitch targets.
    """
    q0 = robot.read().positions_rad
    names = robot.joint_names
    knee, head, left_hip, right_hip = (names.index(n) for n in ("LKneePitch", "HeadPitch", "LHipYawPitch", "RHipYawPitch"))
    start_s = time.monotonic()
    targets = q0
    for k in range(ticks):
        if on_tick is not None:
            on_tick(k)
        robot.read()
        targets = q0 + 0.05 * math.sin(2.0 * math.pi * k / 25.0)
        targets[right_hip] = targets[left_hip] - 0.1
        if k % 5 == 0:
            targets[knee] = 3.0
            targets[head] = math.nan
        robot.command(names, targets)
        delay_s = start_s + (k + 1) * PERIOD_S - time.monotonic()
        if delay_s > 0:
            time.sleep(delay_s)
    return targets


def largest_gap_s(commands: list[ReceivedCommand]) -> float:
    """The longest time between two commands' arrivals [s]."""
    return float(np.diff(np.array([c.stamp_ns for c in commands]) * 1e-9).max())


def stream_on_time(robot: NaoqiRobot, ticks: int, received) -> list[ReceivedCommand]:
    """Stream and return what arrived; retry (twice) only when the gap check fails.

    Idle VMs like this one stall now and then (one run in four had a 67 ms stall): a stall of
    the machine passes on a retry, an adapter that blocks or drifts fails every attempt.
    """
    gaps_ms = []
    for _attempt in range(3):
        received(clear=True)
        stream(robot, ticks)
        commands = received()
        check_commands(commands, ticks)
        gaps_ms.append(round(largest_gap_s(commands) * 1000, 1))
        if gaps_ms[-1] <= 3 * PERIOD_S * 1000:
            return commands
    pytest.fail(f"a gap over 3 periods in every attempt: largest gaps {gaps_ms} ms")


def check_commands(commands: list[ReceivedCommand], expected: int) -> None:
    """The acceptance checks on what the peer received, timing aside."""
    assert len(commands) == expected
    gaps_s = np.diff(np.array([c.stamp_ns for c in commands]) * 1e-9)
    assert abs(np.median(gaps_s) - PERIOD_S) < 0.005
    for command in commands:
        assert set(command.names) <= set(JOINT_NAMES)
        assert len(set(command.names)) == len(command.names)
        values = dict(zip(command.names, command.values))
        for name, value in values.items():
            assert math.isfinite(value), name
            assert LOWER[name] <= value <= UPPER[name], (name, value)
        assert values["LHipYawPitch"] == values["RHipYawPitch"]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# ------------------------------------------------------------------ streaming


def test_stream_at_50hz_arrives_on_time_clamped_nan_free_hips_equal(emulator, control):
    robot = NaoqiRobot(emulator.url)  # the product defaults, 100 ms deadline included
    robot.connect()
    robot.command(stiffness=1.0, ramp_s=0.05)
    commands = stream_on_time(robot, 60, control.received_commands)
    robot.close()
    assert all(c.method == "ALMotion.setAngles" and c.fraction == robot.fraction_max_speed for c in commands)
    # HeadPitch's NaN ticks are dropped from the command, never sent
    assert sum("HeadPitch" not in c.names for c in commands) == 12
    assert robot.nan_count % 12 == 0 and robot.clamped_count >= 12
    # the clamped knee target reaches the robot as its upper limit
    assert max(dict(zip(c.names, c.values))["LKneePitch"] for c in commands) == UPPER["LKneePitch"]


def test_latency_of_every_call_is_recorded(robot):
    robot.drain_call_records()
    stream(robot, 20)
    time.sleep(0.05)
    robot.read()  # collects the replies still in flight
    records = robot.drain_call_records()
    methods = [r.method for r in records]
    # a send per tick, and the joints read by one batched ALMemory read (the emulator publishes
    # them), never getAngles. A read per tick where the peer answers within the tick's wait; a
    # tick whose previous read is still on its way uses that one instead of piling up another
    # (one CI run on a busy machine saw 20 reads for the 21 readings), so half is the floor
    assert methods.count("ALMotion.setAngles") == 20
    assert 11 <= methods.count("ALMemory.getListData") <= 22 and "ALMotion.getAngles" not in methods
    # every call measured and answered; how fast is the machine's to say (a busy one answers
    # some past the 20 ms control deadline), within the slow-call deadline
    assert all(r.ok and 0.0 < r.latency_s < SLOW_CALL_DEADLINE_S for r in records)
    summary = robot.latency_summary()["ALMotion.setAngles"]
    assert summary.count >= 20 and summary.failures == 0
    assert 0.0 < summary.median_s <= summary.p95_s <= summary.max_s < SLOW_CALL_DEADLINE_S
    assert robot.drain_call_records() == []


def test_measured_angles_follow_targets_at_the_speed_fraction(robot):
    robot.command(stiffness=1.0, ramp_s=0.05)
    robot.stand()
    q0 = robot.read().positions_rad
    head = JOINT_NAMES.index("HeadYaw")
    target = q0.copy()
    target[head] = q0[head] + 0.4
    start_s = time.monotonic()
    robot.command(JOINT_NAMES, target)
    # non-blocking: the call returns long before the joint can get there
    assert time.monotonic() - start_s < 0.05
    time.sleep(0.06)
    partway = robot.read().positions_rad[head] - q0[head]
    # HeadYaw at fraction 0.4 of 8.27 rad/s covers at most ~0.27 rad in 80 ms
    assert 0.02 < partway < 0.4 * 8.27 * 0.1
    # there by 0.2 s; read until then, as a tick does (a reply later than the tick's wait is the
    # next read's: one busy run's single read after 0.5 s idle got the reading from before it)
    deadline_s = time.monotonic() + 1.0
    reached = robot.read().positions_rad[head]
    while abs(reached - target[head]) > 0.01 and time.monotonic() < deadline_s:
        time.sleep(0.02)
        reached = robot.read().positions_rad[head]
    assert reached == pytest.approx(target[head], abs=0.01)
    robot.command(JOINT_NAMES, q0)


def test_dcm_timed_commands(emulator, control):
    with NaoqiRobot(emulator.url, command_mode="dcm") as robot:
        robot.command(stiffness=1.0, ramp_s=0.05)
        commands = stream_on_time(robot, 30, control.received_commands)
        assert all(c.method == "DCM.setAlias" and c.names == JOINT_NAMES for c in commands)
        head = JOINT_NAMES.index("HeadYaw")
        q0 = robot.read().positions_rad
        target = q0.copy()
        target[head] += 0.3
        robot.command(("HeadYaw",), target[[head]])
        time.sleep(0.4)
        assert robot.read().positions_rad[head] == pytest.approx(target[head], abs=0.01)
        robot.command(("HeadYaw",), q0[[head]])


def test_other_peer_with_documented_almotion_signatures():
    with naoqi_peer(PEER_SCRIPT.name) as url, NaoqiRobot(url) as robot, PeerLogClient(url) as log:
        info = robot.info()
        assert (info.backend, info.body_id, info.battery_percent, info.temperatures_c) == ("naoqi", "unknown", None, {})
        assert not info.emulated, "a NAOqi peer that does not say it is an emulator counts as a NAO"
        robot.command(stiffness=1.0, ramp_s=0.01)
        stream_on_time(robot, 40, log.received_commands)
        assert robot.events() == []
        # that peer's joints jump to their targets: the reading is the last clamped command
        sent = robot.last_sent_targets_rad()
        np.testing.assert_allclose(robot.read().positions_rad, sent, atol=1e-6)
        assert sent[JOINT_NAMES.index("RHipYawPitch")] == sent[JOINT_NAMES.index("LHipYawPitch")]


@pytest.mark.slow
def test_the_rendered_camera_against_a_peer_without_a_physics_world_is_refused_in_one_line(tmp_path):
    # a NAOqi peer that is not the emulator publishes no world: nothing to render, and nothing moved
    with naoqi_peer(PEER_SCRIPT.name) as url:
        argv = [
            "run-trial",
            "--robot",
            "naoqi",
            "--naoqi-url",
            url,
            "--camera",
            "mujoco",
            "--fps",
            "1",
            "--duration",
            "3",
            "--no-dashboard",
            "--output",
            str(tmp_path),
        ]
        result = subprocess.run([sys.executable, "-m", "nao_lab.cli", *argv], capture_output=True, text=True, timeout=300)
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
        error = result.stderr.strip().splitlines()[-1]
        assert "--camera mujoco draws a MuJoCo world, and this robot publishes none" in error and "fake-naoqi --world mujoco" in error
        with PeerLogClient(url) as log:
            assert log.received_commands() == [], "the robot was moved before the refusal"


class PeerLogClient:
    """Reads the minimal peer's PeerLog service as ReceivedCommands."""

    def __init__(self, url: str):
        import qi

        self._session = qi.Session()
        self._session.connect(url)
        self._log = self._session.service("PeerLog")
        self._start = 0

    def received_commands(self, clear: bool = False) -> list[ReceivedCommand]:
        rows = self._log.commands()
        if clear:
            self._start = len(rows)
            return []
        return [ReceivedCommand(int(r[0]), "ALMotion.setAngles", tuple(r[1]), tuple(r[2]), float(r[3])) for r in rows[self._start :]]

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self._session.close()


# ------------------------------------------------------------------ failures


def test_killing_the_emulator_mid_loop_raises_within_half_a_second():
    process = FakeNaoqiProcess()
    process.start()
    robot = NaoqiRobot(process.url)
    robot.connect()
    robot.command(stiffness=1.0, ramp_s=0.01)
    killed_at: list[float] = []

    def kill_at_tick_20(k: int) -> None:
        if k == 20:
            process.kill()
            killed_at.append(time.monotonic())

    try:
        with pytest.raises(RobotConnectionError) as caught:
            stream(robot, 200, on_tick=kill_at_tick_20)
        elapsed_s = time.monotonic() - killed_at[0]
        assert elapsed_s < 0.5
        message = str(caught.value)
        assert process.url in message and "lost" in message
        assert any(e.kind == "link_lost" for e in robot.events())
        # later calls fail at once, with the same reason
        with pytest.raises(RobotConnectionError, match="link to NAOqi is lost"):
            robot.read()
    finally:
        robot.close()
        process.kill()


def test_replies_slower_than_the_deadline_never_block_a_tick_and_abort_after_n(emulator, control):
    robot = NaoqiRobot(emulator.url, max_missed_deadlines=10)  # the default 20 ms deadline
    robot.connect()
    before = robot.read()
    control.set_reply_delay(0.3)  # every reply 300 ms late: a robot that stopped answering
    tick_s = []
    try:
        with pytest.raises(RobotConnectionError, match=r"no reply from NAOqi within the 20 ms deadline for 10 control ticks in a row"):
            for _ in range(20):
                began = time.monotonic()
                robot.request_state()
                robot.read()  # the previous reading when the new one is late
                robot.command(JOINT_NAMES, before.positions_rad)
                tick_s.append(time.monotonic() - began)
                time.sleep(PERIOD_S)
        # no tick waited for a late reply (300 ms): each fits its control period
        assert 9 <= len(tick_s) <= 11 and max(tick_s) < PERIOD_S, tick_s
    finally:
        control.set_reply_delay(0.0)
    time.sleep(0.7)
    # a slow robot is an abort, not a lost link: the safe stop can still be sent
    assert robot.connected
    robot.stand()
    assert robot.read().stamp_ns > before.stamp_ns
    robot.close()


def test_refused_connection_names_the_address():
    url = f"tcp://127.0.0.1:{free_port()}"
    robot = NaoqiRobot(url, connect_timeout_s=1.0)
    start_s = time.monotonic()
    with pytest.raises(RobotConnectionError, match=r"cannot connect to NAOqi") as caught:
        robot.connect()
    assert time.monotonic() - start_s < 1.0
    assert url in str(caught.value) and caught.value.url == url


def test_unroutable_address_fails_within_the_connect_timeout():
    url = "tcp://192.0.2.1:9559"  # TEST-NET-1: never routed
    robot = NaoqiRobot(url, connect_timeout_s=0.5)
    start_s = time.monotonic()
    with pytest.raises(RobotConnectionError) as caught:
        robot.connect()
    assert time.monotonic() - start_s < 0.5 + 0.3
    assert url in str(caught.value)
    assert not robot.connected


def test_calls_before_connect_say_so():
    with pytest.raises(RobotConnectionError, match=r"connect\(\) first"):
        NaoqiRobot().read()


def test_hot_joint_refuses_the_start(robot, control):
    control.set_joint_temperature("LKneePitch", 68.0, 1)
    try:
        robot.drain_call_records()
        with pytest.raises(HotJointError, match=r"joint LKneePitch is hot \(68 deg C") as caught:
            robot.command(stiffness=1.0, ramp_s=0.05)
        assert caught.value.joint == "LKneePitch" and caught.value.state == 1
        with pytest.raises(HotJointError, match="LKneePitch"):
            robot.wake_up()
        # refused before anything moved: no stiffness or wake-up call went out
        assert not any(r.method in ("ALMotion.stiffnessInterpolation", "ALMotion.wakeUp") for r in robot.drain_call_records())
        control.set_joint_temperature("RAnklePitch", 75.0, 3)
        with pytest.raises(HotJointError, match=r"joint RAnklePitch is critically hot .* \(also hot: LKneePitch\)"):
            robot.command(stiffness=1.0, ramp_s=0.05)
        assert robot.info().temperature_states["RAnklePitch"] == 3
        # the background monitor (about 1 Hz, never in a tick) reports each joint turning hot once
        events, waited_until = [], time.monotonic() + 3.0
        while len(events) < 2 and time.monotonic() < waited_until:
            time.sleep(0.1)
            events += robot.events()
        time.sleep(1.2)
        events += robot.events()
        assert {e.kind for e in events} == {"hot_joint"} and len(events) == 2
    finally:
        control.set_joint_temperature("LKneePitch", 35.0, 0)
        control.set_joint_temperature("RAnklePitch", 35.0, 0)
    robot.command(stiffness=1.0, ramp_s=0.05)


def test_fall_manager_events_become_robot_events(robot, control):
    robot.events()
    control.simulate_fall()
    deadline_s = time.monotonic() + 2.0
    kinds: list[str] = []
    while time.monotonic() < deadline_s and not {"falling", "fallen"} <= set(kinds):
        kinds += [e.kind for e in robot.events()]
        time.sleep(0.01)
    # each event arrives once; their order depends on qi's delivery threads
    assert sorted(kinds) == ["fallen", "falling"]
    # like the fall manager, the emulator freed the joints
    assert max(control.stiffnesses()) == 0.0
    robot.stand()
    assert min(control.stiffnesses()) == 1.0
    assert robot.events() == []  # standing up is no new fall


def test_tilting_the_emulated_robot_over_raises_the_fall_events(robot, control):
    robot.command(stiffness=1.0, ramp_s=0.05)
    robot.stand()
    robot.events()
    stance = robot.emulator_world().world_state().stance
    knee = "LAnklePitch" if stance == "left" else "RAnklePitch"  # a bent knee would put the robot on its other foot
    robot.command((knee,), np.array([UPPER[knee]]))
    kinds: list[str] = []
    assert_until = time.monotonic() + 2.0
    while time.monotonic() < assert_until and "fallen" not in kinds:
        kinds += [e.kind for e in robot.events()]
        time.sleep(0.02)
    assert sorted(set(kinds)) == ["fallen", "falling"]
    # the fall stopped the knee before the limit, and the joints are free
    assert robot.read().positions_rad[JOINT_NAMES.index(knee)] < UPPER[knee] - 0.1
    assert max(control.stiffnesses()) == 0.0
    robot.stand()


def test_close_keeps_a_standing_robot_stiff(emulator, control):
    with NaoqiRobot(emulator.url) as robot:
        robot.command(stiffness=1.0, ramp_s=0.05)
        robot.stand()
    assert min(control.stiffnesses()) == 1.0
    robot.close()  # idempotent
    with NaoqiRobot(emulator.url) as robot:
        robot.rest()  # only on request
        assert max(control.stiffnesses()) == 0.0
        robot.wake_up()
        assert min(control.stiffnesses()) == 1.0


def test_info_for_the_trial_metadata(robot):
    info = robot.info()
    assert info.backend == "naoqi"
    assert info.body_id == "NAOLAB-EMULATOR-0001"
    assert info.emulated, "the emulator says it is one (the dashboard shows EMULATOR, not REAL ROBOT)"
    assert "fake-naoqi" in info.version
    assert info.battery_percent == 100.0
    assert set(info.temperatures_c) == set(JOINT_NAMES) == set(info.temperature_states)


def test_world_state_of_the_emulated_robot(robot):
    world = robot.emulator_world().world_state()
    stance_sole = world.transform_sole_to_world(world.stance)
    assert stance_sole[2, 3] == pytest.approx(0.0, abs=1e-9)
    for pose in (world.transform_torso_to_world, world.transform_left_sole_to_world, world.transform_right_sole_to_world):
        np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
        np.testing.assert_array_equal(pose[3], [0, 0, 0, 1])
    # the torso stands above the soles, at a NAO's height
    assert 0.2 < world.transform_torso_to_world[2, 3] < 0.4
    # the stamp is on the shared UTC-based monotonic timeline
    assert abs(world.stamp_ns - time.time_ns()) < 5e9


# ------------------------------------------------------------------ targets and options (no link)


def test_targets_are_sanitized_before_sending():
    robot = NaoqiRobot()
    names, values = robot.sanitize_targets(("RHipYawPitch", "LHipYawPitch", "LKneePitch", "HeadYaw"), np.array([-0.4, 0.2, 9.0, np.nan]))
    assert dict(zip(names, values)) == {"LHipYawPitch": 0.2, "LKneePitch": UPPER["LKneePitch"], "RHipYawPitch": 0.2}
    names, values = robot.sanitize_targets(("RHipYawPitch",), np.array([-2.0]))
    assert dict(zip(names, values)) == {"LHipYawPitch": LOWER["LHipYawPitch"], "RHipYawPitch": LOWER["RHipYawPitch"]}
    # a NaN LHipYawPitch leaves RHipYawPitch's finite value to both
    names, values = robot.sanitize_targets(("LHipYawPitch", "RHipYawPitch"), np.array([np.nan, 0.1]))
    assert dict(zip(names, values)) == {"LHipYawPitch": 0.1, "RHipYawPitch": 0.1}
    with pytest.raises(UnknownJointError, match="LHand"):
        robot.sanitize_targets(("LHand",), np.array([0.5]))
    with pytest.raises(ValueError):
        robot.sanitize_targets(("HeadYaw",), np.zeros(2))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"url": "localhost:9559"}, "naoqi_url"),
        ({"url": "tcp://nao.local:99999"}, "naoqi_url"),
        ({"fraction_max_speed": 0.0}, "naoqi.fraction_max_speed"),
        ({"fraction_max_speed": 1.5}, "naoqi.fraction_max_speed"),
        ({"command_mode": "torque"}, "naoqi.mode"),
        ({"call_deadline_s": 0.0}, "naoqi.call_deadline_s"),
    ],
)
def test_bad_options_are_refused(kwargs, field):
    with pytest.raises(ConfigError) as caught:
        make_naoqi_robot(**kwargs)
    assert caught.value.field == field


# ------------------------------------------------------------------ CLI and the optional SDK


def test_fake_naoqi_cli_bad_port(capsys):
    assert main(["fake-naoqi", "--port", "70000"]) == 2
    err = capsys.readouterr().err
    assert "--port 70000 is out of range 0..65535" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as caught:
        main(["fake-naoqi", "--port", "ninety"])
    assert caught.value.code == 2
    assert "invalid int value: 'ninety'" in capsys.readouterr().err


def test_fake_naoqi_cli_port_in_use(emulator, capsys):
    port = emulator.url.rsplit(":", 1)[1]
    assert main(["fake-naoqi", "--port", port]) == 2
    err = capsys.readouterr().err
    assert "the NAOqi emulator cannot listen" in err and "in use" in err and f"tcp://127.0.0.1:{port}" in err
    assert "Traceback" not in err


def test_fake_naoqi_cli_bad_host(capsys):
    assert main(["fake-naoqi", "--port", "0", "--host", "no-such-host.invalid"]) == 2
    err = capsys.readouterr().err
    assert "cannot listen" in err and "no-such-host.invalid" in err and "Traceback" not in err


def test_without_qi_everything_else_works_and_naoqi_names_the_install():
    script = textwrap.dedent(
        """
        import sys
        sys.modules["qi"] = None  # as if qi were not installed
        import nao_lab, nao_lab.naoqi.backend, nao_lab.naoqi.emulator
        from nao_lab.cli import main
        from nao_lab.errors import MissingDependencyError
        try:
            nao_lab.naoqi.backend.make_naoqi_robot("tcp://127.0.0.1:9559")
        except MissingDependencyError as error:
            print("factory:", error)
        print("cli:", main(["fake-naoqi", "--port", "0"]))
        try:
            main(["--help"])
        except SystemExit as exit:
            print("help:", exit.code)
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert "factory: the optional package 'qi' is not installed; install it with: pip install 'nao-lab[naoqi]'" in result.stdout
    assert "cli: 2" in result.stdout and "help: 0" in result.stdout
    assert "pip install 'nao-lab[naoqi]'" in result.stderr and "Traceback" not in result.stderr
    assert "fake-naoqi" in result.stdout  # listed by --help


def test_a_slow_link_within_the_deadline_is_no_miss(emulator, control):
    """Replies 10 ms late, as over a busy Wi-Fi: later than a tick waits, within the deadline."""
    robot = NaoqiRobot(emulator.url, max_missed_deadlines=3)
    robot.connect()
    control.set_reply_delay(0.010)
    try:
        stamps = []
        for _ in range(40):
            robot.request_state()
            state = robot.read()
            robot.command(JOINT_NAMES, state.positions_rad)
            stamps.append(state.stamp_ns)
            time.sleep(PERIOD_S)
        assert len(set(stamps)) >= 30  # the readings move on, a tick behind at most
    finally:
        control.set_reply_delay(0.0)
        robot.close()
