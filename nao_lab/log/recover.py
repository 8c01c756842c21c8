"""Recovering a trial log cut short by a crash: every complete record, re-written as a valid MCAP.

A trial killed by SIGKILL or a power loss leaves an MCAP file with no summary section and maybe
a partial last chunk. mcap's stream reader drops the whole partial chunk (its record is short,
so mcap never opens it), and no seeking reader (``make_reader``, Foxglove's indexed loading)
opens it at all. Recovery walks the file record by record (:func:`intact_records`, through
which :mod:`nao_lab.log.reader` reads a cut file too) and writes a new file with a summary,
chunk and message indexes and statistics, holding:

- every complete top-level record of the data section: schemas, channels, messages, metadata
  records and attachments (with their CRC checked where they carry one);
- every complete record inside the chunk the file ends in. Our writer's chunks are uncompressed
  by default, so the records of a cut chunk are simply the bytes present; a zstd or lz4 chunk
  is decompressed as a stream, which yields its prefix block by block (zstd blocks are up to
  128 KiB, lz4 blocks 64 KiB), so only the records of the last, incomplete block are lost.

A complete file is re-written the same way (its summary is regenerated, not copied). Channel
and schema ids are kept whenever the input numbers them 1, 2, 3, ... in order of appearance,
as mcap writers (ours among them) do; otherwise they are renumbered and the report says so.
Message log and publish times, sequence numbers and data bytes are kept as they are.

The output gets one more metadata record, :data:`RECOVER_METADATA_NAME`, saying where it came
from and what was lost. A file of zeros at the end (a power loss after the file grew but
before its blocks were written) ends the walk like a cut does.
"""

from __future__ import annotations

import errno
import io
import mmap
import os
import struct
import zlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema

from nao_lab.errors import ConfigError, LogReadError, MissingDependencyError
from nao_lab.log.reader import is_truncated

#: Metadata record the recovered file gets: source, whether it was truncated, what was lost.
RECOVER_METADATA_NAME = "nao_lab.recover"
#: Chunk size of the recovered file [bytes], the recorder's default.
OUTPUT_CHUNK_SIZE_BYTES = 4 * 1024 * 1024

_MAGIC_BYTES = 8
# opcode (1 byte) and record length (8 bytes) before every record's body.
_RECORD_HEADER_BYTES = 9
# Smallest body of a Message record: channel id (2), sequence (4), log time (8), publish time (8).
_MESSAGE_FIXED_BYTES = 22
# Chunk body before its compression string's length: start and end time, uncompressed size
# (8 bytes each), uncompressed CRC (4).
_CHUNK_FIXED_BYTES = 28
_RECORD_NAMES = {opcode.value: opcode.name.lower() for opcode in Opcode}


class DestinationExistsError(ConfigError):
    """The file recovery would write exists and may not be overwritten."""


@dataclass(frozen=True)
class CutRecord:
    """The record the input file ends inside.

    Attributes:
        kind: Its record type ("chunk", "attachment", "metadata", ...), "record header" when the
            file ends within a record's first 9 bytes, or "zeros" for a zero-filled tail.
        offset: Where it starts in the input [bytes].
        declared_bytes: Its length as its header declares it, header included [bytes]; 0 when unknown.
        present_bytes: How much of it the input holds [bytes].
        compression: The chunk's compression ("" for none; only for chunks).
        messages_salvaged: Messages recovered from inside it (only for chunks).
    """

    kind: str
    offset: int
    declared_bytes: int
    present_bytes: int
    compression: str = ""
    messages_salvaged: int = 0


@dataclass
class RecoveryReport:
    """What :func:`recover_log` wrote.

    Attributes:
        source: The input file.
        destination: The recovered file.
        truncated: Whether the input lacked its summary (was cut short).
        data_section_complete: Whether every record of the input's data section was intact (a
            complete file, or one cut inside its summary section only).
        input_bytes: Size of the input [bytes].
        kept_bytes: Bytes of the input before the point where recovery stopped: the end of the
            last intact record (inside an uncompressed cut chunk: of its last complete record;
            a compressed cut chunk that yielded records counts whole) [bytes].
        output_bytes: Size of the recovered file [bytes].
        dropped_bytes: ``input_bytes - kept_bytes``: the cut record's present part, or the cut
            summary, which the output regenerates [bytes].
        messages_per_topic: Messages recovered, by topic.
        attachments: Names of the attachments recovered, in file order.
        metadata: Names of the metadata records recovered, in file order (without the one
            recovery adds).
        chunks: Chunks the messages came from, the cut one included.
        ids_renumbered: Whether schema or channel ids had to be renumbered.
        cut: The record the input ends inside, or None when it ends on a record boundary.
        problems: Anything else dropped or doubtful, one sentence each (a CRC mismatch, a message
            on an unknown channel, an unsupported compression).
    """

    source: Path
    destination: Path
    truncated: bool
    data_section_complete: bool
    input_bytes: int
    kept_bytes: int
    output_bytes: int
    messages_per_topic: Counter[str] = field(default_factory=Counter)
    attachments: list[str] = field(default_factory=list)
    metadata: list[str] = field(default_factory=list)
    chunks: int = 0
    ids_renumbered: bool = False
    cut: CutRecord | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def dropped_bytes(self) -> int:
        return self.input_bytes - self.kept_bytes

    @property
    def message_count(self) -> int:
        return sum(self.messages_per_topic.values())

    def as_dict(self) -> dict[str, Any]:
        """The report as plain JSON types."""
        return {
            "source": str(self.source),
            "destination": str(self.destination),
            "truncated": self.truncated,
            "data_section_complete": self.data_section_complete,
            "input_bytes": self.input_bytes,
            "kept_bytes": self.kept_bytes,
            "dropped_bytes": self.dropped_bytes,
            "output_bytes": self.output_bytes,
            "message_count": self.message_count,
            "messages_per_topic": dict(sorted(self.messages_per_topic.items())),
            "attachments": list(self.attachments),
            "metadata": list(self.metadata),
            "chunks": self.chunks,
            "ids_renumbered": self.ids_renumbered,
            "cut": None if self.cut is None else vars(self.cut).copy(),
            "problems": list(self.problems),
        }

    def describe_input(self) -> str:
        """One sentence: was the input cut, where, and what that cost."""
        if not self.truncated:
            return "complete (it had its summary): re-written as it was"
        if self.data_section_complete:
            return "cut inside its summary section: every record of its data section was intact"
        if self.cut is None:
            return f"cut at byte {self.input_bytes} on a record boundary: nothing was lost but the summary"
        cut = self.cut
        if cut.kind == "zeros":
            return f"ends in {cut.present_bytes} bytes of zeros from byte {cut.offset} (a power loss after the file grew)"
        if cut.kind == "record header":
            return f"cut at byte {self.input_bytes}, inside the 9-byte header of the record at byte {cut.offset}"
        inside = f", {cut.messages_salvaged} messages salvaged from it" if cut.kind == "chunk" else ""
        return (
            f"cut at byte {self.input_bytes}, inside the {cut.kind} record at byte {cut.offset} "
            f"({cut.present_bytes} of {cut.declared_bytes} bytes present{inside}); {self.dropped_bytes} bytes dropped"
        )


# ---------------------------------------------------------------------------------------------
# Walking the input.


class _Damaged(Exception):
    """A record whose bytes are all present but cannot be parsed: the walk stops there."""


def _read_record(record_type: Any, body: bytes | memoryview, length: int | None = None) -> Any:
    """Parse one complete record body with mcap's own record reader; :class:`_Damaged` if malformed."""
    stream = ReadDataStream(io.BytesIO(body))
    try:
        return record_type.read(stream) if length is None else record_type.read(stream, length)
    except (McapError, struct.error, UnicodeDecodeError, ValueError) as error:
        raise _Damaged(f"{type(error).__name__}: {error}") from None


def _chunk_records(data: bytes | memoryview) -> tuple[list[Any], int]:
    """The complete Schema, Channel and Message records at the start of a chunk's records.

    Returns them and the bytes they take; the walk stops at the first record that is cut or
    malformed, and skips record types a chunk may hold that we do not know (as MCAP says).
    """
    records: list[Any] = []
    position = 0
    while position + _RECORD_HEADER_BYTES <= len(data):
        opcode = data[position]
        (length,) = struct.unpack_from("<Q", data, position + 1)
        end = position + _RECORD_HEADER_BYTES + length
        if opcode == 0 or end > len(data):
            break
        body = data[position + _RECORD_HEADER_BYTES : end]
        try:
            if opcode == Opcode.MESSAGE:
                if length < _MESSAGE_FIXED_BYTES:
                    break
                records.append(_read_record(Message, body, length))
            elif opcode == Opcode.SCHEMA:
                records.append(_read_record(Schema, body))
            elif opcode == Opcode.CHANNEL:
                records.append(_read_record(Channel, body))
        except _Damaged:
            break
        position = end
    return records, position


def _decompress(compression: str, data: bytes | memoryview) -> bytes | memoryview:
    """A chunk's records, as much of them as ``data`` (whole or a prefix) decodes to."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        try:
            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        except zstandard.ZstdError as error:
            raise _Damaged(f"zstd: {error}") from None
    if compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise MissingDependencyError("lz4", "pip install lz4") from None
        try:
            return lz4.frame.LZ4FrameDecompressor().decompress(data)
        except RuntimeError as error:
            raise _Damaged(f"lz4: {error}") from None
    raise _Damaged(f"unsupported chunk compression {compression!r}")


def _parse_chunk_prefix(body: memoryview) -> tuple[str, memoryview]:
    """The compression and the records bytes present of a chunk record's body, which may be cut
    anywhere past its compression string."""
    # start and end time, uncompressed size, uncompressed CRC, then the compression's length
    if len(body) < _CHUNK_FIXED_BYTES + 4:
        raise _Damaged("chunk header cut")
    (name_length,) = struct.unpack_from("<I", body, _CHUNK_FIXED_BYTES)
    records_start = _CHUNK_FIXED_BYTES + 4 + name_length + 8
    if len(body) < records_start:
        raise _Damaged("chunk header cut")
    compression = bytes(body[_CHUNK_FIXED_BYTES + 4 : records_start - 8]).decode("utf-8", errors="replace")
    (records_length,) = struct.unpack_from("<Q", body, records_start - 8)
    return compression, body[records_start : records_start + records_length]


@dataclass
class _Walk:
    """Where the walk of the input ended."""

    kept_bytes: int = _MAGIC_BYTES
    data_section_complete: bool = False
    chunks: int = 0
    cut: CutRecord | None = None
    problems: list[str] = field(default_factory=list)


def _walk(data: memoryview, walk: _Walk) -> Iterator[Any]:
    """Yield the recoverable records of an MCAP file in file order: Header, Schema, Channel,
    Message, Metadata, Attachment. Fills ``walk`` with where and why it stopped."""
    size = len(data)
    position = _MAGIC_BYTES
    while True:
        if position >= size:
            return
        if position + _RECORD_HEADER_BYTES > size:
            walk.cut = CutRecord("record header", position, 0, size - position)
            return
        opcode = data[position]
        (length,) = struct.unpack_from("<Q", data, position + 1)
        end = position + _RECORD_HEADER_BYTES + length
        kind = _RECORD_NAMES.get(opcode, f"unknown (opcode 0x{opcode:02x})")
        if opcode == 0:
            walk.cut = CutRecord("zeros", position, 0, size - position)
            return
        if end > size:
            walk.cut = CutRecord(kind, position, _RECORD_HEADER_BYTES + length, size - position)
            if opcode == Opcode.CHUNK:
                yield from _salvage_cut_chunk(data[position + _RECORD_HEADER_BYTES :], position, walk)
            return
        body = data[position + _RECORD_HEADER_BYTES : end]
        try:
            if opcode == Opcode.HEADER:
                yield _read_record(Header, body)
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                records, used = _chunk_records(data[position:end])
                if used != end - position:
                    raise _Damaged("malformed")
                yield from records
            elif opcode == Opcode.CHUNK:
                yield from _whole_chunk(body, position, walk)
            elif opcode == Opcode.METADATA:
                yield _read_record(Metadata, body)
            elif opcode == Opcode.ATTACHMENT:
                attachment = _read_record(Attachment, body)
                (crc,) = struct.unpack_from("<I", body, len(body) - 4)
                if crc != 0 and crc != zlib.crc32(body[:-4]):
                    walk.problems.append(f"attachment {attachment.name!r} at byte {position} fails its CRC: dropped")
                else:
                    yield attachment
            elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
                walk.kept_bytes = end
                walk.data_section_complete = True
                return
        except _Damaged as error:
            walk.problems.append(f"{kind} record at byte {position} is malformed ({error}): the walk stops there")
            return
        # anything else (message indexes, unknown record types) carries nothing to recover
        position = end
        walk.kept_bytes = end


def _whole_chunk(body: memoryview, position: int, walk: _Walk) -> Iterator[Any]:
    """The records of a chunk whose record is complete, checked against its size and CRC."""
    chunk = _read_record(Chunk, body)
    walk.chunks += 1
    try:
        records_data = _decompress(chunk.compression, chunk.data)
    except _Damaged as error:
        walk.problems.append(f"chunk at byte {position}: {error}: its messages are lost")
        return
    records, used = _chunk_records(records_data)
    intact = len(records_data) == chunk.uncompressed_size and used == len(records_data)
    if intact and chunk.uncompressed_crc != 0 and zlib.crc32(records_data) != chunk.uncompressed_crc:
        intact = False
    if not intact:
        walk.problems.append(
            f"chunk at byte {position} fails its size or CRC check: its {len(records)} records up to the first malformed one are kept and may be corrupt"
        )
    yield from records


def _salvage_cut_chunk(body: memoryview, position: int, walk: _Walk) -> Iterator[Any]:
    """The complete records inside the chunk the file ends in."""
    try:
        compression, records_present = _parse_chunk_prefix(body)
    except _Damaged:
        return
    walk.chunks += 1
    try:
        records_data = _decompress(compression, records_present)
    except _Damaged as error:
        walk.problems.append(f"cut chunk at byte {position}: {error}")
        return
    records, used = _chunk_records(records_data)
    messages = sum(isinstance(record, Message) for record in records)
    assert walk.cut is not None
    walk.cut = CutRecord(walk.cut.kind, walk.cut.offset, walk.cut.declared_bytes, walk.cut.present_bytes, compression, messages)
    if records:
        if compression == "":
            walk.kept_bytes = position + walk.cut.present_bytes - (len(records_present) - used)
        else:
            walk.kept_bytes = position + walk.cut.present_bytes
    yield from records


def intact_records(data: bytes | mmap.mmap) -> Iterator[Any]:
    """The complete records of the MCAP file ``data``, in file order, up to where it stops
    being intact: Header, Schema, Channel, Message, Metadata and Attachment records, those
    inside the chunk a cut file ends in too. What recovery writes, for a reader of the cut file
    itself (:mod:`nao_lab.log.reader`)."""
    with memoryview(data) as view:
        records = _walk(view, _Walk())
        try:
            yield from records
        finally:
            records.close()  # a suspended walk holds views of ``data``


# ---------------------------------------------------------------------------------------------
# Writing the output.


def _first_chunk_compression(data: memoryview) -> str:
    """The compression of the input's first chunk ("" when none or no chunk): the output's."""
    position = _MAGIC_BYTES
    while position + _RECORD_HEADER_BYTES <= len(data):
        opcode = data[position]
        (length,) = struct.unpack_from("<Q", data, position + 1)
        if opcode == 0:
            break
        if opcode == Opcode.CHUNK:
            try:
                return _parse_chunk_prefix(data[position + _RECORD_HEADER_BYTES : position + _RECORD_HEADER_BYTES + length])[0]
            except _Damaged:
                break
        position += _RECORD_HEADER_BYTES + length
    return ""


def _check_paths(source: Path, destination: Path, overwrite: bool) -> None:
    if destination.resolve() == source.resolve() or (destination.exists() and os.path.samefile(source, destination)):
        raise ConfigError("the output is the input; recovery never writes over the file it reads", path=destination)
    if destination.is_dir():
        raise ConfigError("the output is a directory; name a file", path=destination)
    if destination.exists() and not overwrite:
        raise DestinationExistsError("the output exists; refusing to overwrite it", path=destination)
    if not destination.parent.is_dir():
        raise ConfigError("the output's directory does not exist", path=destination)


def recover_log(source: str | Path, destination: str | Path, *, overwrite: bool = False) -> RecoveryReport:
    """Write every recoverable record of the MCAP file ``source`` to a new, indexed MCAP file.

    The output is written beside ``destination`` under a temporary name and moved into place
    when it is complete, so a failed recovery leaves no half-written file and, with
    ``overwrite``, the previous file intact.

    Args:
        source: The log, complete or cut short.
        destination: The file to write.
        overwrite: Replace ``destination`` if it exists.

    Raises:
        LogReadError: When ``source`` is missing or not an MCAP file.
        DestinationExistsError: When ``destination`` exists and ``overwrite`` is False.
        ConfigError: When ``destination`` is ``source``, a directory or in a missing directory.
    """
    source = Path(source)
    destination = Path(destination)
    truncated = is_truncated(source)  # also refuses a missing or non-MCAP source
    _check_paths(source, destination, overwrite)
    temporary = destination.with_name(f".{destination.name}.recovering-{os.getpid()}")
    with open(source, "rb") as input_stream:
        mapped = mmap.mmap(input_stream.fileno(), 0, access=mmap.ACCESS_READ)
    report = RecoveryReport(
        source=source,
        destination=destination,
        truncated=truncated,
        data_section_complete=False,
        input_bytes=len(mapped),
        kept_bytes=_MAGIC_BYTES,
        output_bytes=0,
    )
    try:
        with open(temporary, "xb") as output:
            _recover_into(mapped, output, report)
            output.flush()
            os.fsync(output.fileno())
            report.output_bytes = output.tell()
        if overwrite:
            os.replace(temporary, destination)
        else:
            try:
                os.link(temporary, destination)  # unlike a rename, fails if a file appeared there meanwhile
            except FileExistsError:
                raise DestinationExistsError("the output exists; refusing to overwrite it", path=destination) from None
    finally:
        mapped.close()
        temporary.unlink(missing_ok=True)
    return report


def _recover_into(mapped: mmap.mmap | bytes, output: BinaryIO, report: RecoveryReport, compress: bool = False) -> None:
    """Every recoverable record of ``mapped`` into ``output``: chunks compressed as the
    source's first chunk was, or with zstd when ``compress`` (to fit where the source was)."""
    from mcap.writer import CompressionType, Writer

    walk = _Walk()
    with memoryview(mapped) as data:
        compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}.get(_first_chunk_compression(data), CompressionType.NONE)
        if compress:
            compression = CompressionType.ZSTD
        records = _walk(data, walk)
        try:
            first = next(records, None)
            if first is not None and not isinstance(first, Header):
                raise LogReadError("not an MCAP file: its first record is not a header", report.source)
            writer = Writer(output, chunk_size=OUTPUT_CHUNK_SIZE_BYTES, compression=compression)
            writer.start(profile="" if first is None else first.profile, library="nao_lab" if first is None else first.library)
            ids = _Ids()
            for record in records:
                _write_record(writer, record, ids, report, walk)
        finally:
            records.close()  # a suspended walk holds views of the mapped file
    if report.truncated:
        report.kept_bytes = walk.kept_bytes
        report.cut = walk.cut
    else:
        report.kept_bytes = report.input_bytes
    report.data_section_complete = walk.data_section_complete
    report.chunks = walk.chunks
    report.problems.extend(walk.problems)
    writer.add_metadata(
        RECOVER_METADATA_NAME,
        {
            "source": report.source.name,
            "source_bytes": str(report.input_bytes),
            "truncated": str(report.truncated).lower(),
            "kept_bytes": str(report.kept_bytes),
            "messages": str(report.message_count),
            "input": report.describe_input(),
            "recovered_at": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        },
    )
    writer.finish()


@dataclass
class _Ids:
    """Input ids to output ids: schemas by id, channels by id (with their topic)."""

    schemas: dict[int, int] = field(default_factory=dict)
    channels: dict[int, tuple[int, str]] = field(default_factory=dict)


def _write_record(writer: Any, record: Any, ids: _Ids, report: RecoveryReport, walk: _Walk) -> None:
    """Write one recovered record to the output."""
    if isinstance(record, Message):
        channel = ids.channels.get(record.channel_id)
        if channel is None:
            walk.problems.append(f"message at {record.log_time} ns on unknown channel {record.channel_id}: dropped")
            return
        channel_id, topic = channel
        writer.add_message(
            channel_id=channel_id,
            log_time=record.log_time,
            publish_time=record.publish_time,
            data=record.data,
            sequence=record.sequence,
        )
        report.messages_per_topic[topic] += 1
    elif isinstance(record, Schema):
        if record.id not in ids.schemas:  # MCAP allows a schema to be repeated
            ids.schemas[record.id] = writer.register_schema(name=record.name, encoding=record.encoding, data=record.data)
            report.ids_renumbered |= ids.schemas[record.id] != record.id
    elif isinstance(record, Channel):
        if record.id in ids.channels:
            return
        if record.schema_id != 0 and record.schema_id not in ids.schemas:
            walk.problems.append(f"channel {record.topic} names schema {record.schema_id}, which the file lacks: written without one")
        channel_id = writer.register_channel(
            topic=record.topic,
            message_encoding=record.message_encoding,
            schema_id=ids.schemas.get(record.schema_id, 0),
            metadata=dict(record.metadata),
        )
        ids.channels[record.id] = (channel_id, record.topic)
        report.ids_renumbered |= channel_id != record.id
    elif isinstance(record, Metadata):
        writer.add_metadata(record.name, dict(record.metadata))
        report.metadata.append(record.name)
    elif isinstance(record, Attachment):
        writer.add_attachment(
            create_time=record.create_time,
            log_time=record.log_time,
            name=record.name,
            media_type=record.media_type,
            data=record.data,
        )
        report.attachments.append(record.name)


def recover_in_place(path: str | Path) -> RecoveryReport:
    """Make the log at ``path`` a valid, indexed MCAP file again, keeping every complete
    message: what a trial does when its writer died or its disk filled.

    The new file is written beside the old one and moved over it. Where the disk has no room
    for both (it filled), the new file is built in memory, its chunks compressed with zstd
    (a trial's JSON and base64 images shrink by a quarter or more: it fits where the cut file
    was, with its index), and written over the old one; if even that does not fit, the old
    bytes are put back as they were, and the error is raised.

    Raises:
        LogReadError: ``path`` is missing or not an MCAP file.
        OSError: The disk has no room even for the recovered file alone.
    """
    path = Path(path)
    temporary = path.with_name(f".{path.name}.recovered-{os.getpid()}")
    try:
        report = recover_log(path, temporary, overwrite=True)
        os.replace(temporary, path)
        report.destination = path
        return report
    except OSError as error:
        temporary.unlink(missing_ok=True)
        if error.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
    original = path.read_bytes()
    report = RecoveryReport(
        source=path,
        destination=path,
        truncated=is_truncated(path),
        data_section_complete=False,
        input_bytes=len(original),
        kept_bytes=_MAGIC_BYTES,
        output_bytes=0,
    )
    recovered = io.BytesIO()
    _recover_into(original, recovered, report, compress=True)
    try:
        with open(path, "r+b") as stream:
            stream.truncate(0)
            stream.write(recovered.getbuffer())
            stream.flush()
            os.fsync(stream.fileno())
    except OSError:
        with open(path, "r+b") as stream:  # the old bytes fit where they were
            stream.truncate(0)
            stream.write(original)
        raise
    report.output_bytes = recovered.tell()
    return report
