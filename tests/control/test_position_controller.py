"""The IK-adapted controller: phase, start-up substitution, step switching, failure handling."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.control.position_controller import ControllerConfig, PositionController, start_posture
from nao_lab.gait.gait import load_gait
from nao_lab.gait.trajectory import LinearXd
from nao_lab.math.rotations import planar_transform
from nao_lab.model.nao_model import NaoModel

GAIT = load_gait("configs/gaits/default.yaml")
XD = LinearXd(0.04, -0.01)


def _controller(open_loop=False, **overrides):
    model = NaoModel()
    joints, stance_pose = start_posture(model, GAIT, XD, 0.01, "left")
    config = ControllerConfig(open_loop=open_loop, **overrides)
    return PositionController(model, GAIT, XD, config, "left", stance_pose, joints), joints, stance_pose


def test_start_posture_puts_the_base_one_centimetre_ahead(model):
    joints, stance_pose = start_posture(model, GAIT, XD, 0.01, "left")
    torso = model.transform_torso_to_world_from_stance("left", stance_pose, joints)
    assert torso[0, 3] - XD.position(0.0) == pytest.approx(0.01, abs=1e-8)
    assert stance_pose[0, 3] - torso[0, 3] == pytest.approx(-GAIT.theta_start_m, abs=1e-8)


def test_startup_substitution_until_the_error_is_inside_the_band():
    controller, joints, stance_pose = _controller(servo_lead_s=0.0)
    x_d0 = XD.position(0.0)
    out = controller.step(0.0, joints, stance_pose, x_d0 + 0.01)
    assert out.theta_source == "startup"
    assert out.theta_m == pytest.approx(x_d0 - stance_pose[0, 3])
    out = controller.step(0.02, joints, stance_pose, XD.position(0.02) + 0.001)
    assert out.theta_source == "feedback"
    assert out.theta_m == pytest.approx(XD.position(0.02) + 0.001 - stance_pose[0, 3])
    # once in, the feedback stays even if the error grows again
    out = controller.step(0.04, joints, stance_pose, XD.position(0.04) + 0.02)
    assert out.theta_source == "feedback"


def test_open_loop_uses_theta_d_and_the_planned_stance():
    controller, joints, stance_pose = _controller(open_loop=True)
    moved = stance_pose.copy()
    moved[0, 3] += 0.05  # what vision would say: ignored in open loop
    out = controller.step(0.0, joints, moved, 0.5)
    assert out.theta_source == "open_loop"
    np.testing.assert_allclose(out.transform_stance_sole_to_world, stance_pose)


def test_missing_estimate_falls_back_to_theta_d():
    controller, joints, stance_pose = _controller()
    out = controller.step(0.0, joints, stance_pose, None)
    assert out.theta_source == "fallback"


def _swing_lifted_joints(model, stance_pose) -> np.ndarray:
    """Joint angles of mid-step (the swing sole 2.56 cm up), by the stance IK."""
    from nao_lab.control.desired import desired_outputs
    from nao_lab.control.ik import StanceIK, bent_knee_joints

    theta_mid = 0.5 * (GAIT.theta_start_m + GAIT.theta_end_m)
    h, _ = desired_outputs(GAIT, XD, "left", 0.0, theta_mid)
    h[0] = stance_pose[0, 3] + theta_mid
    return StanceIK(model, tolerance=1e-9, max_iterations=60).solve(h, "left", stance_pose, bent_knee_joints(model)).joint_positions_rad


def test_step_switches_only_when_the_swing_sole_is_down_near_s_1_after_it_was_lifted(model):
    # a wide start-up band: feedback θ from the first tick; no limit on θ's rate
    controller, joints, stance_pose = _controller(servo_lead_s=0.0, startup_band_m=1.0, theta_rate_factor=None)
    late = GAIT.theta_end_m - 0.0005
    # s ~ 1 and the swing sole on the floor, but it has not left it in this step: no landing
    # (a shove that throws θ forward, or a sliding stance foot, looks so)
    out = controller.step(0.0, joints, stance_pose, stance_pose[0, 3] + late)
    assert not out.switched and out.stance == "left"
    # the swing foot rises (measured), then is down again at s ~ 1: the step ends
    controller.step(0.02, _swing_lifted_joints(model, stance_pose), stance_pose, stance_pose[0, 3] + late)
    out = controller.step(0.04, joints, stance_pose, stance_pose[0, 3] + late)
    assert out.switched and out.stance == "right" and out.step_index == 1
    # x_st and the held stance pose are now the landed foot's (one step behind, here)
    assert out.transform_stance_sole_to_world[0, 3] == pytest.approx(stance_pose[0, 3] - GAIT.step_length_m, abs=1e-6)
    assert out.transform_stance_sole_to_world[1, 3] == pytest.approx(-0.05, abs=1e-6)
    # early in a step with the swing sole down, lifted before: no switch
    controller, joints, stance_pose = _controller(servo_lead_s=0.0, startup_band_m=1.0, theta_rate_factor=None)
    controller.step(0.0, _swing_lifted_joints(model, stance_pose), stance_pose, stance_pose[0, 3] + GAIT.theta_start_m + 0.003)
    out = controller.step(0.02, joints, stance_pose, stance_pose[0, 3] + GAIT.theta_start_m + 0.003)
    assert not out.switched and out.stance == "left"


def test_the_phase_follows_a_jump_of_the_estimate_at_most_at_its_rate_limit():
    controller, joints, stance_pose = _controller(servo_lead_s=0.0, startup_band_m=1.0)
    x_st = stance_pose[0, 3]
    first = controller.step(0.0, joints, stance_pose, XD.position(0.0))
    assert first.theta_m == pytest.approx(XD.position(0.0) - x_st)
    # a shove: the estimate jumps 2 cm forward; θ moves 3 x 0.04 m/s x 20 ms a tick
    thetas = [controller.step(0.02 * k, joints, stance_pose, XD.position(0.0) + 0.02).theta_m for k in range(1, 12)]
    np.testing.assert_allclose(np.diff([first.theta_m, *thetas])[:8], 3 * 0.04 * 0.02, rtol=1e-9)
    assert thetas[-1] == pytest.approx(XD.position(0.0) + 0.02 - x_st)  # and then catches up
    # and back: the same limit
    back = controller.step(0.24, joints, stance_pose, XD.position(0.0))
    assert thetas[-1] - back.theta_m == pytest.approx(3 * 0.04 * 0.02, rel=1e-9)
    # without the limit the phase takes the estimate as it is
    controller, joints, stance_pose = _controller(servo_lead_s=0.0, startup_band_m=1.0, theta_rate_factor=None)
    controller.step(0.0, joints, stance_pose, XD.position(0.0))
    assert controller.step(0.02, joints, stance_pose, XD.position(0.0) + 0.02).theta_m == pytest.approx(XD.position(0.0) + 0.02 - x_st)


def test_failed_ik_holds_the_last_good_target_and_flags_it():
    controller, joints, stance_pose = _controller(servo_lead_s=0.0)
    good = controller.step(0.0, joints, stance_pose, XD.position(0.0))
    assert not good.ik_failed
    far = planar_transform(stance_pose[0, 3] - 0.5, 0.05, 0.0)  # the torso cannot reach x_d from here
    bad = controller.step(0.02, joints, far, XD.position(0.02))
    assert bad.ik_failed and not bad.ik_converged
    np.testing.assert_allclose(bad.joint_targets_rad, good.joint_targets_rad)


def test_targets_respect_speed_limits_per_tick():
    controller, joints, stance_pose = _controller(servo_lead_s=0.0)
    first = controller.step(0.0, joints, stance_pose, None)
    # a big jump in the desired base: the targets move at most v_max * dt
    second = controller.step(0.02, joints, planar_transform(stance_pose[0, 3] + 0.04, 0.05, 0.0), None)
    step = np.abs(second.joint_targets_rad - first.joint_targets_rad)
    assert np.all(step <= controller.model.velocity_limit_rad_s * 0.02 + 1e-12)


def _short_landing_joints(model, stance_pose, theta_m: float, x_sw_m: float) -> np.ndarray:
    """Joint angles at the end of a step whose swing sole is down only ``x_sw_m`` ahead (a short step)."""
    from nao_lab.control.desired import desired_outputs
    from nao_lab.control.ik import StanceIK, bent_knee_joints

    h, _ = desired_outputs(GAIT, XD, "left", 0.0, GAIT.theta_end_m)
    h[0], h[5] = stance_pose[0, 3] + theta_m, x_sw_m
    return StanceIK(model, tolerance=1e-9, max_iterations=60).solve(h, "left", stance_pose, bent_knee_joints(model)).joint_positions_rad


@pytest.mark.parametrize("restart", [False, True])
def test_after_a_short_step_the_next_phase_starts_at_zero_and_still_ends_at_theta_end(model, restart):
    controller, joints, stance_pose = _controller(servo_lead_s=0.0, startup_band_m=1.0, theta_rate_factor=None, restart_phase=restart)
    theta = GAIT.theta_end_m - 0.0005
    controller.step(0.0, _swing_lifted_joints(model, stance_pose), stance_pose, stance_pose[0, 3] + theta)
    landing = controller.step(0.02, _short_landing_joints(model, stance_pose, theta, 0.015), stance_pose, stance_pose[0, 3] + theta)
    assert landing.switched and landing.stance == "right"
    # the new stance foot is 1.5 cm ahead, half a step: θ is half-way through the new step's range
    theta_new = theta - 0.015
    assert landing.theta_m == pytest.approx(theta_new, abs=1e-6)
    raw_s = (theta_new - GAIT.theta_start_m) / GAIT.step_length_m
    assert landing.s == pytest.approx(0.0 if restart else raw_s, abs=1e-6)
    x_st = landing.transform_stance_sole_to_world[0, 3]
    for fraction in (0.5, 1.0):
        theta_then = theta_new + fraction * (GAIT.theta_end_m - theta_new)
        out = controller.step(0.04, joints, landing.transform_stance_sole_to_world, x_st + theta_then)
        assert out.s == pytest.approx(fraction if restart else min(raw_s + fraction * (1 - raw_s), 1.0), abs=1e-6)
