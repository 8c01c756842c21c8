"""Reading and validating trial logs, complete or cut short by a crash: the container.

This module reads a log's records: its channels, messages (decoded by their channel's
encoding, :data:`DECODERS`), metadata, attachments and statistics. A trial's typed series
(ticks, frames, detections, events, footholds) are :mod:`nao_lab.log.trial_log`'s, which
every reader of a recorded trial goes through.

A complete log (written to the end by :class:`nao_lab.log.recorder.Recorder`) has a summary
section: it is read with mcap's seeking reader, messages in log-time order, with its
statistics. A log cut short (SIGKILL, power loss) has no summary and its last chunk may be
partial: mcap's ``make_reader`` cannot open it, and its stream reader drops the partial chunk
whole (up to a chunk of messages, most of a second of a trial), so it is walked record by
record as recovery walks it (:func:`nao_lab.log.recover.intact_records`): every complete
message, those inside the cut chunk too, in file order, and the result says that the file
was truncated.
"""

from __future__ import annotations

import base64
import json
import mmap
from collections import Counter
from collections.abc import Collection, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Message, Metadata, Schema

from nao_lab.errors import LogReadError
from nao_lab.log import foxglove_protobuf

_MCAP_MAGIC = b"\x89MCAP0\r\n"


class LogMessage(NamedTuple):
    """One decoded message of a trial log.

    Attributes:
        topic: Its topic.
        stamp_ns: Its log time [ns since the UTC epoch].
        message: The decoded message: the dict of its schema's fields.
        schema_name: Name of its channel's schema ("" when the channel has none).
    """

    topic: str
    stamp_ns: int
    message: dict[str, Any]
    schema_name: str


@dataclass(frozen=True)
class LogAttachment:
    """A file embedded in a trial log.

    Attributes:
        name: Its name, e.g. "config.yaml".
        media_type: Its media type, e.g. "application/yaml".
        data: Its bytes.
        log_time_ns: When it was added [ns].
    """

    name: str
    media_type: str
    data: bytes
    log_time_ns: int


@dataclass(frozen=True)
class LogChannel:
    """A channel of a trial log.

    Attributes:
        topic: Its topic.
        message_encoding: Its message encoding ("json", or "protobuf" for Foxglove's types
            from log format 3).
        schema_name: Its schema's name ("" if it has none).
        schema_encoding: Its schema's encoding ("jsonschema" or "protobuf"; "" if none).
        schema_data: The schema document's bytes (empty if none).
    """

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


@dataclass(frozen=True)
class LogStatistics:
    """The statistics record of a complete log.

    Attributes:
        message_count: Messages in the file.
        channel_count: Channels.
        schema_count: Schemas.
        attachment_count: Attachments.
        metadata_count: Metadata records.
        chunk_count: Chunks.
        message_start_ns: Earliest log time [ns].
        message_end_ns: Latest log time [ns].
        messages_per_topic: Message count by topic.
    """

    message_count: int
    channel_count: int
    schema_count: int
    attachment_count: int
    metadata_count: int
    chunk_count: int
    message_start_ns: int
    message_end_ns: int
    messages_per_topic: dict[str, int]


@dataclass
class LogFile:
    """A log file's records read into memory, as the container holds them (a trial's typed
    series are :mod:`nao_lab.log.trial_log`'s).

    Attributes:
        path: The file.
        truncated: True when the file was cut short (no summary): only its intact prefix was read.
        messages: Messages, in log-time order for complete files, file order for truncated ones.
        channels: Channels by topic.
        metadata: Metadata records, name -> {key: value}.
        attachments: Embedded files.
        statistics: The file's statistics record (complete files only).
    """

    path: Path
    truncated: bool
    messages: list[LogMessage]
    channels: dict[str, LogChannel]
    metadata: dict[str, dict[str, str]]
    attachments: list[LogAttachment]
    statistics: LogStatistics | None

    def topic(self, topic: str) -> list[LogMessage]:
        """The messages of one topic, in the order of :attr:`messages`."""
        return [m for m in self.messages if m.topic == topic]

    @property
    def last_stamp_ns(self) -> int | None:
        """The latest log time of any message [ns], or None for an empty log."""
        return max((m.stamp_ns for m in self.messages), default=None)


# Errors that mark the end of the intact prefix of a cut file.
_TRUNCATION_ERRORS: tuple[type[BaseException], ...] = (McapError, EOFError, ValueError, IndexError, KeyError, OSError)


def _is_truncation_error(error: BaseException) -> bool:
    if isinstance(error, _TRUNCATION_ERRORS):
        return True
    # struct.error (short read of a record header) and zstd errors of a cut chunk.
    return type(error).__name__ in ("error", "ZstdError")


def _open(path: Path) -> BinaryIO:
    try:
        stream = open(path, "rb")
    except OSError as error:
        raise LogReadError(f"cannot open the log: {error.strerror or error}", path) from None
    if stream.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
        stream.close()
        raise LogReadError("not an MCAP file (or cut before its first bytes)", path)
    stream.seek(0)
    return stream


def _summary_or_none(stream: BinaryIO) -> Any:
    """The summary of a complete file, or None when the file has no intact footer and summary."""
    try:
        return SeekingReader(stream).get_summary()
    except Exception as error:
        if _is_truncation_error(error):
            return None
        raise


@contextmanager
def _opened(path: Path) -> Iterator[tuple[BinaryIO, Any]]:
    """The log open at its start, and its summary (None when it was cut short)."""
    with _open(path) as stream:
        summary = _summary_or_none(stream)
        stream.seek(0)
        yield stream, summary


def is_truncated(path: str | Path) -> bool:
    """Whether the log at ``path`` lacks its summary (it was cut short)."""
    path = Path(path)
    with _open(path) as stream:
        return _summary_or_none(stream) is None


class RawMessage(NamedTuple):
    """One message of a log, its bytes not decoded.

    Attributes:
        topic: Its topic.
        stamp_ns: Its log time [ns since the UTC epoch].
        schema_name: Name of its channel's schema ("" when the channel has none).
        message_encoding: Its channel's message encoding (a key of :data:`DECODERS`).
        data: Its bytes.
    """

    topic: str
    stamp_ns: int
    schema_name: str
    message_encoding: str
    data: bytes


def _decode_json(schema_name: str, data: bytes) -> dict[str, Any]:
    return json.loads(data)


#: Message encoding -> decoder ``(schema name, bytes) -> dict`` of a message into the fields of
#: its schema. Log format 2 writes every channel as JSON; format 3 writes Foxglove's types as
#: protobuf (:mod:`nao_lab.log.foxglove_protobuf`), decoded into the same fields, so every
#: reader above (:mod:`nao_lab.log.trial_log`) reads both alike.
DECODERS: dict[str, Any] = {"json": _decode_json, foxglove_protobuf.MESSAGE_ENCODING: foxglove_protobuf.decode}


def decode(raw: RawMessage, path: Path) -> LogMessage:
    """A raw message decoded by its channel's encoding.

    Raises:
        LogReadError: Its encoding is unknown, or its bytes do not decode.
    """
    decoder = DECODERS.get(raw.message_encoding)
    if decoder is None:
        readable = ", ".join(DECODERS)
        raise LogReadError(
            f"message on {raw.topic} at {raw.stamp_ns} ns is not JSON or protobuf (this version reads {readable}); channel encoding is {raw.message_encoding!r}",
            path,
        )
    try:
        decoded = decoder(raw.schema_name, raw.data)
    except ValueError as error:
        raise LogReadError(
            f"message on {raw.topic} at {raw.stamp_ns} ns is not {raw.message_encoding.upper()} ({error}); channel encoding is {raw.message_encoding!r}",
            path,
        ) from None
    return LogMessage(topic=raw.topic, stamp_ns=raw.stamp_ns, message=decoded, schema_name=raw.schema_name)


def _raw(channel: Any, schema: Any, message: Any) -> RawMessage:
    return RawMessage(channel.topic, int(message.log_time), "" if schema is None else schema.name, channel.message_encoding, message.data)


def iter_raw(path: str | Path, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
    """Stream the messages of a log undecoded, in the order :func:`iter_log` yields them.

    Raises:
        LogReadError: When the file is missing or not an MCAP file.
    """
    path = Path(path)
    with _opened(path) as (stream, summary):
        wanted = None if topics is None else list(topics)
        if summary is not None:
            for schema, channel, message in SeekingReader(stream).iter_messages(topics=wanted, log_time_order=True):
                yield _raw(channel, schema, message)
            return
    yield from _cut_messages(path, None if topics is None else set(topics))


def iter_log(path: str | Path, topics: Collection[str] | None = None) -> Iterator[LogMessage]:
    """Stream the messages of a trial log, decoded.

    Complete files yield in log-time order; truncated files yield their intact prefix in file
    order, then stop without error (use :func:`is_truncated` to know which it was).

    Args:
        path: The log.
        topics: Decode and yield only these topics' messages (None: all). The others are
            skipped undecoded: a reader that needs a few small topics does not parse the
            camera's frames.

    Raises:
        LogReadError: When the file is missing or not an MCAP file, or a message does not decode.
    """
    path = Path(path)
    for raw in iter_raw(path, topics):
        yield decode(raw, path)


def message_at(path: str | Path, topic: str, stamp_ns: int, occurrence: int = 0) -> LogMessage | None:
    """The ``occurrence``-th message of ``topic`` logged at ``stamp_ns``, decoded (None: none):
    a complete log seeks to it with its chunk index, a cut one is streamed up to it.

    Raises:
        LogReadError: When the file is missing or not an MCAP file, or the message does not decode.
    """
    path = Path(path)
    seen = 0
    with _opened(path) as (stream, summary):
        if summary is not None:
            for schema, channel, message in SeekingReader(stream).iter_messages(topics=[topic], starting_at=stamp_ns, ending_before=stamp_ns + 1):
                if seen == occurrence:
                    return decode(_raw(channel, schema, message), path)
                seen += 1
            return None
    for raw in _cut_messages(path, {topic}):
        if raw.stamp_ns == stamp_ns:
            if seen == occurrence:
                return decode(raw, path)
            seen += 1
    return None


def read_head_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The metadata records at the start of a log, without reading its messages.

    The recorder writes them right after the header, so the records are streamed up to the
    first one that is neither; a log written otherwise falls back to the summary's index.

    Raises:
        LogReadError: When the file is missing or not an MCAP file.
    """
    from mcap.records import Header
    from mcap.stream_reader import StreamReader

    path = Path(path)
    metadata: dict[str, dict[str, str]] = {}
    with _open(path) as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif not isinstance(record, Header):
                    break
        except Exception:
            pass  # a cut or damaged head: what was read is the answer
        if metadata:
            return metadata
        try:
            stream.seek(0)
            return {record.name: dict(record.metadata) for record in SeekingReader(stream).iter_metadata()}
        except Exception:
            return {}


def _cut_records(path: Path) -> Iterator[Any]:
    """The complete records of the cut log at ``path``, in file order: what recovery keeps."""
    from nao_lab.log.recover import intact_records  # recovery reads through this module: imported when used

    with open(path, "rb") as stream, mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
        yield from intact_records(mapped)


def _cut_messages(path: Path, topics: Collection[str] | None) -> Iterator[RawMessage]:
    """The complete messages of the cut log at ``path`` on ``topics`` (None: all), in file
    order, undecoded; a message on a channel the file never declared is skipped, as recovery skips it."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record in _cut_records(path):
        if isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is not None and (topics is None or channel.topic in topics):
                yield _raw(channel, schemas.get(channel.schema_id), record)
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record


def _cut_summary(path: Path) -> tuple[dict[str, LogChannel], list[Metadata], list[Attachment]]:
    """The channels (by topic), metadata and attachments of the cut log at ``path``."""
    schemas: dict[int, Schema] = {}
    channels: dict[str, LogChannel] = {}
    metadata: list[Metadata] = []
    attachments: list[Attachment] = []
    for record in _cut_records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.topic] = _log_channel(record, schemas.get(record.schema_id))
        elif isinstance(record, Metadata):
            metadata.append(record)
        elif isinstance(record, Attachment):
            attachments.append(record)
    return channels, metadata, attachments


def _log_channel(channel: Any, schema: Any) -> LogChannel:
    return LogChannel(
        topic=channel.topic,
        message_encoding=channel.message_encoding,
        schema_name="" if schema is None else schema.name,
        schema_encoding="" if schema is None else schema.encoding,
        schema_data=b"" if schema is None else bytes(schema.data),
    )


def read_log(path: str | Path, topics: Collection[str] | None = None) -> LogFile:
    """Read a whole trial log: messages, channels, metadata, attachments, statistics.

    Args:
        path: The log.
        topics: Decode only these topics' messages (None: all); channels, metadata,
            attachments and statistics are read whole either way.

    Raises:
        LogReadError: When the file is missing or not an MCAP file.
    """
    path = Path(path)
    with _opened(path) as (stream, summary):
        if summary is not None:
            reader = SeekingReader(stream)
            channels = {channel.topic: _log_channel(channel, summary.schemas.get(channel.schema_id)) for channel in summary.channels.values()}
            metadata_records = list(reader.iter_metadata())
            attachment_records = list(reader.iter_attachments())
            statistics = None
            if summary.statistics is not None:
                stats = summary.statistics
                statistics = LogStatistics(
                    message_count=stats.message_count,
                    channel_count=stats.channel_count,
                    schema_count=stats.schema_count,
                    attachment_count=stats.attachment_count,
                    metadata_count=stats.metadata_count,
                    chunk_count=stats.chunk_count,
                    message_start_ns=stats.message_start_time,
                    message_end_ns=stats.message_end_time,
                    messages_per_topic={summary.channels[channel_id].topic: count for channel_id, count in stats.channel_message_counts.items()},
                )
        else:
            channels, metadata_records, attachment_records = _cut_summary(path)
            statistics = None
    messages = list(iter_log(path, topics))
    return LogFile(
        path=path,
        truncated=summary is None,
        messages=messages,
        channels=channels,
        metadata={record.name: dict(record.metadata) for record in metadata_records},
        attachments=[LogAttachment(name=a.name, media_type=a.media_type, data=bytes(a.data), log_time_ns=int(a.log_time)) for a in attachment_records],
        statistics=statistics,
    )


def decode_image(message: dict[str, Any]) -> bytes:
    """The image bytes of a decoded foxglove.CompressedImage message: its bytes as they are
    (protobuf, log format 3), or base64 text (JSON, format 2 and the live view).

    Raises:
        ValueError: Text that is not base64.
    """
    data = message["data"]
    return bytes(data) if isinstance(data, bytes | bytearray) else base64.b64decode(data, validate=True)


# ---------------------------------------------------------------------------------------------
# Validation.


@dataclass(frozen=True)
class MessageProblem:
    """A message that does not match its schema.

    Attributes:
        topic: Its topic.
        stamp_ns: Its log time [ns].
        field: JSON path of the offending field.
        detail: What is wrong.
    """

    topic: str
    stamp_ns: int
    field: str
    detail: str


@dataclass
class LogValidationReport:
    """Result of :func:`validate_log`.

    Attributes:
        path: The file.
        truncated: Whether the file was cut short (only its intact prefix was checked).
        messages_checked: Messages checked, by topic.
        channel_problems: Channels without a schema, with an encoding this version does not
            read, whose schema is not a valid JSON Schema, or (protobuf) whose type is not
            Foxglove's: topic -> reason.
        message_problems: The first ``max_problems`` messages that do not validate.
        message_problem_count: All messages that do not validate.
    """

    path: Path
    truncated: bool
    messages_checked: Counter[str] = field(default_factory=Counter)
    channel_problems: dict[str, str] = field(default_factory=dict)
    message_problems: list[MessageProblem] = field(default_factory=list)
    message_problem_count: int = 0

    @property
    def ok(self) -> bool:
        """True when every channel has a valid schema and every message matches it."""
        return not self.channel_problems and self.message_problem_count == 0

    def summary(self) -> str:
        """A few human-readable lines."""
        lines = [
            f"{self.path}: {'OK' if self.ok else 'INVALID'}"
            f"{' (truncated: intact prefix checked)' if self.truncated else ''}, "
            f"{sum(self.messages_checked.values())} messages on {len(self.messages_checked)} topics"
        ]
        lines += [f"  channel {topic}: {reason}" for topic, reason in self.channel_problems.items()]
        lines += [f"  {p.topic} @ {p.stamp_ns}: {p.field}: {p.detail}" for p in self.message_problems]
        if self.message_problem_count > len(self.message_problems):
            lines.append(f"  ... {self.message_problem_count - len(self.message_problems)} more invalid messages")
        return "\n".join(lines)


def validate_log(path: str | Path, max_problems: int = 50) -> LogValidationReport:
    """Check that every channel has a schema and every message validates against it.

    A JSON channel's message is checked against its JSON Schema; a JSON foxglove.CompressedImage's
    data must also be valid base64 (the schema's ``contentEncoding`` is an annotation that
    jsonschema does not enforce). A protobuf channel (Foxglove's types, log format 3) must carry
    the FileDescriptorSet of the official type (``foxglove-schemas-protobuf``: the same type,
    the same fields), and its messages decode as that type (:func:`read_log` decodes them).

    Args:
        path: The log.
        max_problems: How many invalid messages to describe in detail.

    Raises:
        LogReadError: When the file is missing or not an MCAP file.
    """
    from jsonschema import Draft202012Validator
    from jsonschema.exceptions import SchemaError, best_match

    log = read_log(path)
    report = LogValidationReport(path=log.path, truncated=log.truncated)
    validators: dict[str, Any] = {}
    for topic, channel in log.channels.items():
        if channel.message_encoding == foxglove_protobuf.MESSAGE_ENCODING:
            problem_of_channel = _protobuf_channel_problem(channel)
            if problem_of_channel:
                report.channel_problems[topic] = problem_of_channel
        elif channel.message_encoding != "json":
            report.channel_problems[topic] = f"message encoding is {channel.message_encoding!r}, not 'json' or 'protobuf'"
        elif not channel.schema_name:
            report.channel_problems[topic] = "channel has no schema"
        elif channel.schema_encoding != "jsonschema":
            report.channel_problems[topic] = f"schema encoding is {channel.schema_encoding!r}, not 'jsonschema'"
        else:
            try:
                schema = json.loads(channel.schema_data)
                Draft202012Validator.check_schema(schema)
            except (ValueError, SchemaError) as error:
                report.channel_problems[topic] = f"schema {channel.schema_name} is not a valid JSON Schema: {error}"
                continue
            validators[topic] = Draft202012Validator(schema)

    def problem(message: LogMessage, field_path: str, detail: str) -> None:
        report.message_problem_count += 1
        if len(report.message_problems) < max_problems:
            report.message_problems.append(MessageProblem(message.topic, message.stamp_ns, field_path, detail))

    for message in log.messages:
        report.messages_checked[message.topic] += 1
        validator = validators.get(message.topic)
        if validator is None:
            continue
        error = best_match(validator.iter_errors(message.message))
        if error is not None:
            problem(message, error.json_path, error.message)
        elif message.schema_name == "foxglove.CompressedImage":
            try:
                decode_image(message.message)
            except ValueError as decode_error:
                problem(message, "$.data", f"not valid base64: {decode_error}")
    return report


def _protobuf_channel_problem(channel: LogChannel) -> str | None:
    """Why a protobuf channel is not one of Foxglove's types as the official package declares
    it, or None when it is."""
    if channel.schema_encoding != foxglove_protobuf.SCHEMA_ENCODING:
        return f"schema encoding is {channel.schema_encoding!r}, not 'protobuf'"
    if channel.schema_name not in foxglove_protobuf.PROTOBUF_TYPES:
        return f"protobuf type {channel.schema_name or 'none'!r} is not one of Foxglove's types a trial log holds"
    logged = foxglove_protobuf.message_fields(channel.schema_data, channel.schema_name)
    official = foxglove_protobuf.message_fields(foxglove_protobuf.schema_data(channel.schema_name), channel.schema_name)
    if logged != official:
        return f"schema {channel.schema_name} declares the fields {', '.join(logged) or 'none'}, the official type {', '.join(official)}"
    return None


def message_bytes_per_s(path: str | Path) -> float:
    """What a complete log grows by per second of trial [bytes/s]: the file's bytes but its
    attachments (a fixed part: config, calibration, layout), over the time its messages span.
    Not the disk watch's rate (:mod:`nao_lab.trial.disk`), which counts the whole file to be
    on the safe side; this one is the format's cost, compared across formats by the bench."""
    path = Path(path)
    with _open(path) as stream:
        summary = _summary_or_none(stream)
    if summary is None or summary.statistics is None:
        raise LogReadError("no summary (a log cut short: run nao-lab recover on it first)", path)
    statistics = summary.statistics
    attached = sum(index.data_size for index in summary.attachment_indexes)
    span_s = max((statistics.message_end_time - statistics.message_start_time) * 1e-9, 1e-3)
    return (path.stat().st_size - attached) / span_s
