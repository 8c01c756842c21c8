"""A trial's log as typed series: the one read model of every reader of a recorded trial.

Replay and report (:mod:`nao_lab.replay.trial_data`), the re-runs (``replay --rerun`` and
``--calibration``) and the dashboard's trial pages read a log through :func:`read_trial_log`,
which returns a :class:`TrialLog`: the trial's ticks, its ground truth, its camera frames
(their stamps; a frame's JPEG is read on demand), its tag detections, its events with their
structured fields (an abort's reason, a step's index and foot, a safe stop's outcome), its
footholds (defined here once), its metadata and its attachments.

How a log's bytes become messages is the container's (:mod:`nao_lab.log.reader`): the MCAP
records, complete or cut short by a crash (every intact record is read), and a decoder per
message encoding (:data:`nao_lab.log.reader.DECODERS`). Log format 2 writes JSON; format 3
writes Foxglove's types as protobuf, which decode to the same fields, so both read through
:func:`_build`, and :attr:`TrialLog.format_version` says which was read. A format whose
fields differ would get its own builder of these series beside it. Nothing here reads a message's text, but for the one
documented fallback of older logs (:func:`_legacy_event_fields`).

Ticks: every logged tick writes one message on each of /estimate/base, /control/desired,
/control/phase and /control/status (the last stamped at the tick's deadline, the others at
the joint reading), and with a ground truth one on /sim/ground_truth, in that order: the
k-th message of each topic is the k-th tick. The start phase logs ground truth too, before
the first tick; those messages are not a tick's. A tick cut in the middle is dropped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.errors import LogReadError
from nao_lab.gait.gait import gait_from_dict
from nao_lab.log import foxglove_protobuf, schemas
from nao_lab.log.messages import BaseEstimate, ControlOutputs, ControlStatus, FootOnFloor, GroundTruth, Phase, TagDetections, TrialResult
from nao_lab.log.reader import (
    LogAttachment,
    LogChannel,
    LogFile,
    LogMessage,
    LogStatistics,
    decode,
    decode_image,
    iter_raw,
    message_at,
    read_head_metadata,
    read_log,
)
from nao_lab.log.schemas import (
    DESIRED_TOPIC,
    DETECTIONS_TOPIC,
    ESTIMATE_TOPIC,
    JOINT_STATES_TOPIC,
    JOINT_TARGETS_TOPIC,
    PHASE_TOPIC,
    STATUS_TOPIC,
    TRUTH_TOPIC,
)
from nao_lab.math.rotations import planar_pose

__all__ = [
    "Detection",
    "Event",
    "Foothold",
    "Frame",
    "LogAttachment",
    "LogChannel",
    "LogStatistics",
    "TickSeries",
    "TrialLog",
    "TruthSeries",
    "format_version_of",
    "parse_event",
    "read_head_metadata",
    "read_trial_log",
]

#: The topics of a tick, without which there is no trial to replay, and the fields read from
#: each (of nao-lab's messages: those their declarations cannot do without).
TICK_FIELDS: dict[str, tuple[str, ...]] = {
    STATUS_TOPIC: ControlStatus.read_keys(),
    DESIRED_TOPIC: ControlOutputs.read_keys(),
    ESTIMATE_TOPIC: BaseEstimate.read_keys(),
    PHASE_TOPIC: Phase.read_keys(),
    schemas.EVENTS_TOPIC: ("message", "name"),
}
#: Topics read when the log has them, and the fields read from each.
OPTIONAL_FIELDS: dict[str, tuple[str, ...]] = {
    TRUTH_TOPIC: GroundTruth.read_keys(),
    DETECTIONS_TOPIC: TagDetections.read_keys(),
    schemas.FOOTPRINTS_TOPIC: ("poses",),
    schemas.RESULT_TOPIC: TrialResult.read_keys(),
}
#: Each tick's robot messages, read with ``joints=True`` (the re-runs' inputs and outputs).
JOINT_TOPICS = (JOINT_STATES_TOPIC, schemas.BODY_SENSORS_TOPIC, JOINT_TARGETS_TOPIC)
#: The /control/status field of the latencies of the frames a tick used [ms] (logs that have it).
FRAME_TO_COMMAND_FIELD = "frame_to_command_ms"
#: The runner's nominal footholds when the log carries no gait (RunnerSettings' default) [m].
DEFAULT_NOMINAL_FOOT_Y_M = {"left": 0.05, "right": -0.05}


@dataclass(frozen=True)
class Foothold:
    """Where a foot landed: what the runner scores, and what a log's reader rebuilds.

    Attributes:
        t_s: Landing time since the trial start [s].
        side: "left" or "right".
        x_m, y_m, yaw_rad: Its pose on the floor in the world.
        nominal_y_m: Its nominal lateral position [m].
    """

    t_s: float
    side: str
    x_m: float
    y_m: float
    yaw_rad: float
    nominal_y_m: float


@dataclass(frozen=True)
class Event:
    """One event of /trial/events (a foxglove.Log), with the fields its name carries.

    Attributes:
        stamp_ns: Its log time [ns].
        level: foxglove.Log's level (1 DEBUG ... 5 FATAL).
        name: Its name: the component, and for the runner's structured events what happened.
        text: Its message, as Foxglove shows it.
        abort_reason, abort_message: An abort's reason ("tags_lost", ...) and what it says.
        step_index, side: A step's index and the foot that landed.
        stop: A safe stop's outcome: "confirmed", "failed" or "unknown".
        camera_ended: The recorded camera ran out of frames.
    """

    stamp_ns: int
    level: int | None
    name: str
    text: str
    abort_reason: str | None = None
    abort_message: str | None = None
    step_index: int | None = None
    side: str | None = None
    stop: str | None = None
    camera_ended: bool = False


@dataclass(frozen=True)
class TickSeries:
    """One row per logged control tick: arrays and tuples of one length.

    Attributes:
        tick_index: The tick's number on the runner's grid.
        deadline_ns: Its deadline [ns] (/control/status).
        reading_ns: The stamp of its joint reading [ns] (the log time of its /estimate/base).
        lateness_ms: Wake-up lateness [ms].
        overruns: Overrun ticks so far.
        desired_names: The names of h_d's components.
        desired: h_d per tick (ticks x outputs).
        base_estimate_m: p_b per tick (ticks x 3) [m].
        estimate_mode: The estimator's mode per tick ("lost" when it had no sighting).
        stance: The controller's stance foot per tick.
        step_index: The controller's step per tick.
        theta_m: θ per tick [m].
        frame_to_command_ms: Per tick, from each frame it used, its capture, to the command
            [ms]; None for a log whose status has no such field.
        joints: Per tick, its robot messages by topic (:data:`JOINT_TOPICS`, the decoded
            message or absent), with ``joints=True`` only; a message belongs to the last tick
            whose estimate came before it at the same stamp.
    """

    tick_index: np.ndarray
    deadline_ns: np.ndarray
    reading_ns: np.ndarray
    lateness_ms: np.ndarray
    overruns: np.ndarray
    desired_names: tuple[str, ...]
    desired: np.ndarray
    base_estimate_m: np.ndarray
    estimate_mode: tuple[str, ...]
    stance: tuple[str, ...]
    step_index: np.ndarray
    theta_m: np.ndarray
    frame_to_command_ms: tuple[tuple[float, ...], ...] | None
    joints: tuple[dict[str, dict[str, Any]], ...] | None = None

    def __len__(self) -> int:
        return int(self.tick_index.size)

    def desired_component(self, name: str) -> np.ndarray:
        """h_d's component ``name`` ("x_b", "y_b", ...) per tick (h_d's first two are x_b, y_b
        in a log whose names are missing)."""
        if name in self.desired_names:
            return self.desired[:, self.desired_names.index(name)]
        return self.desired[:, {"x_b": 0, "y_b": 1}[name]]


@dataclass(frozen=True)
class TruthSeries:
    """The simulator's ground truth at each tick (the start phase's samples are not a tick's).

    Attributes:
        torso_xy_m: The torso's true position in the plane per tick (ticks x 2) [m].
        stance: The true stance foot per tick.
        sole_xy_yaw: Per side, the sole's planar pose per tick (ticks x 3) [m, m, rad].
        samples: Ground-truth messages in the log, the start phase's too.
    """

    torso_xy_m: np.ndarray
    stance: tuple[str, ...]
    sole_xy_yaw: dict[str, np.ndarray]
    samples: int


@dataclass(frozen=True)
class Frame:
    """A camera frame of the log: its JPEG is read on demand (:meth:`TrialLog.frame_jpeg`).

    Attributes:
        stamp_ns: Its log time [ns] (its capture).
        occurrence: How many frames before it share its stamp (0 almost always).
    """

    stamp_ns: int
    occurrence: int


@dataclass(frozen=True)
class Detection:
    """One frame's tag detections (/vision/detections).

    Attributes:
        stamp_ns: Its log time [ns].
        capture_ns: The frame's capture [ns] (its ``timestamp``).
        tick_index: The tick that used it (logs of format 2 on; None before).
        feet: The soles it saw.
        message: The logged message (every tag's corners in pixels, for a re-calibration
            and the dashboard's overlays).
    """

    stamp_ns: int
    capture_ns: int
    tick_index: int | None
    feet: tuple[FootOnFloor, ...]
    message: dict[str, Any]


@dataclass
class TrialLog:
    """A trial's log, read (see the module's docstring).

    Attributes:
        path: The file.
        truncated: It was cut short (no summary): only its intact records were read.
        channels: Its channels by topic.
        metadata: Its metadata records, name -> {key: value}.
        attachments: Its embedded files.
        statistics: Its statistics record (complete files only).
        messages_per_topic: Messages per topic (of every topic for a complete file, from its
            statistics; of the topics read for a cut one).
        ticks: The control ticks.
        truth: The ground truth at each tick, None without one.
        events: The events, in log order.
        frames: The camera frames, in log order.
        detections: The tag detections, in log order.
        footprints: The logged sole poses by log stamp: planar (x, y, yaw) of each pose.
        result: The run's counters (/trial/result), None when the log has none.
        first_stamp_ns, last_stamp_ns: The earliest and the latest message of the topics
            read [ns], None without any.
    """

    path: Path
    truncated: bool
    channels: dict[str, LogChannel]
    metadata: dict[str, dict[str, str]]
    attachments: list[LogAttachment]
    statistics: LogStatistics | None
    messages_per_topic: dict[str, int]
    ticks: TickSeries
    truth: TruthSeries | None
    events: list[Event]
    frames: list[Frame]
    detections: list[Detection]
    footprints: dict[int, list[tuple[float, float, float]]]
    result: TrialResult | None
    first_stamp_ns: int | None
    last_stamp_ns: int | None

    # ------------------------------------------------------------------ metadata
    @property
    def format_version(self) -> int:
        """The log's format (:func:`format_version_of` its metadata)."""
        return format_version_of(self.metadata)

    @property
    def software(self) -> str:
        """The program that wrote the log ("nao-lab 0.9.0", or "an unknown program")."""
        return _software(self.metadata)

    @property
    def resolved_config(self) -> dict[str, Any] | None:
        """The trial's resolved config (the config metadata's JSON), None when it has none."""
        return _resolved_config(self.metadata)

    @property
    def run(self) -> dict[str, Any]:
        """The run's settings (planned duration, rate, robot, open_loop, seed, ...), {} when unknown."""
        run = (self.resolved_config or {}).get("_run", {})
        return run if isinstance(run, dict) else {}

    @property
    def config_name(self) -> str:
        return self.metadata.get("config", {}).get("name", "")

    @property
    def robot(self) -> dict[str, str]:
        """The robot metadata record (backend, body_id, ...)."""
        return dict(self.metadata.get("robot", {}))

    @property
    def created_utc_ns(self) -> int | None:
        """When the log was created [ns since the UTC epoch], if recorded."""
        created = self.metadata.get("nao_lab.recorder", {}).get("created_utc_ns", "")
        return int(created) if created.isdigit() else None

    def attachment(self, name: str) -> bytes | None:
        """The bytes of the attachment ``name`` ("gait.yaml", "calibration.yaml", ...), None if it has none."""
        return next((a.data for a in self.attachments if a.name == name), None)

    def yaml_attachment(self, name: str) -> Any:
        """The attachment ``name`` parsed as YAML, None if it has none.

        Raises:
            LogReadError: It is not YAML.
        """
        data = self.attachment(name)
        if data is None:
            return None
        try:
            return yaml.safe_load(data.decode("utf-8"))
        except (UnicodeDecodeError, yaml.YAMLError) as error:
            raise LogReadError(f"its attached {name} is not YAML: {error}", self.path) from None

    @property
    def nominal_foot_y_m(self) -> dict[str, float]:
        """The gait's nominal footholds, from the gait file attached to the log (the runner's
        RunnerSettings.nominal_foot_y_m), else the runner's default."""
        raw = self.yaml_attachment("gait.yaml")
        if raw is None:
            return dict(DEFAULT_NOMINAL_FOOT_Y_M)
        gait = gait_from_dict(raw)
        return {side: gait.nominal_foot_y_m(side) for side in schemas.SIDES}

    # ------------------------------------------------------------------ time
    @property
    def start_ns(self) -> int | None:
        """The trial's t = 0 [ns]: the runner's grid through the first logged tick (None without ticks)."""
        if not len(self.ticks) or not self.run.get("rate_hz"):
            return None
        period_ns = round(1e9 / float(self.run["rate_hz"]))  # as the runner's grid
        return int(self.ticks.deadline_ns[0]) - int(self.ticks.tick_index[0]) * period_ns

    @property
    def times_s(self) -> np.ndarray:
        """Tick times [s since the start]."""
        start = self.start_ns
        return np.zeros(0) if start is None else (self.ticks.deadline_ns - start) * 1e-9

    # ------------------------------------------------------------------ derived
    @property
    def footholds(self) -> list[Foothold]:
        """Where the feet landed, as the runner scores them: wherever the true stance changes,
        at the new stance sole's true pose; without a truth where the controller's step
        changed, at the landed sole's pose the controller held (the tick's footprint)."""
        if self.start_ns is None:
            return []  # no tick, or no grid to place one on
        nominal, times_s = self.nominal_foot_y_m, self.times_s
        footholds = []
        if self.truth is not None:
            previous = None
            for k, stance in enumerate(self.truth.stance):
                if previous is not None and stance != previous:
                    x, y, yaw = self.truth.sole_xy_yaw[stance][k]
                    footholds.append(Foothold(float(times_s[k]), stance, float(x), float(y), float(yaw), nominal[stance]))
                previous = stance
            return footholds
        previous_index = 0  # the controller starts at step 0
        for k, index in enumerate(self.ticks.step_index):
            if index != previous_index:
                stance = self.ticks.stance[k]
                poses = self.footprints.get(int(self.ticks.reading_ns[k]))
                if poses:
                    x, y, yaw = poses[0]
                    footholds.append(Foothold(float(times_s[k]), stance, x, y, yaw, nominal[stance]))
            previous_index = index
        return footholds

    @property
    def abort(self) -> Event | None:
        """The event of the abort that stopped the trial early (the first), None when none did."""
        return next((event for event in self.events if event.abort_reason is not None), None)

    @property
    def camera_ended(self) -> bool:
        """The recorded camera ran out of frames before the trial's end."""
        return any(event.camera_ended for event in self.events)

    def frame_jpeg(self, frame: Frame) -> bytes | None:
        """The image bytes of ``frame``, read from the file (None when it is no longer there).

        Raises:
            LogReadError: The file cannot be read, or the frame does not decode.
        """
        message = message_at(self.path, schemas.IMAGE_TOPIC, frame.stamp_ns, frame.occurrence)
        if message is None:
            return None
        try:
            return decode_image(message.message)
        except (KeyError, TypeError, ValueError) as error:
            raise LogReadError(f"camera frame at {frame.stamp_ns} ns is damaged ({error})", self.path) from None

    def require_trial(self) -> None:
        """Refuse a log that is not a trial log of a version whose topics the series read.

        Raises:
            LogReadError: A tick's topic is missing, a topic has another schema or lacks a
                field read, or the metadata has no run settings.
        """
        _check_trial(self)

    def schema_properties(self, topic: str) -> dict[str, Any]:
        """The properties of the JSON Schema logged for ``topic`` (empty when it has none)."""
        return _schema_properties(self.channels, topic)


def format_version_of(metadata: dict[str, dict[str, str]]) -> int:
    """The format of a log with these metadata records (:data:`nao_lab.log.schemas.LOG_FORMAT_VERSION`
    when it was written; 1 for a log from before the format was recorded)."""
    try:
        return int(metadata.get("nao_lab.recorder", {}).get("log_format", 1))
    except ValueError:
        return 1


def _software(metadata: dict[str, dict[str, str]]) -> str:
    version = metadata.get("software", {}).get("nao-lab") or metadata.get("nao_lab.recorder", {}).get("nao-lab_version")
    return f"nao-lab {version}" if version else "an unknown program"


def _resolved_config(metadata: dict[str, dict[str, str]]) -> dict[str, Any] | None:
    try:
        resolved = json.loads(metadata["config"]["resolved_json"])
    except (KeyError, ValueError):
        return None
    return resolved if isinstance(resolved, dict) else None


def _check_trial(log: LogFile | TrialLog) -> None:
    """:meth:`TrialLog.require_trial`, on what a log's container says (its channels and metadata)."""
    missing = [topic for topic in TICK_FIELDS if topic not in log.channels]
    if missing:
        cut = " (the log was cut before them)" if log.truncated else ""
        raise LogReadError(f"not a nao-lab trial log: it has no {', '.join(missing)} topic{'s' if len(missing) > 1 else ''}{cut}", log.path)
    software = _software(log.metadata)
    for topic, fields in {**TICK_FIELDS, **OPTIONAL_FIELDS}.items():
        channel = log.channels.get(topic)
        if channel is None:
            continue
        expected = schemas.TOPICS[topic].schema_name
        if channel.schema_name != expected:
            raise LogReadError(
                f"written by an incompatible version ({software}): {topic} has schema '{channel.schema_name or 'none'}', replay reads '{expected}'", log.path
            )
        absent = [name for name in fields if name not in _schema_properties(log.channels, topic)]
        if absent:
            raise LogReadError(f"written by an incompatible version ({software}): the {expected} schema of {topic} has no field {', '.join(absent)}", log.path)
    run = (_resolved_config(log.metadata) or {}).get("_run")
    try:
        float(run["duration_s"]), float(run["rate_hz"])
    except (KeyError, TypeError, ValueError):
        raise LogReadError("not a nao-lab trial log: its metadata has no config record with the run's duration and rate", log.path) from None


def read_trial_log(path: str | Path, *, joints: bool = False) -> TrialLog:
    """Read a trial's log into its typed series, in one pass over its messages (the camera's
    frames are not decoded: only their stamps are kept).

    Args:
        path: The log, complete or cut short by a crash.
        joints: Also read each tick's joint reading, foot pressures and targets (the re-runs').

    Raises:
        LogReadError: The file is missing or not MCAP, or a message does not have the layout
            of its schema. A log without a tick reads with empty series (see
            :meth:`TrialLog.require_trial`).
    """
    path = Path(path)
    container = read_log(path, topics=())  # channels, metadata, attachments, statistics
    decoded_topics = {*TICK_FIELDS, *OPTIONAL_FIELDS, *(JOINT_TOPICS if joints else ())}
    by_topic: dict[str, list[LogMessage]] = {topic: [] for topic in decoded_topics}
    frames: list[Frame] = []
    joint_messages: list[LogMessage] = []  # with the estimates, in log order: which tick each belongs to
    first_ns = last_ns = None
    for raw in iter_raw(path, [*decoded_topics, schemas.IMAGE_TOPIC]):
        first_ns = raw.stamp_ns if first_ns is None else min(first_ns, raw.stamp_ns)
        last_ns = raw.stamp_ns if last_ns is None else max(last_ns, raw.stamp_ns)
        if raw.topic == schemas.IMAGE_TOPIC:
            previous = frames[-1] if frames else None
            frames.append(Frame(raw.stamp_ns, previous.occurrence + 1 if previous and previous.stamp_ns == raw.stamp_ns else 0))
            continue
        message = decode(raw, path)
        by_topic[raw.topic].append(message)
        if joints and raw.topic in (ESTIMATE_TOPIC, *JOINT_TOPICS):
            joint_messages.append(message)
    try:
        return _build(container, by_topic, frames, joint_messages if joints else None, (first_ns, last_ns))
    except (KeyError, IndexError, TypeError, ValueError) as error:
        _check_trial(container)  # a log of another version says so, before its messages' layout
        raise LogReadError(f"a message does not have the layout of a nao-lab trial log ({type(error).__name__}: {error})", path) from None


def _planar(pose: dict[str, Any]) -> tuple[float, float, float]:
    x, y, yaw = planar_pose(schemas.transform_from_pose(pose))
    return float(x), float(y), float(yaw)


def _build(
    container: LogFile,
    by_topic: dict[str, list[LogMessage]],
    frames: list[Frame],
    joint_messages: list[LogMessage] | None,
    span_ns: tuple[int | None, int | None],
) -> TrialLog:
    status, desired, estimate, phase = (by_topic[t] for t in (STATUS_TOPIC, DESIRED_TOPIC, ESTIMATE_TOPIC, PHASE_TOPIC))
    count = min(len(status), len(desired), len(estimate), len(phase))  # a tick cut mid-way is dropped
    truth_messages = by_topic[TRUTH_TOPIC]
    if truth_messages and count:
        first_tick_ns = estimate[0].stamp_ns
        truth_messages = [m for m in truth_messages if m.stamp_ns >= first_tick_ns]  # not the start phase's
        count = min(count, len(truth_messages))
    desired = [ControlOutputs.from_message(m.message) for m in desired[:count]]
    estimate_messages = estimate[:count]
    status = [ControlStatus.from_message(m.message) for m in status[:count]]
    estimate = [BaseEstimate.from_message(m.message) for m in estimate_messages]
    phase = [Phase.from_message(m.message) for m in phase[:count]]
    has_latencies = FRAME_TO_COMMAND_FIELD in _schema_properties(container.channels, STATUS_TOPIC)
    ticks = TickSeries(
        tick_index=np.array([m.tick_index for m in status], dtype=np.int64),
        deadline_ns=np.array([m.stamp_ns for m in status], dtype=np.int64),
        reading_ns=np.array([m.stamp_ns for m in estimate_messages], dtype=np.int64),
        lateness_ms=np.array([m.lateness_ms for m in status]),
        overruns=np.array([m.overruns for m in status], dtype=np.int64),
        desired_names=desired[0].names if desired else (),
        desired=np.array([m.values for m in desired]) if desired else np.zeros((0, 0)),
        base_estimate_m=np.array([m.position_m.array() for m in estimate]).reshape(count, 3),
        estimate_mode=tuple(m.mode for m in estimate),
        stance=tuple(m.stance for m in phase),
        step_index=np.array([m.step_index for m in phase], dtype=np.int64),
        theta_m=np.array([m.theta_m for m in phase]),
        frame_to_command_ms=tuple(m.frame_to_command_ms or () for m in status) if has_latencies else None,
        joints=None if joint_messages is None else _joints_of_ticks(joint_messages, count),
    )
    truth = None
    if truth_messages and count:
        states = [GroundTruth.from_message(m.message) for m in truth_messages[:count]]
        truth = TruthSeries(
            torso_xy_m=np.array([(m.torso.position.x, m.torso.position.y) for m in states]),
            stance=tuple(m.stance for m in states),
            sole_xy_yaw={side: np.array([planar_pose(getattr(m, f"{side}_sole").transform()) for m in states]) for side in schemas.SIDES},
            samples=len(by_topic[TRUTH_TOPIC]),
        )
    footprints: dict[int, list[tuple[float, float, float]]] = {}
    for m in by_topic[schemas.FOOTPRINTS_TOPIC]:
        footprints[m.stamp_ns] = [_planar(pose) for pose in m.message["poses"]]
    if container.statistics is not None:
        per_topic = dict(sorted(container.statistics.messages_per_topic.items()))
    else:
        counts = {topic: len(messages) for topic, messages in by_topic.items()}
        counts[schemas.IMAGE_TOPIC] = len(frames)
        per_topic = {topic: n for topic, n in sorted(counts.items()) if topic in container.channels}
    return TrialLog(
        path=container.path,
        truncated=container.truncated,
        channels=container.channels,
        metadata=container.metadata,
        attachments=container.attachments,
        statistics=container.statistics,
        messages_per_topic=per_topic,
        ticks=ticks,
        truth=truth,
        events=[parse_event(m.stamp_ns, m.message) for m in by_topic[schemas.EVENTS_TOPIC]],
        frames=frames,
        detections=[_detection(m) for m in by_topic[DETECTIONS_TOPIC]],
        footprints=footprints,
        result=TrialResult.from_message(by_topic[schemas.RESULT_TOPIC][-1].message) if by_topic[schemas.RESULT_TOPIC] else None,
        first_stamp_ns=span_ns[0],
        last_stamp_ns=span_ns[1],
    )


def _schema_properties(channels: dict[str, LogChannel], topic: str) -> dict[str, Any]:
    """The fields the schema logged for ``topic`` declares: its JSON Schema's properties, or
    (a protobuf channel) its type's fields, each with no schema of its own."""
    channel = channels.get(topic)
    if channel is not None and channel.schema_encoding == foxglove_protobuf.SCHEMA_ENCODING:
        return {name: {} for name in foxglove_protobuf.message_fields(channel.schema_data, channel.schema_name)}
    try:
        properties = json.loads(channels[topic].schema_data).get("properties", {})
    except (KeyError, ValueError, AttributeError):
        return {}
    return properties if isinstance(properties, dict) else {}


def _joints_of_ticks(messages: list[LogMessage], ticks: int) -> tuple[dict[str, dict[str, Any]], ...]:
    """Each tick's joint reading, foot pressure and targets, by position in the log.

    The runner logs a tick's /estimate/base first and its other messages after it, all at the
    reading's stamp (:meth:`nao_lab.trial.tick_log.TickLog.tick`); the log is in log-time
    order, stable in write order. A message belongs to the last tick whose estimate came before
    it: two ticks that used one reading (a late reply: the same stamp twice) stay apart, and
    the start's and the safe stop's readings belong to no tick.
    """
    of_tick: list[dict[str, Any]] = []
    stamps: list[int] = []
    for message in messages:
        if message.topic == ESTIMATE_TOPIC:
            if len(of_tick) == ticks:
                break
            of_tick.append({})
            stamps.append(message.stamp_ns)
        elif of_tick and message.topic not in of_tick[-1] and message.stamp_ns == stamps[-1]:
            of_tick[-1][message.topic] = message.message
    return tuple(of_tick)


def _detection(message: LogMessage) -> Detection:
    detections = TagDetections.from_message(message.message)
    return Detection(message.stamp_ns, detections.stamp_ns, detections.tick_index, detections.feet, message.message)


def parse_event(stamp_ns: int, body: dict[str, Any]) -> Event:
    """The event of a logged foxglove.Log message, with the fields its name carries (an older
    log's: its text, see :func:`_legacy_event_fields`)."""
    name, text = str(body["name"]), str(body["message"])
    level = body.get("level")
    fields: dict[str, Any] = {}
    if name.startswith(schemas.ABORT_EVENT_PREFIX):
        reason = name[len(schemas.ABORT_EVENT_PREFIX) :]
        fields = {"abort_reason": reason, "abort_message": text.removeprefix(schemas.abort_event_text(reason, ""))}
    elif name.startswith(schemas.STEP_EVENT_PREFIX):
        index, _, side = name[len(schemas.STEP_EVENT_PREFIX) :].partition(".")
        if index.isdigit() and side in schemas.SIDES:
            fields = {"step_index": int(index), "side": side}
    elif name.startswith(schemas.STOP_EVENT_PREFIX):
        fields = {"stop": name[len(schemas.STOP_EVENT_PREFIX) :]}
    elif name == schemas.CAMERA_ENDED_EVENT:
        fields = {"camera_ended": True}
    elif name == schemas.TRIAL_EVENT_NAME:
        fields = _legacy_event_fields(text)
    return Event(stamp_ns, None if level is None else int(level), name, text, **fields)


def _legacy_event_fields(text: str) -> dict[str, Any]:
    """The one fallback on an event's text: logs written before the runner named its aborts,
    steps and the camera's end (all under TRIAL_EVENT_NAME) say them only in the text the
    writer's :func:`nao_lab.log.schemas.abort_event_text` and
    :func:`nao_lab.log.schemas.step_event_text` still write: "abort (reason): message",
    "step N: side foot down", "camera ended: ..."."""
    if text.startswith("abort (") and "): " in text:
        reason, _, message = text[len("abort (") :].partition("): ")
        return {"abort_reason": reason, "abort_message": message}
    if text.startswith("camera ended:"):
        return {"camera_ended": True}
    words = text.split(" ")
    if len(words) == 5 and words[0] == "step" and words[1].endswith(":") and words[1][:-1].isdigit() and words[2] in schemas.SIDES:
        if text == schemas.step_event_text(int(words[1][:-1]), words[2]):
            return {"step_index": int(words[1][:-1]), "side": words[2]}
    return {}
