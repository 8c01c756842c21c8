"""`nao-lab run-trial --robot naoqi` end to end against the NAOqi emulator (the real qi protocol)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("qi")

from nao_lab.cli import main
from nao_lab.log.reader import read_log, validate_log
from nao_lab.naoqi.emulator_process import FakeNaoqiControl, FakeNaoqiProcess

#: slow (a trial through a browser, an emulator, a physics robot or a recording): .ci/run runs it after the default suite
pytestmark = pytest.mark.slow


def _run_trial(url: str, tmp_path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "nao_lab.cli", "run-trial", "--robot", "naoqi", "--naoqi-url", url, "--output", str(tmp_path), "--json", *extra],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_trial_over_qi_tracks_and_logs_every_call(tmp_path):
    with FakeNaoqiProcess() as emulator:
        result = _run_trial(emulator.url, tmp_path, "--duration", "6")
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)
    assert metrics["abort_reason"] is None
    # 2-3 mm on an idle machine; a busy one's late replies cost some (5.9 mm seen at load 15)
    assert metrics["rms_x_error_m"] <= 0.007
    # the synthetic camera renders the emulated feet; the emulated robot's links are off by up
    # to 2 % from the estimator's model, as a real NAO's are: about 3.5 mm stay in p_b
    assert metrics["rms_estimate_error_m"] <= 0.005
    log = read_log(metrics["log_path"])
    assert validate_log(metrics["log_path"]).ok
    calls = [c for m in log.messages if m.topic == "/robot/calls" for c in m.message["calls"]]
    sets = [c for c in calls if c["method"] == "ALMotion.setAngles"]
    # every command answered; a busy machine may let one in a hundred miss its deadline
    assert len(sets) >= 6 * 50 * 0.9 and sum(not c["ok"] for c in sets) <= 0.01 * len(sets)
    assert np.median([c["latency_ms"] for c in sets]) < 20.0
    assert log.metadata["robot"]["backend"] == "naoqi"
    assert log.metadata["robot"]["body_id"]
    assert log.metadata["robot"]["emulated"] == "true"
    # the steps ended on the feet's pressure: a re-run from the log lands where the trial did
    from nao_lab.replay.rerun import rerun_log

    rerun = rerun_log(metrics["log_path"])
    assert rerun.ticks == metrics["ticks"] and not rerun.diverged, rerun.summary()["first_divergence"]


def test_killing_the_emulator_mid_trial_aborts_fast_with_a_valid_log(tmp_path):
    emulator = FakeNaoqiProcess()
    emulator.start()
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
            str(tmp_path),
            "--duration",
            "30",
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob("*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)
        killed_ns = time.time_ns()
        emulator.kill()
        stdout, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
        emulator.stop()
    assert process.returncode == 1
    metrics = json.loads(stdout)
    assert metrics["abort_reason"] == "robot_link_lost"
    assert "Traceback" not in stderr
    log = read_log(metrics["log_path"])
    assert not log.truncated and validate_log(metrics["log_path"]).ok
    abort = [m for m in log.messages if m.topic == "/trial/events" and "abort" in m.message["message"]][0]
    assert abort.stamp_ns - killed_ns <= 500_000_000


def test_a_hot_joint_refuses_the_start(tmp_path, capsys):
    with FakeNaoqiProcess() as emulator:
        with FakeNaoqiControl(emulator.url) as control:
            control.set_joint_temperature("LKneePitch", 68.0, 1)
        code = main(["run-trial", "--robot", "naoqi", "--naoqi-url", emulator.url, "--output", str(tmp_path), "--duration", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "LKneePitch" in err and "hot" in err and "Traceback" not in err
    # refused before anything moved; the log, opened before the start, says why
    (path,) = tmp_path.glob("*.mcap")
    log = read_log(path)
    assert validate_log(path).ok
    events = [m.message for m in log.messages if m.topic == "/trial/events"]
    assert any(e["name"] == "nao_lab.trial.start" and e["message"].startswith("start refused") and "LKneePitch" in e["message"] for e in events)
    assert not [m for m in log.messages if m.topic == "/robot/joint_targets"]


def test_unreachable_robot_fails_within_the_connect_timeout(tmp_path, capsys):
    began = time.monotonic()
    code = main(["run-trial", "--robot", "naoqi", "--naoqi-url", "tcp://127.0.0.1:9", "--output", str(tmp_path), "--duration", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "tcp://127.0.0.1:9" in err
    assert time.monotonic() - began < 15.0


def test_a_bad_naoqi_url_is_refused(tmp_path, capsys):
    code = main(["run-trial", "--robot", "naoqi", "--naoqi-url", "http://nao.local", "--output", str(tmp_path), "--duration", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "tcp://" in err and "Traceback" not in err


def test_synthetic_camera_on_a_robot_without_a_world_is_refused(tmp_path, capsys):
    # the minimal ALMotion peer is NAOqi without the emulator's world service, like a real NAO
    from tests.conftest import naoqi_peer

    with naoqi_peer("minimal_almotion_peer.py") as url:
        code = main(["run-trial", "--robot", "naoqi", "--naoqi-url", url, "--output", str(tmp_path), "--duration", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "--camera synthetic" in err and "Traceback" not in err
    assert not list(tmp_path.glob("*.mcap"))


def test_a_trial_through_a_stall_of_the_link_reruns_exactly(tmp_path):
    """The link stops answering for 150 ms mid-trial: for those ticks the backend has no fresh
    reading and uses the last one again, so several ticks share a stamp; the re-run still
    gives each tick its own targets."""
    from nao_lab.replay.rerun import rerun_log

    with FakeNaoqiProcess() as emulator, FakeNaoqiControl(emulator.url) as control:
        argv = ["run-trial", "--robot", "naoqi", "--naoqi-url", emulator.url, "--output", str(tmp_path), "--json", "--duration", "4", "--no-dashboard"]
        trial = subprocess.Popen([sys.executable, "-m", "nao_lab.cli", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while not list(tmp_path.glob("*.mcap")) and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(4.0)  # past the start, into the trial
            control.stall(0.15)
            stdout, stderr = trial.communicate(timeout=60)
        finally:
            if trial.poll() is None:
                trial.kill()
    assert trial.returncode == 0, stderr
    metrics = json.loads(stdout)
    stamps = [m.stamp_ns for m in read_log(metrics["log_path"], topics=["/estimate/base"]).messages]
    assert len(set(stamps)) < len(stamps), "no tick reused a reading: the stall came after the trial"
    rerun = rerun_log(metrics["log_path"])
    assert rerun.ticks == metrics["ticks"] and not rerun.diverged, rerun.summary()["first_divergence"]
