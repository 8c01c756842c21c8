"""`nao-lab simulate`: the IK-adapted controller on the kinematic mock robot, or (``--model
full-order``) the paper's torque controller, Eq. (15), on the hybrid full-order model.

Exit codes: 0; 1 when, with ``--model full-order``, a stability condition fails (each is
named); 2 for bad input.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from nao_lab.commands.analyze_gains import stability_rows
from nao_lab.commands.common import default_output_path, positive_duration, print_json, print_table, writable_file
from nao_lab.commands.progress import ProgressBar
from nao_lab.config import load_config
from nao_lab.control.torque_controller import PAPER_KD, PAPER_KP, Gains
from nao_lab.errors import ConfigError
from nao_lab.sim.full_order import MOTOR_NAMES
from nao_lab.trial.full_order_simulation import TORQUE_LIMIT_CHOICES, record_full_order_log, run_full_order_simulation
from nao_lab.trial.plots import TrackedRun, plot_footholds, plot_tracking, plot_x_tracking
from nao_lab.trial.simulate import SimulationResult, run_simulation


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `simulate`."""
    parser = subparsers.add_parser(
        "simulate",
        description="Walk the kinematic mock robot (or, --robot mujoco, the MuJoCo physics NAO) under the IK-adapted controller (base estimate: truth plus noise).",
    )
    parser.add_argument("--config", help="experiment config (default: the embedded configs/default.yaml)")
    parser.add_argument("--duration", type=float, help="seconds to simulate (default: the config's, 30)")
    parser.add_argument("--open-loop", action="store_true", help="the open-loop baseline: θ_d and planned footholds")
    parser.add_argument("--seed", type=int, help="seed of every disturbance (default: the config's)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    parser.add_argument("--plot", metavar="PATH", help="Fig. 2-style PNG (default: trials/<UTC>_simulate.png)")
    parser.add_argument("--no-plot", action="store_true", help="write no figure")
    parser.add_argument(
        "--compare",
        action="store_true",
        help="also run the other mode: both drawn, side by side in the summary and under 'modes' in --json "
        "(full-order: the IK-adapted controller's walks drawn beside it)",
    )
    parser.add_argument(
        "--robot", choices=("kinematic", "mujoco"), default="kinematic", help="ik-adapted: the kinematic mock (default) or the MuJoCo physics NAO"
    )
    parser.add_argument(
        "--model",
        choices=("ik-adapted", "full-order"),
        default="ik-adapted",
        help="ik-adapted: the position controller on the kinematic mock (default); "
        "full-order: the torque controller of Eq. (15) on the hybrid full-order model",
    )
    parser.add_argument("--log", metavar="PATH", help="full-order: the MCAP log, which nao-lab replay reads (default: trials/<UTC>_<name>_full_order.mcap)")
    parser.add_argument("--no-log", action="store_true", help="full-order: write no log")
    parser.add_argument("--kp", type=float, default=PAPER_KP, help=f"full-order: Kp (default {PAPER_KP:g})")
    parser.add_argument("--kd", type=float, default=PAPER_KD, help=f"full-order: Kd (default {PAPER_KD:g})")
    parser.add_argument(
        "--torque-limit",
        metavar="|".join(TORQUE_LIMIT_CHOICES),
        help="full-order: saturate the torques at the physics NAO's current limits: rated (the URDF's efforts) or stall "
        "(the stall torques through the gearbox); none (default): Eq. (15) unsaturated, its peaks reported against rated",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the simulation, print the summary, write the figure."""
    duration = positive_duration(args.duration)
    if args.model == "full-order":
        return run_full_order(args, duration)
    if args.torque_limit is not None:
        raise ConfigError(
            "--torque-limit saturates the full-order model's torques (--model full-order); the physics NAO's is mujoco.servo_torque_limit",
            field="--torque-limit",
        )
    loaded = load_config(args.config)
    # checked before the walk: a figure that cannot be written is refused at once, not after it
    figure_path = None if args.no_plot else writable_file(args.plot or default_output_path("trials", "simulate", ".png"), "--plot")
    with ProgressBar("simulate", enabled=None if not args.json else False) as progress:
        result = run_simulation(loaded, duration, args.open_loop, args.seed, progress, robot_name=args.robot)
    runs = [("open loop" if result.open_loop else "closed loop", result)]
    if args.compare:
        other = run_simulation(loaded, duration, not args.open_loop, args.seed, robot_name=args.robot)
        runs.append(("open loop" if other.open_loop else "closed loop", other))
    metrics = dict(result.metrics, open_loop=result.open_loop, seed=args.seed if args.seed is not None else loaded.config.simulate.seed)
    if args.compare:  # both modes' metrics, the asked-for one first (its keys stay at the top level too)
        metrics["modes"] = {label.replace(" ", "_"): dict(r.metrics, open_loop=r.open_loop) for label, r in runs}
    if figure_path is not None:
        path = figure_path
        title = f"{loaded.config.name}: x_d(t) tracking on the {'MuJoCo physics NAO' if args.robot == 'mujoco' else 'kinematic mock'}"
        plot_path = plot_tracking(
            path,
            result.times_s,
            result.x_desired_m,
            [(label, r.x_base_m, r.y_base_m, r.footholds) for label, r in runs],
            title,
        )
        metrics["plot_path"] = str(plot_path)
    # a walk that fell or stalled is a failed run
    code = 1 if metrics["aborted"] else 0
    if args.json:
        print_json(metrics)
        return code
    rows = _summary_rows([r for _, r in runs])
    if "plot_path" in metrics:
        rows.append(("figure", metrics["plot_path"]))
    print_table(rows, "nao-lab simulate: summary" + (" of both modes" if args.compare else ""))
    return code


def _summary_rows(results: list[SimulationResult]) -> list[tuple[str, ...]]:
    """The summary's rows, one column of values per run: with --compare, both modes side by side."""

    def row(name: str, value: Callable[[dict], str]) -> tuple[str, ...]:
        return (name, *(value(r.metrics) for r in results))

    def ended(m: dict) -> str:
        return f"{m['fell']} / {m['aborted']}" + (f" ({m['abort_reason']}: {m['abort_message']})" if m.get("abort_message") else "")

    return [
        ("mode", *("open loop (θ_d, planned footholds)" if r.open_loop else "closed loop (θ = x_b - x_st)" for r in results)),
        row("duration", lambda m: f"{m['duration_s']:.1f} s"),
        row("steps", lambda m: str(m["steps"])),
        row("rms x error (2nd half)", lambda m: f"{m['rms_x_error_m'] * 1000:.2f} mm"),
        row("max |x error| (2nd half)", lambda m: f"{m['max_abs_x_error_m'] * 1000:.2f} mm"),
        row("final x error", lambda m: f"{m['final_x_error_m'] * 1000:+.2f} mm"),
        row("rms y error (2nd half)", lambda m: f"{m['rms_y_error_m'] * 1000:.2f} mm"),
        row("max |foothold y error|", lambda m: f"{m['max_abs_foot_y_error_m'] * 1000:.2f} mm"),
        row("fell / aborted", ended),
    ]


def _physics_run(loaded, duration_s: float) -> TrackedRun:
    """The IK-adapted controller on the MuJoCo physics NAO in simulated time (no log): the
    paper's Webots curve. Its label says where it ended."""
    from nao_lab.trial.factory import build_trial

    parts = build_trial(loaded, robot_name="mujoco", duration_s=duration_s, realtime=False)
    with parts.robot, parts.vision:
        parts.runner.start_up()
        trial = parts.runner.run()
    ended = "" if trial.abort is None else f", ended at {trial.metrics['duration_s']:.1f} s: {trial.abort.reason}"
    return TrackedRun(f"IK-adapted, physics NAO (MuJoCo{ended})", trial.times_s, trial.x_base_m, trial.x_desired_m, trial.footholds, trial.y_base_m)


def _torque_limit_rows(result) -> list[tuple[str, str]]:
    """What the saturation did, and what the analytic conditions still say."""
    if result.torque_limit == "none":
        return [("torque limit", "none (Eq. 15 unsaturated); peaks above against the rated efforts")]
    if result.last_saturated_s is None:
        return [("torque limit", f"{result.torque_limit}: never reached; Eq. (15) ran as the paper's")]
    shares = sorted(zip(result.saturated_share, MOTOR_NAMES), reverse=True)
    worst = ", ".join(f"{name} {100 * share:.1f} %" for share, name in shares[:3] if share > 0)
    return [
        ("torque limit", f"{result.torque_limit}: saturated until {result.last_saturated_s:.3f} s (samples at the limit: {worst})"),
        (
            "conditions",
            "A, impact invariance and B are of the unsaturated law: they hold for the run only once no motor saturates; "
            + ("the run meets B as observed" if result.condition_b_observed and result.trace.broke_off_s is None else "the run does NOT meet them"),
        ),
    ]


def run_full_order(args: argparse.Namespace, duration: float | None) -> int:
    """`simulate --model full-order`: Eq. (15) on the hybrid model; 1 when a condition fails."""
    gains = Gains(args.kp, args.kd)
    torque_limit = "none" if args.torque_limit is None else args.torque_limit
    if torque_limit not in TORQUE_LIMIT_CHOICES:
        raise ConfigError(f"{torque_limit!r} is no torque limit: choose one of {', '.join(TORQUE_LIMIT_CHOICES)}", field="--torque-limit")
    loaded = load_config(args.config)
    # checked before the simulation: a log or figure that cannot be written is refused at once
    log_path = None if args.no_log else writable_file(args.log or default_output_path("trials", f"{loaded.config.name}_full_order", ".mcap"), "--log")
    plot_stem = None if args.no_plot else writable_file(args.plot or default_output_path("trials", "simulate", ".png"), "--plot").with_suffix("")
    with ProgressBar("simulate", enabled=None if not args.json else False) as progress:
        result = run_full_order_simulation(loaded, duration, gains, progress=progress, torque_limit=torque_limit)
    summary = result.summary()
    if log_path is not None:
        summary["log_path"] = str(record_full_order_log(log_path, loaded, result, gains))
    if plot_stem is not None:
        runs = [TrackedRun("full-order (Eq. 15)", result.times_s, result.x_base_m, result.x_desired_m, result.footholds, result.y_base_m)]
        if args.compare:  # as the paper's Fig. 2 draws MATLAB beside Webots
            other = run_simulation(loaded, duration, False, args.seed)
            runs.append(TrackedRun("IK-adapted, kinematic mock", other.times_s, other.x_base_m, other.x_desired_m, other.footholds, other.y_base_m))
            runs.append(_physics_run(loaded, result.metrics["duration_s"]))
        stem = plot_stem
        title = f"{loaded.config.name}: x_d(t) tracking, full-order model, Kp = {gains.kp:g}, Kd = {gains.kd:g}"
        paths = plot_x_tracking(stem, runs, title) + plot_footholds(
            stem.with_name(stem.name + "_footholds"), runs, {side: loaded.gait.nominal_foot_y_m(side) for side in ("left", "right")}, title
        )
        summary["plot_path"] = str(paths[0])
        summary["plot_paths"] = [str(p) for p in paths]
    if args.json:
        print_json(summary)
        return 1 if result.failures else 0
    m, st = summary, result.stability
    rows = [
        ("model", "full-order hybrid (Section II), torque controller Eq. (15)"),
        ("gains", f"Kp = {gains.kp:g}, Kd = {gains.kd:g}"),
        ("duration / steps", f"{m['duration_s']:.2f} s / {m['steps']}"),
        ("final x error", f"{m['final_x_error_m']:+.3e} m"),
        ("rms x / y error (2nd half)", f"{m['rms_x_error_m']:.3e} / {m['rms_y_error_m']:.3e} m"),
        ("|x(T_k+)|", " ".join(f"{n:.2e}" for n in result.post_impact_error_norms)),
        ("ratios", " ".join(f"{r:.3g}" for r in result.post_impact_ratios)),
        ("condition B (observed)", f"{'holds' if result.condition_b_observed else 'FAILS'}: {m['condition_b_observation']}"),
        *stability_rows(st),
        ("stance sole drift", f"{result.stance_drift_m:.2e} m"),
        ("impact energy change (max)", f"{result.energy_gain_j:+.2e} J"),
        ("landed sole twist after impact", f"{result.landing_sole_twist:.2e}"),
        (
            "peak torque / limit (worst)",
            f"{m['worst_torque_motor']}: {m['worst_torque_ratio']:.2f}x its {m['torque_limits_nm'][m['worst_torque_motor']]:g} N m; after the first step {m['worst_torque_ratio_after_first_step']:.2f}x",
        ),
        *_torque_limit_rows(result),
        ("tracked", f"{'yes' if result.tracked else 'NO'}: final x error {m['final_x_error_m']:+.3e} m"),
        ("real-time factor", f"{m['realtime_factor']:.2f}x"),
    ]
    if "log_path" in m:
        rows.append(("log", m["log_path"]))
    if "plot_path" in m:
        rows.append(("figure", m["plot_path"]))
    rows += [("FAILED", failure) for failure in result.failures]
    print_table(rows, "nao-lab simulate --model full-order: summary")
    return 1 if result.failures else 0
