"""The physics NAO as a config makes it: its servos, its mass mismatch, its push."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.clock import SimClock
from nao_lab.config import load_config
from nao_lab.control.position_controller import start_posture
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import mass_scaled_params, robot_params
from nao_lab.trial.factory import build_trial

pytest.importorskip("mujoco")

from nao_lab.trial.physics_robot import physics_robot

NOMINAL = robot_params("V6")


def _config(tmp_path, text: str):
    path = tmp_path / "physics.yaml"
    path.write_text(text)
    return load_config(path)


def _robot(loaded, seed: int = 0, duration_s: float | None = None):
    joints, stance_pose = start_posture(NaoModel(NOMINAL), loaded.gait, loaded.xd, loaded.config.initial_error_m, loaded.gait.stance)
    clock = SimClock()
    return physics_robot(loaded, clock, seed, joints, loaded.gait.stance, stance_pose, duration_s=duration_s), clock


def test_a_partial_config_sets_the_servos_and_the_rest_stays_default(tmp_path):
    loaded = _config(tmp_path, "mujoco:\n  servo_time_constant_s: 0.05\n  floor_friction: 0.6\n")
    robot, _ = _robot(loaded)
    assert robot.options.servo.time_constant_s == 0.05 and robot.options.floor_friction == 0.6
    assert robot.options.servo.velocity_gain_ratio == load_config().config.mujoco.servo_velocity_gain_ratio
    assert robot.mass_kg == pytest.approx(NOMINAL.total_mass_kg, rel=1e-9)


def test_the_simulated_body_is_heavier_and_the_controller_keeps_the_nominal_model(tmp_path):
    loaded = _config(tmp_path, "mujoco:\n  link_mass_scale: 1.1\n")
    parts = build_trial(loaded, robot_name="mujoco", duration_s=0.1, realtime=False)
    with parts.robot:
        assert parts.robot.mass_kg == pytest.approx(1.1 * NOMINAL.total_mass_kg, rel=1e-9)
        standing_kg = sum(parts.robot.read().foot_weight_kg)
        assert standing_kg == pytest.approx(1.1 * NOMINAL.total_mass_kg, rel=0.02)  # the FSRs weigh the real body
    assert parts.runner.controller.model.params.total_mass_kg == pytest.approx(NOMINAL.total_mass_kg, rel=1e-12)


def test_each_link_gets_its_own_seeded_mass_factor_within_the_error():
    def factors(seed: int) -> np.ndarray:
        scaled = mass_scaled_params(NOMINAL, np.random.default_rng(seed), mass_error=0.1)
        return np.array([a.mass_kg / b.mass_kg for a, b in zip(scaled.links, NOMINAL.links)])

    first = factors(0)
    assert ((0.9 <= first) & (first <= 1.1)).all() and first.std() > 0.03
    np.testing.assert_array_equal(first, factors(0))  # the seed decides
    assert not np.allclose(first, factors(1))
    scaled = mass_scaled_params(NOMINAL, np.random.default_rng(0), mass_error=0.1)
    for link, nominal, factor in zip(scaled.links, NOMINAL.links, first):
        np.testing.assert_allclose(link.inertia_kgm2, np.array(nominal.inertia_kgm2) * factor)
        assert link.com_m == nominal.com_m


def test_a_push_without_a_time_comes_at_mid_trial(tmp_path):
    loaded = _config(tmp_path, "mujoco:\n  push:\n    impulse_n_s: 0.5\n    direction_deg: 0\n")
    robot, clock = _robot(loaded, duration_s=4.0)
    placed_ns = clock.now_ns()
    clock.advance_ns(int(1.99e9))
    assert robot.events() == []
    clock.advance_ns(int(0.02e9))
    events = robot.events()
    assert [e.kind for e in events] == ["push"] and events[0].stamp_ns - placed_ns == pytest.approx(2.0e9, abs=1.1e6)
    assert "0.5 N s at 0 deg" in events[0].message


def test_the_push_time_spread_is_drawn_by_the_seed(tmp_path):
    loaded = _config(tmp_path, "mujoco:\n  push:\n    at_s: 1.0\n    at_spread_s: 0.4\n")

    def push_time_s(seed: int) -> float:
        robot, clock = _robot(loaded, seed=seed)
        placed_ns = clock.now_ns()
        for _ in range(160):
            clock.advance_ns(10_000_000)
            events = robot.events()
            if events:
                return (events[0].stamp_ns - placed_ns) / 1e9
        raise AssertionError("no push")

    times = [push_time_s(seed) for seed in (0, 1, 2)]
    assert all(0.6 - 1e-3 <= t <= 1.4 + 1e-3 for t in times) and len({round(t, 3) for t in times}) == 3
    assert push_time_s(0) == times[0]


def test_the_inertial_unit_reads_the_true_torso_plus_a_seeded_bias_and_noise(tmp_path):
    from nao_lab.math.rotations import rpy_from_matrix

    def readings(text: str, seed: int):
        robot, _ = _robot(_config(tmp_path, text), seed=seed)
        with robot:
            true_rpy = rpy_from_matrix(robot.world_state().transform_torso_to_world[:3, :3])
            return np.array(robot.read().torso_angles_rad) - true_rpy[:2], robot

    exact, robot = readings("mujoco: {}\n", 0)
    np.testing.assert_allclose(exact, 0.0, atol=1e-12)  # the default: the truth
    biased, robot = readings("mujoco:\n  inertial_bias_sigma_deg: 1.0\n", 0)
    np.testing.assert_allclose(biased, robot.inertial_error.bias_rad, atol=1e-12)
    assert 0.0 < np.abs(biased).max() < np.radians(4.0)  # drawn with a 1 degree sigma
    again, _ = readings("mujoco:\n  inertial_bias_sigma_deg: 1.0\n", 0)
    other, _ = readings("mujoco:\n  inertial_bias_sigma_deg: 1.0\n", 1)
    np.testing.assert_array_equal(again, biased)  # seeded
    assert not np.allclose(other, biased)
    noisy, robot = readings("mujoco:\n  inertial_noise_sigma_deg: 0.5\n", 0)
    assert robot.inertial_error.bias_rad == (0.0, 0.0) and 0.0 < np.abs(noisy).max() < np.radians(2.5)
