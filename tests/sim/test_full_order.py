"""The hybrid full-order model: constrained dynamics (Eqs. 2-7), reset map (Eq. 9), a walk."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from nao_lab.control.outputs import OutputMap
from nao_lab.control.position_controller import start_posture
from nao_lab.model.nao_model import SOLE_FRAMES
from nao_lab.sim.full_order import N_MOTORS, FullOrderModel
from nao_lab.sim.hybrid import reset_map
from nao_lab.trial.full_order_simulation import run_full_order_simulation


@pytest.fixture(scope="module")
def standing(model, default_config):
    gait, xd = default_config.gait, default_config.xd
    joints, pose = start_posture(model, gait, xd, 0.01, gait.stance)
    q = model.configuration_from_stance(gait.stance, pose, joints)
    return q, gait.stance


def test_constrained_dynamics_keep_the_constraints_and_match_eq_4(model, standing):
    q, stance = standing
    full = FullOrderModel(model)
    outputs = OutputMap(model)
    outputs.values_and_jacobian(q, stance)
    basis = outputs.constrained_basis(q, stance)
    rng = np.random.default_rng(0)
    v = basis @ rng.normal(0.0, 0.5, basis.shape[1])
    u = rng.normal(0.0, 1.0, N_MOTORS)
    dynamics = full.dynamics(q, v, stance)
    a = dynamics.acceleration(u)
    # Eq. (3): J q'' + J' q' = 0 ; Eq. (4): M q'' + c̄ = B̄ u ; Eq. (2) with F of Eq. (6)
    assert np.abs(dynamics.constraint_jacobian @ a + dynamics.constraint_drift).max() < 1e-9
    assert np.abs(dynamics.inertia @ a + dynamics.bias_bar - dynamics.actuation_bar @ u).max() < 1e-9
    force = dynamics.constraint_force(u)
    residual = dynamics.inertia @ a + dynamics.bias - dynamics.actuation @ u - dynamics.constraint_jacobian.T @ force
    assert np.abs(residual).max() < 1e-9
    # the drift J' q' against a finite difference of J q' along the motion
    h = 1e-6
    def twist(sign):
        q_h = pin.integrate(model.model, q, sign * h * v)
        pin.computeJointJacobians(model.model, model.data, q_h)
        pin.updateFramePlacements(model.model, model.data)
        return pin.getFrameJacobian(model.model, model.data, model.frame_id(SOLE_FRAMES[stance]), pin.LOCAL) @ v
    finite = (twist(1.0) - twist(-1.0)) / (2 * h)
    assert np.allclose(finite, dynamics.constraint_drift[:6], atol=1e-6)


def test_reset_map_stops_the_landing_foot_and_loses_energy(model, standing):
    q, stance = standing
    full = FullOrderModel(model)
    rng = np.random.default_rng(1)
    landing = "right" if stance == "left" else "left"
    for _ in range(5):
        v_minus = rng.normal(0.0, 0.5, model.nv)
        v_plus, _ = reset_map(model, q, v_minus, landing)
        twist = model.frame_jacobian(q, SOLE_FRAMES[landing], pin.LOCAL) @ v_plus
        assert np.abs(twist).max() < 1e-10
        left, right = model.hip_coupling_index
        assert abs(v_plus[model.v_index[left]] - v_plus[model.v_index[right]]) < 1e-10
        assert full.kinetic_energy_j(q, v_plus) <= full.kinetic_energy_j(q, v_minus) + 1e-12


def test_a_walk_converges_keeps_the_stance_sole_and_contracts_at_impacts(default_config):
    result = run_full_order_simulation(default_config, 1.9, analyse=False)
    summary = result.summary()
    assert summary["steps"] == 2
    assert abs(summary["final_x_error_m"]) < 1e-6
    assert np.abs(result.y_base_m - result.y_desired_m).max() < 1e-5
    assert result.stance_drift_m < 1e-6
    assert result.energy_gain_j <= 1e-12
    assert result.landing_sole_twist < 1e-9
    assert result.post_impact_error_norms[0] < 1e-3 * result.error_norms[0]
    assert result.condition_b_observed
    assert not result.failures
