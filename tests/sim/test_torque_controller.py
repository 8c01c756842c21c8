"""Eq. (15) linearises the outputs: on the full-order model y'' = -Kp y - Kd y'."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.control.outputs import OutputMap
from nao_lab.control.position_controller import start_posture
from nao_lab.control.torque_controller import Gains, TorqueController
from nao_lab.errors import ConfigError
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.pin import pin
from nao_lab.sim.full_order import FullOrderModel


@pytest.mark.parametrize("t_s", [0.1, 0.5])
def test_output_dynamics_are_linear(model, default_config, t_s):
    gait, xd = default_config.gait, default_config.xd
    joints, pose = start_posture(model, gait, xd, 0.01, gait.stance)
    q = model.configuration_from_stance(gait.stance, pose, joints)
    controller = TorqueController(NaoModel(), gait, xd)
    plant = FullOrderModel(NaoModel())
    outputs = OutputMap(model)
    outputs.values_and_jacobian(q, gait.stance)
    basis = outputs.constrained_basis(q, gait.stance)
    v = controller.orbit_velocity(t_s, q, gait.stance, pose[0, 3]) + basis @ np.random.default_rng(2).normal(0, 0.2, 23)
    x_st = float(pose[0, 3])
    u = controller.torques(t_s, q, v, gait.stance, x_st)
    a = plant.dynamics(q, v, gait.stance).acceleration(u)
    error = controller.tracking_error(t_s, q, v, gait.stance, x_st)

    def y_dot(h):
        q_h = pin.integrate(plant.model.model, q, h * v + 0.5 * h * h * a)
        return controller.tracking_error(t_s + h, q_h, v + h * a, gait.stance, x_st).y_dot

    h = 1e-5
    y_ddot = (y_dot(h) - y_dot(-h)) / (2 * h)
    command = -484.0 * error.y - 44.0 * error.y_dot
    assert np.abs(y_ddot - command).max() < 1e-5 * max(1.0, np.abs(command).max())


def test_orbit_velocity_zeroes_the_error_rate(model, default_config):
    gait, xd = default_config.gait, default_config.xd
    joints, pose = start_posture(model, gait, xd, 0.0, gait.stance)
    q = model.configuration_from_stance(gait.stance, pose, joints)
    controller = TorqueController(NaoModel(), gait, xd)
    v = controller.orbit_velocity(0.0, q, gait.stance, pose[0, 3])
    error = controller.tracking_error(0.0, q, v, gait.stance, pose[0, 3])
    assert np.abs(error.y_dot).max() < 1e-10
    assert np.abs(error.y).max() < 1e-6


@pytest.mark.parametrize("kp, kd", [(-1.0, 44.0), (484.0, 0.0), (float("nan"), 44.0)])
def test_gains_must_be_positive(kp, kd):
    with pytest.raises(ConfigError):
        Gains(kp, kd)
