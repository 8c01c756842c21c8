"""A trial's result, made from what its run counted once the safe stop has ended.

The loop counts as it runs (ticks, overruns, lost ticks, lateness, frame-to-command times,
frames), the tracking record holds every tick's base and target
(:mod:`nao_lab.trial.tracking_record`), and the stop says whether the robot stands. The
result is :func:`nao_lab.trial.metrics.trial_metrics` of them plus the run's own keys
(``run-trial --json``), and the series the plots draw. The counts no tick's message holds go
to the log as well (:func:`result_message`, on ``/trial/result``), so that a replay's
metrics are the run's (:func:`nao_lab.replay.metrics.trial_metrics`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nao_lab.log import schemas
from nao_lab.trial.metrics import trial_metrics
from nao_lab.trial.outcome import StopOutcome, TrialResult
from nao_lab.trial.runner_settings import RunnerSettings
from nao_lab.trial.safety import Abort
from nao_lab.trial.tracking_record import TrackingRecord


@dataclass(frozen=True)
class RunCounts:
    """What the run counted, for its result.

    Attributes:
        ticks: Ticks whose controller ran (a tick that held its target on an old reading
            does not count).
        overruns: Ticks that overran their period.
        lost_ticks: Ticks whose base estimate was lost.
        stale_readings: Ticks whose joint reading was too old to command from.
        lateness_ms: Wake-up lateness of every tick that ran, overruns included [ms].
        frame_to_command_ms: Capture-to-command time of every frame used [ms].
        frames_captured: The camera's frames since the walk started.
        frames_processed: The frames vision processed since the walk started.
        camera_ended: The recording played its last frame before the trial's end.
        realtime_factor: Trial time over wall time (None: no wall time passed).
    """

    ticks: int
    overruns: int
    lost_ticks: int
    stale_readings: int
    lateness_ms: list[float]
    frame_to_command_ms: list[float]
    frames_captured: int
    frames_processed: int
    camera_ended: bool
    realtime_factor: float | None


def build_result(
    abort: Abort | None,
    counts: RunCounts,
    record: TrackingRecord,
    settings: RunnerSettings,
    stop: StopOutcome | None,
    world_known: bool,
    priorities: dict[str, str],
    vision_figures: dict[str, Any],
) -> TrialResult:
    """The trial's result.

    Args:
        abort: Why the trial stopped early, or None.
        counts: What the run counted.
        record: The tracking record of the ticks that ran.
        settings: The runner's settings (the planned duration, the degraded thresholds).
        stop: How the safe stop ended (None: it did not run).
        world_known: Whether the run had a ground truth's provider: a run without a tick is
            still scored as the truth's.
        priorities: What the loop and the vision got of the trial's priorities, in words
            (``mode``, ``loop``, ``vision``).
        vision_figures: The vision's own keys (:meth:`nao_lab.trial.vision_feed.VisionFeed.figures`).
    """
    ground_truth = bool(record.estimate_error_m) or (not record.t_s and world_known)
    metrics = trial_metrics(
        np.array(record.t_s),
        np.array(record.x_base_m),
        np.array(record.x_desired_m),
        np.array(record.y_base_m),
        np.array(record.y_desired_m),
        record.footholds,
        planned_duration_s=settings.duration_s,
        estimate_error_m=np.array(record.estimate_error_m) if record.estimate_error_m else None,
        ground_truth=ground_truth,
        ticks=counts.ticks,
        overruns=counts.overruns,
        lost_ticks=counts.lost_ticks,
        lateness_ms=counts.lateness_ms,
        frame_to_command_ms=counts.frame_to_command_ms,
        frames_captured=counts.frames_captured,
        frames_processed=counts.frames_processed,
        realtime_factor=counts.realtime_factor,
        camera_ended=counts.camera_ended,
        abort_reason=abort.reason if abort else None,
        abort_message=abort.message if abort else None,
        min_frame_share=settings.min_frame_share,
        max_lost_tick_share=settings.max_lost_tick_share,
    )
    metrics["stop_confirmed"] = None if stop is None else stop.standing
    metrics["stop_summary"] = None if stop is None else stop.summary
    metrics["stale_readings"] = counts.stale_readings
    metrics["priorities"] = dict(priorities)
    metrics.update(vision_figures)
    return TrialResult(
        metrics,
        abort,
        counts.ticks,
        counts.overruns,
        np.array(counts.lateness_ms),
        np.array(counts.frame_to_command_ms),
        np.array(record.t_s),
        np.array(record.x_base_m),
        np.array(record.y_base_m),
        np.array(record.x_desired_m),
        list(record.footholds),
        ground_truth,
        counts.camera_ended,
        stop,
    )


def result_message(stamp_ns: int, counts: RunCounts, abort: Abort | None) -> dict:
    """The ``/trial/result`` message: the run's counts that no tick's message holds, for a
    replay's metrics."""
    return schemas.trial_result(
        stamp_ns,
        counts.ticks,
        counts.overruns,
        counts.lost_ticks,
        counts.frames_captured,
        counts.frames_processed,
        counts.realtime_factor,
        counts.camera_ended,
        abort.reason if abort else None,
        abort.message if abort else None,
    )
