"""The stance IK reaches its targets, keeps the stance sole and the hip coupling, never leaves the limits."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.control.desired import desired_outputs
from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.control.outputs import OutputMap
from nao_lab.gait.gait import load_gait
from nao_lab.gait.trajectory import LinearXd
from nao_lab.math.rotations import planar_transform
from nao_lab.model.joints import joint_index

GAIT = load_gait("configs/gaits/default.yaml")


@pytest.fixture(scope="module")
def ik(model):
    return StanceIK(model, tolerance=1e-8, max_iterations=50)


def _gait_target(stance: str, s: float, x_st: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    xd = LinearXd(0.04, 0.0)
    theta = GAIT.theta_start_m + s * GAIT.step_length_m
    h, _ = desired_outputs(GAIT, xd, stance, 0.0, theta)
    h[0] = x_st + theta
    return h, planar_transform(x_st, GAIT.nominal_foot_y_m(stance), 0.0)


@pytest.mark.parametrize("stance", ["left", "right"])
@pytest.mark.parametrize("s", [0.0, 0.3, 0.5, 0.8, 1.0])
def test_ik_reaches_gait_targets_from_bent_knees(model, ik, stance, s):
    h, sole = _gait_target(stance, s)
    result = ik.solve(h, stance, sole, bent_knee_joints(model))
    assert result.converged and result.residual < 1e-8
    outputs = OutputMap(model)
    np.testing.assert_allclose(outputs.values(result.q, stance), h, atol=1e-7)
    stance_frame = "l_sole" if stance == "left" else "r_sole"
    np.testing.assert_allclose(model.transform_frame_to_world(result.q, stance_frame), sole, atol=1e-12)
    joints = result.joint_positions_rad
    assert joints[joint_index("LHipYawPitch")] == joints[joint_index("RHipYawPitch")]
    assert np.all(joints >= model.lower_rad) and np.all(joints <= model.upper_rad)


def test_random_targets_near_the_gait_are_reached_or_flagged_within_limits(model, ik):
    rng = np.random.default_rng(7)
    reached = 0
    for _ in range(40):
        h, sole = _gait_target("left", rng.uniform(0, 1))
        h[:11] += rng.normal(0.0, [0.01, 0.01, 0.01, 0.05, 0.05, 0.01, 0.01, 0.01, 0.05, 0.05, 0.05])
        result = ik.solve(h, "left", sole, bent_knee_joints(model))
        joints = result.joint_positions_rad
        assert np.all(np.isfinite(joints))
        assert np.all(joints >= model.lower_rad) and np.all(joints <= model.upper_rad)
        reached += result.converged
    assert reached >= 36


def test_unreachable_target_is_flagged_finite_and_within_limits(model, ik):
    h, sole = _gait_target("left", 0.5)
    h[2] = 0.5  # torso 50 cm up: longer than the legs
    result = ik.solve(h, "left", sole, bent_knee_joints(model))
    assert not result.converged
    assert result.residual > 0.1
    joints = result.joint_positions_rad
    assert np.all(np.isfinite(joints))
    assert np.all(joints >= model.lower_rad) and np.all(joints <= model.upper_rad)


def test_nan_warm_start_and_nan_target_never_give_nan(model, ik):
    h, sole = _gait_target("left", 0.5)
    result = ik.solve(h, "left", sole, np.full(24, np.nan))
    assert result.converged
    h[3] = np.nan
    result = ik.solve(h, "left", sole, bent_knee_joints(model))
    assert not result.converged
    assert np.all(np.isfinite(result.joint_positions_rad))


def test_warm_start_needs_few_iterations(model, ik):
    h, sole = _gait_target("left", 0.40)
    first = ik.solve(h, "left", sole, bent_knee_joints(model))
    h2, _ = _gait_target("left", 0.42)
    second = ik.solve(h2, "left", sole, first.joint_positions_rad)
    assert second.converged and second.iterations < first.iterations and second.iterations <= 3
