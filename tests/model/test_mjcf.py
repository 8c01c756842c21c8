"""The MuJoCo model against the pinocchio model: one parameter table, the same robot."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.errors import ConfigError
from nao_lab.math.rotations import matrix_from_rpy
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES
from nao_lab.model.mjcf import FOOT_BODIES, SOLE_SITES, TORSO_SITE, MjcfOptions, ServoSettings, mjcf_from_params, sole_box
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import joint_motor, robot_params
from nao_lab.model.pin import pin

mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module", params=("V6", "V5"))
def models(request):
    params = robot_params(request.param)
    mj_model = mujoco.MjModel.from_xml_string(mjcf_from_params(params))
    return NaoModel(params), mj_model, mujoco.MjData(mj_model)


def _random_configurations(model: NaoModel, count: int, seed: int = 0):
    """(4x4 torso pose, joint angles within the limits), ``count`` of them."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        torso = np.eye(4)
        torso[:3, :3] = matrix_from_rpy(*rng.uniform(-np.pi, np.pi, 3))
        torso[:3, 3] = rng.uniform(-1.0, 1.0, 3)
        yield torso, rng.uniform(model.lower_rad, model.upper_rad)


def _set(mj_model, mj_data, torso: np.ndarray, joints_rad: np.ndarray) -> None:
    quaternion_xyzw = pin.SE3ToXYZQUAT(pin.SE3(torso[:3, :3], torso[:3, 3]))[3:]
    mj_data.qpos[:3] = torso[:3, 3]
    mj_data.qpos[3:7] = np.roll(quaternion_xyzw, 1)
    for name, angle in zip(JOINT_NAMES, joints_rad):
        mj_data.qpos[mj_model.joint(name).qposadr[0]] = angle
    mujoco.mj_forward(mj_model, mj_data)


def _pose(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = np.asarray(rotation).reshape(3, 3)
    transform[:3, 3] = position
    return transform


def test_total_mass_is_the_tables(models):
    model, mj_model, _ = models
    assert mj_model.body_subtreemass[mj_model.body("torso").id] == pytest.approx(model.mass_kg, abs=1e-12)


def test_frames_and_centre_of_mass_agree_at_random_configurations(models):
    model, mj_model, mj_data = models
    worst_m, worst_rot = 0.0, 0.0
    for torso, joints in _random_configurations(model, 20):
        _set(mj_model, mj_data, torso, joints)
        q = model.configuration(torso, joints)
        model.forward_kinematics(q)
        poses = {"torso": _pose(mj_data.site(TORSO_SITE).xpos, mj_data.site(TORSO_SITE).xmat)}
        for side in ("left", "right"):
            site = mj_data.site(SOLE_SITES[side])
            body = mj_data.body(FOOT_BODIES[side])
            poses[SOLE_SITES[side]] = _pose(site.xpos, site.xmat)
            poses[FOOT_BODIES[side]] = _pose(body.xpos, body.xmat)
        for name, pose in poses.items():
            expected = model.frame_transform(name)
            worst_m = max(worst_m, np.abs(pose[:3, 3] - expected[:3, 3]).max())
            worst_rot = max(worst_rot, np.abs(pose[:3, :3] - expected[:3, :3]).max())
        com = mj_data.subtree_com[mj_model.body("torso").id]
        np.testing.assert_allclose(com, model.center_of_mass(q), atol=1e-9)
    assert worst_m < 1e-9 and worst_rot < 1e-9


def test_mass_matrices_agree_so_do_the_inertias(models):
    """With the torso upright both free joints share their velocity convention, so the joint
    space inertia matrices must agree, less the motors' armature MuJoCo adds."""
    model, mj_model, mj_data = models
    rng = np.random.default_rng(1)
    torso = np.eye(4)
    torso[:3, 3] = (0.2, -0.1, 0.3)
    joints = rng.uniform(model.lower_rad, model.upper_rad)
    _set(mj_model, mj_data, torso, joints)
    mass_mj = np.zeros((mj_model.nv, mj_model.nv))
    mujoco.mj_fullM(mj_model, mj_data, mass_mj)
    mass_mj -= np.diag(mj_model.dof_armature)
    mass_pin = pin.crba(model.model, model.data, model.configuration(torso, joints))
    mass_pin = np.triu(mass_pin) + np.triu(mass_pin, 1).T
    mj_dofs = list(range(6)) + [mj_model.joint(name).dofadr[0] for name in JOINT_NAMES]
    pin_dofs = list(range(6)) + list(model.v_index)
    np.testing.assert_allclose(mass_mj[np.ix_(mj_dofs, mj_dofs)], mass_pin[np.ix_(pin_dofs, pin_dofs)], atol=1e-12)


def test_limits_armature_damping_and_servos_come_from_the_tables(models):
    model, mj_model, _ = models
    servo = ServoSettings()
    for joint in model.params.joints:
        mj_joint = mj_model.joint(joint.name)
        np.testing.assert_allclose(mj_joint.range, (joint.lower_rad, joint.upper_rad))
        motor = joint_motor(joint.name)
        share = 0.5 if joint.name in HIP_COUPLING else 1.0
        assert mj_model.dof_armature[mj_joint.dofadr[0]] == pytest.approx(share * motor.rotor_inertia_kgm2 * motor.gear_ratio**2)
        assert mj_model.dof_damping[mj_joint.dofadr[0]] == 0.0  # the back-EMF is an actuator, within the current limit
        if joint.name == HIP_COUPLING[1]:
            continue
        # the torque-speed line through the gearbox: a saturated servo and the back-EMF damper
        stall_nm = servo.gearbox_efficiency * motor.stall_torque_nm
        damping = stall_nm / motor.no_load_speed_rad_s
        actuator = mj_model.actuator(joint.name)
        np.testing.assert_allclose(actuator.forcerange, (-stall_nm, stall_nm))
        assert mj_model.actuator(joint.name + "_back_emf").gainprm[2] == pytest.approx(-damping)
        # the current limit (default: the URDF's effort) bounds their sum
        limit_nm = min(joint.effort_limit_nm, stall_nm)
        np.testing.assert_allclose(mj_model.jnt_actfrcrange[mj_joint.id], (-limit_nm, limit_nm))
        # a PD servo tuned on the lossless back-EMF: unsaturated and unloaded, a first-order lag
        # of the chosen time constant with a lossless gearbox
        kv = servo.velocity_gain_ratio * motor.back_emf_damping_nm_s_rad
        assert actuator.biasprm[2] == pytest.approx(-kv)
        assert actuator.gainprm[0] == pytest.approx((motor.back_emf_damping_nm_s_rad + kv) / servo.time_constant_s)
        assert -actuator.biasprm[1] == pytest.approx(actuator.gainprm[0])
    assert mj_model.nu == 2 * 23  # one motor for the two hip yaw-pitch joints, a servo and a damper each
    assert mj_model.opt.timestep == pytest.approx(0.001)


def test_leg_motors_match_the_datasheet():
    hip, knee = joint_motor("LHipRoll"), joint_motor("RKneePitch")
    assert hip.gear_ratio == 201.3 and knee.gear_ratio == 130.85
    assert hip.stall_torque_nm == pytest.approx(13.0845, abs=1e-3)
    assert knee.stall_torque_nm == pytest.approx(8.5053, abs=1e-3)
    assert 1.6 < knee.continuous_torque_nm < 2.5 < hip.continuous_torque_nm < 3.6


def test_the_hip_yaw_pitch_joints_are_held_equal():
    params = robot_params("V6")
    mj_model = mujoco.MjModel.from_xml_string(mjcf_from_params(params))
    mj_data = mujoco.MjData(mj_model)
    mj_model.opt.gravity[:] = 0.0
    mj_data.ctrl[mj_model.actuator("LHipYawPitch").id] = -0.3
    mj_data.ctrl[[i for i in range(mj_model.nu) if mj_model.actuator(i).name.endswith("_back_emf")]] = 1.0  # drivers on
    mujoco.mj_step(mj_model, mj_data, nstep=1000)
    left, right = (mj_data.qpos[mj_model.joint(name).qposadr[0]] for name in HIP_COUPLING)
    # within a servo of finite gain (81 N m/rad through the gearbox) against the about 0.85 N m
    # the coupling's constraint carries at rest
    assert left == pytest.approx(-0.3, abs=0.015)
    assert right == pytest.approx(left, abs=1e-3)


def test_sole_boxes_cover_the_sole_outline():
    params = robot_params("V6")
    outline = np.array(params.left_sole_outline_m)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        centre, half = sole_box(params, side)
        points = outline * (1.0, sign)
        assert (np.abs(points - centre[:2]) <= half[:2] + 1e-12).all()
        assert 2 * half[0] == pytest.approx(0.1548, abs=1e-3) and 2 * half[1] == pytest.approx(0.0905, abs=1e-3)
        assert centre[2] - half[2] == pytest.approx(-params.sole_below_ankle_m)  # bottom face on the sole plane


def test_bad_options_are_refused():
    with pytest.raises(ConfigError, match="timestep"):
        MjcfOptions(timestep_s=0.02)
    with pytest.raises(ConfigError, match="time constant"):
        ServoSettings(time_constant_s=0.0)
