"""A replayed trial's metrics: the trial's own (same names, same functions, same inputs as
``nao-lab run-trial --json``), and what replay adds: the convergence time, the step lengths
and the foot tags' dropouts.

A figure the log does not hold is None, never estimated: the frames the camera captured and
vision processed, the real-time factor, the recorder's dropped messages, and the
frame-to-command latency of a log whose /control/status does not carry it (:data:`NOT_IN_LOG`
lists them, and each replay's ``not_in_log`` says which it lacked).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from nao_lab.replay.trial_data import TagSightings, TrialData, load_trial
from nao_lab.trial.metrics import convergence_time_s, step_lengths_m, timing_metrics, walk_metrics

#: Half-width of the band of the convergence time [m].
CONVERGENCE_BAND_M = 0.002
#: Metrics of run-trial that no log holds: None in replay.
NOT_IN_LOG = ("frames_captured", "frames_processed", "realtime_factor", "log_messages_dropped")


def trial_metrics(data: TrialData) -> dict[str, Any]:
    """The trial's metric dictionary, key for key as the runner makes it
    (:meth:`nao_lab.trial.runner.TrialRunner._result`, plus run-trial's log_messages_dropped)."""
    abort = data.abort_reason
    if data.ticks:
        metrics = walk_metrics(data.times_s, data.x_base_m, data.x_desired_m, data.y_base_m, data.y_desired_m, data.footholds,
                               fell=abort == "fell", aborted=abort is not None, planned_duration_s=data.planned_duration_s,
                               estimate_error_m=data.estimate_error_m)  # fmt: skip
    else:
        metrics = walk_metrics(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), [], aborted=True,
                               planned_duration_s=data.planned_duration_s)  # fmt: skip
    timing = timing_metrics(data.lateness_ms, [] if data.frame_to_command_ms is None else data.frame_to_command_ms)
    metrics.update({
        "ground_truth": data.ground_truth,
        "ticks": data.ticks,
        "overruns": data.overruns,
        "loop_lateness_p50_ms": timing["loop_lateness_p50_ms"],
        "loop_lateness_p99_ms": timing["loop_lateness_p99_ms"],
        "loop_lateness_max_ms": timing["loop_lateness_max_ms"],
        "frames_captured": None,
        "frames_processed": None,
        "lost_ticks": data.lost_ticks,
        "realtime_factor": None,
        "frame_to_command_p50_ms": timing["frame_to_command_p50_ms"],
        "frame_to_command_p99_ms": timing["frame_to_command_p99_ms"],
        "camera_ended": data.camera_ended,
        "abort_reason": abort,
        "abort_message": data.abort_message,
        "log_messages_dropped": None,
    })  # fmt: skip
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
    and what the log held: log_path, truncated, log_end_s, messages_per_topic, not_in_log."""
    metrics = trial_metrics(data)
    lengths = step_lengths_m(data.footholds)
    metrics.update({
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
        "truncated": data.truncated,
        "log_end_s": data.log_end_s,
        "messages_per_topic": data.messages_per_topic,
        "not_in_log": [*NOT_IN_LOG, *(() if data.frame_to_command_ms is not None else ("frame_to_command_p50_ms", "frame_to_command_p99_ms"))],
    })  # fmt: skip
    return metrics


def replay_log(path: str | Path) -> tuple[TrialData, dict[str, Any]]:
    """A log's series and its metrics: the metrics path of `nao-lab replay`."""
    data = load_trial(path)
    return data, replay_metrics(data)
