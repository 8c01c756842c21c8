"""The start transition keeps loaded soles still, lifts the stepping foot clear, keeps the CoM
over the stance sole while it is up, respects the joint speed limits and ends on the target.

Ground truth is the model's forward kinematics of the streamed joint targets, with the stance
sole as the reference (the only sole loaded throughout).
"""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.control.outputs import OutputMap
from nao_lab.control.position_controller import start_posture
from nao_lab.control.start_transition import StartTransition, plan_start_transition
from nao_lab.errors import ConfigError, NaoLabError
from nao_lab.model.joints import OTHER_SIDE, UPPER_JOINTS, joint_index
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.output_names import OUTPUT_NAMES
from nao_lab.model.postures import stand_init_joints

RATE_HZ = 50.0
SOLE_TOLERANCE_M = 1e-4
SOLE_TOLERANCE_RAD = 1e-3
FRACTIONS = (0.3, 0.15)
UPPER_INDEX = np.array([joint_index(n) for n in UPPER_JOINTS])


@pytest.fixture(scope="module")
def targets(model, default_config) -> dict[str, np.ndarray]:
    """The default gait's start posture per stance side."""
    return {
        stance: start_posture(model, default_config.gait, default_config.xd, default_config.config.initial_error_m, stance)[0] for stance in ("left", "right")
    }


@pytest.fixture(scope="module")
def transitions(model, targets) -> dict[tuple[str, float], StartTransition]:
    """StandInit to the start posture, per (stance, speed fraction)."""
    return {
        (stance, fraction): plan_start_transition(model, stand_init_joints(), targets[stance], stance, fraction, RATE_HZ)
        for stance in ("left", "right")
        for fraction in FRACTIONS
    }


def _swing_sole_in_stance_sole(model: NaoModel, stance: str, joints: np.ndarray) -> np.ndarray:
    stance_sole = model.transform_sole_to_torso(stance, joints)
    swing_sole = model.transform_sole_to_torso(OTHER_SIDE[stance], joints)
    return np.linalg.inv(stance_sole) @ swing_sole


def _torso_in_stance_sole(model: NaoModel, stance: str, joints: np.ndarray) -> np.ndarray:
    return np.linalg.inv(model.transform_sole_to_torso(stance, joints))


def _rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip(0.5 * (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0), -1.0, 1.0)))


def _assert_same_pose(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    distance = np.linalg.norm(actual[:3, 3] - expected[:3, 3])
    assert distance <= SOLE_TOLERANCE_M, f"{what}: moved {1e3 * distance:.3f} mm"
    assert _rotation_angle(actual, expected) <= SOLE_TOLERANCE_RAD, f"{what}: turned"


def _phase_samples(transition: StartTransition, name: str) -> np.ndarray:
    """Joint samples of a phase, both ends included."""
    ((_, begin_s, end_s),) = [p for p in transition.phases if p[0] == name]
    inside = (transition.times_s >= begin_s - 1e-9) & (transition.times_s <= end_s + 1e-9)
    return transition.joints_rad[inside]


def _inside_margin(point: np.ndarray, polygon: np.ndarray) -> float:
    """Smallest signed distance of ``point`` to the edge lines of a convex counter-clockwise polygon (> 0 inside)."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    cross = edges[:, 0] * (point[1] - polygon[:, 1]) - edges[:, 1] * (point[0] - polygon[:, 0])
    return float(np.min(cross / np.linalg.norm(edges, axis=1)))


def _stance_outline(model: NaoModel, stance: str) -> np.ndarray:
    outline = np.array(model.params.left_sole_outline_m)
    # the right sole mirrors the left; reversing keeps the outline counter-clockwise
    return outline if stance == "left" else (outline * [1.0, -1.0])[::-1]


@pytest.mark.parametrize("stance", ["left", "right"])
def test_phases_and_samples(transitions, stance):
    transition = transitions[(stance, 0.3)]
    assert [p[0] for p in transition.phases] == ["shift_over_stance", "lift_step", "shift_back"]
    assert transition.stance == stance
    assert transition.phases[0][1] == 0.0 and transition.phases[-1][2] == pytest.approx(transition.duration_s)
    for (_, _, end_s), (_, begin_s, _) in zip(transition.phases[:-1], transition.phases[1:]):
        assert end_s == pytest.approx(begin_s)
    np.testing.assert_allclose(np.diff(transition.times_s), 1.0 / RATE_HZ)
    assert transition.times_s[0] == 0.0 and transition.joints_rad.shape == (len(transition.times_s), 24)
    lift_begin_s, lift_end_s = transition.phases[1][1:]
    assert transition.phase_at(0.0) == "shift_over_stance"
    assert transition.phase_at(0.5 * (lift_begin_s + lift_end_s)) == "lift_step"
    assert transition.phase_at(transition.duration_s) == "shift_back"


@pytest.mark.parametrize("stance", ["left", "right"])
def test_starts_and_ends_on_the_given_joints(transitions, targets, stance):
    transition = transitions[(stance, 0.3)]
    np.testing.assert_allclose(transition.joints_rad[0], stand_init_joints(), atol=1e-6)
    np.testing.assert_allclose(transition.joints_rad[-1], targets[stance], atol=1e-6)


@pytest.mark.parametrize("stance", ["left", "right"])
def test_double_support_phases_keep_both_soles_still(model, transitions, targets, stance):
    transition = transitions[(stance, 0.3)]
    for phase, reference_joints in (("shift_over_stance", stand_init_joints()), ("shift_back", targets[stance])):
        reference = _swing_sole_in_stance_sole(model, stance, reference_joints)
        for joints in _phase_samples(transition, phase):
            _assert_same_pose(_swing_sole_in_stance_sole(model, stance, joints), reference, f"{phase}: the soles")


@pytest.mark.parametrize("stance", ["left", "right"])
def test_upper_body_reaches_the_target_during_the_first_phase(transitions, targets, stance):
    transition = transitions[(stance, 0.3)]
    first_phase = _phase_samples(transition, "shift_over_stance")
    np.testing.assert_allclose(first_phase[-1, UPPER_INDEX], targets[stance][UPPER_INDEX], atol=1e-9)
    later = transition.joints_rad[len(first_phase) - 1 :, UPPER_INDEX]
    np.testing.assert_allclose(later, np.broadcast_to(targets[stance][UPPER_INDEX], later.shape), atol=1e-9)


@pytest.mark.parametrize("stance", ["left", "right"])
def test_lifted_step_clears_the_floor_and_lands_flat_at_the_target_place(model, transitions, targets, stance):
    samples = _phase_samples(transitions[(stance, 0.3)], "lift_step")
    swing = np.array([_swing_sole_in_stance_sole(model, stance, joints) for joints in samples])
    start_place = _swing_sole_in_stance_sole(model, stance, stand_init_joints())
    target_place = _swing_sole_in_stance_sole(model, stance, targets[stance])
    # the torso stays put over the stance sole: only the stepping leg moves
    torso = _torso_in_stance_sole(model, stance, samples[0])
    for joints in samples:
        _assert_same_pose(_torso_in_stance_sole(model, stance, joints), torso, "lift_step: the torso over the stance sole")
    # straight up before any travel over the floor, and straight down after it
    height = swing[:, 2, 3] - start_place[2, 3]
    from_start = np.linalg.norm(swing[:, :2, 3] - start_place[:2, 3], axis=1)
    to_target = np.linalg.norm(swing[:, :2, 3] - target_place[:2, 3], axis=1)
    travelling = (from_start > 1e-3) & (to_target > 1e-3)
    assert travelling.any() and np.all(height[travelling] >= 0.01)
    assert height.max() == pytest.approx(0.015, abs=1e-6)
    assert height.min() >= -1e-6
    _assert_same_pose(swing[-1], target_place, "lift_step: the landed sole")
    assert abs(target_place[2, 3]) < 1e-6 and _rotation_angle(target_place, np.eye(4)) < 1e-6  # flat on the floor


@pytest.mark.parametrize("stance", ["left", "right"])
def test_com_stays_inside_the_stance_sole_while_the_foot_is_up(model, transitions, stance):
    outline = _stance_outline(model, stance)
    for joints in _phase_samples(transitions[(stance, 0.3)], "lift_step"):
        q = model.configuration_from_stance(stance, np.eye(4), joints)
        assert _inside_margin(model.center_of_mass(q)[:2], outline) > 0.01


@pytest.mark.parametrize("fraction", FRACTIONS)
@pytest.mark.parametrize("stance", ["left", "right"])
def test_joint_speeds_stay_under_the_fraction_of_their_limits(model, transitions, stance, fraction):
    transition = transitions[(stance, fraction)]
    speeds = np.abs(np.diff(transition.joints_rad, axis=0)) * RATE_HZ
    assert np.all(speeds <= fraction * model.velocity_limit_rad_s)
    assert np.max(speeds / model.velocity_limit_rad_s) > 0.5 * fraction  # and the time is not wasted


@pytest.mark.parametrize("stance", ["left", "right"])
def test_a_smaller_speed_fraction_takes_longer(transitions, stance):
    slow, fast = transitions[(stance, min(FRACTIONS))], transitions[(stance, max(FRACTIONS))]
    assert slow.duration_s > fast.duration_s
    for (_, slow_begin, slow_end), (_, fast_begin, fast_end) in zip(slow.phases, fast.phases):
        assert slow_end - slow_begin >= fast_end - fast_begin


def test_same_feet_is_one_short_double_support_move(model, targets):
    start = stand_init_joints()
    transition = plan_start_transition(model, start, start, "left")
    assert [p[0] for p in transition.phases] == ["shift"]
    assert transition.duration_s <= 0.5
    np.testing.assert_allclose(transition.joints_rad, np.broadcast_to(start, transition.joints_rad.shape), atol=1e-9)
    # the arms may still move: the feet decide whether a step is needed
    target = start.copy()
    target[UPPER_INDEX] = targets["left"][UPPER_INDEX]
    transition = plan_start_transition(model, start, target, "left")
    assert [p[0] for p in transition.phases] == ["shift"]
    np.testing.assert_allclose(transition.joints_rad[-1], target, atol=1e-6)
    reference = _swing_sole_in_stance_sole(model, "left", start)
    for joints in transition.joints_rad:
        _assert_same_pose(_swing_sole_in_stance_sole(model, "left", joints), reference, "shift: the soles")


def _long_step_posture(model: NaoModel, step_m: float) -> np.ndarray:
    """Both feet down, the right one ``step_m`` behind the left, the torso between them."""
    outputs = OutputMap(model).values(model.configuration_from_stance("left", np.eye(4), stand_init_joints()), "left")
    for name, value in (("x_b", -0.5 * step_m), ("z_b", 0.30), ("pitch_b", 0.0), ("x_sw", -step_m)):
        outputs[OUTPUT_NAMES.index(name)] = value
    result = StanceIK(model, tolerance=1e-9, max_iterations=60).solve(outputs, "left", np.eye(4), bent_knee_joints(model))
    assert result.converged  # the target itself stands: only the way there is out of reach
    return result.joint_positions_rad


def test_a_step_out_of_reach_raises_a_clear_error(model):
    with pytest.raises(NaoLabError, match=r"out of reach .*too far apart"):
        plan_start_transition(model, stand_init_joints(), _long_step_posture(model, 0.14), "left")


@pytest.mark.parametrize(("argument", "value"), [("speed_fraction", 0.0), ("speed_fraction", 1.5), ("lift_height_m", 0.005), ("rate_hz", 0.0)])
def test_arguments_out_of_range_are_refused(model, argument, value):
    with pytest.raises(ConfigError, match=argument):
        plan_start_transition(model, stand_init_joints(), stand_init_joints(), "left", **{argument: value})
