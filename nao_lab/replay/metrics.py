"""A replayed trial's metrics: the trial's own (same names, same function, same inputs as
``nao-lab run-trial --json``: :func:`nao_lab.trial.metrics.trial_metrics`), and what replay
adds: the convergence time, the step lengths and the foot tags' dropouts.

A figure the log does not hold is None, never estimated: the recorder's dropped messages
(counted by the trial's process, after its log), and in a log older than format 2 or cut
before its end, the frames captured and processed and the real-time factor (/trial/result)
and the frame-to-command latency (each replay's ``not_in_log`` says which it lacked).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from nao_lab.replay.trial_data import TagSightings, TrialData, load_trial
from nao_lab.trial.metrics import convergence_time_s, step_lengths_m
from nao_lab.trial.metrics import trial_metrics as scored_trial

#: Half-width of the band of the convergence time [m].
CONVERGENCE_BAND_M = 0.002
#: Metrics of run-trial that no log holds: None in replay.
NOT_IN_LOG = ("log_messages_dropped",)
#: Metrics only the log's /trial/result holds (a log cut before its end has none).
RESULT_KEYS = ("frames_captured", "frames_processed", "realtime_factor")


def trial_metrics(data: TrialData) -> dict[str, Any]:
    """The trial's metric dictionary, key for key as the runner makes it
    (:meth:`nao_lab.trial.runner.TrialRunner._result`, plus run-trial's log_messages_dropped)."""
    result = data.result  # the run's own counts when it got to record them: ticks it ran but could not log count too
    metrics = scored_trial(
        data.times_s,
        data.x_base_m,
        data.x_desired_m,
        data.y_base_m,
        data.y_desired_m,
        data.footholds,
        planned_duration_s=data.planned_duration_s,
        estimate_error_m=data.estimate_error_m,
        ground_truth=data.ground_truth,
        ticks=data.ticks if result is None else result.ticks,
        overruns=data.overruns if result is None else result.overruns,
        lost_ticks=data.lost_ticks if result is None else result.lost_ticks,
        lateness_ms=data.lateness_ms,
        frame_to_command_ms=[] if data.frame_to_command_ms is None else data.frame_to_command_ms,
        frames_captured=None if result is None else result.frames_captured,
        frames_processed=None if result is None else result.frames_processed,
        realtime_factor=None if result is None else result.realtime_factor,
        camera_ended=data.camera_ended if result is None else result.camera_ended,
        abort_reason=data.abort_reason if result is None else result.abort_reason,
        abort_message=data.abort_message if result is None else result.abort_message,
    )
    metrics["log_messages_dropped"] = None
    return metrics


def tag_dropouts(tag: TagSightings) -> dict[str, Any]:
    """One foot tag's dropouts: runs of consecutive logged frames that did not see it.

    Keys: tag_id, frames (logged), frames_seen, dropouts (runs), longest_gap_s (the longest
    time without a sighting: from the last frame that saw the tag, or the first frame, to the
    next frame that did, or the last frame; 0 without dropouts).
    """
    seen, times_s = tag.seen, tag.frame_times_s
    longest_s, runs, k = 0.0, 0, 0
    while k < seen.size:
        if seen[k]:
            k += 1
            continue
        end = k
        while end < seen.size and not seen[end]:
            end += 1
        runs += 1
        longest_s = max(longest_s, float(times_s[min(end, seen.size - 1)] - times_s[max(k - 1, 0)]))
        k = end
    return {"tag_id": tag.tag_id, "frames": int(seen.size), "frames_seen": int(seen.sum()), "dropouts": runs, "longest_gap_s": longest_s}


def replay_metrics(data: TrialData) -> dict[str, Any]:
    """The trial's metrics and replay's own: convergence_time_s (into +-2 mm, None when the
    trial ended outside it), step_lengths_m and mean_step_length_m, tag_dropouts per side;
    and what the log held: log_path, log_format, truncated, log_end_s, messages_per_topic, not_in_log."""
    metrics = trial_metrics(data)
    lengths = step_lengths_m(data.footholds)
    metrics.update(
        {
            "convergence_time_s": convergence_time_s(data.times_s, data.x_base_m - data.x_desired_m, CONVERGENCE_BAND_M),
            "convergence_band_m": CONVERGENCE_BAND_M,
            "step_lengths_m": lengths,
            "mean_step_length_m": float(np.mean(lengths)) if lengths else None,
            "footholds_exact": data.footholds_exact,
            "tag_dropouts": {side: tag_dropouts(tag) for side, tag in data.tags.items()},
            "open_loop": data.open_loop,
            "robot": data.run.get("robot"),
            "camera": data.run.get("camera"),
            "log_path": str(data.path),
            "log_format": data.log_format,
            "truncated": data.truncated,
            "log_end_s": data.log_end_s,
            "messages_per_topic": data.messages_per_topic,
            "not_in_log": [
                *NOT_IN_LOG,
                *(() if data.result is not None else RESULT_KEYS),
                *(() if data.frame_to_command_ms is not None else ("frame_to_command_p50_ms", "frame_to_command_p99_ms")),
            ],
        }
    )
    return metrics


def replay_log(path: str | Path) -> tuple[TrialData, dict[str, Any]]:
    """A log's series and its metrics: the metrics path of `nao-lab replay`."""
    data = load_trial(path)
    return data, replay_metrics(data)
