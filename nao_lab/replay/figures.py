"""A replayed trial as the paper's figures draw it (the drawing is :mod:`nao_lab.trial.plots`)."""

from __future__ import annotations

from pathlib import Path

from nao_lab.replay.trial_data import TrialData
from nao_lab.trial.plots import TrackedRun, plot_footholds, plot_x_tracking


def mode_label(data: TrialData) -> str:
    """ "closed loop" or "open loop", and "(estimate p_b)" when the series are not the truth."""
    return ("open loop" if data.open_loop else "closed loop") + ("" if data.ground_truth else " (estimate p_b)")


def tracked_run(data: TrialData, label: str) -> TrackedRun:
    """The trial's series as one run of a figure."""
    return TrackedRun(label, data.times_s, data.x_base_m, data.x_desired_m, data.footholds, data.y_base_m)


def write_trial_figures(data: TrialData, directory: str | Path) -> list[Path]:
    """Fig. 2a / 4 (``<log>_tracking``) and Fig. 2b (``<log>_footholds``), PNG and SVG, into ``directory``."""
    directory = Path(directory)
    run = tracked_run(data, mode_label(data))
    title = f"{data.path.stem}: {data.robot.get('backend', data.run.get('robot', 'robot'))}" + (" (log truncated)" if data.truncated else "")
    return [
        *plot_x_tracking(directory / f"{data.path.stem}_tracking", [run], title),
        *plot_footholds(directory / f"{data.path.stem}_footholds", [run], data.nominal_foot_y_m, title),
    ]
