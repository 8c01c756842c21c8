"""`nao-lab bench`: vision, IK, loop lateness, recorder cost and latency on this machine."""

from __future__ import annotations

import argparse
import sys

from nao_lab.commands.common import positive_duration, print_json, print_table
from nao_lab.trial.bench import run_bench


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `bench`."""
    parser = subparsers.add_parser("bench", help="measure vision, IK, loop lateness and latency on this machine",
                                   description="Measure the trial's hot paths on this machine (about a minute).")  # fmt: skip
    parser.add_argument("--trial-duration", type=float, default=10.0, help="length of the live trial measured [s]")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run every measurement and print one table."""
    duration = positive_duration(args.trial_duration, "--trial-duration")

    def progress(name: str, i: int, n: int) -> None:
        print(f"bench: {name} ({i + 1}/{n}) ...", file=sys.stderr, flush=True)

    s = run_bench(duration, progress)
    if args.json:
        print_json(s)
        return 0
    rows = [
        ("synthetic camera render", f"{s['synthetic_render_ms']:.2f} ms/frame (1080p)"),
        ("vision, full frame (quad_decimate 2)", f"{s['vision_full_frame_ms']:.2f} ms/frame, rms {s['vision_full_frame_rms_mm']:.2f} mm"),
        ("vision, ROI-tracked", f"{s['vision_tracked_ms']:.2f} ms/frame, rms {s['vision_tracked_rms_mm']:.2f} mm ({s['vision_speedup']:.1f}x faster)"),
        ("IK per tick", f"p50 {s['ik_p50_ms']:.3f} ms, p99 {s['ik_p99_ms']:.3f} ms"),
        ("loop lateness, logging on", f"p50 {s['loop_lateness_p50_ms']:.3f} ms, p99 {s['loop_lateness_p99_ms']:.3f} ms, "
                                      f"overruns {s['loop_overruns']}"),  # fmt: skip
        ("loop lateness, logging off", f"p50 {s['loop_lateness_p50_ms_logging_off']:.3f} ms, p99 {s['loop_lateness_p99_ms_logging_off']:.3f} ms"),
        ("recorder cost on the loop", f"{s['recorder_cost_ms']:.3f} ms/tick (p99 {s['recorder_cost_p99_ms']:.3f})"),
        ("frame to command", f"p50 {s['frame_to_command_p50_ms']:.1f} ms, p99 {s['frame_to_command_p99_ms']:.1f} ms"),
    ]
    print_table(rows, "nao-lab bench")
    return 0
