"""The MCAP trial recorder: a context manager whose writing happens in another process.

The control loop calls :meth:`Recorder.record` at 50-100 Hz and must not be disturbed. In
CPython a pure-Python thread in the loop's process makes every tick wait for the GIL switch
interval (about 5 ms), so JSON serialisation, MCAP chunking, compression and file I/O run in a
separate *writer process* (multiprocessing, ``spawn`` context: a fresh interpreter, so none of
the fork-with-threads hazards). The caller side only checks the topic and stamp, pickles the
message dict (about 1.5 us) and appends it to a :class:`queue.SimpleQueue` (C code). A feeder
thread sends the items down a one-way pipe to the writer; it spends its time blocked in
``get()`` or ``write()`` with the GIL released, so it never holds the GIL when the loop wakes
up. When too many items wait, the message is dropped and counted, never waited for: a late
tick is worse than a missing log line.

Only the trial process holds the sending end of the pipe, so when it dies the writer reads
end-of-file (even in the middle of a half-sent image) instead of waiting forever.

The writer process is :mod:`nao_lab.log.writer` (crash safety: a chunk is flushed every
``flush_interval_s``, 0.5 s by default, so a killed trial keeps all but its last half second;
:mod:`nao_lab.log.reader` reads such truncated files). What recording costs a control loop
is measured by :mod:`nao_lab.log.bench`.

Images: ``record_image_jpeg`` stores the camera's JPEG bytes as they are (the data of a
protobuf foxglove.CompressedImage); nothing is decoded or re-encoded. Chunks are zstd-compressed
by default: the 50 Hz JSON shrinks to about 0.42 of its size, JPEG data stays as it is (zstd
costs about 0.2 ms a 1080p frame, in the writer process), and a chunk a crash cuts is still
read up to its last whole zstd block (:mod:`nao_lab.log.recover`).
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection
import pickle
import queue as queue_module
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nao_lab.errors import MessageSchemaError, RecorderError, UnknownTopicError
from nao_lab.ipc import enlarge_pipe, stop_process
from nao_lab.log import foxglove_protobuf
from nao_lab.log.schemas import IMAGE_TOPIC, LOG_FORMAT_VERSION, TOPICS, TopicSpec, schema_dict
from nao_lab.log.writer import (
    CLOSE,
    KIND_IMAGE,
    KIND_MESSAGE,
    RECORDER_METADATA_NAME,
    RECORDER_STATS_METADATA_NAME,
    ChannelSpec,
    WriterOptions,
    writer_main,
)

logger = logging.getLogger(__name__)

#: Earliest accepted stamp: 2000-01-01T00:00:00Z [ns]. Anything earlier is a clock on epoch 0
#: (or a monotonic clock) rather than real UTC time.
MIN_STAMP_NS = 946_684_800 * 1_000_000_000
#: Latest accepted stamp: 2100-01-01T00:00:00Z [ns].
MAX_STAMP_NS = 4_102_444_800 * 1_000_000_000

_COMPRESSIONS = ("none", "zstd")
_JPEG_MAGIC = b"\xff\xd8"
# How often the caller side looks for a writer failure [ns]; a poll() costs about a microsecond.
_HEALTH_CHECK_PERIOD_NS = 100_000_000


#: Most queue items sent to the writer in one write.
_FEED_BATCH_MAX = 64


@dataclass(frozen=True)
class RecorderStats:
    """What a recorder wrote.

    Attributes:
        path: The log file.
        messages_written: Messages in the file.
        messages_dropped: Messages dropped on the caller side because the queue was full.
        messages_rejected: Messages the writer could not serialise (e.g. NaN, numpy scalars).
        first_rejection: Why the first rejected message was rejected, if any.
        chunks_flushed: Chunks closed and flushed to the OS.
        bytes_written: Size of the finished file [bytes].
        end_reason: "closed", "parent_died" or "terminated".
    """

    path: Path
    messages_written: int
    messages_dropped: int
    messages_rejected: int
    first_rejection: str | None
    chunks_flushed: int
    bytes_written: int
    end_reason: str


def _check_stamp(stamp_ns: Any, topic: str | None = None) -> int:
    if isinstance(stamp_ns, bool) or not hasattr(stamp_ns, "__index__"):
        raise RecorderError(f"stamp_ns must be an integer number of nanoseconds, got {stamp_ns!r}", topic=topic)
    stamp = int(stamp_ns)
    if not MIN_STAMP_NS <= stamp < MAX_STAMP_NS:
        raise RecorderError(
            f"stamp_ns {stamp} is not a real UTC time (expected nanoseconds since 1970 between "
            "2000 and 2100; epoch-0, negative and monotonic-clock stamps are refused: use "
            "time.time_ns() or the run's UTC clock)",
            topic=topic,
        )
    return stamp


def _software_versions() -> dict[str, str]:
    import platform
    from importlib import metadata

    versions = {"python": platform.python_version()}
    for package in ("nao-lab", "mcap"):
        try:
            versions[f"{package}_version"] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[f"{package}_version"] = "not installed (source tree)"
    return versions


def _check_metadata(metadata: Mapping[str, Mapping[str, str]] | None) -> dict[str, dict[str, str]]:
    checked: dict[str, dict[str, str]] = {}
    for name, record in (metadata or {}).items():
        if not isinstance(name, str) or not name:
            raise RecorderError(f"metadata record names must be non-empty strings, got {name!r}")
        if name in (RECORDER_METADATA_NAME, RECORDER_STATS_METADATA_NAME):
            raise RecorderError(f"metadata record name '{name}' is reserved for the recorder itself")
        if not isinstance(record, Mapping):
            raise RecorderError(f"metadata record '{name}' must be a dict of str to str, got {type(record).__name__}")
        for key, value in record.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise RecorderError(
                    f"metadata record '{name}': keys and values must be strings, got {key!r}: {value!r} "
                    "(serialise structured values, e.g. the resolved config as YAML or JSON text)"
                )
        checked[name] = dict(record)
    return checked


def _check_attachments(attachments: Sequence[tuple[str, str, bytes]] | None) -> list[tuple[str, str, bytes]]:
    checked = []
    for entry in attachments or ():
        if not (isinstance(entry, tuple | list) and len(entry) == 3):
            raise RecorderError(f"attachments are (name, media_type, bytes) triples, got {entry!r:.80}")
        name, media_type, data = entry
        if not isinstance(name, str) or not name or not isinstance(media_type, str) or not media_type:
            raise RecorderError(f"attachment name and media type must be non-empty strings, got {name!r}, {media_type!r}")
        if not isinstance(data, bytes | bytearray | memoryview):
            raise RecorderError(f"attachment '{name}': data must be bytes, got {type(data).__name__}")
        checked.append((name, media_type, bytes(data)))
    return checked


class Recorder:
    """Records a trial's messages into an MCAP file, from a writer process.

    The writer is started with multiprocessing's ``spawn`` method, so a script that creates a
    Recorder must guard its entry point with ``if __name__ == "__main__":``.

    Use it as a context manager::

        with Recorder(path, metadata={"config": {...}}, attachments=[...]) as recorder:
            recorder.record("/control/phase", stamp_ns, schemas.phase(...))
            recorder.record_image_jpeg(frame_stamp_ns, jpeg_bytes, "camera")

    The constructor returns once the writer process has created the file and written the
    schemas, channels, metadata and attachments; a writer that cannot (an unwritable directory,
    say) raises :class:`RecorderError` here. A writer that fails later (killed, a full disk)
    makes the next ``record`` call raise it, once; later calls drop their messages and count
    them (:attr:`messages_lost_after_failure`), so that logging never blocks what the caller
    must still do.

    Args:
        path: The .mcap file to create. It must not exist yet.
        metadata: Metadata records: name -> {key: value}, all strings.
        attachments: (name, media_type, bytes) files to embed, e.g. the config and gait files.
        validate: Check every message against its topic's JSON Schema on the caller side
            (raises :class:`MessageSchemaError`). Costs 50-500 us per message: for tests and
            development, not for live trials.
        topics: The channels of the log, topic -> spec. Defaults to :data:`schemas.TOPICS`.
        flush_interval_s: Longest time between chunk flushes [s]; bounds the loss on a crash.
        flush_message_count: Messages after which a chunk is flushed regardless of time.
        chunk_size_bytes: Chunk size that closes a chunk early [bytes].
        compression: Chunk compression, "zstd" (default) or "none".
        queue_max_messages: Messages the queue holds before record() starts dropping.
        start_timeout_s: How long to wait for the writer process to start [s].
        close_timeout_s: How long close() waits for the writer to finish the file [s].

    Raises:
        RecorderError: For bad arguments, an existing file, or a writer that cannot start.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        attachments: Sequence[tuple[str, str, bytes]] | None = None,
        *,
        validate: bool = False,
        topics: Mapping[str, TopicSpec] = TOPICS,
        flush_interval_s: float = 0.5,
        flush_message_count: int = 500,
        chunk_size_bytes: int = 4 * 1024 * 1024,
        compression: str = "zstd",
        queue_max_messages: int = 4000,
        start_timeout_s: float = 60.0,
        close_timeout_s: float = 60.0,
    ):
        self.path = Path(path)
        self._closed = True  # until the writer is up, close() has nothing to do
        self._stats: RecorderStats | None = None
        self._failure: RecorderError | None = None
        self._failure_raised = False
        self._dropped = 0
        self._lost_after_failure = 0
        #: Wait for the writer when the queue is full instead of dropping (for simulated time,
        #: where waiting costs nothing; a live loop must never wait, and drops and counts).
        self.wait_when_full = False
        self._close_timeout_s = float(close_timeout_s)
        if compression not in _COMPRESSIONS:
            raise RecorderError(f"compression must be one of {', '.join(_COMPRESSIONS)}, got {compression!r}")
        if not flush_interval_s > 0 or flush_message_count < 1 or chunk_size_bytes < 1 or queue_max_messages < 1:
            raise RecorderError("flush_interval_s must be > 0 and flush_message_count, chunk_size_bytes, queue_max_messages must be >= 1")
        if self.path.exists():
            raise RecorderError("the log file already exists; trial logs are never overwritten", path=self.path)
        self._topics = dict(topics)
        self._channel_index = {topic: index for index, topic in enumerate(self._topics)}
        self._image_index = self._channel_index.get(IMAGE_TOPIC, -1)
        self._validators: dict[str, Any] | None = self._build_validators() if validate else None
        checked_metadata = _check_metadata(metadata)
        checked_attachments = _check_attachments(attachments)

        context = multiprocessing.get_context("spawn")
        self._max_pending = int(queue_max_messages)
        self._pending: queue_module.SimpleQueue[Any] = queue_module.SimpleQueue()
        message_receiver, self._message_conn = context.Pipe(duplex=False)
        enlarge_pipe(self._message_conn.fileno())
        result_receiver, result_sender = context.Pipe(duplex=False)
        self._result_conn = result_receiver
        self._feeder_error: BaseException | None = None
        self._writer_stats: dict[str, Any] | None = None
        self._result_eof = False
        channels = [ChannelSpec(spec.topic, spec.schema_name, spec.schema_encoding, spec.schema_data, spec.message_encoding) for spec in self._topics.values()]
        options = WriterOptions(
            flush_interval_s=float(flush_interval_s),
            flush_message_count=int(flush_message_count),
            chunk_size_bytes=int(chunk_size_bytes),
            compression=compression,
            recorder_metadata={
                "flush_interval_s": str(flush_interval_s),
                "flush_message_count": str(flush_message_count),
                "compression": compression,
                "created_utc_ns": str(time.time_ns()),
                "log_format": str(LOG_FORMAT_VERSION),
                **_software_versions(),
            },
        )
        # daemon: if the trial exits without close(), multiprocessing terminates the writer at
        # interpreter exit, and SIGTERM makes the writer finish the file rather than leave it cut.
        self._process = context.Process(
            target=writer_main,
            name="nao-lab-recorder",
            args=(str(self.path), channels, checked_metadata, checked_attachments, message_receiver, result_sender, options),
            daemon=True,
        )
        self._process.start()
        # Each process keeps only its own ends, so end-of-file tells either side the other is gone.
        result_sender.close()
        message_receiver.close()
        self._wait_until_ready(float(start_timeout_s))
        self._feeder = threading.Thread(target=self._feed, name="nao-lab-recorder-feeder", daemon=True)
        self._feeder.start()
        self._closed = False
        self._next_check_ns = time.monotonic_ns() + _HEALTH_CHECK_PERIOD_NS

    # ------------------------------------------------------------------ public API

    @property
    def topics(self) -> tuple[str, ...]:
        """The declared topics of this log."""
        return tuple(self._topics)

    @property
    def writer_pid(self) -> int | None:
        """Process id of the writer process (for supervision and diagnostics)."""
        return self._process.pid

    @property
    def messages_dropped(self) -> int:
        """Messages dropped so far because the writer fell behind."""
        return self._dropped

    @property
    def messages_lost_after_failure(self) -> int:
        """Messages dropped because the writer had failed (after its failure was raised)."""
        return self._lost_after_failure

    @property
    def failure(self) -> RecorderError | None:
        """The writer's failure, once the recorder has seen it (None while it is healthy)."""
        if self._failure is None and not self._closed:
            self._check_writer()
        return self._failure

    def record(self, topic: str, stamp_ns: int, message: Mapping[str, Any]) -> None:
        """Queue one message for the log. Never blocks.

        Args:
            topic: A declared topic (see :data:`schemas.TOPICS`).
            stamp_ns: Log time [ns since the UTC epoch]: the stamp of the data the message
                derives from (a frame's capture time, a tick's deadline).
            message: The message dict, as the builders of :mod:`nao_lab.log.schemas` make
                it. It is copied (pickled) here, so the caller may reuse it.

        Raises:
            UnknownTopicError: For a topic the log does not declare.
            RecorderError: For a stamp that is not real UTC time, a closed recorder, or a
                writer that failed.
            MessageSchemaError: When validation is on and the message does not match.
        """
        index = self._channel_index.get(topic)
        if index is None:
            raise UnknownTopicError(topic, tuple(self._topics))
        stamp = _check_stamp(stamp_ns, topic)
        if self._validators is not None:
            self._validate(topic, message)
        self._enqueue((KIND_MESSAGE, index, stamp, pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)))

    def record_image_jpeg(self, stamp_ns: int, jpeg_bytes: bytes, frame_id: str = "camera") -> None:
        """Queue one camera frame for /camera/image, JPEG bytes stored as they are.

        Args:
            stamp_ns: Capture time of the frame [ns since the UTC epoch].
            jpeg_bytes: The JPEG file bytes (bytes, bytearray, memoryview or a uint8 array as
                ``cv2.imencode`` returns it).
            frame_id: The camera's frame name.

        Raises:
            RecorderError: When the log has no image topic, the bytes are not JPEG, or for a
                bad stamp, a closed recorder or a failed writer.
        """
        if self._image_index < 0:
            raise UnknownTopicError(IMAGE_TOPIC, tuple(self._topics))
        stamp = _check_stamp(stamp_ns, IMAGE_TOPIC)
        data = jpeg_bytes if isinstance(jpeg_bytes, bytes) else bytes(memoryview(jpeg_bytes))
        if data[:2] != _JPEG_MAGIC:
            raise RecorderError("image data is not JPEG (no FF D8 start-of-image marker)", topic=IMAGE_TOPIC)
        if self._validators is not None and not isinstance(frame_id, str):
            raise MessageSchemaError(IMAGE_TOPIC, "foxglove.CompressedImage", "$.frame_id", "frame_id must be a string")
        self._enqueue((KIND_IMAGE, self._image_index, stamp, (data, str(frame_id))))

    def close(self) -> RecorderStats:
        """Finish the file (remaining messages, summary, footer) and stop the writer.

        Idempotent: later calls return the same statistics.

        Returns:
            What was written.

        Raises:
            RecorderError: When the writer failed and that failure was not raised before, or
                when it does not finish within ``close_timeout_s``.
        """
        if self._stats is not None or self._closed and self._failure is None:
            return self._stats if self._stats is not None else self._empty_stats("closed")
        self._closed = True
        writer_stats: dict[str, Any] | None = None
        self._pending.put(CLOSE)  # the feeder sends it after everything queued before it
        self._feeder.join(timeout=self._close_timeout_s)
        self._check_writer()
        if self._failure is None or self._writer_stats is not None:
            writer_stats = self._wait_for_closed()
        self._shutdown_process()
        self._stats = self._make_stats(writer_stats)
        if self._failure is not None and not self._failure_raised:
            self._failure_raised = True
            raise self._failure
        if self._stats.messages_dropped or self._stats.messages_rejected:
            logger.warning(
                "trial log %s: %d messages dropped (writer behind), %d rejected (%s)",
                self.path,
                self._stats.messages_dropped,
                self._stats.messages_rejected,
                self._stats.first_rejection,
            )
        return self._stats

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: object, exc: object, traceback: object) -> None:
        if exc_type is None:
            self.close()
            return
        # An exception is already on its way: finish the file, and do not mask that exception.
        try:
            self.close()
        except RecorderError as error:
            logger.error("closing trial log %s: %s", self.path, error)

    # ------------------------------------------------------------------ internals

    def _build_validators(self) -> dict[str, Any]:
        from jsonschema import Draft202012Validator

        validators: dict[str, Any] = {}
        by_schema: dict[str, Any] = {}
        for topic, spec in self._topics.items():
            if spec.schema_name not in by_schema:
                by_schema[spec.schema_name] = Draft202012Validator(json_schema_for(spec))
            validators[topic] = by_schema[spec.schema_name]
        return validators

    def _validate(self, topic: str, message: Mapping[str, Any]) -> None:
        import json

        from jsonschema.exceptions import best_match

        assert self._validators is not None  # only called when validation is on
        spec = self._topics[topic]
        error = best_match(self._validators[topic].iter_errors(message))
        if error is not None:
            raise MessageSchemaError(topic, spec.schema_name, error.json_path, error.message)
        if spec.is_protobuf:
            try:
                foxglove_protobuf.encode(spec.schema_name, message)
            except ValueError as exc:
                raise MessageSchemaError(topic, spec.schema_name, "$", f"not encodable as protobuf: {exc}") from None
            return
        try:
            json.dumps(message, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise MessageSchemaError(topic, spec.schema_name, "$", f"not serialisable as strict JSON: {exc}") from None

    def _enqueue(self, item: tuple[int, int, int, Any]) -> None:
        if self._closed:
            raise RecorderError("the recorder is closed", path=self.path)
        now_ns = time.monotonic_ns()
        if now_ns >= self._next_check_ns:
            self._next_check_ns = now_ns + _HEALTH_CHECK_PERIOD_NS
            self._check_writer()
        if self.wait_when_full:
            # simulated time: the loop may wait for the writer, and nothing is dropped
            while self._pending.qsize() >= self._max_pending and self._failure is None:
                time.sleep(0.001)
                self._check_writer()
        if self._failure is not None:
            self._raise_failure_once()
            return
        if not self.wait_when_full and self._pending.qsize() >= self._max_pending:
            if self._dropped == 0:
                logger.warning("trial log %s: the writer is behind; dropping messages", self.path)
            self._dropped += 1
            return
        self._pending.put(item)

    def _raise_failure_once(self) -> None:
        """A writer failure is raised to the caller once; every message after it is dropped
        and counted, so that a caller that carries on (the safe stop) is never stopped by the
        log again."""
        if not self._failure_raised:
            self._failure_raised = True
            raise self._failure
        self._lost_after_failure += 1

    def _feed(self) -> None:
        """Feeder thread: sends queued items to the writer process, in order, until CLOSE."""
        dumps = pickle.dumps
        protocol = pickle.HIGHEST_PROTOCOL
        send_bytes = self._message_conn.send_bytes
        try:
            while True:
                # everything queued so far goes in one write: one wake-up of the writer, and
                # one pickle and one system call here, instead of one per message
                batch = [self._pending.get()]
                while batch[-1] is not CLOSE and len(batch) < _FEED_BATCH_MAX:
                    try:
                        batch.append(self._pending.get_nowait())
                    except queue_module.Empty:
                        break
                send_bytes(dumps(batch, protocol=protocol))
                if batch[-1] is CLOSE:
                    return
        except (OSError, ValueError) as error:
            # The writer is gone (broken pipe); the caller side reports it on its next check.
            self._feeder_error = error

    def _receive_results(self) -> None:
        """Take in what the writer reported so far: failures, and its final statistics."""
        try:
            while not self._result_eof and self._result_conn.poll():
                kind, payload = self._result_conn.recv()
                if kind == "error":
                    self._fail(RecorderError(f"the log writer failed: {payload}", path=self.path))
                elif kind == "closed":
                    self._writer_stats = payload
        except (EOFError, OSError):
            self._result_eof = True

    def _check_writer(self) -> None:
        if self._failure is not None:
            return
        self._receive_results()
        if self._failure is not None:
            return
        # a writer that ended for any reason but our close (a SIGTERM, its parent gone) finished
        # on its own, whether its stats came before our close or with it
        if self._writer_stats is not None and self._writer_stats["end_reason"] != "closed":
            self._fail(
                RecorderError(
                    f"the log writer finished the file on its own ({self._writer_stats['end_reason']}); later messages are not recorded",
                    path=self.path,
                )
            )
        elif self._feeder_error is not None:
            self._fail(RecorderError(f"the log writer does not take messages any more: {self._feeder_error}", path=self.path))
        elif not self._process.is_alive() and self._writer_stats is None:
            self._fail(RecorderError(f"the log writer process exited unexpectedly (exit code {self._process.exitcode})", path=self.path))

    def _fail(self, error: RecorderError) -> None:
        if self._failure is None:
            self._failure = error

    def _wait_until_ready(self, timeout_s: float) -> None:
        ready = multiprocessing.connection.wait([self._result_conn, self._process.sentinel], timeout_s)
        message = None
        if self._result_conn in ready:
            try:
                message = self._result_conn.recv()
            except (EOFError, OSError):
                message = None
        if message is not None and message[0] == "ready":
            return
        if message is not None and message[0] == "error":
            error = RecorderError(f"the log writer could not start: {message[1]}", path=self.path)
        elif not ready:
            error = RecorderError(f"the log writer did not start within {timeout_s:g} s", path=self.path)
        else:
            error = RecorderError(f"the log writer process exited at start (exit code {self._process.exitcode})", path=self.path)
        self._shutdown_process()
        raise error

    def _wait_for_closed(self) -> dict[str, Any] | None:
        deadline = time.monotonic() + self._close_timeout_s
        while self._writer_stats is None:
            self._receive_results()
            if self._writer_stats is not None:
                break
            if self._result_eof or not self._process.is_alive() and not self._result_conn.poll():
                self._fail(RecorderError(f"the log writer exited (code {self._process.exitcode}) before finishing", path=self.path))
                return None
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._fail(RecorderError(f"the log writer did not finish within {self._close_timeout_s:g} s", path=self.path))
                return None
            multiprocessing.connection.wait([self._result_conn, self._process.sentinel], remaining)
        return self._writer_stats

    def _shutdown_process(self) -> None:
        stop_process(self._process)
        # Closing our end also unblocks a feeder stuck on a full pipe to a dead writer.
        self._message_conn.close()
        self._result_conn.close()

    def _empty_stats(self, end_reason: str) -> RecorderStats:
        return RecorderStats(self.path, 0, self._dropped, 0, None, 0, 0, end_reason)

    def _make_stats(self, writer_stats: dict[str, Any] | None) -> RecorderStats:
        if writer_stats is None:
            size = self.path.stat().st_size if self.path.exists() else 0
            return RecorderStats(self.path, 0, self._dropped, 0, None, 0, size, "failed")
        return RecorderStats(
            path=self.path,
            messages_written=writer_stats["messages_written"],
            messages_dropped=self._dropped,
            messages_rejected=writer_stats["messages_rejected"],
            first_rejection=writer_stats["first_rejection"],
            chunks_flushed=writer_stats["chunks_flushed"],
            bytes_written=writer_stats["bytes_written"],
            end_reason=writer_stats["end_reason"],
        )


def json_schema_for(spec: TopicSpec) -> dict[str, Any]:
    """The parsed JSON Schema of a topic."""
    return schema_dict(spec.schema_name)
