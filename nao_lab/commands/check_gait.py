"""`nao-lab check-gait FILE`: margins and residuals of a gait on the full model."""

from __future__ import annotations

import argparse
import math

from nao_lab.commands.common import print_json, print_table
from nao_lab.config import resolve_gait
from nao_lab.control.feasibility import GaitCheckReport, check_gait
from nao_lab.errors import ConfigError
from nao_lab.gait.gait import load_gait
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import VERSIONS, robot_params

#: Leg motors the table shows, the most loaded first (--json carries all of them).
TORQUE_ROWS = 3


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `check-gait`."""
    parser = subparsers.add_parser(
        "check-gait",
        description="Check a gait on the full model: joint limits, ZMP (RNEA), flat stance, leg motor torques against NAO's "
        "ratings (peak and RMS, from the same RNEA), impact invariance (Eq. 13). Exits 1 when any check fails.",
    )
    parser.add_argument("file", metavar="GAIT", help="a gait YAML file, or a library gait's name (default, walk_0.02_m_s, ...; see configs/gaits/library.yaml)")
    parser.add_argument("--speed", type=float, default=0.04, help="walking speed x_d' [m/s] (default 0.04)")
    parser.add_argument("--robot-version", default="V6", choices=VERSIONS)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(run=run)


def torque_rows(report: GaitCheckReport) -> list[tuple[str, str]]:
    """The most loaded leg motors (by the larger of peak / rated and RMS / continuous), with margins."""
    t = report.thresholds
    worst = sorted(report.joint_torques, key=lambda torque: max(torque.peak_ratio, torque.rms_ratio), reverse=True)
    rows = [
        (
            f"torque {torque.joint}",
            f"peak {torque.peak_nm:.2f} of {torque.rated_nm:.3f} N m (margin {(1 - torque.peak_ratio) * 100:.1f} %), "
            f"stride RMS {torque.stride_rms_nm:.2f} of {torque.continuous_nm:.3f} N m (margin {(1 - torque.rms_ratio) * 100:.1f} %; "
            f"step RMS {torque.rms_nm:.2f})",
        )
        for torque in worst[:TORQUE_ROWS]
    ]
    rows.append(("torque need", f"peak <= {t.torque_peak_ratio:.2f} of rated, stride RMS <= {t.torque_rms_ratio:.2f} of continuous"))
    return rows


def run(args: argparse.Namespace) -> int:
    """Check the gait; exit 0 when feasible, 1 when not."""
    if not (math.isfinite(args.speed) and 0 < args.speed <= 0.2):
        raise ConfigError(f"--speed must be in (0, 0.2] m/s, got {args.speed}")
    gait = load_gait(resolve_gait(args.file))
    report = check_gait(NaoModel(robot_params(args.robot_version)), gait, args.speed)
    if args.json:
        print_json(report.to_dict())
    else:
        t = report.thresholds
        rows = [
            ("step", f"{report.step_length_m * 100:.1f} cm in {report.step_duration_s:.2f} s at {report.speed_m_s} m/s"),
            ("joint-limit margin", f"{report.joint_limit_margin_rad:.3f} rad at {report.joint_limit_worst_joint} (need >= {t.joint_limit_margin_rad})"),
            ("joint speed", f"{report.joint_speed_ratio:.2f} of the limit (need <= {t.joint_speed_ratio})"),
            ("ZMP margin in the sole", f"{report.zmp_margin_m * 1000:.1f} mm (need >= {t.zmp_margin_m * 1000:.0f})"),
            ("stance normal force", f"{report.min_normal_force_n:.1f} N min (need > 0)"),
            ("friction ratio", f"{report.max_friction_ratio:.3f} max (need <= {t.friction_coefficient})"),
            *torque_rows(report),
            ("IK residual", f"{report.ik_residual:.1e}"),
            ("impact residual, position", f"{report.impact_position_residual:.1e} (need <= {t.impact_position_residual})"),
            ("impact residual, velocity", f"{report.impact_velocity_residual:.1e} (need <= {t.impact_velocity_residual})"),
            ("impact impulse", f"{report.impact_impulse_n_s:.1e} N s"),
            ("verdict", "feasible" if report.feasible else "INFEASIBLE"),
        ]
        print_table(rows, f"nao-lab check-gait {args.file}")
        for failure in report.failures:
            print(f"  fails: {failure}")
    return 0 if report.feasible else 1
