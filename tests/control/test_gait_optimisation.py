"""`nao-lab plan-gait`: the optimised gait meets the paper's constraints with the margins it reports."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.control.feasibility import check_gait
from nao_lab.control.gait_optimisation import GaitProblem, plan_gait, swing_clearance_m
from nao_lab.gait.gait import load_gait
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.output_names import F_NAMES

PROBLEM = GaitProblem(step_length_m=0.025, step_time_s=0.8, clearance_m=0.03, samples=20)


@pytest.fixture(scope="module")
def model():
    return NaoModel()


@pytest.fixture(scope="module")
def plan(model):
    return plan_gait(model, PROBLEM, "test")


def test_the_plan_converges_to_a_gait_check_gait_accepts(plan, model):
    assert plan.converged and plan.feasible, plan.report.failures
    report = check_gait(model, plan.gait, PROBLEM.speed_m_s)
    assert report.feasible
    assert report.zmp_margin_m == pytest.approx(plan.report.zmp_margin_m, abs=1e-9)
    t = report.thresholds
    assert report.zmp_margin_m >= t.zmp_margin_m and report.joint_limit_margin_rad >= t.joint_limit_margin_rad
    assert report.joint_speed_ratio <= t.joint_speed_ratio and report.min_normal_force_n > 0.0
    assert report.max_friction_ratio <= t.friction_coefficient


def test_impact_invariance_holds_by_construction(plan):
    assert plan.report.impact_position_residual < 1e-9
    assert plan.report.impact_velocity_residual < plan.report.thresholds.impact_velocity_residual
    # the landing velocity is a finite difference of the sampled motion: ~1e-4 N s, not 0
    assert plan.report.impact_impulse_n_s < 1e-3


def test_the_step_has_the_asked_length_duration_and_clearance(plan):
    gait = plan.gait
    assert gait.order == 6
    assert gait.step_length_m == pytest.approx(PROBLEM.step_length_m)
    assert plan.report.step_duration_s == pytest.approx(PROBLEM.step_time_s)
    x_sw = F_NAMES.index("x_sw")
    assert gait.f("left", 0.0)[x_sw] == pytest.approx(-PROBLEM.step_length_m)
    assert gait.f("left", 1.0)[x_sw] == pytest.approx(PROBLEM.step_length_m)
    assert swing_clearance_m(gait) == pytest.approx(PROBLEM.clearance_m) == plan.clearance_m
    z_sw = F_NAMES.index("z_sw")
    assert gait.f("left", 0.0)[z_sw] == gait.f("left", 1.0)[z_sw] == 0.0


def test_plan_gait_writes_a_file_with_its_margins_that_check_gait_accepts(tmp_path, capsys):
    path = tmp_path / "walk.yaml"
    assert main(["plan-gait", "--step-length", "0.025", "--step-time", "0.8", "--clearance", "0.03", "--output", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["feasible"] and out["output"] == str(path)
    assert f"ZMP margin {out['check']['zmp_margin_m'] * 1000:.1f} mm" in path.read_text()
    assert load_gait(path).name == "walk"
    assert main(["check-gait", str(path), "--speed", str(0.025 / 0.8)]) == 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--step-length", "-0.01"], "--step-length"),
        (["--clearance", "0.2"], "clearance must be in"),
        (["--step-time", "0.1"], "step time must be in"),
    ],
)
def test_bad_inputs_exit_2_with_one_line(argv, message, tmp_path, capsys):
    assert main(["plan-gait", *argv, "--output", str(tmp_path / "g.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "g.yaml").exists()


def test_an_infeasible_step_exits_2_naming_the_violated_constraint(tmp_path, capsys):
    # 15 cm in 0.75 s: the base must cover 20 cm/s, and no sway keeps the ZMP in the sole
    path = tmp_path / "g.yaml"
    assert main(["plan-gait", "--step-length", "0.15", "--max-iterations", "3", "--output", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no feasible gait for a 0.15 m step" in err and "ZMP margin" in err and "the stance foot would tip" in err
    assert "Traceback" not in err and not path.exists()


def test_an_optimisation_that_does_not_converge_exits_1_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "g.yaml"
    assert main(["plan-gait", "--max-iterations", "1", "--output", str(path)]) == 1
    assert "did not converge" in capsys.readouterr().err
    assert not path.exists()


def test_the_shipped_library_gaits_pass_check_gait_at_their_speed(model):
    from nao_lab.config import gait_library

    for entry in gait_library():
        report = check_gait(model, load_gait(entry.path), entry.speed_m_s, samples=40)
        assert report.feasible, (entry.path.name, report.failures)
        assert np.isclose(report.speed_m_s, entry.speed_m_s)
