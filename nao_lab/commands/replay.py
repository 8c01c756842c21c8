"""`nao-lab replay`: a trial's metrics and the paper's figures, from its log alone."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from nao_lab.commands.common import print_json, print_table, writable_dir
from nao_lab.errors import ConfigError
from nao_lab.model.joints import JOINT_NAMES
from nao_lab.replay.figures import mode_label, write_trial_figures
from nao_lab.replay.metrics import replay_log
from nao_lab.replay.recalibrate import recalibrated_rerun
from nao_lab.replay.rerun import DEFAULT_TOLERANCE, rerun_log
from nao_lab.replay.trial_data import TrialData
from nao_lab.trial.plots import plot_rerun_targets

#: The joints a re-run's figure draws: one leg's pitch chain and the other hip.
RERUN_PLOTTED_JOINTS = ("LHipPitch", "LKneePitch", "LAnklePitch", "RHipPitch")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `replay`."""
    parser = subparsers.add_parser(
        "replay",
        description="Replay a trial log: the metrics of run-trial, by the same definitions, from the log's topics, "
        "plus the convergence time, the step lengths and the foot tags' dropouts; the paper's figures with --plots.",
    )
    parser.add_argument("log", metavar="TRIAL.mcap", help="the trial's log")
    parser.add_argument("--json", action="store_true", help="print one JSON object (run-trial --json's names)")
    parser.add_argument("--plots", metavar="DIR", help="write Fig. 2a/4 and Fig. 2b as PNG and SVG into DIR")
    rerun = parser.add_argument_group("re-run (a regression test of the code on a recorded trial)")
    rerun.add_argument(
        "--rerun",
        action="store_true",
        help="feed the logged inputs tick by tick through the current estimator and controller and diff every "
        "joint target, h_d, θ and p_b against the logged ones; exit 1 above --tolerance",
    )
    rerun.add_argument("--config", metavar="F", help="with --rerun: re-run under this (partial) config instead of the trial's: a counterfactual")
    rerun.add_argument(
        "--tolerance", type=float, default=DEFAULT_TOLERANCE, help=f"largest difference that is no divergence [rad, m] (default {DEFAULT_TOLERANCE:g})"
    )
    rerun.add_argument(
        "--calibration",
        metavar="NEW.yaml",
        help="recompute the soles from the logged tag corners through another floor calibration, re-run the estimator and report how p_b would have changed",
    )
    rerun.add_argument(
        "--layout",
        metavar="FILE",
        help="with --calibration: the marker layout NEW.yaml was made from (default: the one it carries, else the trial's or the shipped one when it was made from it)",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Replay the log; exit 0 (a bad log raises LogReadError: exit 2). A re-run exits 1 when
    it diverges from the log (a counterfactual never does: it is meant to differ)."""
    if args.config is not None and not args.rerun:
        raise ConfigError("--config goes with --rerun (it names the settings of the re-run)", field="--config")
    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        raise ConfigError(f"--tolerance must be a non-negative number, got {args.tolerance}", field="--tolerance")
    if args.rerun and args.calibration:
        raise ConfigError("--rerun and --calibration are two replays: give one", field="--calibration")
    if args.layout is not None and not args.calibration:
        raise ConfigError("--layout goes with --calibration (it names the layout that calibration was made from)", field="--layout")
    if args.plots:  # checked before the log is read: figures that cannot be written are refused at once
        writable_dir(args.plots, "--plots")
    if args.rerun:
        return _rerun(args)
    if args.calibration:
        return _recalibrate(args)
    data, metrics = replay_log(args.log)
    if args.plots:
        metrics["plot_paths"] = [str(path) for path in write_trial_figures(data, args.plots)]
    if args.json:
        print_json(metrics)
    else:
        print_table(_summary_rows(data, metrics), "nao-lab replay: summary")
    if data.truncated:
        print(f"nao-lab replay: {_truncation(data)}", file=sys.stderr)
    return 0


def _rerun(args: argparse.Namespace) -> int:
    if args.config is not None and not args.plots and Path(args.log).parent.is_dir():
        # the counterfactual's figure goes beside the log: checked before the re-run, not after it
        writable_dir(Path(args.log).parent, "--plots")
    result = rerun_log(args.log, args.config, args.tolerance)
    summary = result.summary()
    if args.config is not None or args.plots:
        directory = Path(args.plots) if args.plots else Path(args.log).parent
        label = f"counterfactual: {Path(args.config).name}" if args.config else "re-run (the trial's config)"
        summary["plot_paths"] = [
            str(p)
            for p in plot_rerun_targets(
                directory / f"{Path(args.log).stem}_{'counterfactual' if args.config else 'rerun'}",
                result.times_s,
                result.logged_targets_rad,
                result.rerun_targets_rad,
                JOINT_NAMES,
                RERUN_PLOTTED_JOINTS,
                label,
                f"{Path(args.log).stem}: targets from the logged inputs" + (" (counterfactual: the robot never got them)" if args.config else ""),
            )
        ]
    if args.json:
        print_json(summary)
    else:
        rows = [
            ("log", str(args.log)),
            ("config", summary["config"] + (" (counterfactual)" if result.counterfactual else "")),
            ("ticks", str(result.ticks)),
            ("tolerance", f"{result.tolerance:g}"),
        ]
        for name, diff in summary["outputs"].items():
            where = "" if diff["worst_tick"] is None else f" (tick {diff['worst_tick']}, {diff['worst_component']})"
            rows.append((f"max |Δ {name}|", f"{diff['max_abs_diff']:.3g}{where}"))
        first = summary["first_divergence"]
        rows.append(("first divergence", "none" if first is None else f"tick {first['tick']}: {first['output']} {first['component']}"))
        rows.append(("speed", "n/a" if summary["realtime_factor"] is None else f"{summary['realtime_factor']:.0f}x real time"))
        rows += [("figure", path) for path in summary.get("plot_paths", [])]
        print_table(rows, "nao-lab replay --rerun: " + ("counterfactual" if result.counterfactual else "the code against the log"))
    if result.diverged and not result.counterfactual:
        first = summary["first_divergence"]
        print(
            f"nao-lab replay: the re-run diverges from the log at tick {first['tick']} ({first['output']} {first['component']}, "
            f"max |Δ| {summary['outputs'][first['output']]['max_abs_diff']:.3g} > {result.tolerance:g})",
            file=sys.stderr,
        )
        return 1
    return 0


def _recalibrate(args: argparse.Namespace) -> int:
    _, report = recalibrated_rerun(args.log, args.calibration, args.layout)
    if args.json:
        print_json(report)
    else:

        def mm(xy: dict) -> str:
            return f"x {1000 * xy['x']:+.2f} mm, y {1000 * xy['y']:+.2f} mm"

        print_table(
            [
                ("log", str(args.log)),
                ("calibration", f"{report['calibration']} (residual {report['calibration_rms_mm']:.2f} mm RMS)"),
                ("markers", f"{report['layout']} ({_layout_note(report['same_layout_as_trial'])})"),
                ("ticks", str(report["ticks"])),
                ("p_b shift, max |.|", mm(report["p_b_shift_max_abs_m"])),
                ("p_b shift, rms", mm(report["p_b_shift_rms_m"])),
                ("p_b shift at the end", mm(report["p_b_shift_final_m"])),
                ("joint targets, max |Δ|", f"{report['joint_targets_max_abs_diff_rad']:.3g} rad (a counterfactual: from the logged joints)"),
            ],
            "nao-lab replay --calibration: p_b through another calibration",
        )
    return 0


def _layout_note(same_layout_as_trial: bool | None) -> str:
    if same_layout_as_trial is None:
        return "the log holds no layout to compare with"
    return "the trial's layout" if same_layout_as_trial else "not the trial's layout: its world frame may differ"


def _truncation(data: TrialData) -> str:
    end = "before its first tick" if data.log_end_s is None else f"at t = {data.log_end_s:.2f} s"
    return f"truncated: the log ends {end} ({data.ticks} ticks recovered of the planned {data.planned_duration_s:.1f} s)"


def _summary_rows(data: TrialData, m: dict) -> list[tuple[str, str]]:
    """run-trial's summary rows, as far as the log holds them, then replay's own."""
    p_b = "" if m["ground_truth"] else " (estimate)"

    def mm(value: float | None, sign: str = "") -> str:
        return "n/a" if value is None or math.isnan(value) else f"{value * 1000:{sign}.2f} mm"

    def ms(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.1f} ms"

    dropouts = "; ".join(
        f"{side} tag {d['tag_id']}: {d['dropouts']} dropouts, longest {1000 * d['longest_gap_s']:.0f} ms" for side, d in m["tag_dropouts"].items()
    )
    lengths = m["step_lengths_m"]
    return [
        ("log", f"{m['log_path']} (format {m['log_format']})"),
        ("recovered", _truncation(data) if data.truncated else f"complete, {data.ticks} ticks"),
        ("messages", ", ".join(f"{topic} {count}" for topic, count in m["messages_per_topic"].items())),
        ("mode", mode_label(data)),
        ("robot / camera", f"{m['robot']} / {m['camera']}"),
        ("duration", f"{m['duration_s']:.1f} s, {m['steps']} steps" + (" (camera ended)" if m["camera_ended"] else "")),
        ("metrics window", m["metrics_window"]),
        ("rms x error" + p_b, mm(m["rms_x_error_m"])),
        ("max |x error|" + p_b, mm(m["max_abs_x_error_m"])),
        ("final x error" + p_b, mm(m["final_x_error_m"], "+")),
        ("rms y error" + p_b, mm(m["rms_y_error_m"])),
        ("max |foothold y error|" + p_b, mm(m["max_abs_foot_y_error_m"]) + ("" if m["footholds_exact"] else " (footholds from the estimate)")),
        ("rms estimate error", "n/a (no ground truth)" if m["rms_estimate_error_m"] is None else mm(m["rms_estimate_error_m"])),
        ("convergence into ±2 mm", "not within the band at the end" if m["convergence_time_s"] is None else f"t = {m['convergence_time_s']:.2f} s"),
        ("step length mean", "n/a" if not lengths else f"{1000 * m['mean_step_length_m']:.1f} mm over {len(lengths)} steps"),
        ("tag dropouts", dropouts or "no detections logged"),
        ("lost ticks", str(m["lost_ticks"])),
        ("frame to command p50 / p99", f"{ms(m['frame_to_command_p50_ms'])} / {ms(m['frame_to_command_p99_ms'])}"),
        ("loop lateness p99 / max", f"{ms(m['loop_lateness_p99_ms'])} / {ms(m['loop_lateness_max_ms'])}"),
        ("overruns", str(m["overruns"])),
        ("abort", "none" if m["abort_reason"] is None else f"{m['abort_reason']}: {m['abort_message']}"),
        ("not in the log", ", ".join(m["not_in_log"])),
        *((("figures", ", ".join(m["plot_paths"])),) if "plot_paths" in m else ()),
    ]
