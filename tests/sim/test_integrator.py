"""The hybrid integrator's Runge-Kutta step: the DOP853 tableau and its order on the free-flyer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_lab.control.outputs import OutputMap
from nao_lab.control.position_controller import start_posture
from nao_lab.model.pin import pin
from nao_lab.sim.full_order import N_MOTORS, FullOrderModel
from nao_lab.sim.integrator import RK_MATRIX, RK_NODES, RK_ORDER, RK_WEIGHTS, HybridIntegrator, HybridState


def test_the_tableau_meets_the_quadrature_conditions_and_matches_exp_to_order_8():
    assert np.allclose(RK_MATRIX, np.tril(RK_MATRIX, -1))  # explicit
    assert np.allclose(RK_MATRIX.sum(axis=1), RK_NODES, atol=1e-15)
    for k in range(1, RK_ORDER + 1):
        assert RK_WEIGHTS @ RK_NODES ** (k - 1) == pytest.approx(1.0 / k, abs=1e-14), k
    # y' = z y: one step gives R(z) = 1 + z b^T (I - z A)^-1 1, which matches e^z up to z^8
    for z in (0.1, -0.2):
        stability = 1.0 + z * RK_WEIGHTS @ np.linalg.solve(np.eye(len(RK_WEIGHTS)) - z * RK_MATRIX, np.ones(len(RK_WEIGHTS)))
        assert abs(stability - math.exp(z)) < 10 * abs(z) ** (RK_ORDER + 1) / math.factorial(RK_ORDER + 1)


@pytest.fixture(scope="module")
def falling(model, default_config):
    """The start posture with a random constrained velocity (a turning torso), no torques."""
    gait, xd = default_config.gait, default_config.xd
    joints, pose = start_posture(model, gait, xd, 0.0, gait.stance)
    q = model.configuration_from_stance(gait.stance, pose, joints)
    outputs = OutputMap(model)
    outputs.values_and_jacobian(q, gait.stance)
    v = outputs.constrained_basis(q, gait.stance) @ np.random.default_rng(0).normal(0.0, 0.5, 23)
    full = FullOrderModel(model)
    model.forward_kinematics(q)
    return full, gait, q, v, full.sole_pose(gait.stance)


def _integrate(falling, h_s: float, duration_s: float = 0.08) -> tuple[np.ndarray, np.ndarray]:
    full, gait, q, v, anchor = falling
    integrator = HybridIntegrator(full, gait, lambda t, q, v, stance, x: np.zeros(N_MOTORS), dt_s=h_s, baumgarte_rate_hz=0.0)
    state = HybridState(0.0, q.copy(), v.copy(), gait.stance, anchor)
    for _ in range(int(round(duration_s / h_s))):
        state.q, state.v, _ = integrator.step(state, h_s)
        state.t_s += h_s
    return state.q, state.v


def test_a_step_has_order_8_on_the_free_flyer_too(model, falling):
    # adding stage velocities to the torso's SE(3) pose instead of integrating them in
    # tangent coordinates makes the method second order (errors 4 times less per halving)
    q_ref, v_ref = _integrate(falling, 0.0025)
    errors = []
    for h in (0.04, 0.02):
        q, v = _integrate(falling, h)
        errors.append((np.linalg.norm(pin.difference(model.model, q_ref, q)), np.linalg.norm(v - v_ref)))
    (q_coarse, v_coarse), (q_fine, v_fine) = errors
    assert q_coarse / q_fine > 2.0**7 and v_coarse / v_fine > 2.0**7
    assert q_fine < 1e-9 and v_fine < 1e-8
