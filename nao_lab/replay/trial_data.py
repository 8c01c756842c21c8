"""A trial's per-tick series, rebuilt from its log as the runner collected them.

The runner scores each tick it ran (:meth:`nao_lab.trial.runner.TrialRunner._collect`): the
true base when there is a ground truth, else the estimate p_b; x_d and y_d from h_d; a
foothold wherever the true stance changes (or, without a truth, where the controller
switched). Every logged tick writes one message on each of /estimate/base, /control/desired,
/control/phase and /control/status (the last stamped at the tick's deadline, the others at
the joint reading), and with a truth one on /sim/ground_truth, in that order: the k-th
message of each topic is the k-th tick. The start phase logs ground truth too, before the
first tick; those messages are skipped.

Only the topics the series need are decoded (the camera's frames are not). A log cut short
by a crash is read up to its last intact record; a tick cut in the middle is dropped.

Compatible logs: every topic read has our schema name (:data:`nao_lab.log.schemas.TOPICS`)
and its logged schema declares every field read here; the config metadata holds the run's
planned duration and rate. Anything else is refused with :class:`LogReadError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.errors import LogReadError
from nao_lab.gait.gait import gait_from_dict
from nao_lab.log.reader import LogMessage, TrialLog, read_log
from nao_lab.log.schemas import (
    EVENTS_TOPIC,
    FOOTPRINTS_TOPIC,
    RESULT_TOPIC,
    TOPICS,
    abort_of_event,
    is_camera_ended_event,
    stamp_ns_from_timestamp,
    transform_from_pose,
)
from nao_lab.math.rotations import planar_pose
from nao_lab.trial.metrics import Foothold

STATUS_TOPIC = "/control/status"
DESIRED_TOPIC = "/control/desired"
ESTIMATE_TOPIC = "/estimate/base"
PHASE_TOPIC = "/control/phase"
TRUTH_TOPIC = "/sim/ground_truth"
DETECTIONS_TOPIC = "/vision/detections"

#: Topics without which there is no trial to replay, and the fields read from each.
REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    STATUS_TOPIC: ("timestamp", "tick_index", "lateness_ms", "overruns"),
    DESIRED_TOPIC: ("values",),
    ESTIMATE_TOPIC: ("position_m", "mode"),
    PHASE_TOPIC: ("stance", "step_index"),
    EVENTS_TOPIC: ("message", "name"),
}
#: Topics read when the log has them, and the fields read from each.
OPTIONAL_FIELDS: dict[str, tuple[str, ...]] = {
    TRUTH_TOPIC: ("stance", "torso", "left_sole", "right_sole"),
    DETECTIONS_TOPIC: ("timestamp", "feet"),
    FOOTPRINTS_TOPIC: ("poses",),
    RESULT_TOPIC: ("ticks", "frames_captured", "frames_processed", "realtime_factor"),
}

#: The /control/status field of the latencies of the frames a tick used [ms] (logs that have it).
FRAME_TO_COMMAND_FIELD = "frame_to_command_ms"
#: The runner's nominal footholds when the log carries no gait (RunnerSettings' default) [m].
_DEFAULT_NOMINAL_FOOT_Y_M = {"left": 0.05, "right": -0.05}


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
    """A trial's series and facts, as far as its log holds them.

    Attributes:
        path: The log.
        truncated: The log was cut short (no summary): only its intact prefix was read.
        messages_per_topic: Messages recovered per topic read (of every topic when the log is
            complete: its statistics).
        start_ns: The trial's t = 0 [ns] (None when no tick was logged).
        planned_duration_s: The planned duration [s].
        rate_hz: The control rate [Hz].
        run: The run's settings from the config metadata (robot, camera, open_loop, seed, ...).
        config_name: The config's name.
        robot: The robot metadata record (backend, body_id, ...).
        created_utc_ns: When the log was created [ns since the UTC epoch], if recorded.
        nominal_foot_y_m: Nominal lateral foothold per side [m], from the gait attached to the log.
        times_s: Tick times [s since the start].
        x_base_m, y_base_m: Base position per tick (the truth when there is one, else p_b) [m].
        x_desired_m, y_desired_m: h_d's x and y per tick [m].
        estimate_error_m: |p_b - truth| in the plane per tick [m]; None without a truth.
        ground_truth: Whether the positions are the truth.
        footholds: Where the feet landed.
        footholds_exact: Whether the footholds are the runner's own: from the truth, or (log
            format 2 on) the landed sole the controller held; else the estimator's pose of it.
        lateness_ms: Wake-up lateness per logged tick [ms].
        overruns: Overrun ticks (the last logged tick's count).
        lost_ticks: Ticks whose estimate was lost.
        frame_to_command_ms: From each used frame's capture to the command [ms]; None when the
            log does not hold it (see :data:`FRAME_TO_COMMAND_FIELD`).
        abort_reason, abort_message: Why the trial stopped early, from its events (None: it did not).
        camera_ended: The camera's recording ended before the trial.
        tags: Sightings of each foot's tag.
        log_end_s: The latest message of the log [s since the start] (None without ticks).
        result: The run's counters (/trial/result), None when the log has none (an older
            log, or one cut before the trial ended).
    """

    path: Path
    truncated: bool
    messages_per_topic: dict[str, int]
    start_ns: int | None
    planned_duration_s: float
    rate_hz: float
    run: dict[str, Any]
    config_name: str
    robot: dict[str, str]
    created_utc_ns: int | None
    nominal_foot_y_m: dict[str, float]
    times_s: np.ndarray
    x_base_m: np.ndarray
    y_base_m: np.ndarray
    x_desired_m: np.ndarray
    y_desired_m: np.ndarray
    estimate_error_m: np.ndarray | None
    ground_truth: bool
    footholds: list[Foothold]
    footholds_exact: bool
    lateness_ms: np.ndarray
    overruns: int
    lost_ticks: int
    frame_to_command_ms: np.ndarray | None
    abort_reason: str | None
    abort_message: str | None
    camera_ended: bool
    tags: dict[str, TagSightings] = field(default_factory=dict)
    log_end_s: float | None = None
    result: dict[str, Any] | None = None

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
    path = Path(path)
    topics = [*REQUIRED_FIELDS, *OPTIONAL_FIELDS]
    log = read_log(path, topics=topics)
    _check_compatible(log)
    run = _run_settings(log)
    by_topic: dict[str, list[LogMessage]] = {topic: [] for topic in topics}
    for message in log.messages:
        by_topic[message.topic].append(message)
    try:
        return _rebuild(log, run, by_topic)
    except (KeyError, IndexError, TypeError, ValueError) as error:
        raise LogReadError(f"a message does not have the layout of a nao-lab trial log ({type(error).__name__}: {error})", path) from None


def log_format(log: TrialLog) -> int:
    """The log's format version (:data:`nao_lab.log.schemas.LOG_FORMAT_VERSION`; 1 before it was recorded)."""
    try:
        return int(log.metadata.get("nao_lab.recorder", {}).get("log_format", 1))
    except ValueError:
        return 1


def _software(log: TrialLog) -> str:
    version = log.metadata.get("software", {}).get("nao-lab") or log.metadata.get("nao_lab.recorder", {}).get("nao-lab_version")
    return f"nao-lab {version}" if version else "an unknown program"


def _check_compatible(log: TrialLog) -> None:
    """Refuse a log that is not a trial log of a version whose topics replay reads."""
    missing = [topic for topic in REQUIRED_FIELDS if topic not in log.channels]
    if missing:
        cut = " (the log was cut before them)" if log.truncated else ""
        raise LogReadError(f"not a nao-lab trial log: it has no {', '.join(missing)} topic{'s' if len(missing) > 1 else ''}{cut}", log.path)
    for topic, fields in {**REQUIRED_FIELDS, **OPTIONAL_FIELDS}.items():
        channel = log.channels.get(topic)
        if channel is None:
            continue
        expected = TOPICS[topic].schema_name
        if channel.schema_name != expected:
            raise LogReadError(
                f"written by an incompatible version ({_software(log)}): {topic} has schema '{channel.schema_name or 'none'}', replay reads '{expected}'",
                log.path,
            )
        properties = _schema_properties(log, topic)
        absent = [name for name in fields if name not in properties]
        if absent:
            raise LogReadError(
                f"written by an incompatible version ({_software(log)}): the {expected} schema of {topic} has no field {', '.join(absent)}", log.path
            )


def _schema_properties(log: TrialLog, topic: str) -> dict[str, Any]:
    """The properties of the JSON Schema logged for ``topic`` (empty when it has none)."""
    try:
        properties = json.loads(log.channels[topic].schema_data).get("properties", {})
    except (KeyError, ValueError, AttributeError):
        return {}
    return properties if isinstance(properties, dict) else {}


def _run_settings(log: TrialLog) -> dict[str, Any]:
    """The run's settings (planned duration, rate, robot, ...) from the config metadata."""
    try:
        run = json.loads(log.metadata["config"]["resolved_json"])["_run"]
        float(run["duration_s"]), float(run["rate_hz"])
    except (KeyError, TypeError, ValueError):
        raise LogReadError("not a nao-lab trial log: its metadata has no config record with the run's duration and rate", log.path) from None
    return run


def _nominal_foot_y_m(log: TrialLog) -> dict[str, float]:
    """The gait's nominal footholds, from the gait file attached to the log (the runner's
    RunnerSettings.nominal_foot_y_m)."""
    for attachment in log.attachments:
        if attachment.name == "gait.yaml":
            try:
                raw = yaml.safe_load(attachment.data.decode("utf-8"))
            except (UnicodeDecodeError, yaml.YAMLError) as error:
                raise LogReadError(f"its attached gait.yaml is not YAML: {error}", log.path) from None
            gait = gait_from_dict(raw)
            return {side: gait.nominal_foot_y_m(side) for side in ("left", "right")}
    return dict(_DEFAULT_NOMINAL_FOOT_Y_M)


def _stamp(message: LogMessage) -> int:
    return stamp_ns_from_timestamp(message.message["timestamp"])


def _rebuild(log: TrialLog, run: dict[str, Any], by_topic: dict[str, list[LogMessage]]) -> TrialData:
    rate_hz = float(run["rate_hz"])
    period_ns = round(1e9 / rate_hz)  # as the runner's grid
    status, desired, estimate, phase = (by_topic[t] for t in (STATUS_TOPIC, DESIRED_TOPIC, ESTIMATE_TOPIC, PHASE_TOPIC))
    ticks = min(len(status), len(desired), len(estimate), len(phase))  # a tick cut mid-way is dropped
    truth: list[LogMessage] = []
    if by_topic[TRUTH_TOPIC] and ticks:
        first_tick_ns = estimate[0].stamp_ns
        truth = [m for m in by_topic[TRUTH_TOPIC] if m.stamp_ns >= first_tick_ns]  # not the start phase's
        ticks = min(ticks, len(truth))
    nominal = _nominal_foot_y_m(log)

    start_ns = None
    if ticks:
        start_ns = _stamp(status[0]) - int(status[0].message["tick_index"]) * period_ns
    deadlines_ns = [_stamp(m) for m in status[:ticks]]
    times_s = np.array([(deadline - start_ns) * 1e-9 for deadline in deadlines_ns]) if ticks else np.zeros(0)
    x_desired = np.array([float(m.message["values"][0]) for m in desired[:ticks]])
    y_desired = np.array([float(m.message["values"][1]) for m in desired[:ticks]])
    estimated = np.array([(float(m.message["position_m"]["x"]), float(m.message["position_m"]["y"])) for m in estimate[:ticks]]).reshape(-1, 2)
    lost_ticks = sum(m.message["mode"] == "lost" for m in estimate[:ticks])
    footholds: list[Foothold] = []
    if truth:
        true_xy = np.array([(float(m.message["torso"]["position"]["x"]), float(m.message["torso"]["position"]["y"])) for m in truth[:ticks]])
        x_base, y_base = true_xy[:, 0], true_xy[:, 1]
        estimate_error = np.array([float(np.hypot(*(estimated[k] - true_xy[k]))) for k in range(ticks)])
        previous = None
        for k, message in enumerate(truth[:ticks]):
            stance = message.message["stance"]
            if stance != previous:
                if previous is not None:
                    x, y, yaw = planar_pose(transform_from_pose(message.message[f"{stance}_sole"]))
                    footholds.append(Foothold(float(times_s[k]), stance, x, y, yaw, nominal[stance]))
                previous = stance
    else:
        x_base, y_base = estimated[:, 0].copy(), estimated[:, 1].copy()
        estimate_error = None
        footholds = _controller_footholds(phase[:ticks], by_topic[FOOTPRINTS_TOPIC], estimate[:ticks], times_s, nominal)

    abort_reason = abort_message = None
    camera_ended = False
    for event in by_topic[EVENTS_TOPIC]:
        name, text = str(event.message["name"]), str(event.message["message"])
        abort = abort_of_event(name, text)
        if abort is not None and abort_reason is None:
            abort_reason, abort_message = abort
        elif is_camera_ended_event(name, text):
            camera_ended = True

    lateness_ms = np.array([float(m.message["lateness_ms"]) for m in status[:ticks]])
    overruns = int(status[ticks - 1].message["overruns"]) if ticks else 0
    detections = by_topic[DETECTIONS_TOPIC]
    last_ns = max((m[-1].stamp_ns for m in by_topic.values() if m), default=None)
    return TrialData(
        path=log.path,
        truncated=log.truncated,
        messages_per_topic=_messages_per_topic(log, by_topic),
        start_ns=start_ns,
        planned_duration_s=float(run["duration_s"]),
        rate_hz=rate_hz,
        run=run,
        config_name=log.metadata.get("config", {}).get("name", ""),
        robot=dict(log.metadata.get("robot", {})),
        created_utc_ns=_created_ns(log),
        nominal_foot_y_m=nominal,
        times_s=times_s,
        x_base_m=np.asarray(x_base, dtype=float),
        y_base_m=np.asarray(y_base, dtype=float),
        x_desired_m=x_desired,
        y_desired_m=y_desired,
        estimate_error_m=estimate_error,
        ground_truth=bool(truth) or (not ticks and bool(by_topic[TRUTH_TOPIC])),
        footholds=footholds,
        footholds_exact=bool(truth) or log_format(log) >= 2,
        lateness_ms=lateness_ms,
        overruns=overruns,
        lost_ticks=int(lost_ticks),
        frame_to_command_ms=_frame_to_command_ms(log, status[:ticks]),
        abort_reason=abort_reason,
        abort_message=abort_message,
        camera_ended=camera_ended,
        tags=_tag_sightings(detections, start_ns),
        result=by_topic[RESULT_TOPIC][-1].message if by_topic[RESULT_TOPIC] else None,
        log_end_s=None if start_ns is None or last_ns is None else (last_ns - start_ns) * 1e-9,
    )


def _controller_footholds(
    phase: list[LogMessage], footprints: list[LogMessage], estimate: list[LogMessage], times_s: np.ndarray, nominal: dict[str, float]
) -> list[Foothold]:
    """Without a truth the runner scores the controller's switches at the landed sole's pose
    the controller holds, which the tick's footprint records."""
    prints_by_ns = {m.stamp_ns: m for m in footprints}
    footholds = []
    previous_index = 0  # the controller starts at step 0
    for k, message in enumerate(phase):
        index = int(message.message["step_index"])
        if index != previous_index:
            stance = message.message["stance"]
            footprint = prints_by_ns.get(estimate[k].stamp_ns)
            if footprint is not None and footprint.message["poses"]:
                x, y, yaw = planar_pose(transform_from_pose(footprint.message["poses"][0]))
                footholds.append(Foothold(float(times_s[k]), stance, x, y, yaw, nominal[stance]))
        previous_index = index
    return footholds


def _frame_to_command_ms(log: TrialLog, status: list[LogMessage]) -> np.ndarray | None:
    """From each used frame's capture to the command that used it [ms], when the log holds
    it: the ``frame_to_command_ms`` of every tick's /control/status (the frames that tick
    used). None for a log whose ControlStatus schema has no such field."""
    if FRAME_TO_COMMAND_FIELD not in _schema_properties(log, STATUS_TOPIC):
        return None
    return np.array([float(latency) for m in status for latency in m.message.get(FRAME_TO_COMMAND_FIELD, [])])


def _tag_sightings(detections: list[LogMessage], start_ns: int | None) -> dict[str, TagSightings]:
    frames = sorted(detections, key=_stamp)
    base_ns = start_ns if start_ns is not None else (_stamp(frames[0]) if frames else 0)
    times_s = np.array([(_stamp(m) - base_ns) * 1e-9 for m in frames])
    sightings = {}
    for side in ("left", "right"):
        seen = np.zeros(len(frames), dtype=bool)
        tag_id = None
        for k, message in enumerate(frames):
            for foot in message.message["feet"]:
                if foot["side"] == side:
                    seen[k] = True
                    tag_id = int(foot["tag_id"]) if tag_id is None else tag_id
        sightings[side] = TagSightings(side, tag_id, times_s, seen)
    return sightings


def _messages_per_topic(log: TrialLog, by_topic: dict[str, list[LogMessage]]) -> dict[str, int]:
    if log.statistics is not None:
        return dict(sorted(log.statistics.messages_per_topic.items()))
    return {topic: len(messages) for topic, messages in sorted(by_topic.items()) if topic in log.channels}


def _created_ns(log: TrialLog) -> int | None:
    created = log.metadata.get("nao_lab.recorder", {}).get("created_utc_ns", "")
    return int(created) if created.isdigit() else None
