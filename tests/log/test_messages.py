"""nao-lab's own messages, each declared once (nao_lab/log/messages.py): the schema, the
writer and the reader of a message come from its dataclass and agree with one another and
with what earlier versions logged."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated

import numpy as np
import pytest
from jsonschema import Draft202012Validator, ValidationError
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from nao_lab.errors import LogReadError
from nao_lab.log import messages, schemas
from nao_lab.log.reader import read_log
from nao_lab.log.trial_log import read_trial_log

FORMAT2_LOG = Path(__file__).parent / "data" / "format2_trial.mcap"
STAMP_NS = 1_700_000_000_123_456_789
CORNERS_PX = np.array([[900.0, 500.0], [960.0, 500.0], [960.0, 560.0], [900.0, 560.0]])
#: A torso yawed 0.7 rad, rolled 0.1 and pitched -0.2, at (1, 2, 0.3) m.
TORSO = np.eye(4)
TORSO[:3, :3] = Rotation.from_euler("ZYX", [0.7, -0.2, 0.1]).as_matrix()
TORSO[:3, 3] = [1.0, 2.0, 0.3]
SOLE = np.eye(4)
SOLE[:3, :3] = Rotation.from_euler("z", 0.4).as_matrix()
SOLE[:3, 3] = [0.5, 0.05, 0.0]
CONTACTS = SimpleNamespace(force_left_n=np.array([1.0, -2.0, 40.0]), force_right_n=np.zeros(3), zmp_in_world=np.array([0.02, 0.05]))
WORLD = SimpleNamespace(
    stamp_ns=STAMP_NS,
    stance="left",
    transform_torso_to_world=TORSO,
    transform_left_sole_to_world=SOLE,
    transform_right_sole_to_world=np.eye(4),
    contacts=CONTACTS,
)

#: One message of each declared type, as the writers build them (numpy values, as the runner's).
BUILT = {
    "nao_lab.BaseEstimate": messages.BaseEstimate.build(STAMP_NS, np.array([0.01, -0.002, 0.31]), np.float64(0.05), "left", "vision", 12.5),
    "nao_lab.Phase": messages.Phase.build(STAMP_NS, np.float64(0.012), 0.4, "right", np.int64(3), "time"),
    "nao_lab.ControlStatus": messages.ControlStatus.build(STAMP_NS, np.int64(7), 4, 3e-5, np.bool_(True), -0.1, 0.9, 0, np.array([41.0, 21.5])),
    "nao_lab.ControlOutputs": messages.ControlOutputs.build(STAMP_NS, ("x_b", "y_b"), np.array([0.1, -0.02]), rates=np.array([0.2, 0.0])),
    "nao_lab.ControlError": messages.ControlError.build(STAMP_NS, ("x_b", "y_b"), np.array([3e-3, -4e-3]), 0.103, 0.1),
    "nao_lab.JointTargets": messages.JointTargets.build(STAMP_NS, ("HeadYaw", "LKneePitch"), np.array([0.0, 0.7]), np.array([False, True])),
    "nao_lab.JointStates": messages.JointStates.build(
        SimpleNamespace(stamp_ns=STAMP_NS, names=("HeadYaw", "LKneePitch"), positions_rad=np.array([0.01, 0.69]), temperatures_c=np.array([35.0, 41.0]))
    ),
    "nao_lab.BodySensors": messages.BodySensors.build(
        SimpleNamespace(stamp_ns=STAMP_NS, torso_angles_rad=np.array([0.03, -0.04]), foot_weight_kg=np.array([2.5, 2.75]))
    ),
    "nao_lab.TagDetections": messages.TagDetections.build(
        STAMP_NS,
        [messages.TagDetection.of(np.int64(3), "tag36h11", CORNERS_PX.mean(axis=0), CORNERS_PX, np.float64(80.5), 0)],
        [messages.FootOnFloor("left", 3, np.float64(0.1), 0.05, -0.01)],
        "tracked",
        1.25,
        tick_index=np.int64(40),
    ),
    "nao_lab.GroundTruth": messages.GroundTruth.build(WORLD),
    "nao_lab.RobotCalls": messages.RobotCalls.build(
        STAMP_NS, [SimpleNamespace(stamp_ns=STAMP_NS - 1000, method="ALMotion.setAngles", latency_s=4e-4, ok=True)]
    ),
    "nao_lab.TrialResult": messages.TrialResult.build(STAMP_NS, 1500, 2, 0, 150, 149, None, False, "tags_lost", "no tag for 1.2 s"),
}


def test_every_declared_message_is_a_topic_schema_and_its_schema_is_valid_json_schema() -> None:
    assert set(BUILT) == set(messages.MESSAGES)
    topic_schemas = {spec.schema_name for spec in schemas.TOPICS.values()}
    for name, message_type in messages.MESSAGES.items():
        assert name in topic_schemas
        schema = message_type.json_schema()
        Draft202012Validator.check_schema(schema)
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert schemas.schema_dict(name) == schema  # what the recorder registers with the channel


def test_the_declarations_yield_the_schemas_format_2_logged() -> None:
    """The bytes of a channel's schema change only where the old one was wrong."""
    logged = {channel.schema_name: json.loads(channel.schema_data) for channel in read_log(FORMAT2_LOG, topics=()).channels.values()}
    for name, message_type in messages.MESSAGES.items():
        assert message_type.json_schema() == logged[name], name


@pytest.mark.parametrize("name", sorted(BUILT))
def test_a_built_message_validates_serialises_and_reads_back(name: str) -> None:
    message_type, built = messages.MESSAGES[name], BUILT[name]
    Draft202012Validator(message_type.json_schema()).validate(built)
    assert json.loads(json.dumps(built, allow_nan=False)) == built  # plain JSON types only, no numpy
    read = message_type.from_message(built)
    assert read.to_message() == built
    assert read.stamp_ns == STAMP_NS
    assert built["timestamp"] == {"sec": 1_700_000_000, "nsec": 123_456_789}


def test_the_reader_takes_the_fields_it_declares() -> None:
    estimate = messages.BaseEstimate.from_message(BUILT["nao_lab.BaseEstimate"])
    np.testing.assert_array_equal(estimate.position_m.array(), [0.01, -0.002, 0.31])
    assert (estimate.stance, estimate.mode, estimate.vision_age_ms, estimate.frame_id) == ("left", "vision", 12.5, "world")
    status = messages.ControlStatus.from_message(BUILT["nao_lab.ControlStatus"])
    assert (status.tick_index, status.ik_converged, status.frame_to_command_ms) == (7, True, (41.0, 21.5))
    assert type(status.tick_index) is int and type(status.ik_converged) is bool


def test_the_builders_compute_and_check_what_they_derive() -> None:
    error = BUILT["nao_lab.ControlError"]
    assert error["norm"] == pytest.approx(5e-3, rel=1e-12) and error["x_error_m"] == pytest.approx(3e-3, rel=1e-12)
    sensors = BUILT["nao_lab.BodySensors"]
    assert sensors["tilt_rad"] == pytest.approx(0.05, abs=1e-5)  # small angles: the tilt is their hypotenuse
    no_sensors = SimpleNamespace(stamp_ns=STAMP_NS, torso_angles_rad=None, foot_weight_kg=None)
    assert messages.BodySensors.build(no_sensors) is None
    only_feet = messages.BodySensors.build(SimpleNamespace(stamp_ns=STAMP_NS, torso_angles_rad=None, foot_weight_kg=(1.0, 2.0)))
    assert set(only_feet) == {"timestamp", "left_foot_kg", "right_foot_kg"}  # absent, not null
    no_temperatures = SimpleNamespace(stamp_ns=STAMP_NS, names=("HeadYaw",), positions_rad=[0.0], temperatures_c=None)
    assert "temperatures_c" not in messages.JointStates.build(no_temperatures)
    assert messages.JointTargets.build(STAMP_NS, ("HeadYaw",), [0.1])["clamped"] == [False]
    with pytest.raises(ValueError, match="control outputs: 2 names but 1 values"):
        messages.ControlOutputs.build(STAMP_NS, ("x_b", "y_b"), [0.1])
    with pytest.raises(ValueError, match="control output rates: 1 names but 0 values"):
        messages.ControlOutputs.build(STAMP_NS, ("x_b",), [0.1], rates=[])
    with pytest.raises(ValueError, match="joint targets: 1 names but 2 clamp flags"):
        messages.JointTargets.build(STAMP_NS, ("HeadYaw",), [0.1], [True, False])
    with pytest.raises(ValueError, match="joint temperatures: 1 names but 2 values"):
        messages.JointStates.build(SimpleNamespace(stamp_ns=STAMP_NS, names=("HeadYaw",), positions_rad=[0.0], temperatures_c=[30.0, 31.0]))


def test_poses_and_detections_read_back_as_the_world_they_were_built_of() -> None:
    truth = messages.GroundTruth.from_message(BUILT["nao_lab.GroundTruth"])
    np.testing.assert_allclose(truth.torso.transform(), TORSO, atol=1e-12)
    np.testing.assert_allclose(truth.left_sole.transform(), SOLE, atol=1e-12)
    assert truth.contacts.zmp_m == messages.Vector3(0.02, 0.05, 0.0) and truth.contacts.left_force_n.z == 40.0
    without_zmp = SimpleNamespace(**{**vars(WORLD), "contacts": SimpleNamespace(**{**vars(CONTACTS), "zmp_in_world": None})})
    assert messages.GroundTruth.build(without_zmp)["contacts"]["zmp_m"] is None  # null: no ZMP without a contact
    assert "contacts" not in messages.GroundTruth.build(SimpleNamespace(**{**vars(WORLD), "contacts": None}))
    with pytest.raises(ValueError, match="4x4"):
        messages.Pose.of(np.eye(3))
    detections = messages.TagDetections.from_message(BUILT["nao_lab.TagDetections"])
    assert (detections.tick_index, detections.frame_id, detections.feet) == (40, "camera", (messages.FootOnFloor("left", 3, 0.1, 0.05, -0.01),))
    (tag,) = detections.detections
    assert (tag.center_px, tag.corners_px[2]) == (messages.Point2(930.0, 530.0), messages.Point2(960.0, 560.0))
    assert BUILT["nao_lab.RobotCalls"]["calls"][0]["latency_ms"] == pytest.approx(0.4, rel=1e-12)
    result = BUILT["nao_lab.TrialResult"]
    assert (result["realtime_factor"], result["abort_reason"]) == (None, "tags_lost")  # null, not absent


def test_a_misspelt_joint_is_refused_by_the_schema() -> None:
    with pytest.raises(ValidationError):
        Draft202012Validator(messages.JointTargets.json_schema()).validate({**BUILT["nao_lab.JointTargets"], "names": ["HeadYaw", "LKneePitc"]})


def test_a_missing_field_reads_as_older_logs_lacked_it_or_is_refused() -> None:
    phase = dict(BUILT["nao_lab.Phase"])
    del phase["theta_m"]  # logs before theta was logged
    assert math.isnan(messages.Phase.from_message(phase).theta_m)
    status = dict(BUILT["nao_lab.ControlStatus"])
    del status["frame_to_command_ms"]  # logs before format 2
    assert messages.ControlStatus.from_message(status).frame_to_command_ms == ()
    outputs = dict(BUILT["nao_lab.ControlOutputs"])
    del outputs["names"]  # logs before the names were logged
    assert messages.ControlOutputs.from_message(outputs).names == ()
    del phase["stance"]
    with pytest.raises(KeyError, match="stance"):
        messages.Phase.from_message(phase)


def test_the_schema_refuses_what_the_declaration_does_not_allow() -> None:
    validator = Draft202012Validator(messages.Phase.json_schema())
    for bad in ({"stance": "middle"}, {"step_index": -1}, {"typo_m": 0.0}, {"timestamp": {"sec": 0, "nsec": 10**9}}):
        with pytest.raises(ValidationError):
            validator.validate({**BUILT["nao_lab.Phase"], **bad})


def test_optional_and_nullable_fields() -> None:
    @dataclass(frozen=True)
    class Sample(messages.Message):
        TITLE = "test.Sample"

        stamp_ns: messages.Stamp
        nullable: int | None
        maybe: Annotated[float | None, {"description": "absent when None"}] = None

    schema = Sample.json_schema()
    assert schema["required"] == ["timestamp", "nullable"]
    assert schema["properties"]["maybe"] == {"type": "number", "description": "absent when None"}
    assert schema["properties"]["nullable"] == {"type": ["integer", "null"]}
    assert Sample(5, None).to_message() == {"timestamp": {"sec": 0, "nsec": 5}, "nullable": None}
    assert Sample.from_message({"timestamp": {"sec": 0, "nsec": 5}, "maybe": 2, "nullable": None}) == Sample(5, None, 2.0)


def test_a_field_without_a_json_type_is_refused_when_declared() -> None:
    @dataclass(frozen=True)
    class Bad(messages.Message):
        TITLE = "test.Bad"

        stamp_ns: messages.Stamp
        values: list[float]

    with pytest.raises(TypeError, match="no JSON type"):
        Bad.json_schema()


def test_a_log_whose_schema_lacks_a_field_the_reader_needs_is_refused_as_another_version(tmp_path: Path) -> None:
    old_status = messages.ControlStatus.json_schema()
    del old_status["properties"]["ik_residual"]  # as a version before the field would have written it
    path = tmp_path / "older.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        for topic in (schemas.STATUS_TOPIC, schemas.DESIRED_TOPIC, schemas.ESTIMATE_TOPIC, schemas.PHASE_TOPIC, schemas.EVENTS_TOPIC):
            name = schemas.TOPICS[topic].schema_name
            schema = old_status if topic == schemas.STATUS_TOPIC else json.loads(schemas.SCHEMA_TEXTS[name])
            schema_id = writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
            writer.register_channel(topic, "json", schema_id)
        writer.finish()
    with pytest.raises(LogReadError, match="the nao_lab.ControlStatus schema of /control/status has no field ik_residual"):
        read_trial_log(path).require_trial()
