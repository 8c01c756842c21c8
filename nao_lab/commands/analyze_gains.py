"""`nao-lab analyze-gains`: the paper's closed-loop conditions for a lab's own gains, no simulation.

Prints condition (A) (A Hurwitz, the certified convergence rate), the gait's impact
invariance residual |D(t_K, 0)| (Eq. 13), the reset map's Lipschitz constants (Eqs. 18-20)
estimated around the gait, and the sufficient contraction bound of condition (B).

Exit codes: 0 when every condition holds; 1 when one fails (each is named); 2 for bad input.
"""

from __future__ import annotations

import argparse

from nao_lab.commands.common import print_json, print_table
from nao_lab.config import load_config, resolve_gait
from nao_lab.control.stability import IMPACT_INVARIANCE_TOLERANCE, stability_report
from nao_lab.control.torque_controller import PAPER_KD, PAPER_KP, Gains
from nao_lab.gait.gait import load_gait
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import robot_params


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `analyze-gains`."""
    parser = subparsers.add_parser(
        "analyze-gains",
        description="Check Kp, Kd and a gait against the closed-loop conditions of the paper's Section III.D: "
        "A Hurwitz, impact invariance, the reset map's Lipschitz constants and the contraction of condition B. "
        "Exit code 1 when a condition fails.",
    )
    parser.add_argument("--kp", type=float, default=PAPER_KP, help=f"Kp (default {PAPER_KP:g})")
    parser.add_argument("--kd", type=float, default=PAPER_KD, help=f"Kd (default {PAPER_KD:g})")
    parser.add_argument("--gait", metavar="GAIT", help="a gait file, or a library gait's name such as walk_0.03_m_s (default: the config's)")
    parser.add_argument("--config", help="experiment config (default: the embedded configs/default.yaml)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Compute and print the conditions; 1 when one fails."""
    gains = Gains(args.kp, args.kd)
    loaded = load_config(args.config)
    gait = load_gait(resolve_gait(args.gait)) if args.gait else loaded.gait
    report = stability_report(NaoModel(robot_params(loaded.config.robot.version)), gait, loaded.xd, gains)
    if args.json:
        print_json(dict(report.to_dict(), gait=gait.name))
        return 0 if report.holds else 1
    rows = [
        ("gait", f"{gait.name} (step {gait.step_length_m * 100:.1f} cm, {report.continuous.step_duration_s:.3f} s)"),
        ("gains", f"Kp = {gains.kp:g}, Kd = {gains.kd:g}"),
        *stability_rows(report),
        ("verdict", "all conditions hold" if report.holds else "a condition FAILS"),
    ]
    rows += [("FAILED", failure) for failure in report.failures]
    print_table(rows, "nao-lab analyze-gains")
    return 0 if report.holds else 1


def stability_rows(report) -> list[tuple[str, str]]:
    """The closed-loop conditions of a :class:`nao_lab.control.stability.StabilityReport`, one
    row each (analyze-gains, and simulate --model full-order)."""
    c = report.continuous
    eig = ", ".join(f"{e.real:+.4g}{e.imag:+.4g}j" for e in c.eigenvalues)
    return [
        ("A Hurwitz (condition A)", f"{'yes' if c.hurwitz else 'NO'}: eig {eig} (each m = 23 times)"),
        ("convergence rate c3/2", "-" if c.rate_1_s is None else f"{c.rate_1_s:.4g} 1/s (spectral abscissa {c.spectral_abscissa_1_s:.4g})"),
        ("Lyapunov c1, c2, c3", "-" if c.c1 is None else f"{c.c1:.3g}, {c.c2:.3g}, {c.c3:.3g} (shift μ = {c.shift_1_s:.3g})"),
        ("one step: bound / exact", f"{'-' if c.one_step_bound is None else f'{c.one_step_bound:.3g}'} / {c.one_step_exact:.3g}"),
        (
            "impact invariance |D(t_K,0)|",
            f"{report.invariance_residual:.2e} (tolerance {IMPACT_INVARIANCE_TOLERANCE:g}; worst {report.worst_invariance_output})",
        ),
        ("landing phase s", f"{report.landing_phase:.4f}"),
        ("L_Dx (Eq. 19)", f"{report.lipschitz_state:.4g}"),
        ("L_Dt (Eq. 18)", f"{report.lipschitz_time:.4g} 1/s"),
        ("L_Tx (Eq. 20)", f"{report.lipschitz_landing_time:.4g} s"),
        ("L_d = L_Dt L_Tx + L_Dx", f"{report.lipschitz_reset:.4g}"),
        ("contraction ρ (condition B)", "-" if report.contraction_bound is None else f"{report.contraction_bound:.3g} (needs < 1)"),
    ]
