"""`nao-lab plan-gait`: optimise a gait's Bezier coefficients and write a gait file check-gait accepts."""

from __future__ import annotations

import argparse
import sys

from nao_lab.commands.common import print_json, print_table, writable_file
from nao_lab.control.feasibility import GaitCheckReport
from nao_lab.control.gait_optimisation import TORQUE_MARGIN, GaitPlan, GaitProblem, plan_gait
from nao_lab.errors import ConfigError, InfeasibleGaitError
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import VERSIONS, robot_params


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `plan-gait`."""
    parser = subparsers.add_parser(
        "plan-gait",
        description="Optimise the Bezier coefficients of a step (M = 6) for the largest ZMP margin under joint position "
        "and speed limits, a flat stance (normal force, friction), leg motor torques (peak and RMS, with a margin) and "
        "impact invariance (Eq. 13, by construction), "
        "verify it as check-gait does, and write it. Exits 2 when no design meets the constraints (the violated ones "
        "are named; nothing is written), 1 when the optimisation stops short of converging on a feasible design.",
    )
    parser.add_argument("--step-length", type=float, default=0.03, metavar="M", help="foothold spacing and base travel per step [m] (default 0.03)")
    parser.add_argument("--step-time", type=float, default=0.75, metavar="S", help="duration of one step [s] (default 0.75)")
    parser.add_argument("--clearance", type=float, default=0.02, metavar="M", help="swing sole height at mid-step [m] (default 0.02)")
    parser.add_argument("--zmp-target", type=float, default=0.025, metavar="M", help="ZMP margin sought before slower joints count more [m] (default 0.025)")
    parser.add_argument(
        "--torque-margin",
        type=float,
        default=TORQUE_MARGIN,
        metavar="F",
        help=f"fraction of each leg motor's rated effort (peak) and continuous rating (RMS) left free (default {TORQUE_MARGIN})",
    )
    parser.add_argument("--name", help="gait name (default: from the output file name)")
    parser.add_argument("--output", metavar="FILE", help="gait YAML to write (default: print the report only)")
    parser.add_argument("--robot-version", default="V6", choices=VERSIONS)
    parser.add_argument("--seed", type=int, default=0, help="0: start from the pendulum's sway; others jitter that start")
    parser.add_argument(
        "--max-iterations",
        type=int,
        default=GaitProblem.max_iterations,
        metavar="N",
        help=f"SLSQP iterations before giving up (default {GaitProblem.max_iterations})",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(run=run)


def gait_header(plan: GaitPlan, command: str) -> str:
    """The comment block of a planned gait file: how it was made and its margins."""
    r, d = plan.report, plan.design
    return (
        f"Gait '{plan.gait.name}': written by `{command}` (nao_lab.control.gait_optimisation).\n"
        f"A step on the left foot; right steps mirror it. Bezier order M = 6 (Eq. 11).\n"
        f"Step {d.step_length_m * 100:.1f} cm in {r.step_duration_s:.3f} s: {r.speed_m_s:.4f} m/s; clearance "
        f"{plan.clearance_m * 100:.1f} cm; footholds at y = +-{d.foot_y_m:.4f} m; torso at {d.base_height_m:.4f} m.\n"
        f"check-gait at {r.speed_m_s:.4f} m/s: ZMP margin {r.zmp_margin_m * 1000:.1f} mm, joint-limit margin "
        f"{r.joint_limit_margin_rad:.3f} rad ({r.joint_limit_worst_joint}), joint speed {r.joint_speed_ratio:.2f} of the limit,\n"
        f"normal force >= {r.min_normal_force_n:.1f} N, friction ratio <= {r.max_friction_ratio:.3f}, "
        f"impact residuals {r.impact_position_residual:.1e} / {r.impact_velocity_residual:.1e}.\n"
        f"Leg motor torque: {torque_text(r)}.\n"
        f"SLSQP: {plan.iterations} iterations, {plan.evaluations} step evaluations, {plan.elapsed_s:.1f} s.\n"
        f"Rows: outputs f(s) (see nao_lab/control/outputs.py for frames); columns a_0 .. a_6."
    )


def torque_text(report: GaitCheckReport) -> str:
    """The worst leg motor torques of a checked gait, against their ratings."""
    return (
        f"peak {report.torque_peak_ratio:.2f} of the rated effort ({report.torque_peak_worst_joint}), "
        f"stride RMS {report.torque_rms_ratio:.2f} of the continuous rating ({report.torque_rms_worst_joint})"
    )


def run(args: argparse.Namespace) -> int:
    """Plan the gait; 0 when feasible and written, 1 when SLSQP did not converge."""
    if args.step_length <= 0:
        raise ConfigError(f"--step-length must be a positive length [m], got {args.step_length}")
    if args.step_time <= 0:
        raise ConfigError(f"--step-time must be a positive duration [s], got {args.step_time}")
    if args.max_iterations < 1:
        raise ConfigError(f"--max-iterations must be >= 1, got {args.max_iterations}")
    if args.clearance <= 0:
        raise ConfigError(f"--clearance must be a positive height [m], got {args.clearance}")
    # checked before the optimisation: a gait file that cannot be written is refused at once
    output = writable_file(args.output, "--output") if args.output else None
    name = args.name or (output.stem if output else "planned")
    problem = GaitProblem(
        args.step_length,
        args.step_time,
        args.clearance,
        zmp_target_m=args.zmp_target,
        torque_margin=args.torque_margin,
        max_iterations=args.max_iterations,
        seed=args.seed,
    )

    def progress(iteration: int, zmp_margin_m: float) -> None:
        print(f"plan-gait: iteration {iteration}: ZMP margin {zmp_margin_m * 1000:.1f} mm", file=sys.stderr)

    plan = plan_gait(NaoModel(robot_params(args.robot_version)), problem, name, on_iteration=progress)
    if plan.feasible and output is not None:
        command = (
            f"nao-lab plan-gait --step-length {args.step_length} --step-time {args.step_time} "
            f"--clearance {args.clearance} --zmp-target {args.zmp_target} --torque-margin {args.torque_margin} --seed {args.seed}"
        )
        plan.gait.save(output, gait_header(plan, command))
    if args.json:
        print_json(dict(plan.to_dict(), output=str(output) if plan.feasible and output else None))
    else:
        r = plan.report
        rows = [
            ("step", f"{plan.design.step_length_m * 100:.1f} cm in {r.step_duration_s:.3f} s at {r.speed_m_s:.4f} m/s"),
            ("ZMP margin in the sole", f"{r.zmp_margin_m * 1000:.1f} mm (need >= {r.thresholds.zmp_margin_m * 1000:.0f})"),
            ("joint-limit margin", f"{r.joint_limit_margin_rad:.3f} rad at {r.joint_limit_worst_joint}"),
            ("joint speed", f"{r.joint_speed_ratio:.2f} of the limit"),
            ("normal force, friction", f"{r.min_normal_force_n:.1f} N min, ratio {r.max_friction_ratio:.3f} max"),
            ("torque", f"{torque_text(r)} (need <= {r.thresholds.torque_peak_ratio:.2f} / {r.thresholds.torque_rms_ratio:.2f})"),
            ("swing clearance", f"{plan.clearance_m * 1000:.1f} mm"),
            ("impact residuals", f"{r.impact_position_residual:.1e} / {r.impact_velocity_residual:.1e}"),
            ("optimiser", f"{plan.message}: {plan.iterations} iterations, {plan.elapsed_s:.1f} s"),
            ("written", str(output) if plan.feasible and output else "nothing"),
        ]
        print_table(rows, "nao-lab plan-gait")
    if not plan.report.feasible:
        # converged or not, the best design the optimiser found breaks a constraint: name it
        best = "the optimum" if plan.converged else f"the best design found ({plan.message})"
        raise InfeasibleGaitError(
            f"no feasible gait for a {args.step_length} m step in {args.step_time} s: {best} still violates "
            + "; ".join(plan.report.failures)
            + "; no gait written"
        )
    if not plan.converged:
        print(f"nao-lab plan-gait: the optimisation did not converge ({plan.message}); no gait written", file=sys.stderr)
        return 1
    return 0
