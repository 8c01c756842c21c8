"""Topics of a trial log, their schemas, and the builders of their messages.

Where Foxglove has a well-known type for the data, the log uses it: the official protobuf
type (``foxglove-schemas-protobuf``, MCAP message and schema encoding ``protobuf``, see
:mod:`nao_lab.log.foxglove_protobuf`), so Foxglove and Lichtblick show images, transforms,
footprints and events without configuration, and a camera frame is its JPEG bytes. nao-lab's
own messages are JSON (message encoding ``json``) with a JSON Schema (``jsonschema``). Log
format 2 wrote every channel as JSON, Foxglove's types under their JSON Schemas (which stay
here: the live view over Foxglove's WebSocket protocol still sends JSON, and format 2's logs
validate against them):

========================  ==========================  =========================================
topic                     schema                      content
========================  ==========================  =========================================
/camera/image             foxglove.CompressedImage    JPEG frames as captured (raw bytes)
/tf                       foxglove.FrameTransforms    world -> torso, world -> soles
/footprints               foxglove.PosesInFrame       sole poses on the floor
/trial/events             foxglove.Log                starts, aborts, faults, safe stops
/vision/detections        nao_lab.TagDetections       tags in the image, feet on the floor
/estimate/base            nao_lab.BaseEstimate        p_b from vision and kinematics
/control/desired          nao_lab.ControlOutputs      h_d (and its rate)
/control/actual           nao_lab.ControlOutputs      h_c at the measured joint angles
/control/error            nao_lab.ControlError        h_d - h_c, and x_b - x_d
/control/phase            nao_lab.Phase               theta, s, stance, step index
/robot/joint_targets      nao_lab.JointTargets        q_d sent to the robot [rad]
/robot/joint_states       nao_lab.JointStates         measured joint angles [rad], motor temps
/robot/body_sensors       nao_lab.BodySensors         inertial unit angles, foot pressure [kg]
/control/status           nao_lab.ControlStatus       IK iterations and residual, tick timing
/sim/ground_truth         nao_lab.GroundTruth         true poses (simulated robots only)
/trial/result             nao_lab.TrialResult         the run's counters, once at its end
========================  ==========================  =========================================

A replay re-runs a trial from its log alone (``nao-lab replay --rerun``): every tick's joint
reading (/robot/joint_states, stamped as the tick's estimate), its foot pressure
(/robot/body_sensors), the frames it used (/vision/detections with its ``tick_index``) and its
deadline (/control/status) are inputs enough. :data:`LOG_FORMAT_VERSION` counts changes of
that contract; a log records it in its ``nao_lab.recorder`` metadata.

:data:`TOPICS` is the one place where topics are declared, each under a constant
(``STATUS_TOPIC``, ...) that the writers and the readers name. Times inside messages follow
Foxglove's ``{sec, nsec}`` layout; joint names are NAOqi names and angles are radians.

nao-lab's own messages (``nao_lab.*``) are each declared once, as a dataclass in
:mod:`nao_lab.log.messages`, from which their JSON Schema here, their builders here
(``schemas.phase`` is ``messages.Phase.build``, ...) and the read model's parsing come.
Foxglove's types keep their JSON Schemas and JSON builders below (the live view's layout).

The builders turn arrays and dataclasses into message dicts, so the trial runner never writes
a dict layout by hand. They do no I/O; numpy values become plain floats and ints so that the
dicts serialise as JSON.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from nao_lab.log import foxglove_protobuf, messages
from nao_lab.math.rotations import tilt_from_roll_pitch
from nao_lab.naoqi.names import BODY_NAMES

#: Message encoding of the channels of nao-lab's own messages (and of format 2's every channel).
MESSAGE_ENCODING = "json"
#: Schema encoding of their schemas.
SCHEMA_ENCODING = "jsonschema"

#: NAOqi body joint names (``ALMotion.getBodyNames("Body")``): the only names a joint message
#: may carry. The schema lists them so that a log cannot hold a misspelt joint.
NAOQI_JOINT_NAMES: tuple[str, ...] = BODY_NAMES

#: foxglove.Log levels.
LOG_LEVELS: Mapping[str, int] = MappingProxyType({"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5})

SIDES = messages.SIDES


# ---------------------------------------------------------------------------------------------
# Schema pieces. Foxglove's JSON schemas leave every field optional; ours mark them required and
# forbid unknown fields, which keeps Foxglove's layout and lets validation catch a typo.


def _time_schema(description: str) -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
        "required": ["sec", "nsec"],
        "additionalProperties": False,
    }


def _vector3_schema(description: str) -> dict[str, Any]:
    return {**messages.Vector3.object_schema(), "description": description}


def _quaternion_schema(description: str) -> dict[str, Any]:
    return {**messages.Quaternion.object_schema(), "description": description}


def _pose_schema(description: str) -> dict[str, Any]:
    return {**messages.Pose.object_schema(), "description": description}


def _object(title: str, description: str, properties: dict[str, Any], optional: Iterable[str] = ()) -> dict[str, Any]:
    optional = set(optional)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": [name for name in properties if name not in optional],
        "additionalProperties": False,
    }


def _frame_transform_schema() -> dict[str, Any]:
    return {
        "title": "foxglove.FrameTransform",
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _time_schema("Timestamp of transform"),
            "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
            "child_frame_id": {"type": "string", "description": "Name of the child frame"},
            "translation": _vector3_schema("Translation component of the transform [m]"),
            "rotation": _quaternion_schema("Rotation component of the transform"),
        },
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
        "additionalProperties": False,
    }


def _build_schemas() -> dict[str, dict[str, Any]]:
    compressed_image = _object(
        "foxglove.CompressedImage",
        "A compressed image",
        {
            "timestamp": _time_schema("Timestamp of image (its capture time)"),
            "frame_id": {"type": "string", "description": "Frame of reference for the image"},
            "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
            "format": {"type": "string", "description": "Image format (jpeg, png, webp)"},
        },
    )
    frame_transforms = _object(
        "foxglove.FrameTransforms",
        "An array of FrameTransform messages",
        {"transforms": {"type": "array", "items": _frame_transform_schema(), "description": "Array of transforms"}},
    )
    poses_in_frame = _object(
        "foxglove.PosesInFrame",
        "An array of timestamped poses for an object or reference frame in 3D space",
        {
            "timestamp": _time_schema("Timestamp of pose"),
            "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
            "poses": {"type": "array", "items": _pose_schema("A pose"), "description": "Poses in 3D space"},
        },
    )
    log = _object(
        "foxglove.Log",
        "A log message",
        {
            "timestamp": _time_schema("Timestamp of log message"),
            "level": {
                "title": "foxglove.LogLevel",
                "description": "Log level",
                "oneOf": [{"title": name, "const": value} for name, value in LOG_LEVELS.items()],
            },
            "message": {"type": "string", "description": "Log message"},
            "name": {"type": "string", "description": "Process or node name"},
            "file": {"type": "string", "description": "Filename"},
            "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
        },
    )
    schemas = [
        compressed_image,
        frame_transforms,
        poses_in_frame,
        log,
    ]
    schemas += [message.json_schema() for message in messages.MESSAGES.values()]
    return {schema["title"]: schema for schema in schemas}


def _canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


#: Schema name -> JSON Schema text (canonical JSON). Text keeps the table immutable; parse it
#: with :func:`schema_dict`.
SCHEMA_TEXTS: Mapping[str, str] = MappingProxyType({name: _canonical_json(schema) for name, schema in _build_schemas().items()})


@dataclass(frozen=True)
class TopicSpec:
    """One channel of a trial log.

    Attributes:
        topic: MCAP topic.
        schema_name: Name of its schema (a key of :data:`SCHEMA_TEXTS`).
        description: What the topic holds.
    """

    topic: str
    schema_name: str
    description: str

    @property
    def schema_text(self) -> str:
        """The JSON Schema of the topic, as canonical JSON text (of a Foxglove type: its JSON
        layout, which the live view sends and format 2 logged)."""
        return SCHEMA_TEXTS[self.schema_name]

    @property
    def is_protobuf(self) -> bool:
        """Whether the log writes the topic as protobuf: Foxglove's types, from log format 3."""
        return self.schema_name in foxglove_protobuf.PROTOBUF_TYPES

    @property
    def message_encoding(self) -> str:
        """The MCAP message encoding of its channel."""
        return foxglove_protobuf.MESSAGE_ENCODING if self.is_protobuf else MESSAGE_ENCODING

    @property
    def schema_encoding(self) -> str:
        """The MCAP schema encoding of its schema."""
        return foxglove_protobuf.SCHEMA_ENCODING if self.is_protobuf else SCHEMA_ENCODING

    @property
    def schema_data(self) -> bytes:
        """Its schema record's data: the type's FileDescriptorSet, or the JSON Schema's text."""
        return foxglove_protobuf.schema_data(self.schema_name) if self.is_protobuf else self.schema_text.encode("utf-8")

    def encode(self, message: Mapping[str, Any]) -> bytes:
        """A message's bytes as the log writes them and the live Foxglove view sends them
        (:func:`nao_lab.log.foxglove_protobuf.encode_for_channel`).

        Raises:
            ValueError: The message is not of the topic's type, or not strict JSON.
            TypeError: A value JSON cannot hold.
        """
        return foxglove_protobuf.encode_for_channel(self.message_encoding, self.schema_name, message)


IMAGE_TOPIC = "/camera/image"
TF_TOPIC = "/tf"
FOOTPRINTS_TOPIC = "/footprints"
EVENTS_TOPIC = "/trial/events"
#: The name (foxglove.Log ``name``) of the runner's own events on /trial/events.
TRIAL_EVENT_NAME = "nao_lab.trial"
#: An abort's event is named this prefix plus its reason ("nao_lab.trial.abort.tags_lost"),
#: so that a reader takes the reason from the name, never from the text. Older logs name it
#: TRIAL_EVENT_NAME; their text, "abort (reason): message", is all they say.
ABORT_EVENT_PREFIX = "nao_lab.trial.abort."
#: The runner's event when a recorded camera ran out of frames (older logs: TRIAL_EVENT_NAME
#: and a text that begins "camera ended:").
CAMERA_ENDED_EVENT = "nao_lab.trial.camera_ended"
#: The runner's events of the camera check (nao_lab.vision.camera_check): the markers' drift
#: passed the warning (WARNING, once per episode), came back under it (INFO), or the pose was
#: re-solved live (WARNING, vision.recalibrate_live); the first check of a trial (INFO) says
#: what a static camera reads. Its stop is an abort (camera_moved).
CAMERA_CHECK_EVENT = "nao_lab.trial.camera_check"


def abort_event_text(reason: str, message: str) -> str:
    """The text of an abort's event: what Foxglove shows, and older logs' only record."""
    return f"abort ({reason}): {message}"


#: A step's event is named this prefix, the step's index and the foot that landed
#: ("nao_lab.trial.step.3.left"), so that a reader takes them from the name, never from the
#: text. Older logs name it TRIAL_EVENT_NAME; their text, "step 3: left foot down", is all they say.
STEP_EVENT_PREFIX = "nao_lab.trial.step."
#: A safe stop's event is named this prefix and how it ended: "confirmed", "failed" or "unknown".
STOP_EVENT_PREFIX = "nao_lab.trial.stop."


def step_event_name(step_index: int, side: str) -> str:
    """The name of the event of step ``step_index``, ``side``'s foot down."""
    return f"{STEP_EVENT_PREFIX}{int(step_index)}.{side}"


def step_event_text(step_index: int, side: str) -> str:
    """The text of a step's event: what Foxglove shows, and older logs' only record."""
    return f"step {int(step_index)}: {side} foot down"


DETECTIONS_TOPIC = "/vision/detections"
ESTIMATE_TOPIC = "/estimate/base"
DESIRED_TOPIC = "/control/desired"
ACTUAL_TOPIC = "/control/actual"
ERROR_TOPIC = "/control/error"
PHASE_TOPIC = "/control/phase"
JOINT_TARGETS_TOPIC = "/robot/joint_targets"
JOINT_STATES_TOPIC = "/robot/joint_states"
STATUS_TOPIC = "/control/status"
TRUTH_TOPIC = "/sim/ground_truth"
CALLS_TOPIC = "/robot/calls"
BODY_SENSORS_TOPIC = "/robot/body_sensors"
RESULT_TOPIC = "/trial/result"
#: Version of what a trial log holds for a replay (see the module's docstring): 2 adds the
#: ticks' frames (``tick_index``), their frame-to-command times and /trial/result; 3 writes
#: Foxglove's types as protobuf (the camera's JPEG as raw bytes), the same fields as before.
LOG_FORMAT_VERSION = 3

#: Every topic a trial log may hold, declared once.
TOPICS: Mapping[str, TopicSpec] = MappingProxyType(
    {
        spec.topic: spec
        for spec in (
            TopicSpec(IMAGE_TOPIC, "foxglove.CompressedImage", "camera frames, JPEG as captured"),
            TopicSpec(TF_TOPIC, "foxglove.FrameTransforms", "world -> torso and world -> soles"),
            TopicSpec(FOOTPRINTS_TOPIC, "foxglove.PosesInFrame", "sole poses on the floor"),
            TopicSpec(EVENTS_TOPIC, "foxglove.Log", "trial events: start, aborts, faults, safe stop"),
            TopicSpec(DETECTIONS_TOPIC, "nao_lab.TagDetections", "tag detections and sole poses"),
            TopicSpec(ESTIMATE_TOPIC, "nao_lab.BaseEstimate", "base position estimate p_b"),
            TopicSpec(DESIRED_TOPIC, "nao_lab.ControlOutputs", "desired outputs h_d"),
            TopicSpec(ACTUAL_TOPIC, "nao_lab.ControlOutputs", "actual outputs h_c"),
            TopicSpec(ERROR_TOPIC, "nao_lab.ControlError", "output error and x_b - x_d"),
            TopicSpec(PHASE_TOPIC, "nao_lab.Phase", "theta, s, stance, step index"),
            TopicSpec(JOINT_TARGETS_TOPIC, "nao_lab.JointTargets", "joint targets q_d [rad]"),
            TopicSpec(JOINT_STATES_TOPIC, "nao_lab.JointStates", "measured joint angles [rad]"),
            TopicSpec(STATUS_TOPIC, "nao_lab.ControlStatus", "IK effort and tick timing"),
            TopicSpec(TRUTH_TOPIC, "nao_lab.GroundTruth", "true poses, simulation only"),
            TopicSpec(CALLS_TOPIC, "nao_lab.RobotCalls", "robot SDK calls and their latency (NAOqi)"),
            TopicSpec(BODY_SENSORS_TOPIC, "nao_lab.BodySensors", "inertial unit angles and foot pressure totals"),
            TopicSpec(RESULT_TOPIC, "nao_lab.TrialResult", "the run's counters, once at its end"),
        )
    }
)


def schema_dict(schema_name: str) -> dict[str, Any]:
    """A fresh parsed copy of the JSON Schema ``schema_name``.

    Raises:
        KeyError: When no such schema exists.
    """
    return json.loads(SCHEMA_TEXTS[schema_name])


# ---------------------------------------------------------------------------------------------
# Builders (pure). Those of nao-lab's messages declared in nao_lab.log.messages are theirs.

timestamp = messages.timestamp
stamp_ns_from_timestamp = messages.stamp_ns_from_timestamp
base_estimate = messages.BaseEstimate.build
phase = messages.Phase.build
control_status = messages.ControlStatus.build
control_outputs = messages.ControlOutputs.build
control_error = messages.ControlError.build
joint_targets = messages.JointTargets.build
joint_states = messages.JointStates.build
body_sensors = messages.BodySensors.build
tag_detection = messages.TagDetection.of
foot_on_floor = messages.FootOnFloor
tag_detections = messages.TagDetections.build
ground_truth = messages.GroundTruth.build
robot_calls = messages.RobotCalls.build
trial_result = messages.TrialResult.build


def vector3(values: Sequence[float] | np.ndarray) -> dict[str, float]:
    """foxglove.Vector3 of a 3-vector."""
    return messages.Vector3.of(values).to_message()


def quaternion(rotation: np.ndarray) -> dict[str, float]:
    """foxglove.Quaternion ``{x, y, z, w}`` (unit, w >= 0) of a 3x3 rotation matrix."""
    return messages.Quaternion.of(rotation).to_message()


def pose(transform_4x4: np.ndarray) -> dict[str, dict[str, float]]:
    """foxglove.Pose of a 4x4 homogeneous transform (translation [m], rotation)."""
    return messages.Pose.of(transform_4x4).to_message()


def transform_from_pose(pose_dict: Mapping[str, Mapping[str, float]]) -> np.ndarray:
    """4x4 homogeneous transform of a foxglove.Pose (its quaternion normalised first)."""
    return messages.Pose.from_message(pose_dict).transform()


def frame_transform(parent: str, child: str, stamp_ns: int, transform_4x4: np.ndarray) -> dict[str, Any]:
    """foxglove.FrameTransform: the pose of frame ``child`` in frame ``parent``.

    Args:
        parent: Parent frame name, e.g. "world".
        child: Child frame name, e.g. "torso".
        stamp_ns: Time of the transform [ns].
        transform_4x4: Homogeneous transform child -> parent (``transform_child_to_parent``).
    """
    child_pose = messages.Pose.of(transform_4x4)
    return {
        "timestamp": timestamp(stamp_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": child_pose.position.to_message(),
        "rotation": child_pose.orientation.to_message(),
    }


def frame_transforms(transforms: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """foxglove.FrameTransforms of several :func:`frame_transform` dicts."""
    return {"transforms": [dict(t) for t in transforms]}


def poses_in_frame(frame_id: str, stamp_ns: int, transforms_4x4: Iterable[np.ndarray]) -> dict[str, Any]:
    """foxglove.PosesInFrame: several poses (e.g. both soles) in frame ``frame_id``."""
    return {"timestamp": timestamp(stamp_ns), "frame_id": frame_id, "poses": [pose(t) for t in transforms_4x4]}


def log_event(stamp_ns: int, level: str, message: str, name: str = "nao_lab.trial", file: str = "", line: int = 0) -> dict[str, Any]:
    """foxglove.Log of a trial event.

    Args:
        stamp_ns: Time of the event [ns].
        level: One of :data:`LOG_LEVELS` ("INFO", "WARNING", "ERROR", ...).
        message: Human-readable event, e.g. "abort: tag lost for 1.2 s".
        name: Emitting component.
        file: Source file, if known.
        line: Source line, if known.

    Raises:
        ValueError: For an unknown level.
    """
    if level not in LOG_LEVELS:
        raise ValueError(f"unknown log level {level!r}; valid: {', '.join(LOG_LEVELS)}")
    return {
        "timestamp": timestamp(stamp_ns),
        "level": LOG_LEVELS[level],
        "message": str(message),
        "name": str(name),
        "file": str(file),
        "line": int(line),
    }


def compressed_image(stamp_ns: int, image_bytes: bytes, frame_id: str, image_format: str = "jpeg") -> dict[str, Any]:
    """foxglove.CompressedImage in its JSON layout, ``image_bytes`` base64-encoded (the live
    view's, and format 2's; the log writes :func:`nao_lab.log.foxglove_protobuf.compressed_image`)."""
    return {
        "timestamp": timestamp(stamp_ns),
        "frame_id": frame_id,
        "data": base64.b64encode(image_bytes).decode("ascii"),
        "format": image_format,
    }


def world_transforms(world_state: Any, frame_id: str = "world") -> dict[str, Any]:
    """foxglove.FrameTransforms world -> torso, world -> left_sole, world -> right_sole of a WorldState."""
    stamp_ns = world_state.stamp_ns
    return frame_transforms(
        [
            frame_transform(frame_id, "torso", stamp_ns, world_state.transform_torso_to_world),
            frame_transform(frame_id, "left_sole", stamp_ns, world_state.transform_left_sole_to_world),
            frame_transform(frame_id, "right_sole", stamp_ns, world_state.transform_right_sole_to_world),
        ]
    )


def example_messages(stamp_ns: int) -> dict[str, dict[str, Any]]:
    """One plausible, schema-valid message for every topic of :data:`TOPICS` except the image.

    The shapes are those of a real tick (24 joints, 23 outputs, 3 transforms, 2 tags), so the
    messages serve as a realistic load for recorder benchmarks and as fixtures for log tools.

    Args:
        stamp_ns: Stamp of every message [ns since the UTC epoch].
    """
    joints = tuple(name for name in NAOQI_JOINT_NAMES if not name.endswith("Hand"))
    output_names = [f"h_{index}" for index in range(23)]
    angles = np.linspace(-0.5, 0.5, len(joints))
    outputs = np.linspace(-0.1, 0.3, len(output_names))
    torso = np.eye(4)
    torso[:3, 3] = [0.01, 0.0, 0.31]
    left = np.eye(4)
    left[:3, 3] = [0.0, 0.05, 0.0]
    right = np.eye(4)
    right[:3, 3] = [0.03, -0.05, 0.0]
    corners = np.array([[900.0, 500.0], [960.0, 500.0], [960.0, 560.0], [900.0, 560.0]])
    return {
        TF_TOPIC: frame_transforms(
            [
                frame_transform("world", "torso", stamp_ns, torso),
                frame_transform("world", "left_sole", stamp_ns, left),
                frame_transform("world", "right_sole", stamp_ns, right),
            ]
        ),
        FOOTPRINTS_TOPIC: poses_in_frame("world", stamp_ns, [left, right]),
        EVENTS_TOPIC: log_event(stamp_ns, "INFO", "tick"),
        DETECTIONS_TOPIC: tag_detections(
            stamp_ns,
            [tag_detection(tag_id, "tag36h11", corners.mean(axis=0), corners + 200 * tag_id, 80.0, 0) for tag_id in (0, 1)],
            [foot_on_floor("left", 0, 0.0, 0.05, 0.0), foot_on_floor("right", 1, 0.03, -0.05, 0.0)],
            mode="tracked",
            processing_ms=1.0,
        ),
        ESTIMATE_TOPIC: base_estimate(stamp_ns, torso[:3, 3], 0.0, "left", "vision", 12.0),
        DESIRED_TOPIC: control_outputs(stamp_ns, output_names, outputs, rates=outputs * 0.1),
        ACTUAL_TOPIC: control_outputs(stamp_ns, output_names, outputs + 1e-3),
        ERROR_TOPIC: control_error(stamp_ns, output_names, np.full(len(output_names), -1e-3), 0.010, 0.012),
        PHASE_TOPIC: phase(stamp_ns, 0.01, 0.4, "left", 3),
        JOINT_TARGETS_TOPIC: joint_targets(stamp_ns, joints, angles),
        JOINT_STATES_TOPIC: messages.JointStates(stamp_ns, joints, angles).to_message(),
        STATUS_TOPIC: control_status(stamp_ns, 7, 4, 3e-5, True, 0.1, 0.9, 0),
        TRUTH_TOPIC: messages.GroundTruth(stamp_ns, "left", messages.Pose.of(torso), messages.Pose.of(left), messages.Pose.of(right)).to_message(),
        CALLS_TOPIC: messages.RobotCalls(stamp_ns, (messages.RobotCall("ALMotion.setAngles", stamp_ns, 0.4, True),)).to_message(),
        BODY_SENSORS_TOPIC: messages.BodySensors(stamp_ns, 0.01, -0.02, tilt_from_roll_pitch(0.01, -0.02), 5.1, 0.3).to_message(),
        RESULT_TOPIC: trial_result(stamp_ns, 1500, 0, 0, 900, 898, 1.0, False, None, None),
    }
