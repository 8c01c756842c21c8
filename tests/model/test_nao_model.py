"""The NAO model against the documented facts, and every Jacobian against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.control.outputs import OutputMap
from nao_lab.errors import ConfigError, FrameNotFoundError, UnknownJointError
from nao_lab.model.constraints import constraint_jacobian
from nao_lab.model.joints import JOINT_NAMES, LEG_JOINTS, UPPER_JOINTS, mirror_joint_vector
from nao_lab.model.nao_model import FootTagMounting, NaoModel
from nao_lab.model.params import robot_params
from nao_lab.model.pin import pin
from nao_lab.model.urdf import urdf_from_params


def test_total_mass_matches_the_documented_model_sums():
    assert NaoModel(robot_params("V6")).mass_kg == pytest.approx(5.35975, abs=1e-9)
    assert NaoModel(robot_params("V5")).mass_kg == pytest.approx(5.30535, abs=1e-9)


def test_v6_differs_from_v5_only_in_the_head():
    v5, v6 = robot_params("V5"), robot_params("V6")
    differing = [a.name for a, b in zip(v5.links, v6.links) if a != b]
    assert differing == ["Head"]
    assert v5.joints == v6.joints


def test_zero_pose_sole_to_torso_height(model):
    for side, y in (("left", 0.05), ("right", -0.05)):
        sole = model.transform_sole_to_torso(side, np.zeros(24))
        np.testing.assert_allclose(sole[:3, 3], [0.0, y, -(0.085 + 0.1 + 0.1029 + 0.04519)], atol=1e-12)
        np.testing.assert_allclose(sole[:3, :3], np.eye(3), atol=1e-12)


def test_the_model_has_the_papers_24_joints_and_a_free_flyer(model):
    assert model.nq == 31 and model.nv == 30
    assert len(model.joint_names) == 24 and len(UPPER_JOINTS) == 12
    assert set(JOINT_NAMES) == {j.name for j in model.params.joints}
    assert "LHand" not in JOINT_NAMES and "RHand" not in JOINT_NAMES


def test_limits_come_from_the_table(model):
    table = {j.name: j for j in model.params.joints}
    for i, name in enumerate(model.joint_names):
        joint_model = model.model.joints[model.model.getJointId(name)]
        assert model.model.lowerPositionLimit[joint_model.idx_q] == pytest.approx(table[name].lower_rad)
        assert model.model.upperPositionLimit[joint_model.idx_q] == pytest.approx(table[name].upper_rad)
        assert model.lower_rad[i] == table[name].lower_rad
        assert model.velocity_limit_rad_s[i] == table[name].velocity_limit_rad_s
    # spot checks against the documented ranges
    assert table["LKneePitch"].lower_rad == pytest.approx(np.radians(-5.29), abs=1e-4)
    assert table["RKneePitch"].upper_rad == pytest.approx(np.radians(121.47), abs=3e-4)
    assert table["LHipYawPitch"].upper_rad == pytest.approx(0.74081)


def test_hip_yaw_pitch_axes_are_unit_and_mirror(model):
    left = np.array(model.params.joint("LHipYawPitch").axis)
    right = np.array(model.params.joint("RHipYawPitch").axis)
    assert np.linalg.norm(left) == pytest.approx(1.0)
    np.testing.assert_allclose(left * [1, 1, -1], right)


def test_urdf_round_trips_through_pinocchio():
    text = urdf_from_params(robot_params("V6"))
    reloaded = pin.buildModelFromXML(text)
    assert reloaded.nq == 24
    assert reloaded.existFrame("l_sole") and reloaded.existFrame("r_sole")


def test_frames_for_torso_soles_and_tag_mountings():
    mounting = FootTagMounting(offset_m=(0.03, 0.01), height_m=0.05, yaw_rad=0.2)
    model = NaoModel(tag_mountings={"left": mounting})
    q = model.configuration(np.eye(4), np.zeros(24))
    sole = model.transform_frame_to_world(q, "l_sole")
    tag = model.frame_transform("l_foot_tag")
    np.testing.assert_allclose(np.linalg.inv(sole) @ tag, mounting.transform_tag_to_sole(), atol=1e-12)
    with pytest.raises(FrameNotFoundError, match="l_sole"):
        model.frame_id("left_sole")


def test_unknown_version_is_a_config_error():
    with pytest.raises(ConfigError, match="V7"):
        robot_params("V7")


def test_unknown_joint_lists_the_valid_names():
    with pytest.raises(UnknownJointError, match="LKneePitch"):
        robot_params().joint("LKnee")


def test_mirror_of_a_joint_vector_is_an_involution_and_swaps_legs():
    rng = np.random.default_rng(1)
    q = rng.normal(size=24)
    np.testing.assert_allclose(mirror_joint_vector(mirror_joint_vector(q)), q)
    mirrored = dict(zip(JOINT_NAMES, mirror_joint_vector(q)))
    original = dict(zip(JOINT_NAMES, q))
    assert mirrored["LHipRoll"] == -original["RHipRoll"]
    assert mirrored["LHipPitch"] == original["RHipPitch"]
    assert mirrored["RHipYawPitch"] == original["LHipYawPitch"]


def test_mirrored_joints_give_mirrored_sole_poses(model):
    rng = np.random.default_rng(2)
    for _ in range(5):
        joints = rng.uniform(-0.3, 0.3, 24)
        left = model.transform_sole_to_torso("left", joints)
        right_of_mirror = model.transform_sole_to_torso("right", mirror_joint_vector(joints))
        flip = np.diag([1.0, -1.0, 1.0, 1.0])
        np.testing.assert_allclose(flip @ left @ flip, right_of_mirror, atol=1e-12)


def _random_configuration(model: NaoModel, rng: np.random.Generator) -> np.ndarray:
    joints = rng.uniform(model.lower_rad * 0.5, model.upper_rad * 0.5)
    torso = np.eye(4)
    torso[:3, :3] = pin.rpy.rpyToMatrix(*rng.uniform(-0.3, 0.3, 3))
    torso[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return model.configuration(torso, joints)


@pytest.mark.parametrize("frame", ["torso", "l_sole", "r_sole", "l_foot_tag"])
def test_frame_jacobians_match_finite_differences(model, frame):
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = _random_configuration(model, rng)
        jacobian = model.frame_jacobian(q, frame, pin.LOCAL)
        numeric = np.zeros_like(jacobian)
        placement = pin.SE3(model.transform_frame_to_world(q, frame))
        eps = 1e-6
        for i in range(model.nv):
            dv = np.zeros(model.nv)
            dv[i] = eps
            plus = pin.SE3(model.transform_frame_to_world(pin.integrate(model.model, q, dv), frame))
            minus = pin.SE3(model.transform_frame_to_world(pin.integrate(model.model, q, -dv), frame))
            twist_plus, twist_minus = pin.log6(placement.inverse() * plus), pin.log6(placement.inverse() * minus)  # .vector views them
            numeric[:, i] = (twist_plus.vector - twist_minus.vector) / (2 * eps)
        np.testing.assert_allclose(jacobian, numeric, atol=1e-6)


@pytest.mark.parametrize("stance", ["left", "right"])
def test_output_jacobian_matches_finite_differences(model, stance):
    outputs = OutputMap(model)
    rng = np.random.default_rng(4)
    for _ in range(3):
        q = _random_configuration(model, rng)
        _, jacobian = outputs.values_and_jacobian(q, stance)
        numeric = np.zeros_like(jacobian)
        eps = 1e-7
        for i in range(model.nv):
            dv = np.zeros(model.nv)
            dv[i] = eps
            numeric[:, i] = (outputs.values(pin.integrate(model.model, q, dv), stance) - outputs.values(pin.integrate(model.model, q, -dv), stance)) / (2 * eps)
        np.testing.assert_allclose(jacobian, numeric, atol=1e-6)


@pytest.mark.parametrize("stance", ["left", "right"])
def test_constrained_basis_keeps_the_stance_sole_still_and_the_hips_coupled(model, stance):
    outputs = OutputMap(model)
    q = _random_configuration(model, np.random.default_rng(5))
    outputs.values_and_jacobian(q, stance)
    basis = outputs.constrained_basis(q, stance)
    assert basis.shape == (30, 23)
    np.testing.assert_allclose(constraint_jacobian(model, stance) @ basis, 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(basis) == 23
    # moving along the basis leaves the stance sole where it was (to second order)
    sole = "l_sole" if stance == "left" else "r_sole"
    before = model.transform_frame_to_world(q, sole)
    u = np.random.default_rng(6).normal(size=23) * 1e-5
    after = model.transform_frame_to_world(pin.integrate(model.model, q, basis @ u), sole)
    assert np.abs(after - before).max() < 1e-8
    assert LEG_JOINTS[stance][0] == outputs.reduced_joint_names(stance)[0]


def test_sole_to_torso_with_the_constant_base_is_the_general_configurations(model):
    """The identity base is pinocchio's own conversion of the identity, so the fast path gives the
    same bits as building the configuration from np.eye(4)."""
    from nao_lab.model.nao_model import IDENTITY_BASE_XYZQUAT, SOLE_FRAMES, se3_from_matrix

    assert np.array_equal(IDENTITY_BASE_XYZQUAT, pin.SE3ToXYZQUAT(se3_from_matrix(np.eye(4))))
    rng = np.random.default_rng(5)
    for _ in range(20):
        joints = model.clamp_joints(rng.uniform(-1.0, 1.0, len(JOINT_NAMES)))
        for side in ("left", "right"):
            general = model.transform_frame_to_world(model.configuration(np.eye(4), joints), SOLE_FRAMES[side])
            assert np.array_equal(model.transform_sole_to_torso(side, joints), general)
