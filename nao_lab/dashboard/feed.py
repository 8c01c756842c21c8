"""The trial's end of the dashboard: publish status without ever waiting on the server.

:meth:`DashboardFeed.publish` runs inside the 20 ms control tick, so it does almost nothing:
a length check and an append to a :class:`collections.deque` (atomic in CPython, no lock, no
system call). A feeder thread wakes every ``period_s`` (10 ms), pickles what has queued up
in one call and sends it, as one batch, down a one-way pipe to the dashboard server's
process. Waking the feeder on each message would cost the publisher a system call, and
pickling each message on the caller's side costs more than the append (a tick's dict: 3 us
with warm caches, 50 us with the cold ones of a loop that slept); batching does both off the
tick. The feeder spends its time asleep or blocked in ``write()`` with the GIL released.

Nothing here waits on the server or raises because of it:

* a slow server: the pipe fills, the feeder blocks in ``write()``, the queue grows to
  ``max_pending`` messages, then messages are dropped and counted (:attr:`DashboardFeed.dropped`);
* a dead server: the write fails once with a broken pipe, the feeder stops, and every later
  message is dropped and counted at the cost of one attribute check.

Camera images are not queued: a single slot holds the newest pending image, and a newer one
replaces it (counted in :attr:`DashboardFeed.images_dropped`), so a camera faster than the
server never fills the channel and the page always gets the freshest frame.

The e-stop travels the other way as a :class:`multiprocessing.Event` that the server process
sets (:attr:`DashboardFeed.estop`): the trial runner polls it every tick as its ``stop_event``
(``is_set()``: about 1 us).
"""

from __future__ import annotations

import logging
import pickle
import threading
from collections import deque
from collections.abc import Mapping
from typing import Any

logger = logging.getLogger(__name__)

#: Messages queued for the server before publish() starts dropping (10 s of a 50 Hz trial).
DEFAULT_MAX_PENDING = 2048
#: How often the feeder thread sends what has queued up [s]: pages redraw at 20 Hz.
FEED_PERIOD_S = 0.01
#: Most items sent in one write.
BATCH_MAX = 256
#: Kinds of the items of a batch: a message dict, or a camera image (stamp_ns, jpeg).
KIND_MESSAGE, KIND_IMAGE = 0, 1


class DashboardFeed:
    """What a running trial publishes to the dashboard server, and the server's e-stop.

    The server creates it (:attr:`nao_lab.dashboard.server.DashboardServer.feed`) and the trial
    uses it; every method is safe to call from any thread.

    Args:
        connection: The sending end of a one-way pipe to the server process
            (``multiprocessing.Pipe(duplex=False)[1]``).
        estop_event: The event the server sets when the e-stop is pressed.
        max_pending: Messages that may wait for the server before messages are dropped.
        period_s: How often the feeder thread sends what has queued up [s].
    """

    def __init__(self, connection: Any, estop_event: Any, max_pending: int = DEFAULT_MAX_PENDING, period_s: float = FEED_PERIOD_S):
        if max_pending < 1 or not period_s > 0:
            raise ValueError(f"max_pending must be at least 1 and period_s positive, got {max_pending}, {period_s}")
        self._connection = connection
        self._estop = estop_event
        self._max_pending = int(max_pending)
        self._period_s = float(period_s)
        self._pending: deque[Mapping[str, Any]] = deque()
        self._image_lock = threading.Lock()
        self._image: tuple[int, bytes] | None = None
        self._published = 0
        self._dropped = 0
        self._images_dropped = 0
        self._unpicklable = 0
        self._open = True  # False once closed or once the server is gone
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._feed, name="nao-lab-dashboard-feed", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ the trial's side
    @property
    def estop(self) -> Any:
        """The e-stop: a :class:`multiprocessing.Event` the server sets; poll ``is_set()``."""
        return self._estop

    @property
    def dropped(self) -> int:
        """Messages not delivered: the queue was full, the server gone, or the feed closed."""
        return self._dropped

    @property
    def images_dropped(self) -> int:
        """Images replaced by a newer one before they were sent, or not sent at all."""
        return self._images_dropped

    @property
    def published(self) -> int:
        """Messages queued for the server."""
        return self._published

    @property
    def connected(self) -> bool:
        """False once the feed is closed or the server process is gone."""
        return self._open

    def publish(self, message: Mapping[str, Any]) -> None:
        """Send one message of :mod:`nao_lab.status`; never blocks, never raises.

        The dict is queued as it is and pickled by the feeder thread within ``period_s``, with
        the others of its batch: do not change it after publishing (the builders of
        :mod:`nao_lab.status` make a fresh one each time).
        """
        if not self._open or len(self._pending) >= self._max_pending:
            self._dropped += 1
            return
        self._pending.append(message)  # deque.append: atomic, and it wakes nobody
        self._published += 1

    def publish_image(self, stamp_ns: int, jpeg: bytes) -> None:
        """Offer the camera's newest JPEG; an older one not yet sent is replaced. Never blocks."""
        if not self._open:
            self._images_dropped += 1
            return
        with self._image_lock:
            replaced = self._image is not None
            self._image = (stamp_ns, jpeg)
        if replaced:
            self._images_dropped += 1  # the feeder has not taken the older one: it is stale now

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop the feeder after it sent what is queued (waiting at most ``timeout_s``); idempotent."""
        self._stop.set()
        self._thread.join(timeout=timeout_s)
        self._open = False
        if not self._thread.is_alive():
            self._close_connection()
        # else the feeder is stuck writing to a server that does not read: its write fails
        # when the server process ends, and the feeder then closes the connection itself

    def __enter__(self) -> DashboardFeed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the feeder thread
    def _feed(self) -> None:
        # The feeder wakes on a timer rather than on each message: waking a thread costs the
        # publisher a system call, and a tick publishes several messages.
        try:
            while True:
                stopping = self._stop.wait(self._period_s)
                while True:
                    batch = self._take_batch()
                    if not batch:
                        break
                    try:
                        data = self._pickle(batch)
                        self._connection.send_bytes(data)
                    except (OSError, ValueError, EOFError):
                        self._server_gone(sum(1 for kind, _ in batch if kind == KIND_MESSAGE))
                        return
                if stopping:
                    return
        finally:
            self._close_connection()

    def _pickle(self, batch: list[tuple[int, Any]]) -> bytes:
        """The batch pickled in one call; a message that cannot be pickled is left out."""
        try:
            return pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:
            kept = []
            for item in batch:
                try:
                    pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
                except Exception as error:
                    self._dropped += 1
                    self._unpicklable += 1
                    if self._unpicklable == 1:
                        logger.warning("dashboard: a message could not be sent (%s); such messages are dropped", error)
                    continue
                kept.append(item)
            return pickle.dumps(kept, protocol=pickle.HIGHEST_PROTOCOL)

    def _take_batch(self) -> list[tuple[int, Any]]:
        """The newest image, if any, and up to BATCH_MAX queued messages."""
        batch: list[tuple[int, Any]] = []
        with self._image_lock:
            image, self._image = self._image, None
        if image is not None:
            batch.append((KIND_IMAGE, image))
        pending = self._pending
        while pending and len(batch) < BATCH_MAX:
            batch.append((KIND_MESSAGE, pending.popleft()))
        return batch

    def _server_gone(self, lost_messages: int) -> None:
        if self._open:
            logger.warning("dashboard: the server is gone; the trial goes on without it")
        self._open = False
        self._dropped += lost_messages + len(self._pending)  # what still waits will never be sent
        self._pending.clear()
        with self._image_lock:
            if self._image is not None:
                self._images_dropped += 1
            self._image = None

    def _close_connection(self) -> None:
        try:
            self._connection.close()
        except OSError:
            pass


def decode_batch(data: bytes) -> list[tuple[int, Any]]:
    """The items of one batch sent by a feed: (KIND_MESSAGE, message dict) or (KIND_IMAGE, (stamp_ns, jpeg))."""
    return list(pickle.loads(data))
