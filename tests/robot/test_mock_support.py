"""The kinematic mock's support on its own (nao_lab.robot.mock_support): landings switch the
stance and rest the new stance sole where it came down, the slip moves it by what was drawn,
the shortfall slides it back by its fraction of the torso's forward motion, and standing on
both feet the floor holds both soles where they are."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from nao_lab.control.ik import bent_knee_joints
from nao_lab.errors import NaoLabError
from nao_lab.math.rotations import planar_pose, planar_transform
from nao_lab.model.joints import joint_index
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import robot_params
from nao_lab.model.postures import stand_init_joints
from nao_lab.robot.mock_disturbances import MockDisturbances
from nao_lab.robot.mock_sensors import fsr_foot_weights_kg
from nao_lab.robot.mock_support import MockSupport

PARAMS = robot_params("V6")
DT_S = 0.002
T0_NS = 1_000_000_000
# the nominal body but the walking disturbances: slip, shortfall, a touchdown that settles
WALKING = MockDisturbances(seed=4, link_scale_range=0.0, encoder_offset_sigma_rad=0.0, encoder_noise_sigma_rad=0.0)


def _support(joints_rad, disturbances=None, double_support=False, rng=None, model=None):
    d = disturbances or MockDisturbances.none()
    return MockSupport(
        model or NaoModel(PARAMS),
        d,
        rng if rng is not None else np.random.default_rng(d.seed),
        joints_rad,
        "left",
        planar_transform(0.1, 0.05, 0.2),
        substep_s=DT_S,
        contact_height_m=0.001,
        lift_height_m=0.005,
        double_support=double_support,
        support_switch_share=0.6,
        set_down_share=0.25,
    )


def _bent(model) -> np.ndarray:
    return bent_knee_joints(model)


def _lift_right(joints_rad: np.ndarray, knee_rad: float = 0.3) -> np.ndarray:
    lifted = joints_rad.copy()
    lifted[joint_index("RKneePitch")] += knee_rad
    lifted[joint_index("RHipPitch")] -= 0.5 * knee_rad
    lifted[joint_index("RAnklePitch")] -= 0.5 * knee_rad
    return lifted


def _sway(joints_rad: np.ndarray, lateral_rad: float) -> np.ndarray:
    """Hip and ankle rolls as a parallelogram: both soles stay parallel to the floor; positive
    sways the body over the right foot."""
    swayed = joints_rad.copy()
    for side in ("L", "R"):
        swayed[joint_index(f"{side}HipRoll")] += lateral_rad
        swayed[joint_index(f"{side}AnkleRoll")] -= lateral_rad
    return swayed


def _run(support, joints_rad, steps, time_ns=T0_NS):
    for k in range(steps):
        support.step(DT_S, joints_rad, time_ns + int(k * DT_S * 1e9))
    return time_ns + int(steps * DT_S * 1e9)


def _sole_poses(support, joints_rad):
    """(left, right) 4x4 sole poses in the world."""
    _, stance_sole, other_sole, _ = support.bodies(joints_rad)
    return (stance_sole, other_sole) if support.stance == "left" else (other_sole, stance_sole)


def test_a_landing_switches_the_stance_and_rests_the_new_stance_sole_flat_where_it_landed():
    model = NaoModel(PARAMS)
    stand = _bent(model)
    support = _support(stand, model=model)
    left_before, _ = _sole_poses(support, stand)
    t_ns = _run(support, _lift_right(stand), 5)
    assert support.stance == "left" and not support.landings
    assert _sole_poses(support, _lift_right(stand))[1][2, 3] > 0.005  # swinging
    _, right_at_touchdown = _sole_poses(support, stand)  # where the joints bring it down
    support.step(DT_S, stand, t_ns)
    assert support.stance == "right"
    assert [(landing.side, landing.stamp_ns) for landing in support.landings] == [("right", t_ns)]
    # the ideal robot: no slip, no shortfall, no tilt; the sole lies flat where it came down
    pose = support.stance_pose
    np.testing.assert_allclose(pose, planar_transform(*planar_pose(right_at_touchdown)), atol=1e-12)
    np.testing.assert_allclose(pose[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
    landing = support.landings[0]
    np.testing.assert_allclose((landing.x_m, landing.y_m, landing.yaw_rad), planar_pose(right_at_touchdown), atol=1e-12)
    # and the old stance sole, now the swing sole, is where it stood
    np.testing.assert_allclose(_sole_poses(support, stand)[0], left_before, atol=1e-12)


def test_a_tilted_landing_settles_flat_over_the_touchdown_and_slips_by_what_was_drawn():
    model = NaoModel(PARAMS)
    stand = _bent(model)
    rng = np.random.default_rng(WALKING.seed)
    support = _support(stand, WALKING, rng=rng, model=model)
    t_ns = _run(support, _lift_right(stand), 5)
    down = stand.copy()
    down[joint_index("RAnkleRoll")] += 0.03  # the foot comes down rolled
    _, right_at_touchdown = _sole_poses(support, down)
    assert abs(right_at_touchdown[2, 2]) < 1.0 - 1e-5  # tilted
    drawn = copy.deepcopy(rng)  # the draws the landing makes, in its order
    expected_shortfall = float(np.clip(drawn.normal(WALKING.step_shortfall, WALKING.step_shortfall_sigma), 0.0, 0.95))
    sigma = (WALKING.landing_slip_sigma_m, WALKING.landing_slip_sigma_m, WALKING.landing_slip_yaw_sigma_rad)
    expected_slip = drawn.normal(0.0, sigma)
    support.step(DT_S, down, t_ns)
    assert support.stance == "right" and support.stance_shortfall == expected_shortfall
    # nothing jumps at touchdown: the stance sole is where the swing sole came down, tilted
    np.testing.assert_allclose(support.stance_pose, right_at_touchdown, atol=1e-12)
    assert support.settled_stance_pose()[2, 2] == pytest.approx(1.0, abs=1e-12)
    # the left foot lifted and the right leg held still (no forward motion over the right
    # sole, no shortfall): over the touchdown it rolls flat and slips by the drawn x, y, yaw
    lift_left = down.copy()
    lift_left[joint_index("LKneePitch")] += 0.6
    lift_left[joint_index("LHipPitch")] -= 0.3
    lift_left[joint_index("LAnklePitch")] -= 0.3
    _run(support, lift_left, int(WALKING.touchdown_s / DT_S) + 2, t_ns + int(DT_S * 1e9))
    assert support.stance == "right" and len(support.landings) == 1
    pose = support.stance_pose
    np.testing.assert_allclose(pose[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(np.array(planar_pose(pose)) - planar_pose(right_at_touchdown), expected_slip, atol=1e-12)
    np.testing.assert_allclose(support.settled_stance_pose(), pose, atol=1e-12)


def test_the_stance_sole_slides_back_by_its_shortfall_of_the_torsos_forward_motion_only():
    model = NaoModel(PARAMS)
    lifted = _lift_right(_bent(model), knee_rad=0.6)
    support = _support(lifted, WALKING, model=model)
    shortfall = support.stance_shortfall
    assert 0.0 < shortfall < 0.95
    start = planar_pose(support.stance_pose)
    torso_x_m = []
    t_ns = T0_NS
    # rock the torso forward over the stance sole, then back, then forward again
    for pitch_rad in (*np.linspace(0.0, -0.06, 7), *np.linspace(-0.06, 0.0, 7), *np.linspace(0.0, -0.04, 5)):
        joints = lifted.copy()
        joints[joint_index("LAnklePitch")] += pitch_rad
        sole_to_torso = model.transform_sole_to_torso("left", joints)
        torso_x_m.append(float(-(sole_to_torso[:3, :3].T @ sole_to_torso[:3, 3])[0]))
        t_ns = _run(support, joints, 1, t_ns)
    assert support.stance == "left" and not support.landings
    forward_m = np.clip(np.diff([torso_x_m[0], *torso_x_m]), 0.0, None).sum()
    assert forward_m > 0.005 and np.diff(torso_x_m).min() < -0.001  # it went both ways
    x, y, yaw = planar_pose(support.stance_pose)
    # back along the sole's own x axis (yawed 0.2 rad in the world)
    np.testing.assert_allclose([x, y], np.array(start[:2]) - shortfall * forward_m * np.array([np.cos(0.2), np.sin(0.2)]), atol=1e-12)
    assert yaw == pytest.approx(start[2], abs=1e-12)


@pytest.mark.parametrize("lateral_rad, landed", [(0.0, True), (-0.25, False)])
def test_a_foot_set_down_with_the_weight_over_the_other_is_held_not_landed(lateral_rad, landed):
    model = NaoModel(PARAMS)
    swayed = _sway(_bent(model), lateral_rad)
    support = _support(swayed, model=model)
    left_before, _ = _sole_poses(support, swayed)
    share = support.bodies(swayed)[3]
    assert (share >= 0.25) == landed  # the weight over both feet, or over the left
    t_ns = _run(support, _lift_right(swayed), 5)
    _, right_set_down = _sole_poses(support, swayed)
    support.step(DT_S, swayed, t_ns)
    if landed:
        assert support.stance == "right" and len(support.landings) == 1 and not support.on_both_feet
        return
    assert support.stance == "left" and not support.landings and support.on_both_feet
    # held where it came down, the stance sole unmoved
    left, right = _sole_poses(support, swayed)
    np.testing.assert_allclose(left, left_before, atol=1e-12)
    np.testing.assert_allclose(right, planar_transform(*planar_pose(right_set_down)), atol=1e-12)


def test_standing_on_both_feet_keeps_both_soles_where_they_were_and_the_loaded_one_is_the_stance():
    model = NaoModel(PARAMS)
    stand = stand_init_joints()
    support = _support(stand, double_support=True, model=model)
    assert support.on_both_feet
    left_before, right_before = _sole_poses(support, stand)
    _, _, _, share = support.bodies(stand)
    assert share == pytest.approx(0.5, abs=0.05)  # StandInit: the centre of mass about midway
    t_ns = T0_NS
    shares = []
    for lateral_rad in np.linspace(0.0, 0.3, 31):
        joints = _sway(stand, lateral_rad)
        t_ns = _run(support, joints, 5, t_ns)
        support.choose_stance(joints)
        left, right = _sole_poses(support, joints)
        np.testing.assert_allclose(left, left_before, atol=1e-12)
        np.testing.assert_allclose(right, right_before, atol=1e-12)
        shares.append(support.bodies(joints)[3] if support.stance == "left" else 1.0 - support.bodies(joints)[3])
    assert support.stance == "right" and not support.landings
    # the right foot's share grew as the body swayed over it
    assert shares[-1] > 0.6 and np.all(np.diff(shares) > -1e-9)
    # the feet bear the whole robot between them
    weights = fsr_foot_weights_kg(support.stance, support.bodies(joints)[3], model.mass_kg)
    assert sum(weights) == pytest.approx(model.mass_kg, rel=1e-12) and weights[1] > weights[0]
    # lifting the left foot: it swings off, the right one stays where it stood
    lifted = joints.copy()
    lifted[joint_index("LKneePitch")] += 0.4
    lifted[joint_index("LHipPitch")] -= 0.2
    lifted[joint_index("LAnklePitch")] -= 0.2
    _run(support, lifted, 1, t_ns)
    assert not support.on_both_feet and support.stance == "right"
    np.testing.assert_allclose(support.stance_pose, right_before, atol=1e-12)


def test_tipping_over_turns_the_stance_sole_and_nothing_lands():
    model = NaoModel(PARAMS)
    stand = _bent(model)
    support = _support(stand, double_support=True, model=model)
    support.tip_over(1.0, "pitch")
    assert support.tipping and not support.on_both_feet
    _run(support, stand, 100)  # 0.2 s at 1 rad/s
    assert support.topple.angle_rad == pytest.approx(0.2)
    assert support.bodies(stand)[3] == 0.0 and not support.landings
    support.get_up()
    assert not support.tipping


@pytest.mark.parametrize("switch, set_down", [(0.4, 0.25), (1.0, 0.25), (0.6, 0.5), (0.6, -0.1)])
def test_refuses_shares_out_of_range(switch, set_down):
    with pytest.raises(NaoLabError):
        MockSupport(
            NaoModel(PARAMS),
            MockDisturbances.none(),
            np.random.default_rng(0),
            stand_init_joints(),
            "left",
            np.eye(4),
            substep_s=DT_S,
            contact_height_m=0.001,
            lift_height_m=0.005,
            double_support=False,
            support_switch_share=switch,
            set_down_share=set_down,
        )
