"""Several trials side by side: x_b - x_d and the footholds of each overlaid in one figure,
and a summary table (Markdown and CSV) with one row per trial, all from the logs."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nao_lab.errors import LogReadError
from nao_lab.replay.figures import mode_label, tracked_run
from nao_lab.replay.metrics import replay_log
from nao_lab.replay.trial_data import TrialData
from nao_lab.trial.plots import plot_footholds, plot_x_tracking

#: The table's columns: (CSV name, Markdown heading).
COLUMNS: tuple[tuple[str, str], ...] = (
    ("trial", "trial"),
    ("date", "date (UTC)"),
    ("robot", "robot"),
    ("mode", "mode"),
    ("rms_x_error_mm", "rms x error [mm]"),
    ("max_abs_x_error_mm", "max abs x error [mm]"),
    ("final_x_error_mm", "final x error [mm]"),
    ("rms_y_error_mm", "rms y error [mm]"),
    ("steps", "steps"),
    ("abort_reason", "abort"),
    ("duration_s", "duration [s]"),
    ("truncated", "truncated"),
    ("log_path", "log"),
)


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote.

    Attributes:
        rows: One row per trial, keyed by the CSV names of :data:`COLUMNS`.
        markdown_path, csv_path: The tables.
        figure_paths: The overlaid figures (PNG and SVG).
    """

    rows: list[dict[str, Any]]
    markdown_path: Path
    csv_path: Path
    figure_paths: list[Path]


def find_logs(inputs: list[str | Path]) -> list[Path]:
    """The logs named: files as given, a directory as every ``*.mcap`` inside it (sorted).

    Raises:
        LogReadError: A path does not exist, or no log was found.
    """
    logs: list[Path] = []
    for entry in map(Path, inputs):
        if entry.is_dir():
            found = sorted(entry.glob("*.mcap"))
            if not found:
                raise LogReadError("no trial logs (*.mcap) in this directory", entry)
            logs += found
        elif entry.exists():
            logs.append(entry)
        else:
            raise LogReadError("no such file or directory", entry)
    if not logs:
        raise LogReadError("no trial logs given", Path("."))
    return logs


def _mm(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else 1e3 * value


def report_row(data: TrialData, metrics: dict[str, Any]) -> dict[str, Any]:
    """One trial's row of the summary table."""
    return {
        "trial": data.path.stem,
        "date": data.date_utc,
        "robot": data.robot.get("backend") or data.run.get("robot"),
        "mode": mode_label(data),
        "rms_x_error_mm": _mm(metrics["rms_x_error_m"]),
        "max_abs_x_error_mm": _mm(metrics["max_abs_x_error_m"]),
        "final_x_error_mm": _mm(metrics["final_x_error_m"]),
        "rms_y_error_mm": _mm(metrics["rms_y_error_m"]),
        "steps": metrics["steps"],
        "abort_reason": metrics["abort_reason"],
        "duration_s": metrics["duration_s"],
        "truncated": data.truncated,
        "log_path": str(data.path),
    }


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def _markdown(rows: list[dict[str, Any]], figure_paths: list[Path]) -> str:
    lines = ["# Trial report", "", "| " + " | ".join(title for _, title in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row[name]).replace("|", "\\|") or "-" for name, _ in COLUMNS) + " |")
    lines += ["", "Errors are of the true base (the estimate p_b where marked) over the second half of each trial's planned duration.", ""]
    lines += [f"![{path.stem}]({path.name})" for path in figure_paths if path.suffix == ".png"]
    return "\n".join(lines) + "\n"


def write_report(inputs: list[str | Path], output_dir: str | Path) -> Report:
    """Replay every log of ``inputs`` and write ``report.md``, ``report.csv`` and the overlaid
    figures (``tracking``, ``footholds``; PNG and SVG) into ``output_dir``.

    Raises:
        LogReadError: No logs, or a log that cannot be replayed (the message names it).
    """
    output_dir = Path(output_dir)
    trials = [replay_log(path) for path in find_logs(inputs)]
    rows = [report_row(data, metrics) for data, metrics in trials]
    runs = [tracked_run(data, f"{data.path.stem} ({mode_label(data)})") for data, _ in trials if data.ticks]
    title = f"{len(trials)} trials"
    figure_paths: list[Path] = []
    if runs:
        nominal = trials[0][0].nominal_foot_y_m
        figure_paths = [*plot_x_tracking(output_dir / "tracking", runs, title), *plot_footholds(output_dir / "footholds", runs, nominal, title)]
    output_dir.mkdir(parents=True, exist_ok=True)
    csv_path = output_dir / "report.csv"
    with open(csv_path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=[name for name, _ in COLUMNS])
        writer.writeheader()
        writer.writerows({name: "" if row[name] is None else row[name] for name, _ in COLUMNS} for row in rows)
    markdown_path = output_dir / "report.md"
    markdown_path.write_text(_markdown(rows, figure_paths))
    return Report(rows, markdown_path, csv_path, figure_paths)
