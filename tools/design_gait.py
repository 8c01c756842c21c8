#!/usr/bin/env python3
"""Write a gait file from the step family of nao_lab.control.gait_design.

The default gait (configs/gaits/default.yaml) is made with no options: 3 cm steps, 2 cm
clearance, 5 cm lateral footholds, and the lateral sway of a linear inverted pendulum
whose ZMP stays 15 mm inside the stance foot's centre line. ``--optimise`` instead tunes the
sway and base offset for the largest ZMP margin (a stiffer, faster-swaying gait).

    python tools/design_gait.py [--output configs/gaits/default.yaml] [--step-length 0.03] ...
"""

from __future__ import annotations

import argparse
import sys

from nao_lab.commands.common import writable_file
from nao_lab.control.feasibility import check_gait
from nao_lab.control.gait_design import GaitDesign, gait_from_design, lipm_sway, optimise_design
from nao_lab.errors import ConfigError
from nao_lab.model.nao_model import NaoModel


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="configs/gaits/default.yaml")
    parser.add_argument("--name", default="default")
    parser.add_argument("--step-length", type=float, default=0.03, help="[m]")
    parser.add_argument("--speed", type=float, default=0.04, help="nominal speed [m/s]")
    parser.add_argument("--clearance", type=float, default=0.02, help="swing height at mid-step [m]")
    parser.add_argument("--foot-y", type=float, default=0.05, help="lateral foothold [m]")
    parser.add_argument("--base-height", type=float, default=0.31, help="torso height [m]")
    parser.add_argument("--zmp-inset", type=float, default=0.015, help="ZMP inside the foot centre line [m]")
    parser.add_argument("--optimise", action="store_true")
    args = parser.parse_args(argv)
    try:
        output = writable_file(args.output, "--output")  # refused before the design is optimised
    except ConfigError as error:
        raise SystemExit(f"design_gait: {error}") from None

    model = NaoModel()
    com_height_m = args.base_height - 0.047  # CoM sits ~47 mm below the torso origin
    sway = lipm_sway(args.foot_y - args.zmp_inset, com_height_m, args.step_length / args.speed)
    design = GaitDesign(args.step_length, args.foot_y, args.base_height, args.clearance, 0.0, sway)
    if args.optimise:
        design, _ = optimise_design(model, design, args.speed)
    gait = gait_from_design(design, args.name)
    report = check_gait(model, gait, args.speed)
    header = (
        f"Gait '{args.name}': written by tools/design_gait.py (nao_lab.control.gait_design).\n"
        f"A step on the left foot; right steps mirror it. Bezier order M = 6 (Eq. 11).\n"
        f"Step {design.step_length_m * 100:.1f} cm, {design.step_length_m / args.speed:.2f} s at {args.speed} m/s, "
        f"clearance {design.clearance_m * 100:.1f} cm, footholds at y = +-{design.foot_y_m} m, torso at {design.base_height_m} m.\n"
        f"check-gait at {args.speed} m/s: ZMP margin {report.zmp_margin_m * 1000:.1f} mm, "
        f"joint-limit margin {report.joint_limit_margin_rad:.3f} rad, impact residuals "
        f"{report.impact_position_residual:.1e} / {report.impact_velocity_residual:.1e}.\n"
        f"Rows: outputs f(s) (see nao_lab/control/outputs.py for frames); columns a_0 .. a_6."
    )
    gait.save(output, header)
    print(f"wrote {output}: feasible={report.feasible}, ZMP margin {report.zmp_margin_m * 1000:.1f} mm")
    for failure in report.failures:
        print(f"  fails: {failure}")
    return 0 if report.feasible else 1


if __name__ == "__main__":
    sys.exit(main())
