"""A trial's per-tick series as the runner scored them, from its log's read model.

The runner scores each tick it ran (:meth:`nao_lab.trial.runner.TrialRunner._collect`): the
true base when there is a ground truth, else the estimate p_b; x_d and y_d from h_d; a
foothold where :attr:`nao_lab.log.trial_log.TrialLog.footholds` says. The log is read by
:func:`nao_lab.log.trial_log.read_trial_log` (a log cut short by a crash up to its last intact
record); a log of another program or version is refused there
(:meth:`nao_lab.log.trial_log.TrialLog.require_trial`) with :class:`LogReadError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from nao_lab.errors import LogReadError
from nao_lab.log.messages import TrialResult
from nao_lab.log.schemas import TRUTH_TOPIC
from nao_lab.log.trial_log import Detection, Foothold, TrialLog, read_trial_log


@dataclass(frozen=True)
class TagSightings:
    """Which camera frames saw one foot's tag.

    Attributes:
        side: "left" or "right".
        tag_id: Its tag id (None when it was never seen).
        frame_times_s: Capture time of every logged frame [s since the trial start].
        seen: Whether the frame saw this foot, per frame.
    """

    side: str
    tag_id: int | None
    frame_times_s: np.ndarray
    seen: np.ndarray


@dataclass
class TrialData:
    """A trial's series as the runner scored them, over its log's read model.

    What the log holds as it is (its path, metadata, ticks' times, footholds, result) is read
    from :attr:`log`, through the properties below; the fields are what the runner's scoring
    derives from it.

    Attributes:
        log: The log's read model.
        planned_duration_s: The planned duration [s].
        rate_hz: The control rate [Hz].
        x_base_m, y_base_m: Base position per tick (the truth when there is one, else p_b) [m].
        x_desired_m, y_desired_m: h_d's x and y per tick [m].
        estimate_error_m: |p_b - truth| in the plane per tick [m]; None without a truth.
        ground_truth: Whether the positions are the truth.
        footholds_exact: Whether the footholds are the runner's own: from the truth, or (log
            format 2 on) the landed sole the controller held; else the estimator's pose of it.
        lateness_ms: Wake-up lateness per logged tick [ms].
        overruns: Overrun ticks (the last logged tick's count).
        lost_ticks: Ticks whose estimate was lost.
        frame_to_command_ms: From each used frame's capture to the command [ms]; None when the
            log does not hold it (see :data:`nao_lab.log.trial_log.FRAME_TO_COMMAND_FIELD`).
        abort_reason, abort_message: Why the trial stopped early, from its events (None: it did not).
        tags: Sightings of each foot's tag.
        log_end_s: The latest message of the log [s since the start] (None without ticks).
    """

    log: TrialLog
    planned_duration_s: float
    rate_hz: float
    x_base_m: np.ndarray
    y_base_m: np.ndarray
    x_desired_m: np.ndarray
    y_desired_m: np.ndarray
    estimate_error_m: np.ndarray | None
    ground_truth: bool
    footholds_exact: bool
    lateness_ms: np.ndarray
    overruns: int
    lost_ticks: int
    frame_to_command_ms: np.ndarray | None
    abort_reason: str | None
    abort_message: str | None
    tags: dict[str, TagSightings] = field(default_factory=dict)
    log_end_s: float | None = None

    # ------------------------------------------------------------------ the log's own facts
    @property
    def path(self) -> Path:
        """The log."""
        return self.log.path

    @property
    def truncated(self) -> bool:
        """The log was cut short (no summary): only its intact prefix was read."""
        return self.log.truncated

    @property
    def messages_per_topic(self) -> dict[str, int]:
        """Messages recovered per topic read (of every topic for a complete log: its statistics)."""
        return self.log.messages_per_topic

    @property
    def start_ns(self) -> int | None:
        """The trial's t = 0 [ns] (None when no tick was logged)."""
        return self.log.start_ns

    @property
    def run(self) -> dict[str, Any]:
        """The run's settings from the config metadata (robot, camera, open_loop, seed, ...)."""
        return self.log.run

    @property
    def config_name(self) -> str:
        """The config's name."""
        return self.log.config_name

    @property
    def robot(self) -> dict[str, str]:
        """The robot metadata record (backend, body_id, ...)."""
        return self.log.robot

    @property
    def created_utc_ns(self) -> int | None:
        """When the log was created [ns since the UTC epoch], if recorded."""
        return self.log.created_utc_ns

    @property
    def log_format(self) -> int:
        """The log's format (:attr:`nao_lab.log.trial_log.TrialLog.format_version`)."""
        return self.log.format_version

    @property
    def nominal_foot_y_m(self) -> dict[str, float]:
        """Nominal lateral foothold per side [m], from the gait attached to the log."""
        return self.log.nominal_foot_y_m

    @property
    def times_s(self) -> np.ndarray:
        """Tick times [s since the start]."""
        return self.log.times_s

    @property
    def footholds(self) -> list[Foothold]:
        """Where the feet landed (:attr:`nao_lab.log.trial_log.TrialLog.footholds`)."""
        return self.log.footholds

    @property
    def camera_ended(self) -> bool:
        """The camera's recording ended before the trial."""
        return self.log.camera_ended

    @property
    def result(self) -> TrialResult | None:
        """The run's counters (/trial/result), None when the log has none (an older log, or one
        cut before the trial ended)."""
        return self.log.result

    # ------------------------------------------------------------------ derived
    @property
    def ticks(self) -> int:
        """Ticks logged."""
        return int(self.times_s.size)

    @property
    def open_loop(self) -> bool:
        """Whether the trial ran the open-loop baseline."""
        return bool(self.run.get("open_loop", False))

    @property
    def date_utc(self) -> str | None:
        """When the log was created, ISO 8601 UTC."""
        if self.created_utc_ns is None:
            return None
        moment = datetime.fromtimestamp(self.created_utc_ns / 1e9, timezone.utc).replace(microsecond=0)
        return moment.isoformat().replace("+00:00", "Z")


def load_trial(path: str | Path) -> TrialData:
    """Read a trial log and rebuild its per-tick series.

    Raises:
        LogReadError: The file is missing or not MCAP, lacks the topics or metadata of a trial
            log, or was written by an incompatible version.
    """
    log = read_trial_log(path)
    log.require_trial()
    try:
        return _trial_data(log)
    except (KeyError, IndexError, TypeError, ValueError) as error:
        raise LogReadError(f"a message does not have the layout of a nao-lab trial log ({type(error).__name__}: {error})", log.path) from None


def _trial_data(log: TrialLog) -> TrialData:
    ticks, truth, start_ns = log.ticks, log.truth, log.start_ns
    estimated = ticks.base_estimate_m[:, :2]
    if truth is not None:
        x_base, y_base = truth.torso_xy_m[:, 0], truth.torso_xy_m[:, 1]
        estimate_error = np.hypot(*(estimated - truth.torso_xy_m).T)
    else:
        x_base, y_base = estimated[:, 0].copy(), estimated[:, 1].copy()
        estimate_error = None
    abort = log.abort
    latencies = ticks.frame_to_command_ms
    return TrialData(
        log=log,
        planned_duration_s=float(log.run["duration_s"]),
        rate_hz=float(log.run["rate_hz"]),
        x_base_m=np.asarray(x_base, dtype=float),
        y_base_m=np.asarray(y_base, dtype=float),
        x_desired_m=ticks.desired_component("x_b"),
        y_desired_m=ticks.desired_component("y_b"),
        estimate_error_m=estimate_error,
        ground_truth=truth is not None or (not len(ticks) and log.messages_per_topic.get(TRUTH_TOPIC, 0) > 0),
        footholds_exact=truth is not None or log.format_version >= 2,
        lateness_ms=ticks.lateness_ms,
        overruns=int(ticks.overruns[-1]) if len(ticks) else 0,
        lost_ticks=sum(mode == "lost" for mode in ticks.estimate_mode),
        frame_to_command_ms=None if latencies is None else np.array([latency for tick in latencies for latency in tick]),
        abort_reason=None if abort is None else abort.abort_reason,
        abort_message=None if abort is None else abort.abort_message,
        tags=_tag_sightings(log.detections, start_ns),
        log_end_s=None if start_ns is None or log.last_stamp_ns is None else (log.last_stamp_ns - start_ns) * 1e-9,
    )


def _tag_sightings(detections: list[Detection], start_ns: int | None) -> dict[str, TagSightings]:
    frames = sorted(detections, key=lambda detection: detection.capture_ns)
    base_ns = start_ns if start_ns is not None else (frames[0].capture_ns if frames else 0)
    times_s = np.array([(frame.capture_ns - base_ns) * 1e-9 for frame in frames])
    sightings = {}
    for side in ("left", "right"):
        seen = np.array([any(foot.side == side for foot in frame.feet) for frame in frames], dtype=bool)
        tag_id = next((foot.tag_id for frame in frames for foot in frame.feet if foot.side == side), None)
        sightings[side] = TagSightings(side, tag_id, times_s, seen)
    return sightings
