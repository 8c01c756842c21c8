"""The safety envelope, fed the torso poses a trial feeds it; the open loop may drift.

In a trial the envelope sees the base estimate: the stance sole flat on the floor where vision
puts it, composed with the forward kinematics of the measured joints
(``NaoModel.transform_torso_to_world_from_stance``, what the base estimator computes). So the
torso poses below all come from real joint configurations over a flat sole: the steps of the
default gait, a crouch, and the stance leg leaning the whole body.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from nao_lab.config import load_config
from nao_lab.control.feasibility import sample_step
from nao_lab.control.ik import bent_knee_joints
from nao_lab.gait.gait import load_gait
from nao_lab.math.rotations import planar_transform, rpy_from_matrix
from nao_lab.model.joints import LEG_JOINTS, OTHER_SIDE
from nao_lab.model.nao_model import NaoModel
from nao_lab.trial.factory import build_trial
from nao_lab.trial.safety import SafetyEnvelope, SafetyLimits

#: Where vision sees the stance sole: on the floor, anywhere along the path, any heading.
STANCE_SOLE = planar_transform(0.42, 0.05, math.radians(12.0))


def _envelope(model: NaoModel, **limits) -> SafetyEnvelope:
    return SafetyEnvelope(SafetyLimits(**limits), model.joint_names, model.lower_rad, model.upper_rad)


def _estimated_torso(model: NaoModel, stance: str, joints: np.ndarray) -> np.ndarray:
    """The torso pose the base estimate gives for these measured joints."""
    return model.transform_torso_to_world_from_stance(stance, STANCE_SOLE, joints)


def _tilt_deg(torso: np.ndarray) -> tuple[float, float]:
    roll, pitch, _ = rpy_from_matrix(torso[:3, :3])
    return math.degrees(roll), math.degrees(pitch)


def _within_limits(model: NaoModel, joints: np.ndarray) -> bool:
    return bool(np.all(joints > model.lower_rad + 0.02) and np.all(joints < model.upper_rad - 0.02))


@pytest.fixture(scope="module")
def step(model):
    """Measured joints along one step of the default gait (IK of h_d), and the stance side."""
    gait = load_gait("configs/gaits/default.yaml")
    motion = sample_step(model, gait, 0.04, samples=12)
    return [model.joint_positions(q) for q in motion.q[1:-1]], gait.stance  # [1:-1]: inside [0, 1]


def _leaning(model: NaoModel, stance: str, axis: str, lean_rad: float) -> np.ndarray:
    """Bent-knee stance with the stance leg leaning the body by ``lean_rad`` about ``axis``.

    Pitch: the stance hip pitch alone; roll: the stance hip roll and ankle roll together (their
    axes are parallel when the leg's pitch angles add up to zero, as they do here). Whichever
    sign keeps the joints inside their limits is used.
    """
    hip_yaw_pitch, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll = (model.joint_names.index(n) for n in LEG_JOINTS[stance])
    for sign in (1.0, -1.0):
        joints = bent_knee_joints(model)
        if axis == "pitch":
            joints[hip_pitch] += sign * lean_rad
        else:
            joints[hip_roll] += sign * lean_rad / 2
            joints[ankle_roll] += sign * lean_rad / 2
        if _within_limits(model, joints):
            return joints
    raise AssertionError(f"no in-limit lean of {math.degrees(lean_rad):.0f} deg about {axis}")


def test_every_tick_of_a_gait_step_passes(model, step):
    safety = _envelope(model)
    configurations, stance = step
    for joints in configurations:
        torso = _estimated_torso(model, stance, joints)
        assert 0.25 < torso[2, 3] < 0.35  # the gait's torso, over a sole on the floor
        assert safety.check_state(1, 0.004, 0.04, joints, torso) is None


@pytest.mark.parametrize("stance", ["left", "right"])
@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_a_torso_leaning_past_the_tilt_limit_is_a_fall(model, stance, axis):
    safety = _envelope(model)
    limit_deg = math.degrees(safety.limits.max_base_tilt_rad)
    upright = bent_knee_joints(model)
    assert max(map(abs, _tilt_deg(_estimated_torso(model, stance, upright)))) < 1.0
    # a lean within the limit is walking; one past it is falling
    leaning = _leaning(model, stance, axis, math.radians(limit_deg - 8.0))
    torso = _estimated_torso(model, stance, leaning)
    roll, pitch = _tilt_deg(torso)
    assert limit_deg - 10.0 < abs(pitch if axis == "pitch" else roll) < limit_deg
    assert safety.check_state(1, 0.0, 0.0, leaning, torso) is None

    falling = _leaning(model, stance, axis, math.radians(limit_deg + 6.0))
    torso = _estimated_torso(model, stance, falling)
    roll, pitch = _tilt_deg(torso)
    tilted = pitch if axis == "pitch" else roll
    assert abs(tilted) > limit_deg and abs(roll if axis == "pitch" else pitch) < 2.0
    abort = safety.check_state(3, 0.0, 0.0, falling, torso)
    assert abort is not None and abort.reason == "fell" and abort.stamp_ns == 3
    assert f"{axis} {tilted:.0f} deg" in abort.message


def test_a_deep_crouch_is_no_fall_unless_the_height_bound_says_so(model):
    joints = bent_knee_joints(model)
    for name, angle in (("LHipPitch", -1.0), ("LKneePitch", 2.0), ("LAnklePitch", -1.0)):
        joints[model.joint_names.index(name)] = angle
    assert _within_limits(model, joints)
    torso = _estimated_torso(model, "left", joints)
    height = torso[2, 3]
    assert max(map(abs, _tilt_deg(torso))) < 1.0 and 0.20 < height < 0.26  # upright, 5+ cm lower
    assert _envelope(model).check_state(1, 0.0, 0.0, joints, torso) is None
    abort = _envelope(model, min_base_height_m=height + 0.01).check_state(1, 0.0, 0.0, joints, torso)
    assert abort is not None and abort.reason == "fell" and f"{height * 100:.1f} cm" in abort.message


@pytest.mark.parametrize(
    "x_error_m, vision_age_s, reason",
    [
        (0.15, 0.04, "tracking_error"),
        (-0.15, 0.04, "tracking_error"),
        (math.nan, 0.04, "tracking_error"),
        (0.004, 2.5, "tags_lost"),
    ],
)
def test_tracking_and_vision_bounds_abort_mid_step(model, step, x_error_m, vision_age_s, reason):
    configurations, stance = step
    joints = configurations[len(configurations) // 2]
    abort = _envelope(model).check_state(7, x_error_m, vision_age_s, joints, _estimated_torso(model, stance, joints))
    assert abort is not None and abort.reason == reason and abort.stamp_ns == 7 and abort.message


@pytest.mark.parametrize("joint", ["swing KneePitch", "RElbowRoll"])
def test_a_joint_read_at_its_stop_is_named(model, step, joint):
    configurations, stance = step
    name = LEG_JOINTS[OTHER_SIDE[stance]][3] if joint == "swing KneePitch" else joint
    index = model.joint_names.index(name)
    safety = _envelope(model)
    for joints in configurations:
        pushed = joints.copy()
        pushed[index] = model.upper_rad[index] + 0.1  # the servo drives it into its stop ...
        measured = model.clamp_joints(pushed)  # ... and the encoder reads the limit
        torso = _estimated_torso(model, stance, measured)
        np.testing.assert_allclose(torso, _estimated_torso(model, stance, joints))  # no tilt from it
        abort = safety.check_state(1, 0.0, 0.0, measured, torso)
        assert abort is not None and abort.reason == "joint_limit" and name in abort.message


def test_repeated_ik_failures_abort_but_isolated_ones_do_not(model, step):
    safety = _envelope(model, max_consecutive_ik_failures=3)
    configurations, stance = step
    ticks = iter(configurations)
    for ik_failed in (True, True, False, True, True):
        joints = next(ticks)
        assert safety.check_state(1, 0.0, 0.0, joints, _estimated_torso(model, stance, joints)) is None
        assert safety.check_command(1, ik_failed) is None
    assert safety.check_command(1, True).reason == "ik_failures"


def _config_with_tight_bound(tmp_path):
    raw = yaml.safe_load(Path("configs/default.yaml").read_text())
    raw["gait"] = str(Path("configs/gaits/default.yaml").resolve())
    raw["trial"]["max_abs_x_error_m"] = 0.004
    path = tmp_path / "tight.yaml"
    path.write_text(yaml.safe_dump(raw))
    return load_config(path)


@pytest.mark.slow
def test_the_tracking_bound_stops_a_closed_loop_but_not_the_open_loop_baseline(tmp_path):
    loaded = _config_with_tight_bound(tmp_path)
    closed = build_trial(loaded, duration_s=3.0, realtime=False)  # the 1 cm initial error exceeds 4 mm
    with closed.robot, closed.vision:
        assert closed.runner.run().abort.reason == "tracking_error"
    baseline = build_trial(loaded, duration_s=3.0, realtime=False, open_loop=True)
    with baseline.robot, baseline.vision:
        assert baseline.runner.run().abort is None


def test_the_stall_watchdog_aborts_a_walk_without_landings_or_phase_progress():
    from nao_lab.trial.safety import StallWatchdog

    walking = StallWatchdog(max_gap_s=1.5)
    for k in range(300):  # 6 s at 50 Hz, a step every 0.5 s, s climbing in each
        t_s = k * 0.02
        assert walking.check(t_s, int(t_s / 0.5), (t_s % 0.5) / 0.5, k) is None
    # a step that stops at s = 0.4 (the servos cannot lift the robot on)
    stuck = StallWatchdog(max_gap_s=1.5)
    first = next(k for k in range(200) if stuck.check(k * 0.02, 3, min(k * 0.02, 0.4), k) is not None)
    assert 1.5 <= first * 0.02 <= 1.54  # the first tick past the gap
    stuck = StallWatchdog(max_gap_s=1.5)
    aborts = [stuck.check(k * 0.02, 3, min(k * 0.02, 0.4), k) for k in range(77)]
    assert aborts[-1].reason == "stalled" and "no landing for 1.5 s" in aborts[-1].message
