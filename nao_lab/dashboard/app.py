"""The dashboard's web application: pages, the live API, the WebSocket and the recorded trials.

:func:`create_app` builds a FastAPI application from its settings and the objects it serves;
it keeps no global state, so tests build as many as they like. Routes:

==============================================  ================================================
route                                           answer
==============================================  ================================================
GET  /                                          the live page (static/index.html)
GET  /trials, /trials/{name}                    the trials list and one trial's page
GET  /static/...                                the pages' scripts, styles and vendored libraries
GET  /api/health                                {"ok": true, "live": bool}
GET  /api/state?max_points=N                    the live snapshot (:mod:`.live_state`), with estop;
                                                its ticks decimated to N when given
GET  /api/camera.jpg                            the newest camera frame (image/jpeg, no-store);
                                                404 before the first; X-Frame-Index, X-Stamp-Ns
WS   /ws?max_points=N&camera=full|5|2|off        {"type": "snapshot", ...} at once (its ticks
                                                decimated to N, 2000 unless given), then a
                                                delta every 50 ms when something changed (at
                                                least every 250 ms: the heartbeat), each with
                                                "estop" and "live"; and the camera's newest
                                                frames as binary messages (:func:`camera_message`)
                                                at the rate asked for (off unless asked; the page
                                                changes it by sending {"camera": mode})
WS   /ws/status                                 {"type": "status", "state", "estop", "live"} at
                                                once, on change and at least every 250 ms (the
                                                pages without the live view)
POST /api/estop                                 sets the e-stop: {"estop": true}; 409 when no
                                                trial feeds the server or its trial has ended
GET  /api/estop                                 {"estop", "requested", "robot_estop", "available",
                                                "safety_state", "trial_state", "reason"}
GET  /api/trials                                [row, ...] of the recorded trials (:mod:`.trials`)
GET  /api/trials/{name}?max_points=N            one trial: metrics, series, footholds, events
GET  /api/trials/{name}/frames                  [{index, stamp_ns, t_s}]
GET  /api/trials/{name}/frames/{index}.jpg      one camera frame
GET  /api/trials/{name}/frames/{index}/detections  the detections nearest to that frame
==============================================  ================================================

Every request passes :class:`nao_lab.dashboard.security.RequestGuard` first (Host, Origin,
token). The e-stop route is a plain POST on purpose: it works when the WebSocket does not,
and it runs on the event loop itself, never waiting for a worker thread. Both WebSockets
send at least every :data:`HEARTBEAT_S`, so that a page that hears nothing for a second knows
its server (and with it the e-stop) is gone.

Each WebSocket is served by its own task (:func:`_push`), which never queues: it sends the
next message only once the previous one is written out (the transport takes it), and that
message is the delta since the last one *sent*, so a slow browser gets fewer, larger
messages carrying the newest state, holds at most one message and the transport's buffer
on the server, and delays no other browser; one that takes no message for
:data:`SEND_TIMEOUT_S` is dropped (it reconnects to a fresh snapshot). The camera's frames
go the same way, on the page's own socket: a frame is sent when the page's rate allows it
and the previous message is out, and it is always the newest (a browser's HTTP request per
frame cost a headless 1080p page more CPU than decoding the frame). The camera route
answers the newest frame, whatever frame a client asks for.

There is no ``/docs``: FastAPI's Swagger UI loads its scripts from a CDN, and the pages load
nothing from elsewhere; ``/openapi.json`` documents the API.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from fastapi import FastAPI, HTTPException, Query, Request, WebSocket
from fastapi import Path as PathParameter
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool
from starlette.routing import Match
from starlette.websockets import WebSocketDisconnect, WebSocketState

from nao_lab.dashboard.live_state import LiveState
from nao_lab.dashboard.security import RequestGuard, TrialNotFound, check_bind, trial_file
from nao_lab.dashboard.trials import DEFAULT_MAX_POINTS, TrialLibrary, TrialUnreadable
from nao_lab.errors import ConfigError
from nao_lab.status import FINAL_STATES

#: The pages, scripts and styles (written for this API, shipped as package data).
STATIC_DIR = Path(__file__).resolve().parent / "static"
#: How often a WebSocket's news is looked at [s]: the newest camera frame goes out within
#: this of the encoder's (10 Hz) frame.
PUSH_PERIOD_S = 0.05
#: How often a WebSocket is sent a delta at most [s] (the pages want >= 10 Hz), except with a
#: camera frame, which always takes the delta with it: each message wakes the page, and a
#: delta on its own between two frames cost a 1080p page more than a percent of a core.
DELTA_PERIOD_S = 0.1
#: Longest silence on a WebSocket: an empty delta goes out at least this often [s]. A page
#: declares its server lost after 1 s of silence, four heartbeats.
HEARTBEAT_S = 0.25
#: A browser that takes longer than this to take one message is disconnected [s].
SEND_TIMEOUT_S = 5.0
#: Largest ``max_points`` a trial's series may be asked for.
MAX_POINTS_LIMIT = 1_000_000
#: Ticks in a WebSocket's snapshot unless the page asks otherwise: what the live page plots
#: (static/live.js MAX_POINTS). A 30 min trial's full history is 90 000 ticks, 8 MB of JSON:
#: a page opened late would parse it, and a slow link would time out on it, to thin it anyway.
WS_SNAPSHOT_MAX_POINTS = 2000
#: How long closing a WebSocket may wait for its browser [s]: a browser that reads nothing
#: must not hold the connection's task (and its unsent buffer) until the TCP keepalive ends it.
CLOSE_TIMEOUT_S = 1.0
#: Longest text a page may send on its WebSocket (its camera mode); longer is ignored.
MAX_HEARD_CHARS = 200
#: The live page's camera modes: the shortest time between two frames sent [s] (None: none).
#: "5" is the page's default (static/live.js DEFAULT_CAMERA_MODE); a frame is sent up to half
#: a push period early, so that the wake-ups' drift of a ms does not skip a frame.
CAMERA_MODES = {"full": 0.0, "5": 0.2, "2": 0.5, "off": None}
# The keys of a delta that carries no news.
_DELTA_HEAD = frozenset({"type", "cursor", "since", "generation"})


@dataclass
class DashboardSettings:
    """How the dashboard is served.

    Attributes:
        host: Address to listen on; anything but loopback needs ``token``.
        port: TCP port (0: a free one, chosen at bind).
        token: Token that state-changing requests carry, or None (loopback only).
        trials_dir: The directory of the recorded trials.
        live: Whether a trial feeds this dashboard (False: browsing recorded trials only).
    """

    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    trials_dir: Path = field(default_factory=lambda: Path("trials"))
    live: bool = True

    def __post_init__(self) -> None:
        self.trials_dir = Path(self.trials_dir)
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 0 <= self.port <= 65535:
            raise ConfigError(f"the dashboard port must be an integer in 0..65535, got {self.port!r}", field="--dashboard-port")
        check_bind(self.host, self.token)


def camera_message(jpeg: bytes, stamp_ns: int, index: int) -> bytes:
    """A camera frame as a binary WebSocket message: the length of a JSON header (4 bytes,
    little-endian), the header ``{"type": "camera", "index", "stamp_ns"}``, then the JPEG."""
    header = encode_json({"type": "camera", "index": int(index), "stamp_ns": int(stamp_ns)})
    return len(header).to_bytes(4, "little") + header + jpeg


def encode_json(payload: Any) -> bytes:
    """``payload`` as JSON for browsers: non-finite numbers become null, other objects strings."""
    try:
        return json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
    except (ValueError, TypeError):
        return json.dumps(_plain(payload), allow_nan=False, separators=(",", ":")).encode()


def _plain(value: Any) -> Any:
    if isinstance(value, bool) or value is None or isinstance(value, str | int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    try:
        number = float(value)  # numpy scalars
    except (TypeError, ValueError):
        return str(value)
    return number if math.isfinite(number) else None


def _json(kind: str, *errors: int) -> dict[str, Any]:
    """The documented answers of a JSON route: ``kind`` ("object" or "array") and its errors.

    The answers are encoded by :class:`_JSON` without a response model (a long trial's state
    is megabytes: validating it on every request would cost more than sending it).
    """
    answers: dict[int | str, Any] = {200: {"content": {"application/json": {"schema": {"type": kind}}}}}
    for code in errors:
        answers[code] = {"description": _ERRORS[code], "content": {"application/json": {"schema": {"type": "object"}}}}
    return {"response_model": None, "responses": answers}


_ERRORS = {
    401: "a token is needed (the dashboard is served beyond this machine)",
    403: "a cross-site request, or a wrong token",
    404: "no such trial or frame",
    409: "no trial to stop: none feeds this dashboard, or it has ended",
    422: "invalid parameters, or a log that cannot be read",
}


class _JSON(Response):
    media_type = "application/json"

    def render(self, content: Any) -> bytes:
        return encode_json(content)


def create_app(settings: DashboardSettings, live: LiveState | None = None, estop_event: Any = None) -> FastAPI:
    """The dashboard application.

    Args:
        settings: How it is served (its host and token decide the security rules).
        live: The live state a trial feeds, or None: an idle one (browsing only).
        estop_event: The event the e-stop sets (a :class:`multiprocessing.Event` the trial
            polls), or None: one of its own.

    Raises:
        ConfigError: A non-loopback host without a token.
    """
    check_bind(settings.host, settings.token)
    live = live if live is not None else LiveState()
    estop = estop_event if estop_event is not None else threading.Event()
    # The shared event is touched once, when pressed, and read here from a local latch: a
    # multiprocessing.Event takes a lock shared with the trial, and a server killed while
    # holding it would leave the trial's next is_set() waiting forever.
    pressed = threading.Event()
    if estop.is_set():
        pressed.set()
    library = TrialLibrary(settings.trials_dir)
    app = FastAPI(title="nao-lab dashboard", default_response_class=_JSON, docs_url=None, redoc_url=None)
    app.add_middleware(RequestGuard, bind_host=settings.host, token=settings.token)
    app.mount("/static", StaticFiles(directory=STATIC_DIR, check_dir=False), name="static")

    @app.exception_handler(405)
    async def method_not_allowed(request: Request, error: HTTPException) -> Response:
        # a path served by two routes (GET and POST /api/estop): Starlette's own answer names
        # only the first route's methods
        scope = {"type": "http", "path": request.url.path, "method": request.method}
        allowed = sorted({method for route in app.routes if route.matches(scope)[0] != Match.NONE for method in getattr(route, "methods", ()) or ()})
        return _JSON({"detail": "Method Not Allowed"}, status_code=405, headers={"Allow": ", ".join(allowed)})

    def page(file_name: str) -> FileResponse:
        path = STATIC_DIR / file_name
        if not path.is_file():
            raise HTTPException(404, f"the page {file_name} is not installed")
        return FileResponse(path, media_type="text/html", headers={"Cache-Control": "no-cache"})

    def estop_state() -> dict[str, Any]:
        tick = live.last_tick or {}
        safety = tick.get("safety") if isinstance(tick.get("safety"), dict) else {}
        state = live.state
        requested = pressed.is_set()
        robot_estop = bool(safety.get("estop")) or state.get("reason") == "e-stop"
        return {
            "estop": requested or robot_estop,
            "requested": requested,
            "robot_estop": robot_estop,
            "available": refusal_of_a_press() is None,
            "safety_state": safety.get("state"),
            "trial_state": state.get("state"),
            "reason": state.get("reason"),
        }

    # ------------------------------------------------------------------ pages
    @app.get("/", include_in_schema=False)
    def live_page() -> FileResponse:
        return page("index.html")

    @app.get("/trials", include_in_schema=False)
    def trials_page() -> FileResponse:
        return page("trials.html")

    @app.get("/trials/{name}", include_in_schema=False)
    def trial_page(name: str) -> FileResponse:
        try:
            trial_file(settings.trials_dir, name)
        except TrialNotFound as error:
            raise HTTPException(404, str(error)) from None
        return page("trial.html")

    # ------------------------------------------------------------------ live
    @app.get("/api/health", **_json("object"))
    async def health() -> dict[str, Any]:
        """The server answers."""
        return {"ok": True, "live": settings.live}

    @app.get("/api/state", **_json("object", 422))
    def state(max_points: int | None = Query(None, ge=2, le=MAX_POINTS_LIMIT, description="at most this many ticks (default: all kept)")) -> dict[str, Any]:
        """Everything a page needs now: the live snapshot and the e-stop."""
        return dict(live.snapshot(max_points), estop=estop_state()["estop"], live=settings.live)

    @app.get("/api/camera.jpg", response_class=Response, responses={200: {"content": {"image/jpeg": {}}}, 404: {"description": "no camera frame yet"}})
    async def camera(i: str | None = Query(None, max_length=40, description="ignored: lets a page ask for each frame anew")) -> Response:
        """The newest camera frame."""
        image = live.latest_image()
        if image is None:
            raise HTTPException(404, "no camera frame yet")
        jpeg, stamp_ns, index = image
        headers = {"Cache-Control": "no-store", "X-Frame-Index": str(index), "X-Stamp-Ns": str(stamp_ns)}
        return Response(jpeg, media_type="image/jpeg", headers=headers)

    def refusal_of_a_press() -> str | None:
        """Why a press would reach no trial, or None when one would take it."""
        if not settings.live:
            return "no trial running: this dashboard only shows recorded trials, stop the robot by other means"
        ended = live.state.get("state")
        if ended in FINAL_STATES:
            return f"no trial running: the trial has ended ({ended})"
        return None

    @app.post("/api/estop", **_json("object", 401, 403, 409))
    async def press_estop() -> dict[str, bool]:
        """Stop the trial: the runner sees the event at its next tick and stops the robot safely."""
        refusal = refusal_of_a_press()
        if refusal is not None:
            # a press that reaches nobody must not look taken: the page says so at once
            raise HTTPException(409, refusal)
        if not pressed.is_set():
            estop.set()
            pressed.set()
        return {"estop": True}

    @app.get("/api/estop", **_json("object"))
    async def read_estop() -> dict[str, Any]:
        """Whether the e-stop was pressed here, and what the trial's last messages say of it."""
        return estop_state()

    @app.websocket("/ws")
    async def stream(
        websocket: WebSocket, max_points: int = Query(WS_SNAPSHOT_MAX_POINTS, ge=2, le=MAX_POINTS_LIMIT), camera: Literal[tuple(CAMERA_MODES)] = Query("off")
    ) -> None:
        sent = {"cursor": 0, "estop": False, "camera_mode": camera, "camera_index": -1, "camera_s": -math.inf}

        def first() -> str:
            snapshot = dict(live.snapshot(max_points), estop=estop_state()["estop"], live=settings.live)
            sent.update(cursor=snapshot["cursor"], estop=snapshot["estop"])
            return encode_json(snapshot).decode()

        def following(heartbeat_due: bool) -> str | None:
            # a snapshot when a new trial began (short then), or after the page fell behind one
            delta = live.delta(sent["cursor"], max_points)
            estop_now = estop_state()["estop"]
            changed = delta["type"] == "snapshot" or not _DELTA_HEAD.issuperset(delta) or estop_now != sent["estop"]
            if not (changed or heartbeat_due):
                return None
            delta["estop"] = estop_now
            delta["live"] = settings.live
            sent.update(cursor=delta["cursor"], estop=estop_now)
            return encode_json(delta).decode()

        def frame() -> bytes | None:
            """The newest camera frame, when the page's mode wants one now and it is new."""
            interval_s, image = CAMERA_MODES[sent["camera_mode"]], live.latest_image()
            now_s = time.monotonic()
            if interval_s is None or image is None or image[2] == sent["camera_index"] or now_s - sent["camera_s"] < interval_s - PUSH_PERIOD_S / 2:
                return None
            sent.update(camera_index=image[2], camera_s=now_s)
            return camera_message(*image)

        def heard(text: str) -> None:
            """The page changes its camera mode: {"camera": "full" | "5" | "2" | "off"}."""
            with contextlib.suppress(ValueError, TypeError, AttributeError):
                mode = json.loads(text).get("camera")
                if mode in CAMERA_MODES:
                    sent["camera_mode"] = mode

        await _push(websocket, first, following, frame, heard)

    @app.websocket("/ws/status")
    async def status_stream(websocket: WebSocket) -> None:
        sent = {"text": ""}

        def status() -> str:
            sent["text"] = encode_json({"type": "status", "state": live.state, "estop": estop_state()["estop"], "live": settings.live}).decode()
            return sent["text"]

        def following(heartbeat_due: bool) -> str | None:
            previous = sent["text"]
            text = status()
            return text if heartbeat_due or text != previous else None

        await _push(websocket, status, following)

    # ------------------------------------------------------------------ recorded trials
    def trial_call(function, *args):
        try:
            return function(*args)
        except TrialNotFound as error:
            raise HTTPException(404, str(error)) from None
        except TrialUnreadable as error:
            raise HTTPException(422, str(error)) from None

    @app.get("/api/trials", **_json("array"))
    def trials() -> list[dict[str, Any]]:
        """The recorded trials, newest first."""
        return library.rows()

    @app.get("/api/trials/{name}", **_json("object", 404, 422))
    def trial(name: str = PathParameter(max_length=200), max_points: int = Query(DEFAULT_MAX_POINTS, ge=2, le=MAX_POINTS_LIMIT)) -> dict[str, Any]:
        """One trial: its row, metrics, series for the plots, footholds and events."""
        return trial_call(library.detail, name, max_points)

    @app.get("/api/trials/{name}/frames", **_json("array", 404, 422))
    def trial_frames(name: str = PathParameter(max_length=200)) -> list[dict[str, Any]]:
        """The camera frames of a trial."""
        return trial_call(library.frames, name)

    @app.get(
        "/api/trials/{name}/frames/{index}.jpg",
        response_class=Response,
        responses={200: {"content": {"image/jpeg": {}}}, 404: {"description": _ERRORS[404]}, 422: {"description": _ERRORS[422]}},
    )
    def trial_frame(name: str = PathParameter(max_length=200), index: int = PathParameter(ge=0, le=2**31)) -> Response:
        """One camera frame of a trial."""
        jpeg = trial_call(library.frame_jpeg, name, index)
        return Response(jpeg, media_type="image/jpeg", headers={"Cache-Control": "private, max-age=3600"})

    @app.get("/api/trials/{name}/frames/{index}/detections", **_json("object", 404, 422))
    def trial_frame_detections(name: str = PathParameter(max_length=200), index: int = PathParameter(ge=0, le=2**31)) -> dict[str, Any]:
        """The detections logged nearest to one camera frame of a trial."""
        return trial_call(library.frame_detections, name, index)

    return app


async def _push(
    websocket: WebSocket,
    first: Callable[[], str],
    following: Callable[[bool], str | None],
    frame: Callable[[], bytes | None] = lambda: None,
    heard: Callable[[str], None] = lambda text: None,
) -> None:
    """Serve one WebSocket until the browser leaves or cannot keep up.

    ``first()`` is sent at once (built in a worker thread: a long trial's snapshot is
    megabytes); then every :data:`PUSH_PERIOD_S` ``frame()``'s binary message when it has one,
    and, with a frame or :data:`DELTA_PERIOD_S` after the last, ``following(heartbeat_due)``'s
    text when it has one (sent before the frame). ``heartbeat_due`` is true when
    nothing went out for :data:`HEARTBEAT_S`: the answer must then be a message, even one that
    carries no news. What the browser sends is handed to ``heard``.

    Nothing queues: ``following`` and ``frame`` are asked only after the previous message was
    taken by the transport (whose ``send`` waits while its buffer is above its high-water
    mark), so what they answer is everything new since then, in one message, and the newest
    frame.
    """
    await websocket.accept()
    # each connection is its own task: a slow browser delays only itself
    closed = asyncio.Event()
    watcher = asyncio.create_task(_watch_close(websocket, closed, heard))
    try:
        text = await run_in_threadpool(first)
        await asyncio.wait_for(websocket.send_text(text), SEND_TIMEOUT_S)
        last_sent_s = last_text_s = time.monotonic()
        while not closed.is_set():
            try:
                await asyncio.wait_for(closed.wait(), PUSH_PERIOD_S)
                break
            except asyncio.TimeoutError:
                pass
            # the delta before the frame: the frame's detections are on the page when it comes
            data = frame()
            now_s = time.monotonic()
            heartbeat_due = now_s - last_sent_s >= HEARTBEAT_S - PUSH_PERIOD_S / 2
            if data is not None or heartbeat_due or now_s - last_text_s >= DELTA_PERIOD_S - PUSH_PERIOD_S / 2:
                text = following(heartbeat_due)
                last_text_s = now_s
                if text is not None:
                    await asyncio.wait_for(websocket.send_text(text), SEND_TIMEOUT_S)
                    last_sent_s = time.monotonic()
            if data is not None:
                await asyncio.wait_for(websocket.send_bytes(data), SEND_TIMEOUT_S)
                last_sent_s = time.monotonic()
    except (WebSocketDisconnect, asyncio.TimeoutError, RuntimeError, OSError):
        pass  # gone, or too slow to keep up: the page reconnects and starts from a snapshot
    finally:
        watcher.cancel()
        if websocket.client_state == WebSocketState.CONNECTED:
            try:
                # the close frame waits for the buffer to drain, as a message does
                await asyncio.wait_for(websocket.close(), CLOSE_TIMEOUT_S)
            except (asyncio.TimeoutError, RuntimeError, OSError):
                pass


async def _watch_close(websocket: WebSocket, closed: asyncio.Event, heard: Callable[[str], None] = lambda text: None) -> None:
    """Read what the browser sends (its text to ``heard``), to notice when it leaves."""
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            if isinstance(message.get("text"), str) and len(message["text"]) <= MAX_HEARD_CHARS:
                heard(message["text"])
    except (WebSocketDisconnect, RuntimeError, OSError):
        return
    finally:
        closed.set()
