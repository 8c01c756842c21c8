"""`nao-lab replay`: a trial's metrics and the paper's figures, from its log alone."""

from __future__ import annotations

import argparse
import math
import sys

from nao_lab.commands.common import print_json, print_table
from nao_lab.replay.figures import mode_label, write_trial_figures
from nao_lab.replay.metrics import replay_log
from nao_lab.replay.trial_data import TrialData


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `replay`."""
    parser = subparsers.add_parser(
        "replay",
        help="a trial's metrics and figures from its MCAP log (also a log cut short by a crash)",
        description="Replay a trial log: the metrics of run-trial, by the same definitions, from the log's topics, "
        "plus the convergence time, the step lengths and the foot tags' dropouts; the paper's figures with --plots.",
    )
    parser.add_argument("log", metavar="TRIAL.mcap", help="the trial's log")
    parser.add_argument("--json", action="store_true", help="print one JSON object (run-trial --json's names)")
    parser.add_argument("--plots", metavar="DIR", help="write Fig. 2a/4 and Fig. 2b as PNG and SVG into DIR")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Replay the log; exit 0 (a bad log raises LogReadError: exit 2)."""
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

    dropouts = "; ".join(f"{side} tag {d['tag_id']}: {d['dropouts']} dropouts, longest {1000 * d['longest_gap_s']:.0f} ms"
                         for side, d in m["tag_dropouts"].items())  # fmt: skip
    lengths = m["step_lengths_m"]
    return [
        ("log", m["log_path"]),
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
