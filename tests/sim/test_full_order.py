"""The hybrid full-order model: constrained dynamics (Eqs. 2-7), reset map (Eq. 9), a walk,
and condition B observed on its post-impact errors."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.config import LoadedConfig
from nao_lab.control.outputs import OutputMap
from nao_lab.control.position_controller import start_posture
from nao_lab.gait.gait import gait_from_dict
from nao_lab.model.nao_model import SOLE_FRAMES
from nao_lab.model.pin import pin
from nao_lab.sim.full_order import N_MOTORS, FullOrderModel
from nao_lab.sim.hybrid import reset_map
from nao_lab.trial.full_order_simulation import observe_condition_b, run_full_order_simulation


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
    # Eq. (3): J q'' + J' q' = 0 (to rounding: the acceleration is refined on it) ;
    # Eq. (4): M q'' + c̄ = B̄ u ; Eq. (2) with F of Eq. (6)
    assert np.abs(dynamics.constraint_jacobian @ a + dynamics.constraint_drift).max() < 1e-13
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


def test_the_impact_is_the_reset_map_solved_for_the_velocity_change(model, standing):
    q, stance = standing
    full = FullOrderModel(model)
    landing = "right" if stance == "left" else "left"
    rng = np.random.default_rng(3)
    for _ in range(3):
        v_minus = rng.normal(0.0, 0.5, model.nv)
        v_kkt, impulse_kkt = reset_map(model, q, v_minus, landing)
        v_plus, impulse = full.impact(q, v_minus, landing)
        assert np.abs(v_plus - v_kkt).max() < 1e-10 and np.abs(impulse - impulse_kkt).max() < 1e-10
    # a foot that lands at rest: nothing changes, to the rounding of v itself (the KKT
    # solve moves it by ~1e-13, which every step of a walk would pick up as output error)
    outputs = OutputMap(model)
    outputs.values_and_jacobian(q, landing)
    v_at_rest = outputs.constrained_basis(q, landing) @ rng.normal(0.0, 0.5, 23)
    v_plus, impulse = full.impact(q, v_at_rest, landing)
    assert np.abs(v_plus - v_at_rest).max() < 1e-15 and np.abs(impulse).max() < 1e-15


def test_a_walk_converges_keeps_the_stance_sole_and_contracts_at_impacts(default_config):
    result = run_full_order_simulation(default_config, 1.9, analyse=False)
    summary = result.summary()
    assert summary["steps"] == 2
    assert abs(summary["final_x_error_m"]) < 1e-6
    assert np.abs(result.y_base_m - result.y_desired_m).max() < 1e-5
    assert result.stance_drift_m < 1e-6
    assert result.energy_gain_j <= 1e-12
    assert result.landing_sole_twist < 1e-9
    assert all(abs(landing.phase - 1.0) < 1e-12 for landing in result.trace.landings)  # at θ_end to rounding
    # 1 cm decays as the critically damped loop says, |y'(1 s)| = Kp t e^(-22 t) 1 cm, and
    # the second step's ~1e-15 is below what float64 resolves: at the floor
    first, second = result.post_impact_error_norms
    assert first == pytest.approx(484.0 * np.exp(-22.0) * 0.01, rel=0.01)
    floor = result.condition_b.floor
    assert 1e-13 < floor < 1e-10 and second < floor
    assert result.condition_b_observed and result.condition_b.floor_step == 2
    assert result.condition_b.text == f"strictly decreasing until the numerical floor {floor:.1e} at step 2, the last"
    assert not result.failures


def test_a_gait_that_is_not_impact_invariant_fails_condition_b_at_its_first_impact(default_config):
    raw = default_config.gait.to_dict()
    raw["coefficients"]["q_HeadYaw"] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.1]  # the next step starts it at 0
    broken = LoadedConfig(default_config.path, default_config.config, gait_from_dict(raw), default_config.xd)
    result = run_full_order_simulation(broken, 1.1, analyse=False)
    assert result.post_impact_error_norms[0] == pytest.approx(0.1, rel=1e-3)
    assert not result.condition_b_observed and result.condition_b.failed_step == 1
    assert result.failures == [f"condition B (observed): {result.condition_b.text}"]
    assert result.condition_b.text.startswith("not decreasing at step 1")


@pytest.mark.parametrize(
    "norms, holds, floor_step, failed_step, text",
    [
        ([1e-6, 1e-9, 1e-13, 5e-13], True, 3, None, "strictly decreasing until the numerical floor 1.0e-12 at step 3, then at the floor"),
        ([1e-6, 1e-9, 1e-13, 2e-12], False, 3, 4, "strictly decreasing until the numerical floor 1.0e-12 at step 3, then above it at step 4 (2.00e-12)"),
        ([1e-6, 2e-6, 1e-13], False, None, 2, "not decreasing at step 2: |x(T_2+)| = 2.00e-06 >= |x(T_1+)| = 1.00e-06 (numerical floor 1.0e-12)"),
        ([1e-3, 1e-4], True, None, None, "strictly decreasing over all 2 steps, above the numerical floor 1.0e-12"),
        ([], True, None, None, "no impact to observe"),
    ],
)
def test_condition_b_is_observed_down_to_the_floor_and_no_further(norms, holds, floor_step, failed_step, text):
    observation = observe_condition_b(norms, 1e-2, 1e-12)
    assert (observation.holds, observation.floor_step, observation.failed_step, observation.text) == (holds, floor_step, failed_step, text)
