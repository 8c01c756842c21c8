"""Config files a user writes: only what differs, paths relative to them, typos named."""

from __future__ import annotations

import math

import pytest

from nao_lab.cli import main
from nao_lab.config import default_config_path, load_config
from nao_lab.errors import ConfigError


def test_a_config_that_names_only_what_differs_takes_the_shipped_defaults(tmp_path, monkeypatch):
    (tmp_path / "feet.yaml").write_text(
        "feet:\n  left: {id: 3, size_m: 0.05, offset_m: [0.0, 0.0], height_m: 0.03}\n  right: {id: 4, size_m: 0.05, offset_m: [0.0, 0.0], height_m: 0.03}\n"
    )
    (tmp_path / "mine.yaml").write_text("name: lab\nvision: {feet: feet.yaml}\n")
    monkeypatch.chdir(tmp_path.parent)  # relative to the file, not to where the user stands
    loaded = load_config(tmp_path / "mine.yaml")
    shipped = load_config()
    assert loaded.config.name == "lab"
    assert loaded.gait.source == shipped.gait.source and loaded.gait.source.parent.parent == default_config_path().parent
    assert loaded.gait.digest() == shipped.gait.digest()
    assert loaded.resolve(loaded.config.vision.feet) == tmp_path / "feet.yaml"
    assert loaded.config.vision.calibration is None and loaded.config.vision.layout is None  # the shipped ones
    assert loaded.config.controller == shipped.config.controller and loaded.config.trial == shipped.config.trial


def test_a_gait_the_user_writes_is_relative_to_the_users_file(tmp_path):
    (tmp_path / "gaits").mkdir()
    (tmp_path / "gaits" / "mine.yaml").write_text(default_config_path().parent.joinpath("gaits", "default.yaml").read_text())
    (tmp_path / "mine.yaml").write_text("gait: gaits/mine.yaml\n")
    assert load_config(tmp_path / "mine.yaml").gait.source == tmp_path / "gaits" / "mine.yaml"
    (tmp_path / "other.yaml").write_text("gait: gaits/none.yaml\n")
    with pytest.raises(ConfigError, match="none.yaml"):
        load_config(tmp_path / "other.yaml")


def test_a_trajectory_without_a_kind_is_the_straight_one(tmp_path):
    (tmp_path / "slow.yaml").write_text("trajectory: {speed_m_s: 0.03}\n")
    xd = load_config(tmp_path / "slow.yaml").xd
    assert xd.position(10.0) == pytest.approx(0.03 * 10.0 - 0.01)


@pytest.mark.parametrize(
    "text, field, suggestion",
    [
        ("trail: {duration_s: 3}\n", "trail", "trial"),
        ("trajectory: {speed_ms: 0.03}\n", "trajectory.speed_ms", "speed_m_s"),
        ("trial: {durration_s: 3}\n", "trial.durration_s", "duration_s"),
        ("vision: {feets: a.yaml}\n", "vision.feets", "feet"),
        ("controller: {servo_lead: 0.02}\n", "controller.servo_lead", "servo_lead_s"),
    ],
)
def test_an_unknown_field_names_the_closest_valid_one(tmp_path, capsys, text, field, suggestion):
    path = tmp_path / "typo.yaml"
    path.write_text(text)
    assert main(["run-trial", "--config", str(path), "--fast", "--duration", "1", "--output", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"field '{field}'" in err and f"did you mean '{suggestion}'?" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_the_controllers_shove_guards_are_config_fields(tmp_path):
    path = tmp_path / "guards.yaml"
    path.write_text("controller:\n  theta_rate_factor: null\n  lift_height_m: 0.008\n")
    config = load_config(path).controller_config()
    assert config.theta_rate_factor is None and config.lift_height_m == 0.008
    default = load_config().controller_config()
    assert default.theta_rate_factor == 3.0 and default.lift_height_m == 0.005


def test_a_partial_config_turns_the_phase_restart_off_and_the_tipped_estimate_on(tmp_path):
    path = tmp_path / "lab.yaml"
    path.write_text("controller:\n  restart_phase: false\ntrial:\n  tip_deadband_deg: 2.0\n")
    loaded = load_config(path)
    assert loaded.controller_config().restart_phase is False and loaded.tip_deadband_rad == pytest.approx(math.radians(2.0))
    assert loaded.config.controller.servo_lead_s == load_config().config.controller.servo_lead_s  # the rest stays default
    default = load_config()
    assert default.controller_config().restart_phase is True and default.tip_deadband_rad is None


@pytest.mark.parametrize(
    ("section", "line", "field"),
    [
        ("trial", "max_step_gap_s: -1", "trial.max_step_gap_s"),
        ("trial", "disk_reserve_s: -5", "trial.disk_reserve_s"),
        ("naoqi", "max_reading_age_s: 0", "naoqi.max_reading_age_s"),
    ],
)
def test_the_stop_settings_refuse_bad_values_with_exit_2_naming_the_field(tmp_path, capsys, section, line, field):
    path = tmp_path / "bad.yaml"
    path.write_text(f"{section}:\n  {line}\n")
    assert main(["run-trial", "--config", str(path), "--fast", "--duration", "1", "--output", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").glob("*.mcap"))


def test_every_controller_setting_can_be_set_from_a_config_and_reaches_the_controller(tmp_path):
    """Each ControllerConfig field but the open-loop switch (a command-line flag) is in the
    config's controller section, with the same default, and a value set there is the one the
    controller gets."""
    import dataclasses

    from nao_lab.config import ControllerSection
    from nao_lab.control.position_controller import ControllerConfig

    runtime = {f.name: f for f in dataclasses.fields(ControllerConfig)}
    section = ControllerSection.model_fields
    assert set(runtime) - {"open_loop"} == set(section), "a controller setting no config can set, or a config field the controller lacks"
    for name, field in section.items():
        assert field.default == runtime[name].default, name
    changed = {}
    for name, value in ControllerSection().model_dump().items():
        if isinstance(value, bool):
            changed[name] = not value
        elif isinstance(value, int):
            changed[name] = value + 1
        elif isinstance(value, float):
            changed[name] = round(value * 0.9, 12) if name != "rate_hz" else 100.0
    text = "controller:\n" + "".join(f"  {name}: {value}\n" for name, value in changed.items())
    (tmp_path / "mine.yaml").write_text(text.replace("True", "true").replace("False", "false"))
    controller = load_config(tmp_path / "mine.yaml").controller_config()
    for name, value in changed.items():
        assert getattr(controller, name) == pytest.approx(value), name


def test_every_runner_setting_comes_from_the_config(tmp_path):
    """A trial's runner settings are built from its config: each one that a config declares
    (trial.* and naoqi.*), set to another value, reaches the runner; the rest are derived
    (the run's duration and rate, the gait's footholds, the machine's priorities, whether
    the robot has foot pressure sensors, the stall watchdog from x_d(t))."""
    import dataclasses

    from nao_lab.trial.factory import build_trial
    from nao_lab.trial.runner_settings import RunnerSettings

    from_config = {  # RunnerSettings field: (section, field, new value)
        "capture_lead_s": ("trial", "capture_lead_s", 0.013),
        "settle_s": ("trial", "settle_s", 0.7),
        "frame_check_s": ("trial", "frame_check_s", 3.0),
        "min_frame_share": ("trial", "min_frame_share", 0.8),
        "max_lost_tick_share": ("trial", "max_lost_tick_share", 0.02),
        "disk_reserve_s": ("trial", "disk_reserve_s", 12.0),
        "transition_speed_fraction": ("naoqi", "transition_speed_fraction", 0.3),
        "fsr_contact_kg": ("naoqi", "fsr_contact_kg", 0.9),
        "fsr_release_kg": ("naoqi", "fsr_release_kg", 0.3),
        "fsr_min_total_kg": ("naoqi", "fsr_min_total_kg", 2.0),
        "max_reading_age_s": ("naoqi", "max_reading_age_s", 0.05),
        "max_stale_ticks": ("naoqi", "max_missed_deadlines", 30),
        "max_unmoved_landing_s": ("trial", "max_unmoved_landing_s", 0.7),
    }
    # landing_needs_weight_shift: trial.landing_needs_weight_shift for a robot whose FSR sense contact
    derived = {"duration_s", "rate_hz", "nominal_foot_y_m", "priorities", "fsr_landing", "landing_needs_weight_shift", "max_step_gap_s", "robot_read_lead_s"}
    assert {f.name for f in dataclasses.fields(RunnerSettings)} == set(from_config) | derived, "a runner setting neither a config sets nor derived"
    sections: dict[str, dict] = {}
    for section, name, value in from_config.values():
        sections.setdefault(section, {})[name] = value
    (tmp_path / "mine.yaml").write_text("".join(f"{s}:\n" + "".join(f"  {k}: {v}\n" for k, v in fields.items()) for s, fields in sections.items()))
    parts = build_trial(load_config(tmp_path / "mine.yaml"), duration_s=1.0, realtime=False)
    with parts.robot, parts.vision:
        settings = parts.runner.settings
        for runtime_name, (_, _, value) in from_config.items():
            assert getattr(settings, runtime_name) == pytest.approx(value), runtime_name
