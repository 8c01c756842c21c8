"""Log format 3: Foxglove's types as protobuf from the official package, round trips of each
through the writer's encoding and an independent decoder, the camera's JPEG stored as the
encoder made it, and a cut format-3 trial log recovered and read."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from nao_lab.cli import main
from nao_lab.dashboard.trials import TrialLibrary
from nao_lab.log import foxglove_protobuf, schemas
from nao_lab.log.reader import decode_image, read_log, validate_log
from nao_lab.log.recorder import Recorder
from nao_lab.log.recover import recover_log
from nao_lab.log.trial_log import read_trial_log

FOXGLOVE_TOPICS = {"/camera/image", "/tf", "/footprints", "/trial/events"}


def _independent_decoder(schema_name: str):
    """mcap-protobuf-support's decoder, built from the schema record's FileDescriptorSet alone."""
    schema = Schema(id=1, name=schema_name, encoding="protobuf", data=foxglove_protobuf.schema_data(schema_name))
    return DecoderFactory().decoder_for("protobuf", schema)


def test_the_foxglove_topics_are_protobuf_and_the_format_is_3() -> None:
    assert schemas.LOG_FORMAT_VERSION == 3
    assert {topic for topic, spec in schemas.TOPICS.items() if spec.is_protobuf} == FOXGLOVE_TOPICS
    for topic, spec in schemas.TOPICS.items():
        expected = ("protobuf", "protobuf") if topic in FOXGLOVE_TOPICS else ("json", "jsonschema")
        assert (spec.message_encoding, spec.schema_encoding) == expected, topic


@pytest.mark.parametrize("topic", ["/tf", "/footprints", "/trial/events"])
def test_each_foxglove_message_round_trips_through_protobuf(topic: str) -> None:
    spec = schemas.TOPICS[topic]
    message = schemas.example_messages(time.time_ns())[topic]
    data = foxglove_protobuf.encode(spec.schema_name, message)
    assert foxglove_protobuf.decode(spec.schema_name, data) == message
    # the same bytes as the official type, filled field by field, and readable by a decoder
    # that knows only the schema record
    independent = _independent_decoder(spec.schema_name)(data)
    assert independent.DESCRIPTOR.full_name == spec.schema_name
    if topic == "/tf":
        first = independent.transforms[0]
        assert (first.parent_frame_id, first.child_frame_id) == ("world", "torso")
        assert first.translation.z == message["transforms"][0]["translation"]["z"]
        assert first.timestamp.seconds == message["transforms"][0]["timestamp"]["sec"]
    elif topic == "/footprints":
        assert [pose.position.y for pose in independent.poses] == [0.05, -0.05]
    else:
        assert (independent.level, independent.message, independent.name) == (2, "tick", "nao_lab.trial")


def test_an_image_round_trips_with_its_bytes_as_they_are() -> None:
    jpeg = bytes(range(256)) * 10
    stamp_ns = 1_766_000_000_123_456_789
    data = foxglove_protobuf.compressed_image(stamp_ns, jpeg, "camera")
    assert len(data) - len(jpeg) < 40  # the bytes, a stamp, a frame name and "jpeg"
    decoded = foxglove_protobuf.decode("foxglove.CompressedImage", data)
    assert decoded == {"timestamp": {"sec": 1_766_000_000, "nsec": 123_456_789}, "frame_id": "camera", "data": jpeg, "format": "jpeg"}
    assert decode_image(decoded) == jpeg
    assert _independent_decoder("foxglove.CompressedImage")(data).data == jpeg


def test_what_protobuf_cannot_hold_is_refused_with_its_field() -> None:
    message = schemas.example_messages(time.time_ns())["/tf"]
    message["transforms"][0]["translation"]["x"] = float("nan")
    with pytest.raises(ValueError, match=r"\$\.transforms\[0\]\.translation\.x: nan is not a finite number"):
        foxglove_protobuf.encode("foxglove.FrameTransforms", message)
    with pytest.raises(ValueError, match="foxglove.Log has no field 'text'"):
        foxglove_protobuf.encode("foxglove.Log", {"text": "hello"})
    with pytest.raises(ValueError, match="not a foxglove.Log"):
        foxglove_protobuf.encode("foxglove.Log", {"message": 12})
    with pytest.raises(ValueError, match="no protobuf type 'nao_lab.Phase'"):
        foxglove_protobuf.encode("nao_lab.Phase", {})
    with pytest.raises(ValueError, match="not a foxglove.CompressedImage"):
        foxglove_protobuf.decode("foxglove.CompressedImage", b"\xff\xff\xff")


def test_the_logged_image_is_the_encoders_jpeg(tmp_path: Path) -> None:
    image = np.random.default_rng(0).integers(0, 255, (1080, 1920, 3), dtype=np.uint8)
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 80])
    assert ok
    jpeg = encoded.tobytes()
    path = tmp_path / "image.mcap"
    stamp_ns = time.time_ns()
    with Recorder(path) as recorder:
        recorder.record_image_jpeg(stamp_ns, encoded, "camera")  # as cv2.imencode returns it
    with open(path, "rb") as stream:
        ((schema, channel, message),) = list(make_reader(stream).iter_messages())
    assert (schema.name, schema.encoding, channel.message_encoding) == ("foxglove.CompressedImage", "protobuf", "protobuf")
    logged = CompressedImage.FromString(message.data)
    assert logged.data == jpeg and logged.format == "jpeg" and logged.frame_id == "camera"
    assert len(message.data) - len(jpeg) < 40  # no base64: the JPEG and a few bytes of fields
    assert decode_image(read_log(path).topic("/camera/image")[0].message) == jpeg


def test_a_cut_format_3_trial_log_recovers_and_reads(trial_log_path: Path, tmp_path: Path) -> None:
    complete = read_trial_log(trial_log_path)
    assert complete.format_version == 3 and len(complete.frames) >= 5
    assert validate_log(trial_log_path).ok
    cut = tmp_path / "cut.mcap"
    data = trial_log_path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    fixed = tmp_path / "fixed.mcap"
    report = recover_log(cut, fixed)
    assert report.truncated and report.message_count > 0
    assert validate_log(fixed).ok
    recovered = read_trial_log(fixed)
    assert recovered.format_version == 3 and not recovered.truncated
    assert 0 < len(recovered.ticks) < len(complete.ticks) and 0 < len(recovered.frames) < len(complete.frames)
    # the kept frames are the complete log's, byte for byte, and the ticks the same rows
    for frame in recovered.frames:
        assert recovered.frame_jpeg(frame) == complete.frame_jpeg(frame)
    np.testing.assert_array_equal(recovered.ticks.desired, complete.ticks.desired[: len(recovered.ticks)])
    assert [e.name for e in recovered.events] == [e.name for e in complete.events[: len(recovered.events)]]
    # the cut file itself reads too, as the same intact records
    assert len(read_trial_log(cut).frames) == len(recovered.frames)


def test_foxglove_sdks_own_messages_read_as_the_logs() -> None:
    """What Foxglove's own SDK (foxglove-sdk) encodes for the same message, the log's reader
    decodes into the dict the builders made, under the same schema name, encoding and fields."""
    fm = pytest.importorskip("foxglove.messages")
    stamp_ns = 1_766_000_000_250_000_000
    examples = schemas.example_messages(stamp_ns)

    def stamp(time_dict: dict) -> object:
        return fm.Timestamp(sec=time_dict["sec"], nsec=time_dict["nsec"])

    def pose(pose_dict: dict) -> object:
        return fm.Pose(position=fm.Vector3(**pose_dict["position"]), orientation=fm.Quaternion(**pose_dict["orientation"]))

    tf, footprints, event = examples["/tf"], examples["/footprints"], examples["/trial/events"]
    sdk = {
        "/tf": fm.FrameTransforms(
            transforms=[
                fm.FrameTransform(
                    timestamp=stamp(t["timestamp"]),
                    parent_frame_id=t["parent_frame_id"],
                    child_frame_id=t["child_frame_id"],
                    translation=fm.Vector3(**t["translation"]),
                    rotation=fm.Quaternion(**t["rotation"]),
                )
                for t in tf["transforms"]
            ]
        ),
        "/footprints": fm.PosesInFrame(timestamp=stamp(footprints["timestamp"]), frame_id=footprints["frame_id"], poses=[pose(p) for p in footprints["poses"]]),
        "/trial/events": fm.Log(timestamp=stamp(event["timestamp"]), level=fm.LogLevel.Info, message=event["message"], name=event["name"], file="", line=0),
    }
    for topic, message in sdk.items():
        spec = schemas.TOPICS[topic]
        schema = message.get_schema()
        assert (schema.name, schema.encoding) == (spec.schema_name, spec.schema_encoding)
        assert foxglove_protobuf.message_fields(schema.data, schema.name) == foxglove_protobuf.message_fields(spec.schema_data, spec.schema_name)
        assert foxglove_protobuf.decode(spec.schema_name, message.encode()) == examples[topic], topic
    image = fm.CompressedImage(timestamp=fm.Timestamp(sec=1_766_000_000, nsec=250_000_000), frame_id="camera", data=b"\xff\xd8jpeg", format="jpeg")
    assert foxglove_protobuf.decode("foxglove.CompressedImage", image.encode()) == foxglove_protobuf.decode(
        "foxglove.CompressedImage", foxglove_protobuf.compressed_image(stamp_ns, b"\xff\xd8jpeg", "camera")
    )


def test_replay_and_the_dashboard_say_they_read_format_3(trial_log_path: Path, tmp_path: Path) -> None:
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        assert main(["replay", str(trial_log_path), "--json"]) == 0
    assert json.loads(stdout.getvalue())["log_format"] == 3
    shutil.copy(trial_log_path, tmp_path / trial_log_path.name)
    library = TrialLibrary(tmp_path)
    (row,) = library.rows()
    assert row["log_format"] == 3 and library.detail(row["name"])["log_format"] == 3
    assert library.frame_jpeg(row["name"], 0)[:2] == b"\xff\xd8"
