"""The MCAP writer process of a :class:`~nao_lab.log.recorder.Recorder`.

The writer runs in a fresh interpreter (multiprocessing ``spawn``): it takes pickled queue
items from a one-way pipe, serialises them (Foxglove's types as protobuf, nao-lab's own
messages as JSON: each channel as its topic declares, :class:`nao_lab.log.schemas.TopicSpec`),
writes MCAP chunks and flushes them. The recorder on the trial's side only checks, pickles and
queues; everything slow happens here.

Crash safety: the writer closes the current chunk and flushes it to the OS every
``flush_interval_s`` and every ``flush_message_count`` messages, so after a SIGKILL of the
trial (and the writer with it) the file keeps everything but the last half second or so. If
only the trial process dies, the writer reads end-of-file on its pipe (or sees its parent's
sentinel close), writes what is still queued and finishes the file with its summary. It
ignores SIGINT, so Ctrl-C in a terminal reaches the trial, which then closes the recorder;
SIGTERM makes it finish the file and exit. It runs at idle priority so that it yields the
CPU to the control loop.

Queue items are ``(kind, channel index, stamp_ns, payload)``: :data:`KIND_MESSAGE` with a
pickled message dict, :data:`KIND_IMAGE` with ``(jpeg bytes, frame_id)`` (a
foxglove.CompressedImage holding the bytes as they are); :data:`CLOSE`
ends the stream. They cross the pipe in batches: each write is a pickled list of items.
"""

from __future__ import annotations

import functools
import multiprocessing
import pickle
import signal
import time
from dataclasses import dataclass, field
from typing import Any

from nao_lab.ipc import name_this_process, send_quietly
from nao_lab.log import foxglove_protobuf
from nao_lab.priorities import WRITER_NICE, yield_this_thread

#: Metadata record the writer writes itself at the start of every log.
RECORDER_METADATA_NAME = "nao_lab.recorder"
#: Metadata record the writer writes when it finishes a log (counts, end reason).
RECORDER_STATS_METADATA_NAME = "nao_lab.recorder_stats"

#: Queue item kind: a pickled message dict.
KIND_MESSAGE = 0
#: Queue item kind: (JPEG bytes, frame_id) for the image topic.
KIND_IMAGE = 1
#: The item that ends the stream.
CLOSE = None


@dataclass(frozen=True)
class ChannelSpec:
    """A channel as the writer registers it (what :class:`nao_lab.log.schemas.TopicSpec` says
    of its topic, in plain values for the writer process)."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str


# How long the writer waits on an empty queue before checking its clocks and its parent [s].
_WRITER_POLL_S = 0.05


@dataclass(frozen=True)
class WriterOptions:
    """How the writer writes: flush policy, chunking, compression, and its own metadata."""

    flush_interval_s: float
    flush_message_count: int
    chunk_size_bytes: int
    compression: str
    recorder_metadata: dict[str, str] = field(default_factory=dict)


def writer_main(
    path: str,
    channels: list[ChannelSpec],
    metadata: dict[str, dict[str, str]],
    attachments: list[tuple[str, str, bytes]],
    message_conn: Any,
    result_conn: Any,
    options: WriterOptions,
) -> None:
    """Entry point of the writer process. Reports ("ready"|"error"|"closed", payload) on result_conn."""
    name_this_process("nao-lab-writer")
    # Ctrl-C in a terminal goes to the whole process group; the trial handles it and closes us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    terminate_requested = []
    signal.signal(signal.SIGTERM, lambda signum, frame: terminate_requested.append(signum))
    _lower_priority()
    try:
        writer = _LogWriter(path, channels, metadata, attachments, options)
    except Exception as error:
        result_conn.send(("error", f"cannot create the log file: {type(error).__name__}: {error}"))
        result_conn.close()
        raise SystemExit(1) from None
    result_conn.send(("ready", None))
    parent = multiprocessing.parent_process()
    end_reason = "closed"
    failed = False
    try:
        while True:
            if terminate_requested:
                end_reason = "terminated"
                writer.drain(message_conn)
                break
            try:
                batch = pickle.loads(message_conn.recv_bytes()) if message_conn.poll(_WRITER_POLL_S) else []
            except (EOFError, OSError):
                # Only the trial process holds the sending end: it is gone, maybe mid-message.
                end_reason = "parent_died"
                break
            if writer.write_batch(batch):
                break
            if not batch and parent is not None and not parent.is_alive():
                end_reason = "parent_died"
                writer.drain(message_conn)
                break
            writer.maybe_flush()
    except Exception as error:
        failed = True
        send_quietly(result_conn, ("error", f"{type(error).__name__}: {error}"))
    try:
        stats = writer.finish(end_reason)
        result_conn.send(("closed", stats))
    except Exception as error:
        failed = True
        send_quietly(result_conn, ("error", f"cannot finish the log file: {type(error).__name__}: {error}"))
    try:
        result_conn.close()
    except OSError:
        pass
    if failed:
        raise SystemExit(1)


def _lower_priority() -> None:
    """Make the writer yield the CPU to the control loop and vision whenever they want it.

    A higher nice (:data:`nao_lab.priorities.WRITER_NICE`): the loop and vision (real time, or
    nice 0 and below) come first, and the writer still gets its share beside a busy program,
    so that the log is written whatever else runs. It needs ~10 % of a core for a 1080p image
    per tick; if it falls behind, its queue grows, then messages are dropped and counted,
    never the loop delayed.
    """
    yield_this_thread(WRITER_NICE)


class _LogWriter:
    """The MCAP side of the writer process: channels, serialisation, flush policy."""

    def __init__(
        self,
        path: str,
        channels: list[ChannelSpec],
        metadata: dict[str, dict[str, str]],
        attachments: list[tuple[str, str, bytes]],
        options: WriterOptions,
    ):
        from mcap.writer import CompressionType, Writer

        self._options = options
        # "x": never overwrite an existing log, even if one appeared since the caller checked.
        self._stream = open(path, "xb")
        self._writer = Writer(
            self._stream,
            chunk_size=options.chunk_size_bytes,
            compression=CompressionType.ZSTD if options.compression == "zstd" else CompressionType.NONE,
        )
        self._writer.start(profile="", library="nao_lab")
        schema_ids: dict[str, int] = {}
        self._channel_ids: list[int] = []
        self._topics = [channel.topic for channel in channels]
        # per channel, message dict -> bytes
        self._encoders = [self._encoder(channel) for channel in channels]
        for channel in channels:
            if channel.schema_name not in schema_ids:
                schema_ids[channel.schema_name] = self._writer.register_schema(
                    name=channel.schema_name, encoding=channel.schema_encoding, data=channel.schema_data
                )
            self._channel_ids.append(
                self._writer.register_channel(topic=channel.topic, message_encoding=channel.message_encoding, schema_id=schema_ids[channel.schema_name])
            )
        now_ns = time.time_ns()
        self._writer.add_metadata(RECORDER_METADATA_NAME, dict(options.recorder_metadata))
        for name, record in metadata.items():
            self._writer.add_metadata(name, record)
        for name, media_type, data in attachments:
            self._writer.add_attachment(create_time=now_ns, log_time=now_ns, name=name, media_type=media_type, data=data)
        self._writer.flush()
        self._messages_written = 0
        self._messages_rejected = 0
        self._first_rejection: str | None = None
        self._chunks_flushed = 0
        self._unflushed = 0
        self._last_flush = time.monotonic()
        self._finished = False

    def _encoder(self, channel: ChannelSpec) -> Any:
        return functools.partial(foxglove_protobuf.encode_for_channel, channel.message_encoding, channel.schema_name)

    def write_batch(self, batch: list) -> bool:
        """Write one write's worth of queue items; True when it ends with :data:`CLOSE`."""
        for item in batch:
            if item is CLOSE:
                return True
            self.write_item(item)
            self.maybe_flush()  # the flush policy counts messages, however they arrived
        return False

    def write_item(self, item: tuple[int, int, int, Any]) -> None:
        kind, index, stamp_ns, payload = item
        try:
            if kind == KIND_IMAGE:
                data, frame_id = payload
                encoded = foxglove_protobuf.compressed_image(stamp_ns, data, frame_id)
            else:
                encoded = self._encoders[index](pickle.loads(payload))
        except (TypeError, ValueError, pickle.UnpicklingError) as error:
            self._messages_rejected += 1
            if self._first_rejection is None:
                self._first_rejection = f"{self._topics[index]}: {type(error).__name__}: {error}"
            return
        self._writer.add_message(channel_id=self._channel_ids[index], log_time=stamp_ns, publish_time=stamp_ns, data=encoded, sequence=self._messages_written)
        self._messages_written += 1
        self._unflushed += 1

    def maybe_flush(self) -> None:
        if self._unflushed == 0:
            return
        if self._unflushed >= self._options.flush_message_count or time.monotonic() - self._last_flush >= self._options.flush_interval_s:
            self._writer.flush()
            self._chunks_flushed += 1
            self._unflushed = 0
            self._last_flush = time.monotonic()

    def drain(self, message_conn: Any) -> None:
        """Write whatever is still in the pipe (after a parent's death or SIGTERM)."""
        while True:
            try:
                if not message_conn.poll(_WRITER_POLL_S):
                    return
                batch = pickle.loads(message_conn.recv_bytes())
            except (EOFError, OSError):
                return
            if self.write_batch(batch):
                return
            self.maybe_flush()

    def finish(self, end_reason: str) -> dict[str, Any]:
        self._writer.add_metadata(
            RECORDER_STATS_METADATA_NAME,
            {
                "messages_written": str(self._messages_written),
                "messages_rejected": str(self._messages_rejected),
                "first_rejection": self._first_rejection or "",
                "end_reason": end_reason,
            },
        )
        self._writer.finish()
        self._stream.flush()
        bytes_written = self._stream.tell()
        self._stream.close()
        return {
            "messages_written": self._messages_written,
            "messages_rejected": self._messages_rejected,
            "first_rejection": self._first_rejection,
            "chunks_flushed": self._chunks_flushed + 1,
            "bytes_written": bytes_written,
            "end_reason": end_reason,
        }
