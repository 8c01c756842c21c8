"""`nao-lab report`: several trials overlaid in one figure, with a summary table."""

from __future__ import annotations

import argparse

from nao_lab.commands.common import print_table, writable_dir
from nao_lab.replay.report import write_report


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `report`."""
    parser = subparsers.add_parser(
        "report",
        description="Replay several trial logs and write report.md, report.csv and the overlaid figures "
        "(tracking and footholds, PNG and SVG). A directory stands for every *.mcap inside it.",
    )
    parser.add_argument("logs", nargs="+", metavar="TRIAL.mcap|DIR", help="trial logs, or directories of them")
    parser.add_argument("--output", default="report", metavar="DIR", help="directory of the report (default: report/)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Write the report; exit 0 (no logs, or a log that cannot be read: exit 2)."""
    # checked before the logs are replayed: a directory that cannot be written is refused at once
    report = write_report(args.logs, writable_dir(args.output, "--output"))
    rows = [(row["trial"], _row_line(row)) for row in report.rows]
    rows += [("table", f"{report.markdown_path}, {report.csv_path}"), ("figures", ", ".join(str(p) for p in report.figure_paths) or "none")]
    print_table(rows, f"nao-lab report: {len(report.rows)} trial{'s' if len(report.rows) != 1 else ''}")
    return 0


def _row_line(row: dict) -> str:
    return (
        f"{row['mode']}, rms x {_mm(row['rms_x_error_mm'])}, final x {_mm(row['final_x_error_mm'])}, "
        f"{row['steps']} steps, abort {row['abort_reason'] or 'none'}"
    )


def _mm(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f} mm"
