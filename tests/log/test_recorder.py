"""The MCAP trial recorder: round trips through mcap's reader, crash safety, bad inputs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from jsonschema import Draft202012Validator
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

import nao_lab
from nao_lab.errors import MessageSchemaError, NaoLabError, RecorderError, UnknownTopicError
from nao_lab.log import foxglove_protobuf, schemas
from nao_lab.log.reader import decode_image, is_truncated, read_log, validate_log
from nao_lab.log.recorder import RECORDER_STATS_METADATA_NAME, Recorder
from nao_lab.math.rotations import quaternion_from_rotation, rotation_from_quaternion

REPO_ROOT = Path(nao_lab.__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def jpeg_bytes() -> bytes:
    """A real JPEG from OpenCV: a gradient with a tag-like square."""
    image = np.tile(np.linspace(0, 255, 320, dtype=np.uint8), (240, 1))
    image[80:160, 120:200] = 0
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 80])
    assert ok
    return encoded.tobytes()


def _now_ns() -> int:
    return time.time_ns()


# ------------------------------------------------------------------------------ round trip


def test_round_trip_through_the_mcap_reader(tmp_path: Path, jpeg_bytes: bytes) -> None:
    path = tmp_path / "trial.mcap"
    metadata = {"config": {"rate_hz": "50", "yaml": "a: 1\n"}, "robot": {"backend": "kinematic"}}
    attachments = [("config.yaml", "application/yaml", b"a: 1\n"), ("gait.yaml", "application/yaml", b"steps: 3\n")]
    start_ns = _now_ns()
    ticks = 20
    examples = schemas.example_messages(start_ns)  # every tick's, at the first tick's stamp
    with Recorder(path, metadata=metadata, attachments=attachments, validate=True) as recorder:
        for tick in range(ticks):
            stamp_ns = start_ns + tick * 20_000_000
            for topic, message in examples.items():
                recorder.record(topic, stamp_ns, message)
            recorder.record_image_jpeg(stamp_ns - 5_000_000, jpeg_bytes, "camera")
    stats = recorder.close()
    n_topics = len(schemas.TOPICS)
    assert stats.messages_written == ticks * n_topics
    assert stats.messages_dropped == 0 and stats.messages_rejected == 0
    assert stats.bytes_written == path.stat().st_size

    # An independent reader: mcap's own.
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == ticks * n_topics
        assert summary.statistics.channel_count == n_topics
        assert summary.statistics.schema_count == len(schemas.SCHEMA_TEXTS)
        assert summary.statistics.attachment_count == 2
        assert summary.statistics.message_start_time == start_ns - 5_000_000
        assert summary.statistics.message_end_time == start_ns + (ticks - 1) * 20_000_000
        for channel in summary.channels.values():
            spec = schemas.TOPICS[channel.topic]
            schema = summary.schemas[channel.schema_id]
            # Foxglove's types as protobuf (log format 3), nao-lab's own as JSON
            expected = ("protobuf", "protobuf") if spec.schema_name.startswith("foxglove.") else ("json", "jsonschema")
            assert (channel.message_encoding, schema.encoding) == expected
            assert schema.name == spec.schema_name
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        assert counts == {topic: ticks for topic in schemas.TOPICS}
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        assert records["config"] == metadata["config"] and records["robot"] == metadata["robot"]
        assert [(a.name, a.media_type, a.data) for a in reader.iter_attachments()] == attachments
        # Every message validates against the schema stored in the file: a JSON one against
        # its JSON Schema, a protobuf one decodes through the FileDescriptorSet in the file
        # (mcap-protobuf-support's decoder) into the dict the builders made.
        protobuf_decoders = DecoderFactory()
        checked = set()
        for schema, channel, message in reader.iter_messages():
            if schema.encoding == "protobuf":
                decoded = protobuf_decoders.decoder_for(channel.message_encoding, schema)(message.data)
                assert decoded.DESCRIPTOR.full_name == schema.name
                if channel.topic in examples:
                    assert foxglove_protobuf.decode(schema.name, decoded.SerializeToString()) == examples[channel.topic]
            else:
                Draft202012Validator(json.loads(schema.data)).validate(json.loads(message.data))
            checked.add(schema.name)
        assert checked == set(schemas.SCHEMA_TEXTS)

    log = read_log(path)
    assert not log.truncated
    images = log.topic("/camera/image")
    assert len(images) == ticks
    # JPEG bytes are stored exactly as given: no re-encoding, no loss.
    assert all(decode_image(m.message) == jpeg_bytes for m in images)
    assert images[0].message["format"] == "jpeg" and images[0].stamp_ns == start_ns - 5_000_000
    assert [m.stamp_ns for m in log.messages] == sorted(m.stamp_ns for m in log.messages)
    assert log.metadata[RECORDER_STATS_METADATA_NAME]["end_reason"] == "closed"
    report = validate_log(path)
    assert report.ok, report.summary()
    assert sum(report.messages_checked.values()) == ticks * n_topics


def test_zstd_compression_round_trips_and_shrinks_json(tmp_path: Path) -> None:
    sizes = {}
    for compression in ("none", "zstd"):
        path = tmp_path / f"{compression}.mcap"
        start_ns = _now_ns()
        with Recorder(path, compression=compression) as recorder:
            for tick in range(200):
                stamp_ns = start_ns + tick * 10_000_000
                recorder.record("/robot/joint_states", stamp_ns, schemas.example_messages(stamp_ns)["/robot/joint_states"])
        sizes[compression] = path.stat().st_size
        log = read_log(path)
        assert len(log.messages) == 200 and validate_log(path).ok
    assert sizes["zstd"] < 0.6 * sizes["none"]


# ------------------------------------------------------------------------------ schemas and builders


# Field layouts of Foxglove's well-known schemas (docs.foxglove.dev, message schemas).
FOXGLOVE_FIELDS = {
    "foxglove.CompressedImage": {"timestamp", "frame_id", "data", "format"},
    "foxglove.FrameTransforms": {"transforms"},
    "foxglove.PosesInFrame": {"timestamp", "frame_id", "poses"},
    "foxglove.Log": {"timestamp", "level", "message", "name", "file", "line"},
}


def test_foxglove_schemas_have_foxglove_names_and_layouts() -> None:
    for name, fields in FOXGLOVE_FIELDS.items():
        schema = schemas.schema_dict(name)
        assert schema["title"] == name
        assert set(schema["properties"]) == fields
        if "timestamp" in fields:
            assert set(schema["properties"]["timestamp"]["properties"]) == {"sec", "nsec"}
    transform = schemas.schema_dict("foxglove.FrameTransforms")["properties"]["transforms"]["items"]
    assert set(transform["properties"]) == {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}
    assert set(transform["properties"]["rotation"]["properties"]) == {"x", "y", "z", "w"}
    pose = schemas.schema_dict("foxglove.PosesInFrame")["properties"]["poses"]["items"]
    assert set(pose["properties"]) == {"position", "orientation"}
    assert schemas.schema_dict("foxglove.CompressedImage")["properties"]["data"]["contentEncoding"] == "base64"
    levels = [entry["const"] for entry in schemas.schema_dict("foxglove.Log")["properties"]["level"]["oneOf"]]
    assert levels == [0, 1, 2, 3, 4, 5]
    for text in schemas.SCHEMA_TEXTS.values():
        Draft202012Validator.check_schema(json.loads(text))


def test_every_topic_has_a_registered_schema_and_examples_validate() -> None:
    stamp_ns = _now_ns()
    examples = schemas.example_messages(stamp_ns)
    assert set(examples) | {schemas.IMAGE_TOPIC} == set(schemas.TOPICS)
    for topic, spec in schemas.TOPICS.items():
        assert spec.schema_name in schemas.SCHEMA_TEXTS
        if topic in examples:
            Draft202012Validator(json.loads(spec.schema_text)).validate(examples[topic])


def test_schemas_refuse_misspelt_fields_and_joint_names() -> None:
    stamp_ns = _now_ns()
    validator = Draft202012Validator(schemas.schema_dict("nao_lab.JointStates"))
    message = schemas.example_messages(stamp_ns)["/robot/joint_states"]
    assert validator.is_valid(message)
    assert not validator.is_valid({**message, "names": ["LeftKnee"] + message["names"][1:]})
    assert not validator.is_valid({**message, "position_rad": message["positions_rad"]})
    log = Draft202012Validator(schemas.schema_dict("foxglove.Log"))
    assert not log.is_valid({**schemas.log_event(stamp_ns, "INFO", "x"), "level": 7})


def test_frame_transform_matches_scipy_on_random_rotations() -> None:
    rng = np.random.default_rng(4)
    rotations = list(Rotation.random(200, random_state=rng)) + [Rotation.from_euler("z", np.pi), Rotation.from_euler("x", np.pi)]
    for rotation in rotations:
        transform = np.eye(4)
        transform[:3, :3] = rotation.as_matrix()
        transform[:3, 3] = rng.normal(size=3)
        message = schemas.frame_transform("world", "torso", 1_700_000_000_123_456_789, transform)
        q = message["rotation"]
        expected = rotation.as_quat()  # scipy: (x, y, z, w); q and -q are the same rotation
        got = np.array([q["x"], q["y"], q["z"], q["w"]])
        assert got[3] >= 0.0
        assert np.allclose(got, expected, atol=1e-12) or np.allclose(got, -expected, atol=1e-12)
        assert np.allclose(rotation_from_quaternion(got), rotation.as_matrix(), atol=1e-12)
        assert np.allclose(quaternion_from_rotation(rotation.as_matrix()), got, atol=0)
        assert np.allclose(schemas.transform_from_pose(schemas.pose(transform)), transform, atol=1e-12)
        t = message["translation"]
        assert [t["x"], t["y"], t["z"]] == list(transform[:3, 3])
        assert message["timestamp"] == {"sec": 1_700_000_000, "nsec": 123_456_789}
    assert schemas.stamp_ns_from_timestamp(schemas.timestamp(1_700_000_000_000_000_001)) == 1_700_000_000_000_000_001


def test_builders_refuse_mismatched_lengths() -> None:
    with pytest.raises(ValueError, match="3 names but 2 values"):
        schemas.joint_targets(_now_ns(), ["HeadYaw", "HeadPitch", "LHipRoll"], np.zeros(2))
    with pytest.raises(ValueError, match="4x4"):
        schemas.frame_transform("world", "torso", _now_ns(), np.eye(3))
    with pytest.raises(ValueError, match="unknown log level"):
        schemas.log_event(_now_ns(), "LOUD", "x")


# ------------------------------------------------------------------------------ bad inputs


def test_bad_inputs_raise_clear_errors(tmp_path: Path, jpeg_bytes: bytes) -> None:
    path = tmp_path / "bad.mcap"
    stamp_ns = _now_ns()
    message = schemas.example_messages(stamp_ns)["/control/phase"]
    with Recorder(path, validate=True) as recorder:
        with pytest.raises(UnknownTopicError, match="/control/phasee.*declared topics are: .*/control/phase") as info:
            recorder.record("/control/phasee", stamp_ns, message)
        assert isinstance(info.value, NaoLabError) and "/control/phase" in info.value.valid
        for bad_stamp in (0, -1, 1_000_000_000, time.monotonic_ns() % 10**12):
            with pytest.raises(RecorderError, match="not a real UTC time"):
                recorder.record("/control/phase", bad_stamp, message)
        with pytest.raises(RecorderError, match="integer number of nanoseconds"):
            recorder.record("/control/phase", float(stamp_ns), message)
        with pytest.raises(MessageSchemaError, match=r"nao_lab.Phase at \$.stance") as schema_info:
            recorder.record("/control/phase", stamp_ns, {**message, "stance": "middle"})
        assert schema_info.value.field == "$.stance"
        with pytest.raises(MessageSchemaError, match="'step_index' is a required property"):
            recorder.record("/control/phase", stamp_ns, {k: v for k, v in message.items() if k != "step_index"})
        with pytest.raises(MessageSchemaError, match="strict JSON"):
            recorder.record("/control/phase", stamp_ns, {**message, "theta_m": float("nan")})
        with pytest.raises(RecorderError, match="not JPEG"):
            recorder.record_image_jpeg(stamp_ns, b"\x89PNG\r\n\x1a\n", "camera")
        recorder.record("/control/phase", stamp_ns, message)
    assert recorder.close().messages_written == 1  # the refused ones never reached the file
    with pytest.raises(RecorderError, match="already exists"):
        Recorder(path)


@pytest.mark.parametrize(
    ("metadata", "attachments", "match"),
    [
        ({"config": {"rate_hz": 50}}, [], "keys and values must be strings"),
        ({"nao_lab.recorder": {"a": "b"}}, [], "reserved"),
        ({}, [("config.yaml", "application/yaml", "a: 1")], "data must be bytes"),
        ({}, [("config.yaml", b"a: 1")], r"\(name, media_type, bytes\) triples"),
    ],
)
def test_bad_metadata_and_attachments_are_refused(tmp_path: Path, metadata, attachments, match) -> None:
    with pytest.raises(RecorderError, match=match):
        Recorder(tmp_path / "m.mcap", metadata=metadata, attachments=attachments)
    assert not (tmp_path / "m.mcap").exists()


def test_without_validation_unserialisable_messages_are_counted_not_written(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    stamp_ns = _now_ns()
    message = schemas.example_messages(stamp_ns)["/control/phase"]
    with Recorder(path) as recorder:
        recorder.record("/control/phase", stamp_ns, {**message, "theta_m": float("nan")})
        recorder.record("/control/phase", stamp_ns, {**message, "step_index": np.int64(3)})
        recorder.record("/control/phase", stamp_ns, message)
    stats = recorder.close()
    assert (stats.messages_written, stats.messages_rejected) == (1, 2)
    assert stats.first_rejection.startswith("/control/phase: ValueError: Out of range float values")
    assert validate_log(path).ok


def test_close_is_idempotent_and_record_after_close_fails(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path / "c.mcap")
    stamp_ns = _now_ns()
    recorder.record("/trial/events", stamp_ns, schemas.log_event(stamp_ns, "INFO", "start"))
    first = recorder.close()
    assert recorder.close() == first and first.messages_written == 1
    with pytest.raises(RecorderError, match="closed"):
        recorder.record("/trial/events", stamp_ns, schemas.log_event(stamp_ns, "INFO", "late"))
    with recorder:
        pass  # exiting a closed recorder's context is harmless too


def test_caller_mutating_a_message_after_record_does_not_change_the_log(tmp_path: Path) -> None:
    path = tmp_path / "copy.mcap"
    stamp_ns = _now_ns()
    message = schemas.example_messages(stamp_ns)["/control/phase"]
    with Recorder(path) as recorder:
        recorder.record("/control/phase", stamp_ns, message)
        message["step_index"] = 99
    assert read_log(path).messages[0].message["step_index"] == 3


def test_a_full_queue_drops_and_counts_instead_of_blocking(tmp_path: Path) -> None:
    path = tmp_path / "drop.mcap"
    stamp_ns = _now_ns()
    message = schemas.example_messages(stamp_ns)["/robot/joint_states"]
    with Recorder(path, queue_max_messages=2) as recorder:
        for _ in range(2000):
            recorder.record("/robot/joint_states", stamp_ns, message)
    stats = recorder.close()
    assert stats.messages_dropped > 0
    assert stats.messages_written + stats.messages_dropped == 2000
    assert len(read_log(path).messages) == stats.messages_written


# ------------------------------------------------------------------------------ writer failures


@pytest.mark.parametrize("where", ["missing_dir", "file_as_dir"])
def test_writer_that_cannot_create_the_file_raises_on_the_caller_side(tmp_path: Path, where: str) -> None:
    if where == "missing_dir":
        path = tmp_path / "no" / "such" / "dir" / "t.mcap"
        reason = "No such file or directory"
    else:
        (tmp_path / "plain_file").write_text("x")
        path = tmp_path / "plain_file" / "t.mcap"
        reason = "Not a directory"
    with pytest.raises(RecorderError, match=f"could not start: cannot create the log file: .*{reason}") as info:
        Recorder(path)
    assert info.value.path == path


def test_writer_death_mid_trial_surfaces_on_record(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path / "dead.mcap")
    stamp_ns = _now_ns()
    message = schemas.example_messages(stamp_ns)["/control/status"]
    os.kill(recorder.writer_pid, signal.SIGKILL)
    deadline = time.monotonic() + 5.0
    with pytest.raises(RecorderError, match="writer") as info:
        while time.monotonic() < deadline:
            recorder.record("/control/status", _now_ns(), message)
            time.sleep(0.01)
    assert "exited" in str(info.value) or "does not take messages" in str(info.value)
    recorder.close()  # already reported: close finishes quietly
    assert recorder.close().end_reason == "failed"


def test_writer_ignores_sigint_and_finishes_on_sigterm(tmp_path: Path) -> None:
    path = tmp_path / "signals.mcap"
    recorder = Recorder(path)
    stamp_ns = _now_ns()
    message = schemas.example_messages(stamp_ns)["/control/status"]
    recorder.record("/control/status", stamp_ns, message)
    os.kill(recorder.writer_pid, signal.SIGINT)  # Ctrl-C hits the whole process group
    time.sleep(0.2)
    recorder.record("/control/status", stamp_ns + 1, message)
    time.sleep(0.2)
    os.kill(recorder.writer_pid, signal.SIGTERM)
    deadline = time.monotonic() + 10.0
    while is_truncated(path) and time.monotonic() < deadline:
        time.sleep(0.05)
    log = read_log(path)
    assert not log.truncated and len(log.messages) == 2
    assert log.metadata[RECORDER_STATS_METADATA_NAME]["end_reason"] == "terminated"
    with pytest.raises(RecorderError):
        recorder.close()


# ------------------------------------------------------------------------------ crash safety

_TRIAL_SCRIPT = textwrap.dedent(
    """
    import sys, time
    import cv2, numpy as np
    from nao_lab.log import schemas
    from nao_lab.log.recorder import Recorder

    if __name__ == "__main__":
        image = np.random.default_rng(0).integers(0, 255, (360, 640), dtype=np.uint8)
        jpeg = cv2.imencode(".jpg", image)[1].tobytes()
        recorder = Recorder(sys.argv[1], metadata={"config": {"rate_hz": "50"}})
        print(recorder.writer_pid, flush=True)
        period_ns = 20_000_000
        deadline = time.monotonic_ns()
        while True:
            deadline += period_ns
            time.sleep(max(0.0, (deadline - time.monotonic_ns()) / 1e9))
            stamp_ns = time.time_ns()
            for topic, message in schemas.example_messages(stamp_ns).items():
                recorder.record(topic, stamp_ns, message)
            recorder.record_image_jpeg(stamp_ns, jpeg, "camera")
    """
)


def _start_trial(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    script = tmp_path / "trial.py"
    script.write_text(_TRIAL_SCRIPT)
    path = tmp_path / "crash.mcap"
    env = {**os.environ, "PYTHONPATH": f"{REPO_ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    process = subprocess.Popen([sys.executable, str(script), str(path)], stdout=subprocess.PIPE, env=env, start_new_session=True, text=True)
    writer_pid = process.stdout.readline().strip()  # the recorder is up
    assert writer_pid.isdigit(), "the trial script did not start"
    return process, path


def test_sigkill_of_the_whole_trial_keeps_all_but_the_last_second(tmp_path: Path) -> None:
    process, path = _start_trial(tmp_path)
    try:
        time.sleep(2.0)
        kill_ns = time.time_ns()
        os.killpg(process.pid, signal.SIGKILL)  # the trial and its writer process together
    finally:
        process.wait(timeout=10)
    log = read_log(path)
    assert log.truncated
    assert log.metadata["config"] == {"rate_hz": "50"}
    assert log.last_stamp_ns is not None
    lost_s = (kill_ns - log.last_stamp_ns) / 1e9
    assert 0.0 <= lost_s <= 1.0, f"lost {lost_s:.3f} s of data"
    assert len(log.topic("/control/status")) >= 25  # at least half of the ~2 s at 50 Hz survived
    report = validate_log(path)
    assert report.ok and report.truncated, report.summary()


def test_writer_finishes_the_file_when_only_the_trial_process_dies(tmp_path: Path) -> None:
    process, path = _start_trial(tmp_path)
    try:
        time.sleep(1.5)
        kill_ns = time.time_ns()
        os.kill(process.pid, signal.SIGKILL)  # the trial only: its writer must notice
    finally:
        process.wait(timeout=10)
    deadline = time.monotonic() + 20.0
    while is_truncated(path) and time.monotonic() < deadline:
        time.sleep(0.1)
    log = read_log(path)
    assert not log.truncated, "the writer did not finish the file after its parent died"
    assert log.metadata[RECORDER_STATS_METADATA_NAME]["end_reason"] == "parent_died"
    assert 0.0 <= (kill_ns - log.last_stamp_ns) / 1e9 <= 1.0
    assert validate_log(path).ok


# ------------------------------------------------------------------------------ bench entry point


def test_measure_recorder_cost_accounts_for_every_tick_and_message(tmp_path: Path) -> None:
    from nao_lab.log.bench import measure_recorder_cost

    report = measure_recorder_cost(tmp_path, duration_s=1.0, rate_hz=50.0, segment_s=0.2)
    assert report.ticks_on + report.ticks_off == 50
    assert report.ticks_on == 20 and report.ticks_off == 30  # segments alternate off, on, off, ...
    assert report.messages_per_tick == len(schemas.TOPICS)
    assert report.messages_written + report.messages_dropped == report.ticks_on * report.messages_per_tick
    assert 150_000 < report.image_bytes < 300_000  # the synthetic 1080p frame is lab-sized
    assert 0 <= report.record_p50_ms <= report.record_p99_ms
    assert report.lateness_on_p50_ms <= report.lateness_on_p99_ms <= report.lateness_on_max_ms
    assert list(tmp_path.iterdir()) == []  # the benchmark log is removed


@pytest.mark.parametrize("wait", [True, False])
def test_a_full_queue_waits_in_simulated_time_and_drops_in_a_live_loop(tmp_path: Path, wait: bool) -> None:
    stamp_ns = time.time_ns()
    message = schemas.example_messages(stamp_ns)["/robot/joint_states"]
    path = tmp_path / "burst.mcap"
    with Recorder(path, queue_max_messages=2) as recorder:
        recorder.wait_when_full = wait
        for k in range(3000):  # a burst far faster than one message per writer turn
            recorder.record("/robot/joint_states", stamp_ns + k, message)
        dropped = recorder.messages_dropped
    written = sum(1 for m in read_log(path).messages if m.topic == "/robot/joint_states")
    assert written + dropped == 3000
    if wait:
        assert dropped == 0
    else:
        assert dropped > 0  # the loop never waited: what the writer could not take is counted
