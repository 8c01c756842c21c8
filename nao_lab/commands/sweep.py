"""`nao-lab sweep`: many simulated trials over a grid or a seeded sample of config values, with a summary."""

from __future__ import annotations

import argparse
import sys
import time

from nao_lab.commands.common import positive_duration, print_json, print_table, utc_stamp, writable_dir
from nao_lab.errors import ConfigError
from nao_lab.trial.sweep import grid, parse_parameter, plan_trials, plot_sweep, run_sweep, sample, summarise, write_rows


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `sweep`."""
    parser = subparsers.add_parser(
        "sweep",
        description="Run simulated trials (simulated time, no dashboard, no log) for every combination of the swept "
        "config fields, or a seeded sample of them, on a local process pool or a Dask cluster. Writes one row per "
        "trial (CSV and JSON: parameters, metrics, how it ended), a summary and a figure.",
    )
    parser.add_argument("--config", help="base experiment config (default: the embedded configs/default.yaml)")
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="FIELD=VALUES",
        help="a config field and its values: controller.servo_lead_s=0,0.03 or trial.seed=0..9 (repeatable)",
    )
    parser.add_argument("--samples", type=int, metavar="N", help="draw N combinations at random instead of the whole grid")
    parser.add_argument("--seed", type=int, default=0, help="seed of the --samples draw (default 0)")
    parser.add_argument("--robot", default="kinematic", choices=("kinematic", "mujoco"), help="simulated robot (default: kinematic)")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per trial (default 10)")
    parser.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    parser.add_argument("--dask", metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS (tcp://host:8786) instead")
    parser.add_argument("--output", default="trials", metavar="DIR", help="directory of the results (default: trials/)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the summary")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweep; 0 when every trial completed, 1 when any aborted or failed."""
    positive_duration(args.duration)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    parameters = [parse_parameter(spec) for spec in args.param]
    if args.samples is not None:
        if args.samples < 1 or not parameters:
            raise ConfigError("--samples needs N >= 1 and at least one --param")
        combinations = sample(parameters, args.samples, args.seed)
    else:
        combinations = grid(parameters) if parameters else [{}]
    trials = plan_trials(args.config, combinations, args.robot, args.duration)
    directory = writable_dir(args.output, "--output")  # before the sweep runs: its results must have somewhere to go
    names = [p.name for p in parameters]
    where = f"Dask at {args.dask}" if args.dask else f"{args.workers or 'all'} local worker(s)"
    print(f"nao-lab sweep: {len(trials)} trials of {args.duration:g} s on the {args.robot} robot, {where}", file=sys.stderr)
    began = time.perf_counter()
    done = 0

    def progress(row: dict) -> None:
        nonlocal done
        done += 1
        values = ", ".join(f"{n}={row[n]}" for n in names)
        outcome = "ok" if row["success"] else f"FAILED ({row.get('abort_reason')})"
        error = row.get("rms_x_error_m")
        print(
            f"  [{done}/{len(trials)}] {values or 'base config'}: {outcome}"
            + (f", rms x error {error * 1000:.1f} mm" if error is not None else "")
            + f" ({row['wall_s']:.1f} s)",
            file=sys.stderr,
        )

    rows = run_sweep(trials, args.workers, args.dask, progress)
    wall_s = time.perf_counter() - began
    summary = dict(summarise(rows, names), wall_s=wall_s, robot=args.robot, duration_s=args.duration)
    stem = directory / f"{utc_stamp()}_sweep"
    csv_path, json_path = stem.with_suffix(".csv"), stem.with_suffix(".json")
    write_rows(rows, csv_path, json_path, summary)
    figure = plot_sweep(rows, names, stem.with_suffix(".png"))
    summary.update(csv=str(csv_path), json=str(json_path), figure=str(figure))
    if args.json:
        print_json(summary)
    else:
        e = summary["rms_x_error_m"]
        fmt = lambda v: "-" if v is None else f"{v * 1000:.2f} mm"  # noqa: E731
        print_table(
            [
                ("trials", f"{summary['succeeded']}/{summary['trials']} completed ({summary['success_rate']:.0%})"),
                ("failures", ", ".join(f"{k}: {v}" for k, v in summary["failures"].items()) or "none"),
                ("rms x error", f"median {fmt(e['median'])}, p90 {fmt(e['p90'])}, max {fmt(e['max'])}"),
                ("wall time", f"{wall_s:.1f} s"),
                ("rows", f"{csv_path}, {json_path}"),
                ("figure", str(figure)),
            ],
            "nao-lab sweep",
        )
    return 0 if summary["succeeded"] == summary["trials"] else 1
