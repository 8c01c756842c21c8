"""Every fault ends with the robot standing, or says that it could not.

Each test injects one fault into a real trial (the CLI over the NAOqi emulator, whose robot
is then read over qi as a peer would; or the runner on the kinematic mock, whose world is
read afterwards) and asserts the exit code, the reason, that the log opens with the indexed
reader, and the robot's end state from the robot's side. Events are matched by their exact
names.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from nao_lab.config import load_config
from nao_lab.log.recorder import Recorder
from nao_lab.trial.factory import build_trial
from nao_lab.trial.outcome import STOP_CONFIRMED_EVENT, STOP_UNKNOWN_EVENT
from tests.conftest import assert_stands, stop_events

pytest.importorskip("qi")

from nao_lab.naoqi.backend import make_naoqi_robot
from nao_lab.naoqi.emulator_process import FakeNaoqiProcess


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def _process_named(parent: int, name: str, timeout_s: float = 60.0) -> int:
    """The pid of the child of ``parent`` whose /proc comm is ``name``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for child in _children(parent):
            try:
                if Path(f"/proc/{child}/comm").read_text().strip() == name:
                    return child
            except OSError:
                continue
        time.sleep(0.1)
    raise AssertionError(f"no process {name} under {parent}")


def _indexed_messages(path: Path) -> int:
    """Messages the indexed reader finds (it needs the summary: a cut file fails here)."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None, "the log has no summary"
        return sum(1 for _ in reader.iter_messages())


def _wait_walking(log_dir: Path, process: subprocess.Popen, timeout_s: float = 90.0) -> None:
    """Until the trial walks (its log holds the walk phase's first ticks)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()[1]
        logs = list(log_dir.glob("*.mcap"))
        if logs and logs[0].stat().st_size > 400_000:
            return
        time.sleep(0.1)
    raise AssertionError("the trial did not start walking")


def _trial_with_fault(url: str, log_dir: Path, fault, *extra: str) -> tuple[int, dict, str]:
    """A 20 s trial over the emulator; ``fault(process)`` once it walks. Its exit code,
    its --json summary and its stderr."""
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nao_lab.cli",
            "run-trial",
            "--robot",
            "naoqi",
            "--naoqi-url",
            url,
            "--output",
            str(log_dir),
            "--duration",
            "20",
            "--json",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_walking(log_dir, process)
        fault(process)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    return process.returncode, json.loads(stdout), stderr  # the summary is printed whatever happened


def _kill_child(name: str):
    return lambda process: os.kill(_process_named(process.pid, name), signal.SIGKILL)


def _robot_over_qi(url: str):
    """What a peer reads of the emulated robot after the trial: its world and its stiffness."""
    robot = make_naoqi_robot(url, monitor_period_s=0.0)
    robot.connect()
    try:
        return robot.emulator_world().world_state(), robot.read_stiffness()
    finally:
        robot.close()


def _assert_emulated_robot_stands(url: str) -> None:
    world, stiffness = _robot_over_qi(url)
    assert_stands(world)
    assert stiffness == pytest.approx(1.0)


@pytest.fixture
def emulator():
    with FakeNaoqiProcess(keep_world=True) as running:
        yield running


def test_a_killed_log_writer_ends_with_the_robot_standing_and_the_log_recovered(emulator, tmp_path):
    code, metrics, stderr = _trial_with_fault(emulator.url, tmp_path, _kill_child("nao-lab-writer"), "--no-dashboard")
    assert code == 1, stderr
    assert metrics["abort_reason"] == "log_failed" and "writer" in metrics["abort_message"]
    assert metrics["stop_confirmed"] is True
    assert "Traceback" not in stderr and "recovered in place" in stderr
    assert _indexed_messages(Path(metrics["log_path"])) > 300
    _assert_emulated_robot_stands(emulator.url)


@pytest.mark.parametrize(
    ("child", "reason", "extra"), [("nao-lab-dash", "dashboard_lost", ("--dashboard-port", "0")), ("nao-lab-vision", "camera_failed", ("--no-dashboard",))]
)
@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
def test_a_killed_helper_process_ends_the_trial_with_a_safe_stop(emulator, tmp_path, child, reason, extra):
    code, metrics, stderr = _trial_with_fault(emulator.url, tmp_path, _kill_child(child), *extra)
    assert code == 1, stderr
    assert metrics["abort_reason"] == reason and metrics["stop_confirmed"] is True
    assert stop_events(metrics["log_path"]) == [STOP_CONFIRMED_EVENT]
    assert _indexed_messages(Path(metrics["log_path"])) > 300
    _assert_emulated_robot_stands(emulator.url)


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
def test_a_lost_robot_link_says_the_robots_state_is_unknown(tmp_path):
    with FakeNaoqiProcess() as emulator:
        code, metrics, stderr = _trial_with_fault(emulator.url, tmp_path, lambda _process: emulator.kill(), "--no-dashboard")
    assert code == 1
    assert metrics["abort_reason"] == "robot_link_lost" and metrics["stop_confirmed"] is None
    last_line = stderr.strip().splitlines()[-1]
    assert "safe stop failed: robot link lost" in last_line and "the robot's state is unknown" in last_line
    assert "stopped safely" not in stderr
    assert stop_events(metrics["log_path"]) == [STOP_UNKNOWN_EVENT]
    assert _indexed_messages(Path(metrics["log_path"])) > 300


def _signals(*numbers: int, gap_s: float):
    def send(process: subprocess.Popen) -> None:
        for number in numbers:
            process.send_signal(number)
            time.sleep(gap_s)

    return send


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
def test_more_signals_during_the_stop_do_not_interrupt_it(emulator, tmp_path):
    # the second and third arrive while ALRobotPosture takes the robot to StandInit
    code, metrics, stderr = _trial_with_fault(emulator.url, tmp_path, _signals(signal.SIGINT, signal.SIGTERM, gap_s=0.3), "--no-dashboard")
    assert code == 130, stderr
    assert metrics["abort_reason"] == "interrupted" and metrics["stop_confirmed"] is True
    assert "will not be interrupted" in stderr and "Traceback" not in stderr
    assert stop_events(metrics["log_path"]) == [STOP_CONFIRMED_EVENT]
    _assert_emulated_robot_stands(emulator.url)


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
def test_three_quick_sigints_skip_only_the_wait_for_the_final_posture(emulator, tmp_path):
    code, metrics, stderr = _trial_with_fault(emulator.url, tmp_path, _signals(signal.SIGINT, signal.SIGINT, signal.SIGINT, gap_s=0.2), "--no-dashboard")
    assert code == 1  # the stand was not confirmed: said, not hidden
    assert metrics["abort_reason"] == "interrupted" and metrics["stop_confirmed"] is None
    assert "skipping the wait for the final posture" in stderr
    assert stop_events(metrics["log_path"]) == [STOP_UNKNOWN_EVENT]
    # the command that stops the walk was sent all the same: the emulator brings it to a stand
    time.sleep(2.0)
    world, _ = _robot_over_qi(emulator.url)
    assert_stands(world)


# ---------------------------------------------------------------------------------------- the mock


def _run_mock(tmp_path: Path, parts, during=None) -> tuple:
    path = tmp_path / "trial.mcap"
    with parts.robot, parts.vision:
        recorder = Recorder(path, metadata=parts.metadata, attachments=parts.attachments)
        parts.runner.recorder = recorder
        if during is not None:
            during(recorder)
        try:
            result = parts.runner.run()
        finally:
            try:
                recorder.close()
            except Exception:
                pass
    return result, path


def test_a_full_disk_mid_trial_stops_before_it_is_full(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=48m", "tmpfs", str(disk)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        parts = build_trial(load_config(), duration_s=20.0, realtime=False)

        def fill_after_a_while(recorder):
            def fill():
                time.sleep(3.0)
                with open(disk / "filler", "wb") as stream:
                    # all but 12 MiB: the log's own next seconds would fill it
                    # (at most the tmpfs's 48 MiB: a thread that outlives the test must not
                    # fill the disk under it once it is unmounted)
                    free = min(os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize, 48 * 1024 * 1024)
                    stream.write(b"\0" * max(free - 12 * 1024 * 1024, 0))

            threading.Thread(target=fill, daemon=True).start()

        result, path = _run_mock(disk, parts, fill_after_a_while)
        assert result.abort is not None and result.abort.reason == "disk_low", result.abort
        assert result.stop.standing is True
        assert_stands(parts.robot.world_state())
        assert _indexed_messages(path) > 100
        assert stop_events(path) == [STOP_CONFIRMED_EVENT]
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_stalled_walk_is_a_failure(tmp_path):
    parts = build_trial(load_config(), duration_s=20.0, realtime=False)
    robot = parts.robot
    original = robot.command
    frozen = {}

    def stuck_servos(names=(), positions=(), **stiffness):  # after 3 s the legs stop following: the walk stands still
        if robot.world_state().stamp_ns - parts.runner.clock.start_ns > 3e9:
            positions = frozen.setdefault("q", positions)
        original(names, positions, **stiffness)

    robot.command = stuck_servos
    result, path = _run_mock(tmp_path, parts)
    assert result.abort is not None and result.abort.reason == "stalled"
    assert result.metrics["duration_s"] < 3.0 + parts.runner.settings.max_step_gap_s + 0.5
    assert result.stop.standing is True
    assert_stands(robot.world_state())


def test_a_disk_without_room_for_the_trial_refuses_it_before_anything_moves(tmp_path, capsys):
    from nao_lab.cli import main

    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(disk)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        code = main(["run-trial", "--fast", "--no-dashboard", "--output", str(disk)])
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)
    err = capsys.readouterr().err
    assert code == 2
    assert "MiB free" in err and "--output" in err and "Traceback" not in err


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
def test_a_trial_killed_mid_step_leaves_the_next_start_standing(emulator, tmp_path):
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nao_lab.cli",
            "run-trial",
            "--robot",
            "naoqi",
            "--naoqi-url",
            emulator.url,
            "--output",
            str(tmp_path / "first"),
            "--duration",
            "20",
            "--no-dashboard",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    peer = make_naoqi_robot(emulator.url, monitor_period_s=0.0)
    peer.connect()
    try:
        world = peer.emulator_world()
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # until a foot is in the air, then the trial dies with everything it started
            state = world.world_state()
            if max(state.transform_sole_to_world(side)[2, 3] for side in ("left", "right")) > 0.012:
                os.killpg(process.pid, signal.SIGKILL)
                break
            time.sleep(0.02)
        process.wait(timeout=10)
        time.sleep(0.5)
        lifted_m = max(world.world_state().transform_sole_to_world(side)[2, 3] for side in ("left", "right"))
    finally:
        peer.close()
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert lifted_m > 0.005, "the robot was not left mid-step"
    second = subprocess.run(
        [
            sys.executable,
            "-m",
            "nao_lab.cli",
            "run-trial",
            "--robot",
            "naoqi",
            "--naoqi-url",
            emulator.url,
            "--output",
            str(tmp_path / "second"),
            "--duration",
            "3",
            "--no-dashboard",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert second.returncode == 0, second.stderr
    metrics = json.loads(second.stdout)
    from nao_lab.log.reader import read_log

    starts = [m.message["message"] for m in read_log(metrics["log_path"]).messages if m.topic == "/trial/events" and m.message["name"] == "nao_lab.trial.start"]
    # the emulator's wakeUp stands the robot up itself; the check after it reads its sensors
    assert any(e.startswith(("start: standing already: both soles down", "start: now standing")) for e in starts), starts
    world, stiffness = _robot_over_qi(emulator.url)
    assert_stands(world)


def test_a_robot_with_a_foot_in_the_air_goes_to_its_stand_before_the_move(tmp_path):
    """A robot whose wake-up leaves the posture as it is (the kinematic mock, as a NAO that is
    awake already), left with a foot in the air: the start stands it up first."""
    from nao_lab.model.joints import JOINT_NAMES

    parts = build_trial(load_config(), duration_s=2.0, realtime=False)
    robot, clock = parts.robot, parts.runner.clock
    swing = "left" if parts.runner.controller.stance == "right" else "right"
    prefix = "L" if swing == "left" else "R"
    with robot, parts.vision:
        q = robot.read().positions_rad.copy()
        for joint, delta in (("HipPitch", -0.35), ("KneePitch", 0.7), ("AnklePitch", -0.35)):
            q[JOINT_NAMES.index(prefix + joint)] += delta
        robot.command(robot.joint_names, q)
        clock.sleep_until_ns(clock.now_ns() + 1_000_000_000)
        assert robot.world_state().transform_sole_to_world(swing)[2, 3] > 0.01
        path = tmp_path / "trial.mcap"
        with Recorder(path, metadata=parts.metadata, attachments=parts.attachments) as recorder:
            parts.runner.recorder = recorder
            parts.runner.start_up()
            result = parts.runner.run()
    from nao_lab.log.reader import read_log

    starts = [m.message["message"] for m in read_log(path).messages if m.topic == "/trial/events" and m.message["name"] == "nao_lab.trial.start"]
    assert any(e.startswith(f"start: not standing on both feet (the {swing} sole is") for e in starts), starts
    assert any(e.startswith("start: now standing: both soles down") for e in starts)
    assert not any(e.startswith("start: standing already") for e in starts)
    assert result.abort is None and result.stop.standing
    assert_stands(robot.world_state())
