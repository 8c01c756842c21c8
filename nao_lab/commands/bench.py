"""`nao-lab bench`: vision, IK, loop lateness, recorder cost and latency on this machine;
`--quick`: whether this machine keeps up with a live trial, in ~15 s."""

from __future__ import annotations

import argparse
import sys

from nao_lab.commands.common import positive_duration, print_json, print_table
from nao_lab.trial.bench import QUICK_TRIAL_S, run_bench, run_quick_bench

#: The live trials' length without --trial-duration [s].
DEFAULT_TRIAL_S = 10.0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `bench`."""
    parser = subparsers.add_parser(
        "bench", description="Measure the trial's hot paths on this machine (about two minutes; --quick: whether it keeps up, in about 15 s)."
    )
    parser.add_argument(
        "--quick", action="store_true", help=f"a short bench ({QUICK_TRIAL_S:.0f} s live trial): does this machine keep up at the camera and control rates?"
    )
    parser.add_argument(
        "--trial-duration",
        type=float,
        metavar="S",
        help=f"length of each live trial measured [s] (default {DEFAULT_TRIAL_S:.0f}, with --quick {QUICK_TRIAL_S:.0f})",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the measurements and print one table; 0 whatever they show (they are measurements)."""
    duration = positive_duration(args.trial_duration, "--trial-duration")

    def progress(name: str, i: int, n: int) -> None:
        print(f"bench: {name} ({i + 1}/{n}) ...", file=sys.stderr, flush=True)

    if args.quick:
        s = run_quick_bench(duration or QUICK_TRIAL_S, progress)
        if args.json:
            print_json(s)
        else:
            print_table(_quick_rows(s), "nao-lab bench --quick")
            print(s["verdict"])
        return 0
    s = run_bench(duration or DEFAULT_TRIAL_S, progress)
    if args.json:
        print_json(s)
        return 0
    print_table(_rows(s), "nao-lab bench")
    return 0


def _machine_rows(s: dict) -> list[tuple[str, str]]:
    """Which machine: its processor, and its speed on the trial's two per-frame costs."""
    return [
        ("machine", s["machine"]),
        ("machine speed", f"render {s['synthetic_render_ms']:.2f} ms + tracked detection {s['vision_tracked_ms']:.2f} ms per 1080p frame"),
    ]


def _rows(s: dict) -> list[tuple[str, str]]:
    return [
        *_machine_rows(s),
        ("synthetic camera render", f"{s['synthetic_render_ms']:.2f} ms/frame (1080p)"),
        ("vision, full frame (quad_decimate 2)", f"{s['vision_full_frame_ms']:.2f} ms/frame, rms {s['vision_full_frame_rms_mm']:.2f} mm"),
        ("vision, ROI-tracked", f"{s['vision_tracked_ms']:.2f} ms/frame, rms {s['vision_tracked_rms_mm']:.2f} mm ({s['vision_speedup']:.1f}x faster)"),
        ("IK per tick", f"p50 {s['ik_p50_ms']:.3f} ms, p99 {s['ik_p99_ms']:.3f} ms"),
        ("loop lateness, logging on", f"p50 {s['loop_lateness_p50_ms']:.3f} ms, p99 {s['loop_lateness_p99_ms']:.3f} ms, overruns {s['loop_overruns']}"),
        ("loop lateness, logging off", f"p50 {s['loop_lateness_p50_ms_logging_off']:.3f} ms, p99 {s['loop_lateness_p99_ms_logging_off']:.3f} ms"),
        (
            "loop lateness, dashboard / Foxglove",
            f"p99 {s['loop_lateness_p99_ms_dashboard']:.3f} ms (three clients) / "
            + ("not measured (no foxglove-sdk)" if s["loop_lateness_p99_ms_foxglove"] is None else f"{s['loop_lateness_p99_ms_foxglove']:.3f} ms (one client)"),
        ),
        ("recorder cost on the loop", f"{s['recorder_cost_ms']:.3f} ms/tick (p99 {s['recorder_cost_p99_ms']:.3f})"),
        _log_size_row(s),
        ("frame to command", f"p50 {s['frame_to_command_p50_ms']:.1f} ms, p99 {s['frame_to_command_p99_ms']:.1f} ms"),
        *_browser_rows(s),
    ]


def _browser_rows(s: dict) -> list[tuple[str, str]]:
    """The trial watched by one chromium page of its live dashboard."""
    name = "trial with a chromium page (1920x1080)"
    if s["browser_not_measured"]:
        return [(name, s["browser_not_measured"])]
    return [
        (
            name,
            f"chromium {s['browser_cpu_share']:.2f} of a core; frames {100 * s['frames_processed_share_browser']:.0f} % processed, "
            f"lost ticks {s['lost_ticks_browser']}",
        ),
        (
            "  its loop lateness, frame to command",
            f"p99 {s['loop_lateness_p99_ms_browser']:.3f} ms; "
            f"p50 {s['frame_to_command_p50_ms_browser']:.1f} ms, p99 {s['frame_to_command_p99_ms_browser']:.1f} ms",
        ),
    ]


def _log_size_row(s: dict) -> tuple[str, str]:
    return ("log size", f"{s['log_bytes_per_s'] / 1e6:.2f} MB per second of trial (attachments aside)" if s.get("log_bytes_per_s") else "not measured")


def _ms(value: float | None, digits: int = 1) -> str:
    return "n/a" if value is None else f"{value:.{digits}f} ms"


def _quick_rows(s: dict) -> list[tuple[str, str]]:
    share = "n/a" if s["frames_processed_share"] is None else f"{100 * s['frames_processed_share']:.0f} %"
    return [
        *_machine_rows(s),
        (
            "synthetic camera render",
            f"{s['synthetic_render_ms']:.2f} ms/frame (p95 {s['synthetic_render_p95_ms']:.2f}; with its preparation {s['synthetic_render_total_p95_ms']:.2f})",
        ),
        ("vision, ROI-tracked", f"{s['vision_tracked_ms']:.2f} ms/frame (p95 {s['vision_tracked_p95_ms']:.2f})"),
        ("vision, full frame", f"{s['vision_full_frame_ms']:.2f} ms/frame (p95 {s['vision_full_frame_p95_ms']:.2f})"),
        ("IK per tick", f"p50 {s['ik_p50_ms']:.3f} ms, p99 {s['ik_p99_ms']:.3f} ms"),
        (
            f"live trial, {s['trial_duration_s']:g} s",
            f"frames {share} processed, lost ticks {s['lost_ticks']}, "
            f"lateness p99 {_ms(s['loop_lateness_p99_ms'], 2)}, overruns {s['overruns']}, "
            f"abort {s['abort_reason'] or 'none'}",
        ),
        ("frame to command", f"p50 {_ms(s['frame_to_command_p50_ms'])}, p99 {_ms(s['frame_to_command_p99_ms'])}"),
        _log_size_row(s),
    ]
