"""Every bad input: a clear message naming the file and field, exit code 2, no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from nao_lab.cli import main

DEFAULT_CONFIG = Path("configs/default.yaml")
DEFAULT_GAIT = Path("configs/gaits/default.yaml")


def _write_config(tmp_path: Path, edit) -> Path:
    raw = yaml.safe_load(DEFAULT_CONFIG.read_text())
    raw["gait"] = str(DEFAULT_GAIT.resolve())
    edit(raw)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _write_gait(tmp_path: Path, edit) -> Path:
    raw = yaml.safe_load(DEFAULT_GAIT.read_text())
    edit(raw)
    path = tmp_path / "gait.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _run(argv: list[str], capsys) -> tuple[int, str]:
    code = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured.err


@pytest.mark.parametrize(
    "edit, expected",
    [
        (lambda r: r["controller"].__setitem__("rate_hz", "fast"), "controller.rate_hz"),
        (lambda r: r["mock"].__setitem__("servo_tau", 0.03), "mock.servo_tau"),
        (lambda r: r.__setitem__("trajectory", {"kind": "piecewise_linear", "waypoints": [[0, 0], [10, 0.4], [20, 0.5]], "blend_s": 0.0}), "C1"),
        (lambda r: r.__setitem__("trajectory", {"kind": "spiral"}), "trajectory"),
        (lambda r: r["trajectory"].__setitem__("speed_m_s", -0.04), "trajectory.speed_m_s"),
        (lambda r: r.__setitem__("gait", "missing/gait.yaml"), "gait file not found"),
        (lambda r: r["robot"].__setitem__("version", "V7"), "robot.version"),
        (lambda r: r["mujoco"].__setitem__("servo_time_constant_s", 0.0), "mujoco.servo_time_constant_s"),
        (lambda r: r["mujoco"].__setitem__("link_mass_scale", 2.0), "mujoco.link_mass_scale"),
        (lambda r: r["mujoco"].__setitem__("servo_joint_torque_scales", {"LHipRol": 0.5}), "'LHipRol' is no joint"),
        (lambda r: r["mujoco"].__setitem__("servo_joint_torque_scales", {"LHipRoll": 0.0}), "LHipRoll: 0.0 is outside (0, 1]"),
        (lambda r: r["trial"].__setitem__("max_unmoved_landing_s", 0.0), "trial.max_unmoved_landing_s"),
        (lambda r: r["mujoco"].__setitem__("push", {"impuls_n_s": 0.5}), "did you mean 'impulse_n_s'"),
        (lambda r: r["mujoco"].__setitem__("push", {"duration_s": 0.0}), "mujoco.push.duration_s"),
        (lambda r: r["trial"].__setitem__("tip_deadband_deg", -1.0), "trial.tip_deadband_deg"),
        (lambda r: r["controller"].__setitem__("restart_phase", "sometimes"), "controller.restart_phase"),
    ],
)
def test_bad_config_fields(tmp_path, capsys, edit, expected):
    path = _write_config(tmp_path, edit)
    code, err = _run(["simulate", "--config", str(path), "--duration", "1", "--no-plot"], capsys)
    assert code == 2
    assert expected in err
    assert "error:" in err


def test_malformed_yaml_config(tmp_path, capsys):
    path = tmp_path / "broken.yaml"
    path.write_text("controller: {rate_hz: 50\n")
    code, err = _run(["simulate", "--config", str(path), "--no-plot"], capsys)
    assert code == 2 and "broken.yaml" in err


def test_missing_config(tmp_path, capsys):
    code, err = _run(["simulate", "--config", str(tmp_path / "nope.yaml")], capsys)
    assert code == 2 and "not found" in err and "nope.yaml" in err


@pytest.mark.parametrize("duration", ["0", "-3", "nan"])
def test_bad_duration(capsys, duration):
    code, err = _run(["simulate", "--duration", duration, "--no-plot"], capsys)
    assert code == 2 and "--duration" in err


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda r: r["coefficients"].__setitem__("q_LElbowYaww", [0.0] * 7), "q_LElbowYaww"),
        (lambda r: r["coefficients"].__setitem__("z_sw", [0.0, 0.1, 0.0]), "coefficients.z_sw"),
    ],
)
def test_check_gait_bad_gait_files(tmp_path, capsys, edit, field):
    path = _write_gait(tmp_path, edit)
    code, err = _run(["check-gait", str(path)], capsys)
    assert code == 2 and field in err and str(path) in err


def test_check_gait_default_passes_and_infeasible_fails(tmp_path, capsys):
    import json

    code = main(["check-gait", str(DEFAULT_GAIT), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["feasible"] and report["zmp_margin_m"] >= 0.010
    assert {"joint_limit_margin_rad", "impact_position_residual", "impact_velocity_residual"} <= set(report)

    # edited to be infeasible: no lateral sway, so the ZMP leaves the stance sole
    path = _write_gait(tmp_path, lambda r: r["coefficients"].__setitem__("y_b", [0.0] * 7))
    code = main(["check-gait", str(path)])
    out = capsys.readouterr().out
    assert code == 1 and "ZMP margin" in out and "INFEASIBLE" in out


def test_unknown_subcommand_and_flag_exit_2():
    result = subprocess.run([sys.executable, "-m", "nao_lab.cli", "simulate", "--frobnicate"], capture_output=True, text=True)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    result = subprocess.run([sys.executable, "-m", "nao_lab.cli", "check-gait", "nowhere.yaml"], capture_output=True, text=True)
    assert result.returncode == 2 and "not found" in result.stderr and "Traceback" not in result.stderr


@pytest.mark.parametrize(
    ("naoqi", "field"),
    [
        ({"mode": "torque"}, "naoqi.mode"),
        ({"fsr_release_kg": 1.0}, "fsr_release_kg"),
        ({"call_deadline_s": 0.0}, "naoqi.call_deadline_s"),
        ({"transition_speed_fraction": 1.5}, "naoqi.transition_speed_fraction"),
    ],
)
def test_bad_naoqi_settings_are_refused(tmp_path, capsys, naoqi, field):
    config = tmp_path / "lab.yaml"
    config.write_text(yaml.safe_dump({"name": "lab", "naoqi": naoqi}))
    code, err = _run(["run-trial", "--config", str(config), "--fast", "--duration", "1", "--output", str(tmp_path)], capsys)
    assert code == 2 and field in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.glob("*.mcap"))


def test_a_dashboard_port_out_of_range_is_refused(tmp_path, capsys):
    code, err = _run(["run-trial", "--dashboard-port", "70000", "--fast", "--duration", "1", "--output", str(tmp_path)], capsys)
    assert code == 2 and "--dashboard-port 70000" in err and len(err.strip().splitlines()) == 1, err
