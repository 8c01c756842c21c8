"""The trial live in Foxglove: what the log records, served over Foxglove's WebSocket protocol.

``nao-lab run-trial --foxglove [PORT]`` opens the server of the ``foxglove-sdk`` package
(``nao-lab[foxglove]``, imported only then) on 127.0.0.1, with one channel per topic of the
log (:data:`nao_lab.log.schemas.TOPICS`: the same names, schemas and encodings: Foxglove's
types as protobuf, the camera's JPEG as its own bytes, nao-lab's messages as JSON under their
JSON Schemas), and forwards every message the runner records. Foxglove or Lichtblick opened on
``ws://127.0.0.1:PORT`` with the shipped layout (:mod:`nao_lab.log.foxglove`) then shows the
trial as it runs, as it would show its log afterwards.

The control loop must not notice it. :meth:`FoxgloveLive.record` runs inside the tick, so it
does what :class:`nao_lab.dashboard.feed.DashboardFeed` does: a length check and an append to
a bounded :class:`collections.deque` (atomic in CPython, no lock, no system call); a full
queue drops its oldest message and counts it. A sender thread wakes every ``period_s``,
serialises what has queued up as the log's writer does (:meth:`TopicSpec.encode`; the
camera's JPEG in a protobuf foxglove.CompressedImage) and hands it to the SDK, whose own threads (Rust, without
the GIL) send it. The sender shares the loop's GIL, so it is one of the loop's companions
(:func:`nao_lab.priorities.favour_companions` takes every thread that exists when the walk
starts); it serialises only the channels a client subscribed to, so with no client connected
it costs next to nothing. A slow client is the SDK's to handle: each client has a backlog of
:data:`CLIENT_BACKLOG_MESSAGES`, and the oldest message in it is dropped when it is full.

The server checks no token (the SDK has no hook to refuse a connection), and a live trial
shows the lab's camera: it listens on loopback only, and any other host is refused
(:func:`check_foxglove_host`). Another machine reaches it through an SSH tunnel, which
authenticates it: ``ssh -N -L 8765:127.0.0.1:8765 LAB_MACHINE``. Clients only read: the
server advertises no capability (no publishing, parameters or services), so nothing in
Foxglove can move the robot.

The SDK 0.30 speaks the protocol under the name ``foxglove.sdk.v1`` (the framing of
``foxglove.websocket.v1``, renamed): Foxglove connects, Lichtblick from its release with
``foxglove.sdk.v1`` support on.
"""

from __future__ import annotations

import importlib
import logging
import os
import threading
from collections import deque
from collections.abc import Callable, Mapping
from types import ModuleType
from typing import Any

from nao_lab.dashboard.security import is_loopback_host
from nao_lab.errors import ConfigError, MissingDependencyError
from nao_lab.log import foxglove_protobuf
from nao_lab.log.schemas import IMAGE_TOPIC, TOPICS, TopicSpec
from nao_lab.priorities import HELPER_NICE

logger = logging.getLogger(__name__)

#: The command that installs the SDK.
FOXGLOVE_INSTALL_HINT = "pip install 'nao-lab[foxglove]'"
#: The port Foxglove's "Open connection" proposes.
DEFAULT_FOXGLOVE_PORT = 8765
#: The WebSocket subprotocol of the SDK's server.
FOXGLOVE_SUBPROTOCOL = "foxglove.sdk.v1"
#: Messages queued for the sender before the oldest are dropped (about 2 s of a 50 Hz trial's
#: messages: a sender held up longer than that sends what is fresh, not what is old).
DEFAULT_MAX_PENDING = 2048
#: Camera frames queued for the sender before the oldest are dropped (each is ~100 kB).
DEFAULT_MAX_PENDING_IMAGES = 8
#: How often the sender thread sends what has queued up [s]: Foxglove redraws at 60 Hz at most.
SEND_PERIOD_S = 0.01
#: Messages each client's queue holds in the SDK before its oldest is dropped.
CLIENT_BACKLOG_MESSAGES = 1024
#: The server's name, as Foxglove shows it.
SERVER_NAME = "nao-lab trial"


def load_foxglove() -> ModuleType:
    """Import and return the ``foxglove`` module (the ``foxglove-sdk`` package).

    Raises:
        MissingDependencyError: It is not installed; the message gives the install command.
    """
    try:
        return importlib.import_module("foxglove")
    except ImportError:
        raise MissingDependencyError("foxglove-sdk", FOXGLOVE_INSTALL_HINT) from None


def check_foxglove_host(host: str) -> None:
    """Refuse a host that other machines reach: the SDK's server cannot check a token.

    Raises:
        ConfigError: ``host`` is not a loopback address.
    """
    if not isinstance(host, str) or not is_loopback_host(host):
        raise ConfigError(
            f"the Foxglove server checks no token, so it listens on loopback only, not on {host!r}: "
            "from another machine, tunnel it over SSH (ssh -N -L 8765:127.0.0.1:8765 LAB_MACHINE)",
            field="--foxglove",
        )


class FoxgloveLive:
    """The trial's messages to Foxglove clients, from a sender thread; a context manager.

    The runner calls :meth:`record` and :meth:`record_image_jpeg` as it calls the recorder's
    (:attr:`nao_lab.trial.runner.TrialRunner.foxglove`); both never block and never raise.

    Args:
        port: The TCP port (0: a free one, see :attr:`port`).
        host: A loopback address (see :func:`check_foxglove_host`).
        topics: The channels, topic -> spec (default: the log's, :data:`schemas.TOPICS`).
        max_pending: Messages queued before the oldest are dropped.
        max_pending_images: Camera frames queued before the oldest are dropped.
        period_s: How often the sender thread sends what has queued up [s].

    Raises:
        MissingDependencyError: ``foxglove-sdk`` is not installed.
        ConfigError: A host other than loopback, or a port the server cannot listen on.
    """

    def __init__(
        self,
        port: int = DEFAULT_FOXGLOVE_PORT,
        host: str = "127.0.0.1",
        topics: Mapping[str, TopicSpec] = TOPICS,
        max_pending: int = DEFAULT_MAX_PENDING,
        max_pending_images: int = DEFAULT_MAX_PENDING_IMAGES,
        period_s: float = SEND_PERIOD_S,
    ):
        check_foxglove_host(host)
        if not 0 <= int(port) <= 65535:
            raise ConfigError(f"the Foxglove port {port} is out of range 0..65535", field="--foxglove")
        if max_pending < 1 or max_pending_images < 1 or not period_s > 0:
            raise ValueError(
                f"max_pending and max_pending_images must be at least 1 and period_s positive, got {max_pending}, {max_pending_images}, {period_s}"
            )
        foxglove = load_foxglove()
        # a context of its own: the channels go to this server only, never to the SDK's global sinks
        self._context = foxglove.Context()
        self._specs = dict(topics)
        self._channels = {
            topic: foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data),
                message_encoding=spec.message_encoding,
                context=self._context,
            )
            for topic, spec in self._specs.items()
        }
        threads_before = _thread_ids()
        try:
            self._server = foxglove.start_server(
                name=SERVER_NAME, host=host, port=int(port), context=self._context, message_backlog_size=CLIENT_BACKLOG_MESSAGES
            )
        except RuntimeError as error:  # FoxgloveError: the port is taken, say
            raise ConfigError(
                f"the Foxglove server cannot listen on {host}:{port} ({error}); give another port, or 0 for a free one", field="--foxglove"
            ) from None
        # the SDK's threads never take the GIL: like the dashboard's server, they come after any
        # ordinary program (under real time the walk makes them the loop's companions too, with
        # every thread of the process: they never hold the GIL the loop waits for)
        _yield_threads(_thread_ids() - threads_before)
        self.host = host
        self._pending: deque[tuple[str, int, Mapping[str, Any]]] = deque(maxlen=int(max_pending))
        self._images: deque[tuple[int, bytes, str]] = deque(maxlen=int(max_pending_images))
        self._period_s = float(period_s)
        self._dropped = 0
        self._images_dropped = 0
        self._sent = 0
        self._rejected = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._send, name="nao-lab-foxglove-sender", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ the trial's side
    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """What Foxglove's "Open connection > Foxglove WebSocket" takes."""
        return f"ws://{self.host}:{self.port}"

    @property
    def dropped(self) -> int:
        """Messages and frames dropped before they were sent: the queue was full (the sender
        was held up), or they could not be serialised."""
        return self._dropped + self._images_dropped + self._rejected

    @property
    def sent(self) -> int:
        """Messages handed to the server for its subscribed clients."""
        return self._sent

    def record(self, topic: str, stamp_ns: int, message: Mapping[str, Any]) -> None:
        """Queue one message of a log topic; never blocks, never raises.

        The dict is serialised later by the sender thread: do not change it after recording it
        (the builders of :mod:`nao_lab.log.schemas` make a fresh one each time).
        """
        pending = self._pending
        if len(pending) == pending.maxlen:
            self._dropped += 1  # the append below drops the oldest
        pending.append((topic, stamp_ns, message))

    def record_image_jpeg(self, stamp_ns: int, jpeg_bytes: bytes, frame_id: str = "camera") -> None:
        """Queue one camera frame for /camera/image, as the log stores it; never blocks."""
        images = self._images
        if len(images) == images.maxlen:
            self._images_dropped += 1
        images.append((stamp_ns, jpeg_bytes, frame_id))

    def close(self, timeout_s: float = 1.0) -> None:
        """Send what is queued (waiting at most ``timeout_s``) and stop the server; idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=timeout_s)
        self._server.stop()
        if self.dropped:
            logger.warning("Foxglove live: %d messages and frames dropped (the sender was held up, or they were not JSON)", self.dropped)

    def __enter__(self) -> FoxgloveLive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the sender thread
    def _send(self) -> None:
        # The sender wakes on a timer rather than on each message: waking a thread would cost
        # the loop a system call per message.
        while True:
            stopping = self._stop.wait(self._period_s)
            self._send_images()
            self._send_messages()
            if stopping:
                return

    def _send_messages(self) -> None:
        pending = self._pending
        channels = self._channels
        while pending:
            topic, stamp_ns, message = pending.popleft()
            channel = channels.get(topic)
            if channel is not None and channel.has_sinks():  # no subscriber: nothing to serialise
                self._log(channel, stamp_ns, self._specs[topic].encode, message)

    def _send_images(self) -> None:
        images = self._images
        channel = self._channels.get(IMAGE_TOPIC)
        while images:
            stamp_ns, jpeg, frame_id = images.popleft()
            if channel is not None and channel.has_sinks():
                self._log(channel, stamp_ns, lambda image: foxglove_protobuf.compressed_image(*image), (stamp_ns, jpeg, frame_id))

    def _log(self, channel: Any, stamp_ns: int, encode: Callable[[Any], bytes], message: Any) -> None:
        try:
            data = encode(message)
        except (TypeError, ValueError) as error:  # as the log's writer: not of its type, or NaN
            self._rejected += 1
            if self._rejected == 1:
                logger.warning("Foxglove live: a message on %s cannot be encoded (%s); such messages are dropped", channel.topic(), error)
            return
        channel.log(data, log_time=int(stamp_ns))
        self._sent += 1


def _thread_ids() -> set[int]:
    try:
        return {int(name) for name in os.listdir("/proc/self/task")}
    except (OSError, ValueError):
        return set()  # not Linux: threads keep the priority they were born with


def _yield_threads(tids: set[int]) -> None:
    """Threads of this process after any ordinary program (nice +:data:`HELPER_NICE`)."""
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, HELPER_NICE)
        except (OSError, AttributeError):
            pass  # a thread that ended meanwhile keeps nothing to change
