"""Gait files, Bezier polynomials, mirroring and x_d(t) profiles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from nao_lab.control.desired import desired_outputs
from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.errors import ConfigError
from nao_lab.gait.bezier import bezier, bezier_derivatives
from nao_lab.gait.gait import F_NAMES, gait_from_dict, load_gait, mirror_f
from nao_lab.gait.trajectory import LinearXd, PiecewiseLinearXd, VaryingSpeedXd, check_c1
from nao_lab.math.rotations import planar_transform
from nao_lab.model.joints import mirror_joint_vector

DEFAULT_GAIT = Path("configs/gaits/default.yaml")


def test_bezier_end_points_and_end_slopes():
    a = np.array([[0.0, 1.0, 3.0, -2.0, 0.5, 2.0, 4.0]])
    assert bezier(a, 0.0)[0] == pytest.approx(0.0)
    assert bezier(a, 1.0)[0] == pytest.approx(4.0)
    # the end slopes are M (a_1 - a_0) and M (a_M - a_{M-1})
    assert bezier_derivatives(a, 0.0)[1][0] == pytest.approx(6.0)
    assert bezier_derivatives(a, 1.0)[1][0] == pytest.approx(12.0)


def _de_casteljau(coefficients: np.ndarray, s: float) -> np.ndarray:
    """The Bezier polynomial by repeated linear interpolation of its control points."""
    points = np.array(coefficients, dtype=float)
    while points.shape[1] > 1:
        points = (1.0 - s) * points[:, :-1] + s * points[:, 1:]
    return points[:, 0]


@pytest.mark.parametrize("order", [1, 2, 3, 6, 9])
def test_bezier_derivatives_match_central_finite_differences(order):
    rng = np.random.default_rng(order)
    for s in np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, 30)]):
        a = rng.uniform(-1.0, 1.0, size=(5, order + 1))
        f, df, d2f = bezier_derivatives(a, s)
        np.testing.assert_allclose(f, _de_casteljau(a, s), rtol=0, atol=1e-12)
        # central differences of f itself: O(h^2) truncation, well above rounding at these h
        h = 1e-4
        fd1 = (bezier(a, s + h) - bezier(a, s - h)) / (2 * h)
        fd2 = (bezier(a, s + h) - 2 * bezier(a, s) + bezier(a, s - h)) / h**2
        scale = 2.0**order  # bounds |a| times the Bernstein derivative growth M (M - 1) ... / M!
        np.testing.assert_allclose(df, fd1, rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(d2f, fd2, rtol=0, atol=1e-5 * scale)
        if order == 1:
            np.testing.assert_array_equal(d2f, 0.0)  # a straight line


def test_default_gait_loads_with_the_papers_order():
    gait = load_gait(DEFAULT_GAIT)
    assert gait.order == 6 and gait.coefficients.shape == (22, 7)
    assert gait.step_length_m == pytest.approx(0.03)
    assert gait.nominal_foot_y_m("left") == pytest.approx(0.05)
    assert gait.nominal_foot_y_m("right") == pytest.approx(-0.05)


def test_gait_round_trips_through_yaml(tmp_path):
    gait = load_gait(DEFAULT_GAIT)
    gait.save(tmp_path / "copy.yaml", header="copy")
    again = load_gait(tmp_path / "copy.yaml")
    np.testing.assert_allclose(again.coefficients, gait.coefficients, atol=1e-9)
    assert again.digest() == load_gait(tmp_path / "copy.yaml").digest()


def test_mirror_is_an_involution_and_flips_lateral_outputs():
    gait = load_gait(DEFAULT_GAIT)
    np.testing.assert_allclose(mirror_f(mirror_f(gait.coefficients)), gait.coefficients)
    left, right = gait.f("left", 0.3), gait.f("right", 0.3)
    names = dict(zip(F_NAMES, range(22)))
    assert right[names["y_b"]] == -left[names["y_b"]]
    assert right[names["z_sw"]] == left[names["z_sw"]]
    assert right[names["q_RShoulderRoll"]] == -left[names["q_LShoulderRoll"]]


@pytest.mark.parametrize("s", [0.0, 0.25, 0.5, 0.75, 1.0])
def test_left_and_right_steps_mirror_exactly_in_joint_space(model, s):
    gait = load_gait(DEFAULT_GAIT)
    ik = StanceIK(model, tolerance=1e-10, max_iterations=60)
    xd = LinearXd(0.04, 0.0)
    theta = gait.theta_start_m + s * gait.step_length_m
    solutions = {}
    for stance in ("left", "right"):
        h, _ = desired_outputs(gait, xd, stance, 0.0, theta)
        h[0] = theta
        sole = planar_transform(0.0, gait.nominal_foot_y_m(stance), 0.0)
        start = bent_knee_joints(model)
        solutions[stance] = ik.solve(h, stance, sole, start if stance == "left" else mirror_joint_vector(start))
        assert solutions[stance].converged
    np.testing.assert_allclose(solutions["right"].joint_positions_rad, mirror_joint_vector(solutions["left"].joint_positions_rad), atol=1e-8)


def _raw() -> dict:
    return yaml.safe_load(DEFAULT_GAIT.read_text())


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda r: r["coefficients"].__setitem__("z_sw", [0.0, 0.1]), "coefficients.z_sw"),
        (lambda r: r["coefficients"].__setitem__("q_LElbowYaww", [0.0] * 7), "coefficients.q_LElbowYaww"),
        (lambda r: r["coefficients"].__setitem__("q_LKneePitch", [0.0] * 7), "coefficients.q_LKneePitch"),
        (lambda r: r["coefficients"].pop("y_b"), "coefficients.y_b"),
        (lambda r: r.__setitem__("stance", "middle"), "stance"),
        (lambda r: r.__setitem__("order", "six"), "order"),
        (lambda r: r.__setitem__("theta_end_m", -1.0), "theta_end_m"),
        (lambda r: r.__setitem__("speed", 3), "speed"),
        (lambda r: r["coefficients"].__setitem__("x_sw", ["a"] * 7), "coefficients.x_sw"),
    ],
)
def test_bad_gait_fields_are_named(edit, field):
    raw = _raw()
    edit(raw)
    with pytest.raises(ConfigError) as info:
        gait_from_dict(raw, Path("bad.yaml"))
    assert f"field '{field}'" in str(info.value) and "bad.yaml" in str(info.value)


def test_unknown_joint_message_lists_valid_names():
    raw = _raw()
    raw["coefficients"]["q_LElbowYaww"] = [0.0] * 7
    with pytest.raises(ConfigError, match="LElbowYaw"):
        gait_from_dict(raw, Path("bad.yaml"))


def test_missing_and_malformed_gait_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_gait(tmp_path / "none.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="broken.yaml"):
        load_gait(broken)


def test_linear_profile_is_the_papers():
    xd = LinearXd()
    assert xd.position(0.0) == pytest.approx(-0.01)
    assert xd.position(10.0) == pytest.approx(0.39)
    assert xd.velocity(3.0) == pytest.approx(0.04)


def test_piecewise_linear_is_c1_and_passes_its_segments():
    xd = PiecewiseLinearXd((0.0, 10.0, 20.0), (0.0, 0.4, 0.6), blend_s=1.0)
    check_c1(xd, 25.0)
    assert xd.position(5.0) == pytest.approx(0.2)
    assert xd.velocity(15.0) == pytest.approx(0.02)
    for t in (9.5, 10.5):  # blend edges: continuous velocity
        assert xd.velocity(t - 1e-6) == pytest.approx(xd.velocity(t + 1e-6), abs=1e-5)
        assert xd.position(t - 1e-6) == pytest.approx(xd.position(t + 1e-6), abs=1e-7)


def test_varying_speed_profile_is_c1():
    xd = VaryingSpeedXd(0.04, 0.0, 0.02, 10.0)
    check_c1(xd, 30.0)
    assert xd.velocity(0.0) == pytest.approx(0.04 + 0.02 * 2 * np.pi / 10.0)


def test_piecewise_linear_without_blend_is_refused_as_not_c1():
    with pytest.raises(ConfigError, match="C1"):
        PiecewiseLinearXd((0.0, 10.0, 20.0), (0.0, 0.4, 0.6), blend_s=0.0)


def test_check_c1_catches_a_velocity_jump():
    class Kinked(LinearXd):
        def position(self, t_s):
            return 0.04 * t_s if t_s < 5 else 0.2 + 0.08 * (t_s - 5)

        def velocity(self, t_s):
            return 0.04 if t_s < 5 else 0.08

    with pytest.raises(ConfigError, match="not C1"):
        check_c1(Kinked(), 10.0)
