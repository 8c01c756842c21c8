"""The stall is seen: on the physics NAO a landing the kinematics report counts only once the
feet's pressure (the physics' contact forces) shows the weight moved. Roll servos too weak for
the weight shift (their torque limit lowered through the config) make the kinematic test
report landings on feet that bear nothing; the trial refuses them, says so, and stops
standing when the stall lasts."""

from __future__ import annotations

import pytest
import yaml

from nao_lab.config import load_config
from nao_lab.log.reader import read_log
from nao_lab.log.recorder import Recorder
from nao_lab.trial.factory import build_trial
from nao_lab.trial.outcome import LANDING_REFUSED_EVENT, STOP_CONFIRMED_EVENT
from nao_lab.trial.simulate import run_simulation
from tests.conftest import assert_stands, stop_events

pytest.importorskip("mujoco")

ROLLS = ("LHipRoll", "RHipRoll", "LAnkleRoll", "RAnkleRoll")


def _config(tmp_path, scale: float | None, joints=ROLLS, check: bool = True, name: str = "config.yaml"):
    raw = {"trial": {"landing_needs_weight_shift": check}}
    if scale is not None:
        raw["mujoco"] = {"servo_joint_torque_scales": {joint: scale for joint in joints}}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw))
    return load_config(path)


def test_the_default_walk_refuses_no_landing(tmp_path):
    # the kinematics see each landing a control period before the soles touch: no report
    result = run_simulation(_config(tmp_path, None), 10.0, robot_name="mujoco")
    m = result.metrics
    assert not m["aborted"] and m["refused_landings"] == 0 and m["steps"] >= 12
    assert sum(o.landing_refused for o in result.outputs) <= m["steps"] + 1  # a tick a landing at most


def test_a_stalled_weight_shift_stops_as_such_not_as_a_stalled_phase(tmp_path):
    # roll servos at 0.7 of their rated limit: the weight stays on one foot while the
    # kinematics land the other (ground-truth estimate, no camera)
    checked = run_simulation(_config(tmp_path, 0.7, name="checked.yaml"), 8.0, robot_name="mujoco").metrics
    assert checked["abort_reason"] == "weight_not_moved" and checked["refused_landings"] >= 1
    assert "has not moved onto" in checked["abort_message"]
    # without the check the same robot's controller lands by the kinematics alone, and only
    # the phase's stall watchdog stops it, later
    unchecked = run_simulation(_config(tmp_path, 0.7, check=False, name="unchecked.yaml"), 8.0, robot_name="mujoco").metrics
    assert unchecked["abort_reason"] == "stalled" and unchecked["refused_landings"] == 0
    assert unchecked["duration_s"] > checked["duration_s"] - 1.0


def test_the_robots_say_how_their_landings_are_judged():
    from nao_lab.robot.robot import LANDING_BY_FSR, LANDING_BY_KINEMATICS
    from nao_lab.trial.mock_robot import kinematic_mock_at_start

    loaded = load_config()
    parts = build_trial(loaded, robot_name="mujoco", duration_s=2.0, realtime=False)
    assert parts.robot.info().landing == LANDING_BY_FSR and parts.runner.settings.landing_needs_weight_shift
    from nao_lab.clock import SimClock

    mock = kinematic_mock_at_start(loaded, SimClock(), 0)
    assert mock.info().landing == LANDING_BY_KINEMATICS  # its FSR totals model a share: today's kinematic test
    assert not build_trial(loaded, duration_s=2.0, realtime=False).runner.settings.landing_needs_weight_shift


def _trial(tmp_path, loaded, duration_s: float):
    parts = build_trial(loaded, robot_name="mujoco", duration_s=duration_s, realtime=False)
    path = tmp_path / f"{loaded.path.stem}.mcap"
    with parts.robot, parts.vision:
        with Recorder(path, metadata=parts.metadata, attachments=parts.attachments) as recorder:
            parts.runner.recorder = recorder
            result = parts.runner.run()
    return parts, result, path


def _landing_loads_kg(path) -> list[float]:
    """The FSR total of the foot each stance switch of the controller landed on [kg]."""
    log = read_log(path)
    phases = [m.message for m in log.messages if m.topic == "/control/phase"]
    sensors = [m.message for m in log.messages if m.topic == "/robot/body_sensors"]
    assert len(phases) == len(sensors)
    return [s[f"{b['stance']}_foot_kg"] for a, b, s in zip(phases, phases[1:], sensors[1:]) if a["stance"] != b["stance"]]


def _events(path, name):
    return [m.message["message"] for m in read_log(path).messages if m.topic == "/trial/events" and m.message.get("name") == name]


@pytest.mark.slow
def test_a_weak_weight_shift_on_vision_shows_the_event_and_no_false_stance_switch(tmp_path):
    # run-trial on the synthetic camera, roll servos at 0.8 of their rated limit
    _, result, path = _trial(tmp_path, _config(tmp_path, 0.8, name="checked.yaml"), 8.0)
    assert result.abort is None
    loads = _landing_loads_kg(path)
    assert len(loads) >= 8 and min(loads) >= 0.8  # every switch landed on a foot that bears weight
    refused = _events(path, LANDING_REFUSED_EVENT)
    assert refused and all("the foot pressure disagrees" in message for message in refused)
    # the log holds every input of the check: the re-run refuses and lands on the same ticks
    from nao_lab.replay.rerun import rerun_log

    rerun = rerun_log(path)
    assert not rerun.diverged and rerun.diffs["joint_targets"].max_abs == 0.0
    # the kinematics alone switch stances onto feet in the air, and the walk stops
    _, unchecked, unchecked_path = _trial(tmp_path, _config(tmp_path, 0.8, check=False, name="unchecked.yaml"), 8.0)
    assert min(_landing_loads_kg(unchecked_path)) < 0.4 and not _events(unchecked_path, LANDING_REFUSED_EVENT)
    assert unchecked.abort is not None


@pytest.mark.slow
def test_a_persistent_stall_ends_standing_with_its_reason(tmp_path):
    # hip rolls at half their rated limit: the weight shift stalls, the phase sticks at the
    # step's end and the walk's outputs run out of the IK's reach
    parts, result, path = _trial(tmp_path, _config(tmp_path, 0.5, joints=("LHipRoll", "RHipRoll")), 8.0)
    assert result.abort is not None and result.abort.reason == "weight_not_moved"
    assert "hip and ankle roll servos" in result.abort.message
    assert _events(path, LANDING_REFUSED_EVENT)
    assert any("abort (weight_not_moved)" in message for message in _events(path, "nao_lab.trial.abort.weight_not_moved"))
    assert stop_events(path) == [STOP_CONFIRMED_EVENT] and result.stop.standing
    assert_stands(parts.robot.world_state())


@pytest.mark.slow
def test_the_default_physics_trial_on_vision_refuses_no_landing(tmp_path):
    _, result, path = _trial(tmp_path, _config(tmp_path, None), 8.0)
    assert result.abort is None and not _events(path, LANDING_REFUSED_EVENT)
    assert min(_landing_loads_kg(path)) >= 0.8
