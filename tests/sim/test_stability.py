"""The conditions of Section III.D pass for the paper's gains and gait, and fail, by name, otherwise."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from nao_lab.cli import main
from nao_lab.control.stability import continuous_phase_conditions, disturbance_gain_s, stability_report
from nao_lab.control.torque_controller import Gains
from nao_lab.gait.gait import gait_from_dict
from nao_lab.model.nao_model import NaoModel


def test_paper_gains_are_hurwitz_with_a_certified_rate():
    conditions = continuous_phase_conditions(Gains(484.0, 44.0), 0.75)
    assert conditions.hurwitz
    assert np.allclose([e.real for e in conditions.eigenvalues], -22.0, atol=1e-5)
    assert 15.0 < conditions.rate_1_s < 22.0
    # the certificate bounds the true one-step transition from above
    assert conditions.one_step_exact <= conditions.one_step_bound < 1e-3


@pytest.mark.parametrize("kp, kd", [(484.0, 44.0), (1.0, 0.1)])
def test_disturbance_gain_is_the_l1_norm_of_the_impulse_response(kp, kd):
    # y'' + kd y' + kp y = δ(t): (y, y') = e^(At) [0; 1], here by the roots of s^2 + kd s + kp
    roots = np.roots([1.0, kd, kp])
    t = np.linspace(0.0, 40.0 / -roots.real.max(), 400001)
    if np.isclose(roots[0], roots[1]):
        y, y_dot = t * np.exp(roots[0].real * t), (1.0 + roots[0].real * t) * np.exp(roots[0].real * t)
    else:
        y = ((np.exp(roots[0] * t) - np.exp(roots[1] * t)) / (roots[0] - roots[1])).real
        y_dot = ((roots[0] * np.exp(roots[0] * t) - roots[1] * np.exp(roots[1] * t)) / (roots[0] - roots[1])).real
    assert disturbance_gain_s(Gains(kp, kd)) == pytest.approx(np.trapezoid(np.hypot(y, y_dot), t), rel=1e-4)


def test_paper_gains_and_gait_meet_every_condition(default_config):
    report = stability_report(NaoModel(), default_config.gait, default_config.xd, Gains())
    assert report.holds, report.failures
    # zero to rounding: the swing sole lands at rest and every output's rate continues
    assert report.invariance_residual < 1e-12
    assert report.contraction_bound < 1.0
    assert report.lipschitz_landing_time == pytest.approx(1.0 / 0.04)


def test_weak_gains_fail_condition_b_by_name(default_config):
    report = stability_report(NaoModel(), default_config.gait, default_config.xd, Gains(1.0, 0.1))
    assert not report.holds
    assert any(f.startswith("condition B") for f in report.failures)


def test_weak_gains_fail_condition_b_in_a_full_order_walk(capsys):
    assert main(["simulate", "--model", "full-order", "--kp", "1", "--kd", "0.1", "--duration", "1.1", "--json", "--no-log", "--no-plot"]) == 1
    summary = json.loads(capsys.readouterr().out)
    assert any(f.startswith("condition B: the post-impact errors need not contract") for f in summary["failures"])
    # what the walk shows: 1 cm decaying at 0.05 1/s, far above the float64 floor (which the
    # weak loop's L1 gain, 20 s against 0.034 s, raises to ~1e-9)
    assert 0.009 < summary["post_impact_error_norms"][0] < 0.01
    assert summary["post_impact_error_norms"][0] > 1e6 * summary["numerical_floor"]


def _broken_gait_dict(gait) -> dict:
    raw = gait.to_dict()
    # the head ends its step turned: the next step starts it at the mirror of a_0 = 0
    raw["coefficients"]["q_HeadYaw"] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.1]
    return raw


def test_a_gait_that_breaks_impact_invariance_fails_it(default_config):
    broken = gait_from_dict(_broken_gait_dict(default_config.gait))
    report = stability_report(NaoModel(), broken, default_config.xd, Gains())
    assert any(f.startswith("impact invariance") for f in report.failures)
    assert "HeadYaw" in report.worst_invariance_output


def test_analyze_gains_exit_codes(tmp_path, default_config, capsys):
    assert main(["analyze-gains"]) == 0
    assert main(["analyze-gains", "--kp", "1", "--kd", "0.1"]) == 1
    assert "condition B" in capsys.readouterr().out
    gait_file = tmp_path / "broken.yaml"
    gait_file.write_text(yaml.safe_dump(_broken_gait_dict(default_config.gait)))
    assert main(["analyze-gains", "--gait", str(gait_file)]) == 1
    assert main(["analyze-gains", "--kp", "-3"]) == 2
    assert main(["analyze-gains", "--gait", str(tmp_path / "missing.yaml")]) == 2
    assert main(["simulate", "--model", "full-order", "--duration", "0"]) == 2
