"""The MuJoCo NAO, wired to an experiment: its physics, its mass mismatch, its pushes and its
inertial unit's error from the config's ``mujoco`` section.

The robot's body is built from the parameter table scaled by ``link_mass_scale`` and the
seeded ``link_mass_error``; the controller and the estimator keep the nominal table, so a
mismatch between model and robot is what a trial meets. ``mujoco`` is imported only when a
robot is made.
"""

from __future__ import annotations

import math

import numpy as np

from nao_lab.clock import Clock
from nao_lab.config import LoadedConfig
from nao_lab.errors import ConfigError
from nao_lab.model.mjcf import MjcfOptions, ServoSettings
from nao_lab.model.params import mass_scaled_params, robot_params
from nao_lab.trial.mock_robot import double_support_stand

#: Offset of the mass draws' stream from the trial seed: the synthetic camera and the
#: physics draw from the same seed without sharing numbers.
_MASS_SEED_OFFSET = 7919
#: ... and the inertial unit's noise from a stream of its own.
_INERTIAL_SEED_OFFSET = 104729


def mjcf_options(loaded: LoadedConfig) -> MjcfOptions:
    """The physics options the config's ``mujoco`` section gives."""
    m = loaded.config.mujoco
    servo = ServoSettings(
        time_constant_s=m.servo_time_constant_s,
        torque_scale=m.servo_torque_scale,
        velocity_gain_ratio=m.servo_velocity_gain_ratio,
        torque_limit=m.servo_torque_limit,
        gearbox_efficiency=m.gearbox_efficiency,
        joint_torque_scales=tuple(sorted(m.servo_joint_torque_scales.items())),
    )
    return MjcfOptions(timestep_s=m.timestep_s, floor_friction=m.floor_friction, servo=servo)


def physics_robot(
    loaded: LoadedConfig,
    clock: Clock,
    seed: int,
    joints_rad: np.ndarray,
    stance: str,
    transform_stance_sole_to_world: np.ndarray,
    duration_s: float | None = None,
):
    """A :class:`~nao_lab.robot.mujoco_robot.MujocoRobot` standing in ``joints_rad`` with its
    ``stance`` sole at that floor pose.

    Args:
        loaded: The experiment config (its ``robot`` and ``mujoco`` sections).
        clock: The run's clock.
        seed: Seed of the link-mass draws.
        joints_rad, stance, transform_stance_sole_to_world: Where the robot is placed.
        duration_s: The trial's length: a push without ``at_s`` comes at its middle (None:
            no trial, and such a push is refused).
    """
    from nao_lab.robot.mujoco_robot import InertialError, MujocoRobot, Push  # imports mujoco

    m = loaded.config.mujoco
    params = robot_params(loaded.config.robot.version)
    rng = np.random.default_rng(seed + _MASS_SEED_OFFSET)
    body = mass_scaled_params(params, rng, mass_error=m.link_mass_error, mass_scale=m.link_mass_scale)
    pushes: tuple[Push, ...] = ()
    if m.push is not None:
        at_s = m.push.at_s
        if at_s is None:
            if duration_s is None:
                raise ConfigError("a push without at_s comes at the middle of a trial; give at_s here", field="mujoco.push.at_s")
            at_s = 0.5 * duration_s
        at_s = max(at_s + rng.uniform(-m.push.at_spread_s, m.push.at_spread_s), 0.0) if m.push.at_spread_s > 0.0 else at_s
        pushes = (Push(at_s, m.push.impulse_n_s, math.radians(m.push.direction_deg), m.push.duration_s),)
    # drawn after the masses and the push time, so that neither changes with these settings
    bias_rad = tuple(rng.normal(0.0, math.radians(m.inertial_bias_sigma_deg), 2)) if m.inertial_bias_sigma_deg > 0.0 else (0.0, 0.0)
    inertial = InertialError(bias_rad, math.radians(m.inertial_noise_sigma_deg), seed + _INERTIAL_SEED_OFFSET)
    return MujocoRobot(
        body,
        clock,
        joints_rad,
        stance,
        transform_stance_sole_to_world,
        options=mjcf_options(loaded),
        stand_planner=double_support_stand,
        pushes=pushes,
        inertial_error=inertial,
        ambient_temperature_c=m.motor_ambient_c,
        initial_temperature_c=m.motor_initial_c,
    )
