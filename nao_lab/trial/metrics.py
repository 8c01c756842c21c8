"""Scores of a walk: one definition of each, used by simulations, trials, the bench and replay.

All errors are of the true base position (or, on a robot without ground truth, of the
estimate p_b) against the desired one. Every RMS and max figure is taken over one window:
the second half of the planned duration, which skips the convergence from the initial error.
A run that stopped early is scored over the second half of what ran, and says so.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from nao_lab.config import TrialSection
from nao_lab.log.trial_log import Foothold  # where a foot landed: defined once, with the log's read model


@dataclass(frozen=True)
class MetricsWindow:
    """The time window of the RMS and max figures.

    Attributes:
        start_s, end_s: Its bounds since the start [s].
        description: What it is, for the summary ("second half of the planned 30.0 s").
    """

    start_s: float
    end_s: float
    description: str

    def mask(self, times_s: np.ndarray) -> np.ndarray:
        """Which samples lie in the window."""
        times_s = np.asarray(times_s, dtype=float)
        return (times_s >= self.start_s - 1e-9) & (times_s <= self.end_s + 1e-9)


def metrics_window(times_s: np.ndarray, planned_duration_s: float | None = None) -> MetricsWindow:
    """The second half of the planned duration, or of what ran when the run stopped early.

    Args:
        times_s: Sample times since the start [s].
        planned_duration_s: The planned duration [s]; None: what ran is the plan.
    """
    times_s = np.asarray(times_s, dtype=float)
    ran_s = float(times_s[-1] - times_s[0]) if times_s.size else 0.0
    start = float(times_s[0]) if times_s.size else 0.0
    if planned_duration_s is None or ran_s >= planned_duration_s - 1e-6:
        planned = ran_s if planned_duration_s is None else float(planned_duration_s)
        return MetricsWindow(start + 0.5 * planned, start + planned, f"second half of the planned {planned:.1f} s")
    return MetricsWindow(start + 0.5 * ran_s, start + ran_s, f"second half of the {ran_s:.1f} s that ran (stopped early; {planned_duration_s:.1f} s planned)")


def rms(values: np.ndarray) -> float:
    """Root mean square (NaN when empty)."""
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values**2))) if values.size else float("nan")


def max_abs(values: np.ndarray) -> float:
    """Largest magnitude (NaN when empty)."""
    values = np.asarray(values, dtype=float)
    return float(np.max(np.abs(values))) if values.size else float("nan")


def percentiles_ms(values_ms: np.ndarray | list[float]) -> dict[str, float | None]:
    """p50, p99 and max of latencies [ms] (None when there are none)."""
    values = np.asarray(values_ms, dtype=float)
    if not values.size:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99)), "max": float(np.max(values))}


def walk_metrics(
    times_s: np.ndarray,
    x_base_m: np.ndarray,
    x_desired_m: np.ndarray,
    y_base_m: np.ndarray,
    y_desired_m: np.ndarray,
    footholds: list[Foothold],
    fell: bool = False,
    aborted: bool = False,
    planned_duration_s: float | None = None,
    estimate_error_m: np.ndarray | None = None,
) -> dict:
    """The metric dictionary of `nao-lab simulate`, `nao-lab run-trial` and replay.

    Args:
        times_s: Sample times since the start [s].
        x_base_m, y_base_m: Base position per sample [m].
        x_desired_m, y_desired_m: Its desired value per sample [m].
        footholds: Where the feet landed.
        fell: Whether the robot fell.
        aborted: Whether the run was aborted.
        planned_duration_s: The planned duration [s] (None: what ran).
        estimate_error_m: |p_b - truth| in the plane per sample [m], when there is a truth.

    Keys: duration_s, steps, rms_x_error_m and max_abs_x_error_m, final_x_error_m,
    rms_y_error_m, max_abs_foot_y_error_m, rms_estimate_error_m (None without a truth), fell,
    aborted, metrics_window_s and metrics_window (the window of every RMS and max figure).
    """
    times_s = np.asarray(times_s, dtype=float)
    ex = np.asarray(x_base_m, dtype=float) - np.asarray(x_desired_m, dtype=float)
    ey = np.asarray(y_base_m, dtype=float) - np.asarray(y_desired_m, dtype=float)
    duration = float(times_s[-1] - times_s[0]) if times_s.size else 0.0
    window = metrics_window(times_s, planned_duration_s)
    inside = window.mask(times_s)
    foot_errors = [abs(f.y_m - f.nominal_y_m) for f in footholds]
    estimate = None
    if estimate_error_m is not None and len(estimate_error_m):
        estimate = rms(np.asarray(estimate_error_m, dtype=float)[inside])
    return {
        "duration_s": duration,
        "steps": len(footholds),
        "rms_x_error_m": rms(ex[inside]),
        "max_abs_x_error_m": max_abs(ex[inside]),
        "final_x_error_m": float(ex[-1]) if ex.size else float("nan"),
        "rms_y_error_m": rms(ey[inside]),
        "max_abs_foot_y_error_m": float(max(foot_errors)) if foot_errors else 0.0,
        "rms_estimate_error_m": estimate,
        "fell": bool(fell),
        "aborted": bool(aborted),
        "metrics_window_s": [window.start_s, window.end_s],
        "metrics_window": window.description,
    }


def timing_metrics(lateness_ms: np.ndarray | list[float], frame_to_command_ms: np.ndarray | list[float]) -> dict[str, float | None]:
    """The loop's timing keys of a trial's metrics (None where there are no samples).

    Args:
        lateness_ms: Wake-up lateness of every tick that ran, overruns included [ms].
        frame_to_command_ms: From each used frame's capture to the command that used it [ms].

    Keys: loop_lateness_p50_ms, loop_lateness_p99_ms, loop_lateness_max_ms,
    frame_to_command_p50_ms, frame_to_command_p99_ms.
    """
    lateness = percentiles_ms(lateness_ms)
    frame_to_command = percentiles_ms(frame_to_command_ms)
    return {
        "loop_lateness_p50_ms": lateness["p50"],
        "loop_lateness_p99_ms": lateness["p99"],
        "loop_lateness_max_ms": lateness["max"],
        "frame_to_command_p50_ms": frame_to_command["p50"],
        "frame_to_command_p99_ms": frame_to_command["p99"],
    }


def convergence_time_s(times_s: np.ndarray, error_m: np.ndarray, band_m: float = 0.002) -> float | None:
    """The first sample time after which |error| stays within ``band_m`` to the end [s since
    the start]; None when the last sample is outside the band (or there are none).

    Args:
        times_s: Sample times [s].
        error_m: The error per sample, e.g. x_b - x_d [m].
        band_m: Half-width of the band [m].
    """
    times_s = np.asarray(times_s, dtype=float)
    outside = np.flatnonzero(np.abs(np.asarray(error_m, dtype=float)) > band_m)
    if not times_s.size or (outside.size and outside[-1] == times_s.size - 1):
        return None
    first = 0 if not outside.size else int(outside[-1]) + 1
    return float(times_s[first])


def step_lengths_m(footholds: list[Foothold]) -> list[float]:
    """Step lengths along X_W [m]: each landing's x less the previous landing's."""
    return [float(later.x_m - earlier.x_m) for earlier, later in itertools.pairwise(footholds)]


#: A trial that processed less than this share of its camera's frames is degraded, or whose
#: base estimate was lost on more than this share of its ticks (the config's defaults).
DEFAULT_MIN_FRAME_SHARE = TrialSection.model_fields["min_frame_share"].default
DEFAULT_MAX_LOST_TICK_SHARE = TrialSection.model_fields["max_lost_tick_share"].default


def degraded_reasons(
    frames_captured: int | None,
    frames_processed: int | None,
    ticks: int,
    lost_ticks: int,
    min_frame_share: float = DEFAULT_MIN_FRAME_SHARE,
    max_lost_tick_share: float = DEFAULT_MAX_LOST_TICK_SHARE,
) -> list[str]:
    """Why a trial (or a stretch of it) ran degraded: too few of the camera's frames
    processed, too many ticks with the base estimate lost. Empty: not degraded."""
    reasons = []
    if frames_captured and frames_processed is not None and frames_processed < min_frame_share * frames_captured:
        reasons.append(
            f"frames {100 * frames_processed / frames_captured:.0f} % processed ({frames_processed} of {frames_captured}; min {100 * min_frame_share:.0f} %)"
        )
    if ticks > 0 and lost_ticks > max_lost_tick_share * ticks:
        reasons.append(f"lost ticks {100 * lost_ticks / ticks:.1f} % ({lost_ticks} of {ticks}; max {100 * max_lost_tick_share:.0f} %)")
    return reasons


def trial_metrics(
    times_s: np.ndarray,
    x_base_m: np.ndarray,
    x_desired_m: np.ndarray,
    y_base_m: np.ndarray,
    y_desired_m: np.ndarray,
    footholds: list[Foothold],
    *,
    planned_duration_s: float,
    estimate_error_m: np.ndarray | None,
    ground_truth: bool,
    ticks: int,
    overruns: int,
    lost_ticks: int,
    lateness_ms: np.ndarray | list[float],
    frame_to_command_ms: np.ndarray | list[float],
    frames_captured: int | None,
    frames_processed: int | None,
    realtime_factor: float | None,
    camera_ended: bool,
    abort_reason: str | None,
    abort_message: str | None,
    min_frame_share: float = DEFAULT_MIN_FRAME_SHARE,
    max_lost_tick_share: float = DEFAULT_MAX_LOST_TICK_SHARE,
) -> dict:
    """The metric dictionary of a trial (`nao-lab run-trial --json`, and replay of its log):
    :func:`walk_metrics` of the ticks that ran, with the run's counters and timing.

    A run without a tick is scored as aborted, over nothing. ``degraded`` (with
    ``degraded_reasons``) says the run kept too few of its frames or lost too many ticks
    (:func:`degraded_reasons`).
    """
    if len(times_s):
        metrics = walk_metrics(
            times_s,
            x_base_m,
            x_desired_m,
            y_base_m,
            y_desired_m,
            footholds,
            fell=abort_reason == "fell",
            aborted=abort_reason is not None,
            planned_duration_s=planned_duration_s,
            estimate_error_m=estimate_error_m if estimate_error_m is not None and len(estimate_error_m) else None,
        )
    else:
        metrics = walk_metrics(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), [], aborted=True, planned_duration_s=planned_duration_s)
    timing = timing_metrics(lateness_ms, frame_to_command_ms)
    metrics.update(
        {
            "ground_truth": bool(ground_truth),
            "ticks": int(ticks),
            "overruns": int(overruns),
            "loop_lateness_p50_ms": timing["loop_lateness_p50_ms"],
            "loop_lateness_p99_ms": timing["loop_lateness_p99_ms"],
            "loop_lateness_max_ms": timing["loop_lateness_max_ms"],
            "frames_captured": frames_captured,
            "frames_processed": frames_processed,
            "lost_ticks": int(lost_ticks),
            "realtime_factor": realtime_factor,
            "frame_to_command_p50_ms": timing["frame_to_command_p50_ms"],
            "frame_to_command_p99_ms": timing["frame_to_command_p99_ms"],
            "camera_ended": bool(camera_ended),
            "abort_reason": abort_reason,
            "abort_message": abort_message,
        }
    )
    reasons = degraded_reasons(frames_captured, frames_processed, ticks, lost_ticks, min_frame_share, max_lost_tick_share)
    metrics.update({"degraded": bool(reasons), "degraded_reasons": reasons})
    return metrics
