"""The dashboard server: uvicorn in a process of its own, fed by the trial.

The control loop must never share a GIL with a web server, so :class:`DashboardServer` runs
uvicorn and the application of :func:`nao_lab.dashboard.app.create_app` in a separate process
(multiprocessing's ``spawn`` context: a fresh interpreter, none of the fork-with-threads
hazards). Three one-way pipes and one event join the two processes:

* the feed: the trial's :class:`nao_lab.dashboard.feed.DashboardFeed` sends messages and
  images; a thread of the server process folds them into its
  :class:`nao_lab.dashboard.live_state.LiveState`;
* the lifeline: only the parent holds its sending end and never writes to it, so the server
  reads end-of-file exactly when the parent is gone (closed it, or crashed, or was killed)
  and then exits: a crashed trial never leaves a server behind;
* the status pipe: the server reports that it bound its port (or why it could not);
* the e-stop: a :class:`multiprocessing.Event` the server sets and the trial polls.

Uvicorn logs warnings only, without an access log.
"""

from __future__ import annotations

import errno
import http.client
import logging
import multiprocessing
import os
import socket
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from nao_lab.dashboard.app import DashboardSettings
from nao_lab.dashboard.feed import KIND_IMAGE, KIND_MESSAGE, DashboardFeed, decode_batch
from nao_lab.dashboard.security import TOKEN_HEADER
from nao_lab.errors import ConfigError
from nao_lab.ipc import enlarge_pipe, name_this_process, stop_process, yield_to_the_control_loop

logger = logging.getLogger(__name__)

#: How long start() waits for the server to answer [s] (a spawned interpreter imports FastAPI).
DEFAULT_START_TIMEOUT_S = 30.0
#: How long the server may take to finish its answers when told to stop [s].
GRACEFUL_SHUTDOWN_S = 1.0
#: After the parent is gone, the longest the server stays before it exits regardless [s].
ORPHAN_EXIT_S = 2.0


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def _connect_host(host: str) -> str:
    """An address that reaches a server bound to ``host`` from this machine."""
    host = host.strip("[]")
    if host in ("0.0.0.0", ""):
        return "127.0.0.1"
    if host == "::":
        return "::1"
    return host


class DashboardPortInUse(ConfigError):
    """The dashboard's port is taken by another program."""


class DashboardServer:
    """The dashboard, served from its own process; a context manager.

    ::

        with DashboardServer(port=8765, trials_dir="trials") as server:
            print("dashboard on", server.url)
            feed = server.feed  # to the trial: publish(...), publish_image(...), estop
            ...

    Args:
        host: Address to listen on; anything but loopback needs ``token``.
        port: TCP port (0: a free one; :attr:`port` then tells which).
        token: The token requests must carry (off loopback every request, on loopback the
            state-changing ones: :mod:`nao_lab.dashboard.security`), or None.
        trials_dir: The directory of the recorded trials it lists.
        live: Whether a trial feeds it (False: browsing recorded trials only).
        port_flag: The command-line flag that sets ``port``, named when the port is taken.
        start_timeout_s: How long :meth:`start` waits for the server to answer [s].

    Raises:
        ConfigError: A port out of range, or a non-loopback host without a token.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        token: str | None = None,
        trials_dir: str | Path = "trials",
        live: bool = True,
        *,
        port_flag: str = "--dashboard-port",
        start_timeout_s: float = DEFAULT_START_TIMEOUT_S,
    ):
        self.settings = DashboardSettings(host=host, port=port, token=token, trials_dir=Path(trials_dir), live=live)
        self.port_flag = port_flag
        self.start_timeout_s = float(start_timeout_s)
        self._process: Any = None
        self._feed: DashboardFeed | None = None
        self._lifeline: Any = None
        self._estop: Any = None
        self._port: int | None = None
        self._url: str | None = None

    # ------------------------------------------------------------------ properties
    @property
    def url(self) -> str:
        """The dashboard's address, e.g. ``http://127.0.0.1:8765/``.

        Raises:
            ConfigError: Before :meth:`start`.
        """
        if self._url is None:
            raise ConfigError("the dashboard server is not started: call start() or use it as a context manager")
        return self._url

    @property
    def port(self) -> int | None:
        """The TCP port it listens on (None before :meth:`start`)."""
        return self._port

    @property
    def pid(self) -> int | None:
        """The server process's id (None before :meth:`start`)."""
        return None if self._process is None else self._process.pid

    @property
    def feed(self) -> DashboardFeed:
        """The trial's end of the dashboard: publish messages and images, poll the e-stop.

        Raises:
            ConfigError: Before :meth:`start`.
        """
        if self._feed is None:
            raise ConfigError("the dashboard server is not started: call start() before taking its feed")
        return self._feed

    @property
    def running(self) -> bool:
        """Whether the server process is alive."""
        return self._process is not None and self._process.is_alive()

    # ------------------------------------------------------------------ life
    def start(self) -> str:
        """Start the server process and wait until it answers; returns its URL.

        Raises:
            ConfigError: The port is in use or not allowed, the host is not an address of
                this machine, or the server did not answer within the start timeout.
        """
        if self._process is not None:
            return self.url
        context = multiprocessing.get_context("spawn")
        feed_reader, feed_writer = context.Pipe(duplex=False)
        lifeline_reader, lifeline_writer = context.Pipe(duplex=False)
        status_reader, status_writer = context.Pipe(duplex=False)
        enlarge_pipe(feed_writer.fileno())  # room for a camera frame in one write
        self._estop = context.Event()
        process = context.Process(
            target=serve,
            args=(self.settings, feed_reader, lifeline_reader, status_writer, self._estop),
            name="nao-lab-dashboard",
            daemon=True,
        )
        process.start()
        self._process = process
        self._lifeline = lifeline_writer
        # the child holds the other ends: closing ours lets each side see the other go
        for end in (feed_reader, lifeline_reader, status_writer):
            end.close()
        try:
            port = self._wait_bound(status_reader)
            self._port = port
            self._url = f"http://{_url_host(self.settings.host)}:{port}/"
            self._wait_answering(port)
        except BaseException:
            feed_writer.close()
            self._shutdown()
            raise
        finally:
            status_reader.close()
        self._feed = DashboardFeed(feed_writer, self._estop)
        return self._url

    def _wait_bound(self, status_reader: Any) -> int:
        host, port = self.settings.host, self.settings.port
        deadline = time.monotonic() + self.start_timeout_s
        while not status_reader.poll(0.05):
            if not self._process.is_alive():
                break
            if time.monotonic() > deadline:
                raise ConfigError(f"the dashboard server did not start within {self.start_timeout_s:.0f} s")
        try:
            report = status_reader.recv()
        except (EOFError, OSError):
            self._process.join(timeout=2.0)
            raise ConfigError(f"the dashboard server process ended before it listened (exit code {self._process.exitcode})") from None
        if report[0] == "bound":
            return int(report[1])
        _, code, detail = report
        if code == errno.EADDRINUSE:
            raise DashboardPortInUse(
                f"the dashboard port {port} on {host} is in use (another dashboard?): choose another with {self.port_flag} (0 picks a free one)",
                field=self.port_flag,
            )
        if code == errno.EACCES:
            raise ConfigError(
                f"the dashboard may not listen on port {port} (ports below 1024 need privileges): choose another with {self.port_flag}", field=self.port_flag
            )
        if code == errno.EADDRNOTAVAIL or code == "gaierror":
            raise ConfigError(f"the dashboard cannot listen on {host}: it is not an address of this machine ({detail})")
        raise ConfigError(f"the dashboard cannot listen on {host}:{port}: {detail}")

    def _wait_answering(self, port: int) -> None:
        """Poll /api/health until it answers 200 (uvicorn starts serving just after binding)."""
        deadline = time.monotonic() + self.start_timeout_s
        last_error = "no answer"
        while time.monotonic() < deadline:
            if not self._process.is_alive():
                raise ConfigError(f"the dashboard server process ended at start (exit code {self._process.exitcode})")
            connection = http.client.HTTPConnection(_connect_host(self.settings.host), port, timeout=1.0)
            try:
                # off loopback every request needs the token, this one too
                token = self.settings.token
                connection.request("GET", "/api/health", headers={} if token is None else {TOKEN_HEADER: token})
                response = connection.getresponse()
                response.read()
                if response.status == 200:
                    return
                last_error = f"HTTP {response.status}"
            except OSError as error:
                last_error = str(error)
            finally:
                connection.close()
            time.sleep(0.02)
        raise ConfigError(f"the dashboard server did not answer within {self.start_timeout_s:.0f} s ({last_error})")

    def close(self) -> None:
        """Stop feeding and stop the server process; idempotent."""
        if self._feed is not None:
            self._feed.close(timeout_s=0.5)
        self._shutdown()
        if self._feed is not None:
            self._feed.close(timeout_s=0.5)  # a feeder stuck on a full pipe ends with the process

    def _shutdown(self) -> None:
        if self._lifeline is not None:
            self._lifeline.close()  # the server sees end-of-file and stops serving
            self._lifeline = None
        process = self._process
        if process is None:
            return
        process.join(timeout=GRACEFUL_SHUTDOWN_S + 1.0)
        if process.is_alive():
            process.terminate()
            stop_process(process, wait_s=2.0)

    def __enter__(self) -> DashboardServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# The server process.


def _bind(host: str, port: int) -> socket.socket:
    family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
    sock = socket.socket(family, kind, proto)
    try:
        # SO_REUSEADDR skips TIME_WAIT after a restart; on Linux it does not let two servers share a port
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(128)
    except BaseException:
        sock.close()
        raise
    return sock


def _receive(feed_reader: Any, live: Any) -> None:
    """Fold what the trial sends into the live state, until the trial closes the feed."""
    while True:
        try:
            data = feed_reader.recv_bytes()
        except (EOFError, OSError):
            return
        try:
            items = decode_batch(data)
        except Exception:
            logger.warning("dashboard: a damaged batch from the trial was skipped")
            continue
        for kind, payload in items:
            if kind == KIND_MESSAGE:
                live.fold(payload)
            elif kind == KIND_IMAGE:
                stamp_ns, jpeg = payload
                live.set_image(stamp_ns, jpeg)


def _watch_parent(lifeline: Any, server: Any) -> None:
    """Stop the server when the parent is gone; exit regardless if it does not stop in time."""
    try:
        lifeline.recv()
    except (EOFError, OSError):
        pass
    server.should_exit = True
    time.sleep(ORPHAN_EXIT_S)
    os._exit(0)


def serve(settings: DashboardSettings, feed_reader: Any, lifeline: Any, status: Any, estop_event: Any) -> None:
    """The server process's main: bind, report, serve until the parent goes.

    Args:
        settings: How to serve.
        feed_reader: The receiving end of the trial's feed.
        lifeline: The receiving end of the lifeline (end-of-file: the parent is gone).
        status: Where to report ("bound", port) or ("error", errno or "gaierror", detail).
        estop_event: The e-stop event the trial polls.
    """
    name_this_process("nao-lab-dash")
    yield_to_the_control_loop()  # a browser's request never takes the loop's core
    try:
        sock = _bind(settings.host, settings.port)
    except socket.gaierror as error:
        status.send(("error", "gaierror", str(error)))
        return
    except OSError as error:
        status.send(("error", error.errno, error.strerror or str(error)))
        return
    import uvicorn

    from nao_lab.dashboard.app import create_app
    from nao_lab.dashboard.live_state import LiveState

    port = sock.getsockname()[1]
    live = LiveState()
    app = create_app(replace(settings, port=port), live, estop_event)
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off", timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S)
    server = uvicorn.Server(config)
    threading.Thread(target=_receive, args=(feed_reader, live), name="dashboard-receive", daemon=True).start()
    threading.Thread(target=_watch_parent, args=(lifeline, server), name="dashboard-lifeline", daemon=True).start()
    status.send(("bound", port))
    status.close()
    server.run(sockets=[sock])
