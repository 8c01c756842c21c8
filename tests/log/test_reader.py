"""Reading trial logs: complete, cut at any byte, or not MCAP at all; validation reports."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Footer
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from nao_lab.errors import LogReadError
from nao_lab.log import schemas
from nao_lab.log.reader import _is_truncation_error, decode_image, is_truncated, iter_log, read_log, validate_log
from nao_lab.log.recorder import Recorder

JPEG = b"\xff\xd8\xff\xe0" + bytes(range(256)) * 40 + b"\xff\xd9"
TICKS = 60
TOPICS_PER_TICK = ("/control/phase", "/control/status", "/robot/joint_states")


@pytest.fixture(scope="module")
def complete_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A log of 60 ticks in many small chunks (a flush every 20 messages)."""
    path = tmp_path_factory.mktemp("logs") / "complete.mcap"
    start_ns = time.time_ns()
    metadata = {"config": {"rate_hz": "50"}}
    attachments = [("config.yaml", "application/yaml", b"rate_hz: 50\n")]
    with Recorder(path, metadata=metadata, attachments=attachments, flush_message_count=20) as recorder:
        for tick in range(TICKS):
            stamp_ns = start_ns + tick * 20_000_000
            examples = schemas.example_messages(stamp_ns)
            for topic in TOPICS_PER_TICK:
                recorder.record(topic, stamp_ns, examples[topic])
            recorder.record_image_jpeg(stamp_ns, JPEG, "camera")
    return path


def test_complete_log_reads_with_statistics(complete_log: Path) -> None:
    log = read_log(complete_log)
    assert not log.truncated and not is_truncated(complete_log)
    assert len(log.messages) == TICKS * 4
    assert log.statistics is not None and log.statistics.message_count == TICKS * 4
    assert log.statistics.chunk_count >= 10
    assert log.statistics.messages_per_topic == {topic: TICKS for topic in (*TOPICS_PER_TICK, "/camera/image")}
    assert log.metadata["config"] == {"rate_hz": "50"}
    assert [(a.name, a.data) for a in log.attachments] == [("config.yaml", b"rate_hz: 50\n")]
    assert set(log.channels) == set(schemas.TOPICS)
    # Foxglove's types as protobuf, nao-lab's own messages as JSON (log format 3)
    encodings = {topic: (c.message_encoding, c.schema_encoding) for topic, c in log.channels.items()}
    protobuf = {"/camera/image", "/tf", "/footprints", "/trial/events"}
    assert encodings == {topic: ("protobuf", "protobuf") if topic in protobuf else ("json", "jsonschema") for topic in schemas.TOPICS}
    assert {m.schema_name for m in log.messages} == {schemas.TOPICS[t].schema_name for t in (*TOPICS_PER_TICK, "/camera/image")}
    assert all(decode_image(m.message) == JPEG for m in log.topic("/camera/image"))
    assert list(iter_log(complete_log)) == log.messages


def test_complete_log_yields_in_log_time_order(tmp_path: Path) -> None:
    path = tmp_path / "order.mcap"
    start_ns = time.time_ns()
    message = schemas.log_event(start_ns, "INFO", "x")
    with Recorder(path, flush_message_count=2) as recorder:
        for offset_ns in (5, 1, 4, 2, 3):  # frames arrive after the ticks they belong to
            recorder.record("/trial/events", start_ns + offset_ns, message)
    assert [m.stamp_ns - start_ns for m in read_log(path).messages] == [1, 2, 3, 4, 5]


def test_log_cut_at_any_offset_reads_its_intact_prefix(complete_log: Path, tmp_path: Path) -> None:
    data = complete_log.read_bytes()
    full = read_log(complete_log).messages  # stamps increase tick by tick, so file order == time order
    previous_count = -1
    for fraction in (0.02, 0.1, 0.25, 0.5, 0.75, 0.9, 0.999):
        cut = tmp_path / f"cut_{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        with open(cut, "rb") as stream, pytest.raises(Exception) as raised:  # which one depends on where the cut falls
            make_reader(stream).get_summary()  # what mcap alone does with a cut file
        assert _is_truncation_error(raised.value), raised.value
        log = read_log(cut)
        assert log.truncated and log.statistics is None
        assert log.messages == full[: len(log.messages)], f"cut at {fraction}: not a prefix"
        assert len(log.messages) >= previous_count
        previous_count = len(log.messages)
        # Metadata and attachments come first in our logs, so every cut keeps them.
        assert log.metadata["config"] == {"rate_hz": "50"}
        assert log.attachments[0].data == b"rate_hz: 50\n"
        # Schemas and channels travel in the first chunk, ahead of its messages.
        if log.messages:
            assert set(log.channels) == set(schemas.TOPICS)
        report = validate_log(cut)
        assert report.ok and report.truncated
    assert previous_count >= 0.8 * len(full)  # a cut near the end loses at most the last chunks


def test_log_cut_just_before_its_footer_loses_nothing(complete_log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "no_summary.mcap"
    data = complete_log.read_bytes()
    # The data section ends where the summary starts; cutting there keeps every message.
    with open(complete_log, "rb") as stream:
        footer = next(r for r in StreamReader(stream).records if isinstance(r, Footer))
    cut.write_bytes(data[: footer.summary_start])
    log = read_log(cut)
    assert log.truncated and len(log.messages) == TICKS * 4


@pytest.mark.parametrize(
    ("content", "match"),
    [(None, "cannot open the log"), (b"", "not an MCAP file"), (b"\x89MCA", "not an MCAP file"), (b"hello world, not a log", "not an MCAP file")],
)
def test_unreadable_files_raise_log_read_error(tmp_path: Path, content: bytes | None, match: str) -> None:
    path = tmp_path / "x.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(LogReadError, match=match) as info:
        read_log(path)
    assert info.value.path == path
    with pytest.raises(LogReadError):
        validate_log(path)


def _write_raw_log(path: Path, channels: list[tuple[str, str, str, str, bytes]], messages: list[tuple[int, bytes]]) -> None:
    """A log written with mcap's writer directly: (topic, encoding, schema name, schema encoding, schema)."""
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        ids = []
        for topic, message_encoding, schema_name, schema_encoding, schema_data in channels:
            schema_id = writer.register_schema(schema_name, schema_encoding, schema_data) if schema_name else 0
            ids.append(writer.register_channel(topic, message_encoding, schema_id))
        for channel_index, data in messages:
            writer.add_message(ids[channel_index], time.time_ns(), data, time.time_ns())
        writer.finish()


def test_validate_log_reports_every_kind_of_problem(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    stamp_ns = time.time_ns()
    image_schema = schemas.SCHEMA_TEXTS["foxglove.CompressedImage"].encode()
    phase_schema = schemas.SCHEMA_TEXTS["nao_lab.Phase"].encode()
    good_phase = schemas.phase(stamp_ns, 0.01, 0.5, "left", 2)
    _write_raw_log(
        path,
        [
            ("/camera/image", "json", "foxglove.CompressedImage", "jsonschema", image_schema),
            ("/control/phase", "json", "nao_lab.Phase", "jsonschema", phase_schema),
            ("/no/schema", "json", "", "", b""),
            ("/bad/schema", "json", "broken", "jsonschema", b'{"type": 12}'),
            ("/cbor", "cbor", "nao_lab.Phase", "jsonschema", phase_schema),
        ],
        [
            (0, json.dumps({**schemas.compressed_image(stamp_ns, JPEG, "camera"), "data": "@@not base64@@"}).encode()),
            (0, json.dumps(schemas.compressed_image(stamp_ns, JPEG, "camera")).encode()),
            (1, json.dumps(good_phase).encode()),
            (1, json.dumps({**good_phase, "s": "half"}).encode()),
            (2, b"{}"),
        ],
    )
    report = validate_log(path)
    assert not report.ok
    assert set(report.channel_problems) == {"/no/schema", "/bad/schema", "/cbor"}
    assert "no schema" in report.channel_problems["/no/schema"]
    assert "not a valid JSON Schema" in report.channel_problems["/bad/schema"]
    assert "not 'json'" in report.channel_problems["/cbor"]
    assert report.message_problem_count == 2
    problems = {(p.topic, p.field) for p in report.message_problems}
    assert problems == {("/camera/image", "$.data"), ("/control/phase", "$.s")}
    assert report.messages_checked == {"/camera/image": 2, "/control/phase": 2, "/no/schema": 1}
    text = report.summary()
    assert "INVALID" in text and "/control/phase" in text and "base64" in text


def test_validate_log_limits_detailed_problems(tmp_path: Path) -> None:
    path = tmp_path / "many.mcap"
    phase_schema = schemas.SCHEMA_TEXTS["nao_lab.Phase"].encode()
    _write_raw_log(path, [("/control/phase", "json", "nao_lab.Phase", "jsonschema", phase_schema)], [(0, b'{"s": 1}')] * 30)
    report = validate_log(path, max_problems=5)
    assert report.message_problem_count == 30 and len(report.message_problems) == 5
    assert "25 more invalid messages" in report.summary()


def test_a_message_that_is_not_json_raises_log_read_error(tmp_path: Path) -> None:
    path = tmp_path / "cbor.mcap"
    phase_schema = schemas.SCHEMA_TEXTS["nao_lab.Phase"].encode()
    _write_raw_log(path, [("/control/phase", "cbor", "nao_lab.Phase", "jsonschema", phase_schema)], [(0, b"\xa1\x61s\x01")])
    with pytest.raises(LogReadError, match="message on /control/phase at .* is not JSON.*'cbor'"):
        read_log(path)


def test_the_logs_rate_is_its_bytes_but_the_attachments_over_the_span_of_its_messages(tmp_path):
    from nao_lab.log import schemas
    from nao_lab.log.reader import message_bytes_per_s
    from nao_lab.log.recorder import Recorder

    path = tmp_path / "trial.mcap"
    attachment = os.urandom(200_000)  # a fixed part (incompressible): not a rate
    start_ns = time.time_ns()
    with Recorder(path, attachments=[("calibration.png", "image/png", attachment)]) as recorder:
        for tick in range(101):  # 2 s at 50 Hz
            recorder.record(schemas.EVENTS_TOPIC, start_ns + tick * 20_000_000, schemas.log_event(start_ns, "INFO", os.urandom(300).hex()))
    size = path.stat().st_size
    rate = message_bytes_per_s(path)
    assert rate == pytest.approx((size - len(attachment)) / 2.0, rel=1e-6)
    assert rate < size / 2.0 and rate > 50 * 600  # the messages' bytes (600 hex characters each), a second of them
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: size // 2])
    with pytest.raises(LogReadError, match="no summary"):
        message_bytes_per_s(cut)
