"""Gait feasibility on the full model: ZMP from RNEA, impact invariance, limits."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.control.feasibility import check_gait, contact_wrench, sample_step, zmp_in_world
from nao_lab.control.gait_design import GaitDesign, gait_from_design
from nao_lab.control.outputs import OutputMap
from nao_lab.gait.gait import load_gait
from nao_lab.model.constraints import constraint_jacobian
from nao_lab.model.pin import pin
from nao_lab.sim.hybrid import reset_map


def test_default_gait_is_feasible_with_a_10mm_zmp_margin(model):
    report = check_gait(model, load_gait("configs/gaits/default.yaml"))
    assert report.feasible, report.failures
    assert report.zmp_margin_m >= 0.010
    assert report.joint_limit_margin_rad >= 0.05
    assert report.impact_position_residual < 1e-6
    assert report.impact_velocity_residual < 5e-3


def test_static_zmp_is_the_centre_of_mass_projection(model):
    motion = sample_step(model, load_gait("configs/gaits/default.yaml"), 0.04, samples=12)
    q = motion.q[5]
    zmp = zmp_in_world(contact_wrench(model, q, np.zeros(30), np.zeros(30)))
    np.testing.assert_allclose(zmp, model.center_of_mass(q)[:2], atol=1e-9)
    wrench = contact_wrench(model, q, np.zeros(30), np.zeros(30))  # .linear views it: keep it alive
    assert wrench.linear[2] == pytest.approx(model.mass_kg * 9.81, rel=1e-6)


def test_a_gait_without_sway_tips_over_the_inner_edge(model):
    gait = gait_from_design(GaitDesign(sway_m=(0.0, 0.0, 0.0)))
    report = check_gait(model, gait)
    assert not report.feasible
    assert report.zmp_margin_m < 0.0
    assert any("ZMP" in f for f in report.failures)


def test_a_gait_with_too_low_a_torso_hits_the_joint_limits(model):
    report = check_gait(model, gait_from_design(GaitDesign(base_height_m=0.22)))
    assert not report.feasible
    assert any("joint-limit" in f or "IK" in f for f in report.failures)


def test_reset_map_stops_the_landing_sole_and_conserves_momentum_about_it(model):
    outputs = OutputMap(model)
    motion = sample_step(model, load_gait("configs/gaits/default.yaml"), 0.04, samples=20)
    q = motion.q[10]
    rng = np.random.default_rng(0)
    v_minus = motion.v[10] + rng.normal(0, 0.05, 30)
    v_plus, impulse = reset_map(model, q, v_minus, "right")
    outputs.values_and_jacobian(q, "right")
    np.testing.assert_allclose(constraint_jacobian(model, "right") @ v_plus, 0.0, atol=1e-10)
    # an impact with a sole already at rest changes nothing
    resting = outputs.constrained_basis(q, "right") @ rng.normal(0, 0.1, 23)
    v_same, no_impulse = reset_map(model, q, resting, "right")
    np.testing.assert_allclose(v_same, resting, atol=1e-10)
    assert np.abs(no_impulse).max() < 1e-9
    # kinetic energy never grows in a plastic impact
    inertia = pin.crba(model.model, model.data, q)
    inertia = np.triu(inertia) + np.triu(inertia, 1).T
    assert v_plus @ inertia @ v_plus <= v_minus @ inertia @ v_minus + 1e-12
