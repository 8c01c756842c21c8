"""`nao-lab simulate`: the IK-adapted controller on the kinematic mock robot."""

from __future__ import annotations

import argparse

from nao_lab.commands.common import default_output_path, positive_duration, print_json, print_table
from nao_lab.commands.progress import ProgressBar
from nao_lab.config import load_config
from nao_lab.trial.plots import plot_tracking
from nao_lab.trial.simulate import run_simulation


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `simulate`."""
    parser = subparsers.add_parser(
        "simulate",
        help="walk the kinematic mock robot under the IK-adapted controller",
        description="Walk the kinematic mock robot under the IK-adapted controller (base estimate: truth plus noise).",
    )
    parser.add_argument("--config", help="experiment config (default: the embedded configs/default.yaml)")
    parser.add_argument("--duration", type=float, help="seconds to simulate (default: the config's, 30)")
    parser.add_argument("--open-loop", action="store_true", help="the open-loop baseline: θ_d and planned footholds")
    parser.add_argument("--seed", type=int, help="seed of every disturbance (default: the config's)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    parser.add_argument("--plot", metavar="PATH", help="Fig. 2-style PNG (default: trials/<UTC>_simulate.png)")
    parser.add_argument("--no-plot", action="store_true", help="write no figure")
    parser.add_argument("--compare", action="store_true", help="also run the other mode and draw both")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the simulation, print the summary, write the figure."""
    duration = positive_duration(args.duration)
    loaded = load_config(args.config)
    with ProgressBar("simulate", enabled=None if not args.json else False) as progress:
        result = run_simulation(loaded, duration, args.open_loop, args.seed, progress)
    runs = [("open loop" if result.open_loop else "closed loop", result)]
    if args.compare:
        other = run_simulation(loaded, duration, not args.open_loop, args.seed)
        runs.append(("open loop" if other.open_loop else "closed loop", other))
    metrics = dict(result.metrics, open_loop=result.open_loop, seed=args.seed if args.seed is not None else loaded.config.simulate.seed)
    if not args.no_plot:
        path = args.plot or default_output_path("trials", "simulate", ".png")
        title = f"{loaded.config.name}: x_d(t) tracking on the kinematic mock"
        plot_path = plot_tracking(
            path, result.times_s, result.x_desired_m,
            [(label, r.x_base_m, r.y_base_m, r.footholds) for label, r in runs], title,
        )  # fmt: skip
        metrics["plot_path"] = str(plot_path)
    if args.json:
        print_json(metrics)
        return 0
    m = metrics
    rows = [
        ("mode", "open loop (θ_d, planned footholds)" if result.open_loop else "closed loop (θ = x_b - x_st)"),
        ("duration", f"{m['duration_s']:.1f} s"),
        ("steps", str(m["steps"])),
        ("rms x error (2nd half)", f"{m['rms_x_error_m'] * 1000:.2f} mm"),
        ("max |x error| (2nd half)", f"{m['max_abs_x_error_m'] * 1000:.2f} mm"),
        ("final x error", f"{m['final_x_error_m'] * 1000:+.2f} mm"),
        ("rms y error (2nd half)", f"{m['rms_y_error_m'] * 1000:.2f} mm"),
        ("max |foothold y error|", f"{m['max_abs_foot_y_error_m'] * 1000:.2f} mm"),
        ("fell / aborted", f"{m['fell']} / {m['aborted']}"),
    ]
    if "plot_path" in m:
        rows.append(("figure", m["plot_path"]))
    print_table(rows, "nao-lab simulate: summary")
    return 0
