"""The dashboard application in-process (FastAPI's TestClient): the live state it folds, its
routes, the WebSocket, the e-stop, and who may press it."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from nao_lab import status as messages
from nao_lab.dashboard import app as app_module
from nao_lab.dashboard.app import STATIC_DIR, WS_SNAPSHOT_MAX_POINTS, DashboardSettings, create_app, encode_json
from nao_lab.dashboard.live_state import LiveState
from nao_lab.dashboard.security import check_bind, is_loopback_host
from nao_lab.errors import ConfigError

LOOPBACK = "http://127.0.0.1:8765"
# the test client joins WebSocket paths to ws://testserver: give the whole URL
WS_URL = "ws://127.0.0.1:8765/ws"
TOKEN = "a-long-enough-token"
JPEG = b"\xff\xd8\xff\xe0 not really a picture \xff\xd9"


def _tick(t_s: float, x_b_m: float = 0.0, x_d_m: float = 0.0, estop: bool = False) -> dict:
    return {
        "type": "tick",
        "t_s": t_s,
        "duration_s": 10.0,
        "x_b_m": x_b_m,
        "x_d_m": x_d_m,
        "y_b_m": 0.001,
        "y_d_m": 0.0,
        "error_m": x_b_m - x_d_m,
        "s": 0.5,
        "stance": "left",
        "step": 1,
        "theta_source": "feedback",
        "estimate_mode": "vision",
        "lost_ticks": 0,
        "overruns": 0,
        "lateness_ms": 0.1,
        "frame_share": 1.0,
        "link": {"state": "n/a", "latency_ms": None},
        "safety": {"state": "ok", "estop": estop},
    }


def _trial() -> dict:
    return messages.trial("kinematic", "kinematic-mock", "synthetic", (640, 480), 10.0, 50.0, [[0, 0], [10, 10]], "default")


@pytest.fixture
def live() -> LiveState:
    return LiveState()


@pytest.fixture
def estop() -> threading.Event:
    return threading.Event()


@pytest.fixture
def client(tmp_path, live, estop) -> TestClient:
    app = create_app(DashboardSettings(trials_dir=tmp_path), live, estop)
    with TestClient(app, base_url=LOOPBACK) as test_client:
        yield test_client


# ---------------------------------------------------------------------------------------------
# The live state: folding, snapshot, delta.


def test_snapshot_before_any_trial_is_idle(live):
    snapshot = live.snapshot()
    assert snapshot["type"] == "snapshot" and snapshot["state"]["state"] == "idle"
    assert snapshot["trial"] is None and snapshot["tick"] is None and snapshot["ticks"] == [] and snapshot["frame"] is None


def test_folding_keeps_last_messages_history_and_final_state(live):
    live.fold(_trial())
    live.fold(messages.checklist([("calibration", True, "0.15 mm"), ("battery", False, "12 %")]))
    live.fold(messages.state("walk"))
    for k in range(5):
        live.fold(_tick(0.02 * k, x_b_m=0.001 * k))
    live.fold(messages.foothold("left", 0.03, 0.05, 0.05, 0.08))
    live.fold(messages.detections(123, [(3, [[0, 0], [1, 0], [1, 1], [0, 1]])], [], None))
    live.fold(messages.state("aborted", reason="e-stop", message="stopped from the dashboard", standing=True, log="20261221T183000Z_default.mcap", exit_code=1))
    live.set_image(456, JPEG)
    snapshot = live.snapshot()
    assert snapshot["trial"]["robot"]["kind"] == "mock"
    assert [item["ok"] for item in snapshot["checklist"]["items"]] == [True, False]
    assert snapshot["state"] == {
        "type": "state",
        "state": "aborted",
        "reason": "e-stop",
        "message": "stopped from the dashboard",
        "standing": True,
        "log": "20261221T183000Z_default.mcap",
        "exit_code": 1,
    }
    assert [tick["t_s"] for tick in snapshot["ticks"]] == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08])
    assert snapshot["ticks"][-1] == snapshot["tick"] == _tick(0.08, x_b_m=0.004)  # the last one is complete
    assert set(snapshot["ticks"][0]) == {"t_s", "x_b_m", "x_d_m", "y_b_m", "y_d_m", "error_m"}
    assert snapshot["footholds"][0]["side"] == "left"
    assert snapshot["detections"]["markers"][0]["id"] == 3
    assert snapshot["frame"] == {"index": 0, "stamp_ns": 456, "bytes": len(JPEG)}
    assert live.latest_image() == (JPEG, 456, 0)
    assert snapshot["received"] == {"messages": 11, "images": 1, "ignored": 0, "rejected": 0}


def test_delta_carries_only_what_changed_since_the_cursor(live):
    live.fold(_trial())
    live.fold(messages.state("walk"))
    live.fold(_tick(0.0))
    cursor = live.snapshot()["cursor"]
    assert set(live.delta(cursor)) == {"type", "cursor", "since", "generation"}  # nothing new
    live.fold(_tick(0.02))
    live.fold(_tick(0.04))
    live.fold(messages.foothold("right", 0.06, -0.05, -0.05, 0.04))
    delta = live.delta(cursor)
    assert delta["type"] == "delta" and delta["since"] == cursor and delta["cursor"] > cursor
    assert [tick["t_s"] for tick in delta["ticks"]] == pytest.approx([0.02, 0.04])
    assert delta["tick"]["t_s"] == 0.04 and len(delta["footholds"]) == 1
    assert "trial" not in delta and "state" not in delta and "frame" not in delta
    live.fold(messages.state("done"))
    live.set_image(1, JPEG)
    later = live.delta(delta["cursor"])
    assert later["state"]["state"] == "done" and later["frame"]["index"] == 0 and "ticks" not in later


def test_a_new_trial_clears_the_history_and_old_cursors_get_a_snapshot(live):
    live.fold(_trial())
    live.fold(_tick(0.0))
    live.set_image(1, JPEG)
    old = live.snapshot()
    live.fold(_trial())
    answer = live.delta(old["cursor"])
    assert answer["type"] == "snapshot" and answer["generation"] == old["generation"] + 1
    assert answer["ticks"] == [] and answer["state"]["state"] == "idle"
    assert answer["frame"]["index"] == 0  # the camera's newest frame stays
    assert live.delta(10**9)["type"] == "snapshot"  # not a cursor of this state


def test_bad_and_unknown_messages_are_counted_not_raised(live):
    live.fold({"type": "tick", "t_s": 1.0})  # missing fields
    live.fold({"type": "warp"})
    live.fold("not a dict")  # type: ignore[arg-type]
    live.fold({"type": "state"})
    received = live.snapshot()["received"]
    assert received == {"messages": 0, "images": 0, "ignored": 2, "rejected": 2}
    assert live.snapshot()["ticks"] == []


def test_long_trials_thin_old_ticks_and_keep_recent_ones():
    live = LiveState(max_ticks=100)
    for k in range(1000):
        live.fold(_tick(0.02 * k))
    times = [tick["t_s"] for tick in live.snapshot()["ticks"]]
    assert len(times) <= 100 and times == sorted(times)
    assert times[-1] == pytest.approx(0.02 * 999)
    assert times[-40:] == pytest.approx([0.02 * k for k in range(960, 1000)])  # recent ticks at full rate
    assert times[0] == pytest.approx(0.0)  # the start is still there, coarser


def test_a_snapshot_is_decimated_to_max_points_with_its_newest_half_at_full_rate():
    live = LiveState()
    for k in range(90_000):  # 30 min at 50 Hz
        live.fold(_tick(0.02 * k))
    ticks = live.snapshot(max_points=2000)["ticks"]
    times = [tick["t_s"] for tick in ticks]
    assert len(times) == 2000 and times == sorted(times)
    assert times[0] == 0.0 and times[-1] == pytest.approx(0.02 * 89_999)
    assert times[-1000:] == pytest.approx([0.02 * k for k in range(89_000, 90_000)])  # the newest 1000, all of them
    assert ticks[-1]["type"] == "tick" and ticks[-1]["safety"] == {"state": "ok", "estop": False}  # the complete last tick
    assert len(live.snapshot()["ticks"]) == 90_000  # asked for nothing: all
    assert len(live.snapshot(max_points=100_000)["ticks"]) == 90_000
    assert len(live.delta(10**9, max_points=50)["ticks"]) == 50  # a page that fell behind gets a short snapshot too


def test_non_finite_numbers_become_null_in_json(live):
    live.fold(_tick(0.0, x_b_m=float("nan")))
    live.fold(_tick(0.02, x_b_m=float("inf")))
    text = encode_json(live.snapshot()).decode()
    assert "NaN" not in text and "Infinity" not in text and '"x_b_m":null' in text


# ---------------------------------------------------------------------------------------------
# Routes.


def test_pages_and_static_files(client):
    for path in ("/", "/trials"):
        response = client.get(path)
        assert response.status_code == 200 and response.headers["content-type"].startswith("text/html")
    assert client.get("/trials/no-such-trial").status_code == 404
    some_file = next(p for p in sorted(STATIC_DIR.iterdir()) if p.is_file())
    assert client.get(f"/static/{some_file.name}").status_code == 200
    assert client.get("/static/").status_code == 404  # no directory listing
    assert client.get("/static/..%2Fapp.py").status_code == 404
    assert client.get("/static/%2e%2e/app.py").status_code == 404


def test_state_and_camera(client, live):
    assert client.get("/api/camera.jpg").status_code == 404  # no frame yet
    live.fold(_trial())
    live.fold(_tick(0.0))
    live.set_image(123, JPEG)
    state = client.get("/api/state").json()
    assert state["type"] == "snapshot" and state["trial"]["config"] == "default" and state["estop"] is False
    response = client.get("/api/camera.jpg", params={"i": 0})
    assert response.status_code == 200 and response.content == JPEG
    assert response.headers["content-type"] == "image/jpeg" and response.headers["cache-control"] == "no-store"
    assert response.headers["x-frame-index"] == "0" and response.headers["x-stamp-ns"] == "123"


def test_the_camera_serves_its_newest_frame_whatever_frame_is_asked_for(client, live):
    live.set_image(1, JPEG)
    live.set_image(2, JPEG + b"2")
    response = client.get("/api/camera.jpg", params={"i": 0})
    assert response.headers["x-frame-index"] == "1" and response.content == JPEG + b"2"


def _frames_within(ws, seconds: float) -> list[dict]:
    """The camera frames a WebSocket receives within ``seconds`` (its text messages skipped):
    each as its header, with its JPEG under "jpeg"."""
    frames, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        message = ws.receive()
        if message.get("bytes") is not None:
            data = message["bytes"]
            length = int.from_bytes(data[:4], "little")
            frames.append(dict(json.loads(data[4 : 4 + length]), jpeg=data[4 + length :]))
    return frames


@pytest.mark.slow  # a trial of several seconds
def test_the_page_socket_pushes_the_newest_frames_at_the_rate_its_camera_mode_asks_for(client, live):
    stop = threading.Event()

    def camera():  # a live view at 20 fps, faster than any mode
        k = 0
        while not stop.is_set():
            live.set_image(1000 + k, JPEG + bytes([k % 256]))
            k += 1
            time.sleep(0.05)

    feeder = threading.Thread(target=camera, daemon=True)
    feeder.start()
    try:
        with client.websocket_connect(WS_URL) as ws:  # a client that names no mode is sent none
            assert ws.receive_json()["type"] == "snapshot"
            assert _frames_within(ws, 0.6) == []
        with client.websocket_connect(WS_URL + "?camera=full") as ws:
            ws.receive_json()
            full = _frames_within(ws, 1.0)
            assert len(full) >= 8, len(full)  # every new frame the socket's 50 ms period allows
            indices = [frame["index"] for frame in full]
            assert indices == sorted(set(indices)), "each frame once, newest first"
            newest = live.latest_image()
            assert full[-1]["index"] <= newest[2] and full[-1]["jpeg"].startswith(JPEG)
            assert all(frame["type"] == "camera" and frame["stamp_ns"] >= 1000 for frame in full)
            ws.send_text(json.dumps({"camera": "2"}))  # the page changes its mode
            _frames_within(ws, 0.2)
            assert 1 <= len(_frames_within(ws, 1.6)) <= 4  # two a second
            ws.send_text(json.dumps({"camera": "off"}))
            _frames_within(ws, 0.2)
            assert _frames_within(ws, 0.6) == []
            ws.send_text("not json")  # ignored, as any other text
            ws.send_text(json.dumps({"camera": "1000 fps"}))
            assert _frames_within(ws, 0.4) == [] and ws.receive_json()["type"] == "delta"  # still served
        with client.websocket_connect(WS_URL + "?camera=2") as ws:
            ws.receive_json()
            assert 1 <= len(_frames_within(ws, 1.1)) <= 3
    finally:
        stop.set()
        feeder.join(2.0)


def test_state_and_websocket_snapshots_are_decimated(client, live):
    live.fold(_trial())
    for k in range(5000):
        live.fold(_tick(0.02 * k))
    assert len(client.get("/api/state").json()["ticks"]) == 5000
    assert len(client.get("/api/state", params={"max_points": 100}).json()["ticks"]) == 100
    assert client.get("/api/state", params={"max_points": 1}).status_code == 422
    with client.websocket_connect(WS_URL) as ws:  # a page opened late gets what it plots
        assert len(ws.receive_json()["ticks"]) == WS_SNAPSHOT_MAX_POINTS
    with client.websocket_connect(WS_URL + "?max_points=300") as ws:
        times = [tick["t_s"] for tick in ws.receive_json()["ticks"]]
        assert 250 <= len(times) <= 300 and times[-150:] == pytest.approx([0.02 * k for k in range(4850, 5000)])


def test_estop_sets_the_event_and_reads_back(client, live, estop):
    assert client.get("/api/estop").json()["estop"] is False
    response = client.post("/api/estop")
    assert response.status_code == 200 and response.json() == {"estop": True}
    assert estop.is_set()
    assert client.get("/api/estop").json()["requested"] is True
    assert client.post("/api/estop").json() == {"estop": True}  # pressing again is fine


def test_estop_reads_the_robots_stop_from_the_last_tick(client, live):
    live.fold(_tick(0.0, estop=True))
    answer = client.get("/api/estop").json()
    assert answer["estop"] is True and answer["robot_estop"] is True and answer["requested"] is False
    assert answer["safety_state"] == "ok"


def test_estop_reads_the_trials_stop_from_its_state(client, live):
    live.fold(messages.state("stop", reason="e-stop", message="the dashboard's e-stop"))
    answer = client.get("/api/estop").json()
    assert answer["estop"] is True and answer["robot_estop"] is True and answer["trial_state"] == "stop"
    live.fold(messages.state("aborted", reason="e-stop", standing=True, log="t.mcap", exit_code=1))
    answer = client.get("/api/estop").json()
    assert answer["robot_estop"] is True and answer["trial_state"] == "aborted" and answer["available"] is False


def test_estop_is_refused_when_no_trial_feeds_the_server(tmp_path, estop):
    app = create_app(DashboardSettings(trials_dir=tmp_path, live=False), LiveState(), estop)
    with TestClient(app, base_url=LOOPBACK) as browsing:
        refused = browsing.post("/api/estop")
        assert refused.status_code == 409 and "no trial running" in refused.json()["detail"]
        assert not estop.is_set()
        answer = browsing.get("/api/estop").json()
        assert answer["available"] is False and answer["estop"] is False and answer["requested"] is False


@pytest.mark.parametrize("final", messages.FINAL_STATES)
def test_estop_is_refused_once_the_trial_has_ended(client, live, estop, final):
    live.fold(messages.state("walk"))
    assert client.get("/api/estop").json()["available"] is True
    live.fold(messages.state(final, standing=True, log="20261221T183000Z_default.mcap", exit_code=0))
    refused = client.post("/api/estop")
    assert refused.status_code == 409 and final in refused.json()["detail"]
    assert not estop.is_set() and client.get("/api/estop").json()["available"] is False


@pytest.mark.parametrize("path", ["/ws", "/ws/status"])
def test_websockets_send_a_heartbeat_at_least_every_250_ms_when_the_trial_is_silent(client, path):
    with client.websocket_connect(f"ws://127.0.0.1:8765{path}") as ws:
        first = ws.receive_json()
        assert first["type"] == ("snapshot" if path == "/ws" else "status") and first["live"] is True
        arrivals = []
        for _ in range(6):
            message = ws.receive_json()
            arrivals.append(time.monotonic())
            assert message["estop"] is False and message["live"] is True
        gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
        assert max(gaps) < 0.3, gaps  # the page calls 1 s of silence a lost server


def test_the_status_websocket_tells_the_trials_end_at_once(client, live):
    with client.websocket_connect("ws://127.0.0.1:8765/ws/status") as ws:
        assert ws.receive_json()["state"]["state"] == "idle"
        began = time.monotonic()
        live.fold(messages.state("aborted", reason="e-stop", standing=False, log="20261221T183000Z_default.mcap", exit_code=1))
        status = ws.receive_json()
        while status["state"]["state"] == "idle":
            status = ws.receive_json()
        assert time.monotonic() - began < 0.2
        assert status["state"] == messages.state("aborted", reason="e-stop", standing=False, log="20261221T183000Z_default.mcap", exit_code=1)
        assert status["estop"] is True  # the trial reports the e-stop's stop


def test_websocket_snapshot_then_deltas_to_two_clients(client, live):
    live.fold(_trial())
    with client.websocket_connect(WS_URL) as first, client.websocket_connect(WS_URL) as second:
        snapshots = [first.receive_json(), second.receive_json()]
        assert all(s["type"] == "snapshot" and s["trial"]["robot"]["backend"] == "kinematic" for s in snapshots)
        began = time.monotonic()
        live.fold(messages.state("walk"))
        live.fold(_tick(0.02, x_b_m=0.001))
        for ws in (first, second):
            delta = ws.receive_json()
            while "tick" not in delta:  # a heartbeat may come first
                delta = ws.receive_json()
            assert delta["type"] == "delta" and delta["state"]["state"] == "walk"
            assert delta["ticks"][-1]["x_b_m"] == 0.001 and delta["estop"] is False
        assert time.monotonic() - began < 1.0  # pushed within a few 50 ms periods
        live.fold(_tick(0.04))
        assert first.receive_json()["ticks"][-1]["t_s"] == 0.04


def test_websocket_tells_about_the_estop(client, live):
    with client.websocket_connect(WS_URL) as ws:
        assert ws.receive_json()["estop"] is False
        assert client.post("/api/estop").status_code == 200
        assert ws.receive_json()["estop"] is True


class _ScriptedWebSocket:
    """One browser on /ws, spoken to in ASGI: it connects, takes what it is sent (each message
    waits while ``taking`` is clear, as a browser that reads nothing makes the transport
    wait; ``reads_nothing``: from the first message on), and leaves when told."""

    def __init__(self, app, reads_nothing: bool = False):
        self.app, self.reads_nothing = app, reads_nothing
        self.received: list[dict] = []
        self.sends = 0  # messages the server began to send, taken or not
        self.taking = asyncio.Event()
        self.taking.set()
        self.leave = asyncio.Event()

    async def _receive(self):
        if not hasattr(self, "_connected"):
            self._connected = True
            return {"type": "websocket.connect"}
        await self.leave.wait()
        return {"type": "websocket.disconnect", "code": 1000}

    async def _send(self, message):
        if message["type"] == "websocket.accept":
            return
        self.sends += message["type"] == "websocket.send"
        if self.reads_nothing:
            self.taking.clear()
        await self.taking.wait()
        if message["type"] == "websocket.send":
            self.received.append(json.loads(message["text"]))

    def run(self):
        scope = {
            "type": "websocket",
            "asgi": {"version": "3.0"},
            "scheme": "ws",
            "path": "/ws",
            "raw_path": b"/ws",
            "query_string": b"",
            "root_path": "",
            "headers": [(b"host", b"127.0.0.1:8765")],
            "subprotocols": [],
            "server": ("127.0.0.1", 8765),
            "client": ("127.0.0.1", 50000),
            "app": self.app,
        }
        return asyncio.create_task(self.app(scope, self._receive, self._send))

    def tick_times(self) -> list[float]:
        return [tick["t_s"] for message in self.received for tick in message.get("ticks", [])]


def test_a_slow_browser_is_sent_one_coalesced_delta_and_delays_no_other(tmp_path, live, estop):
    app = create_app(DashboardSettings(trials_dir=tmp_path), live, estop)
    live.fold(_trial())

    async def scenario():
        fast, slow = _ScriptedWebSocket(app), _ScriptedWebSocket(app)
        tasks = [fast.run(), slow.run()]
        while len(fast.received) < 1 or len(slow.received) < 1:
            await asyncio.sleep(0.01)
        slow.taking.clear()  # the slow browser stops reading
        for k in range(100):  # 2 s of a trial, in 0.5 s
            live.fold(_tick(0.02 * k))
            if k % 10 == 9:
                await asyncio.sleep(0.05)
        await asyncio.sleep(0.1)
        stuck_sends, fast_deltas = slow.sends, len(fast.received) - 1
        slow.taking.set()
        while not slow.tick_times() or slow.tick_times()[-1] < 0.02 * 99:
            await asyncio.sleep(0.01)
        for browser in (fast, slow):
            browser.leave.set()
        await asyncio.wait_for(asyncio.gather(*tasks), 2.0)
        return fast, slow, stuck_sends, fast_deltas

    fast, slow, stuck_sends, fast_deltas = asyncio.run(scenario())
    assert stuck_sends == 2, "the server queued messages for a browser that took none"  # the snapshot and the one waiting
    assert fast_deltas >= 5, "a slow browser delayed another"
    every_tick = pytest.approx([0.02 * k for k in range(100)])
    assert fast.tick_times() == every_tick and slow.tick_times() == every_tick  # nothing lost, nothing twice
    # the slow one got the waiting message, then everything since in one: not a backlog
    assert len([m for m in slow.received[1:] if m.get("ticks")]) <= 2


def test_a_browser_that_takes_nothing_is_dropped(tmp_path, live, estop, monkeypatch):
    monkeypatch.setattr(app_module, "SEND_TIMEOUT_S", 0.3)
    monkeypatch.setattr(app_module, "CLOSE_TIMEOUT_S", 0.2)
    app = create_app(DashboardSettings(trials_dir=tmp_path), live, estop)

    async def scenario():
        stuck = _ScriptedWebSocket(app, reads_nothing=True)  # and never leaves: not even the close frame goes out
        await asyncio.wait_for(stuck.run(), 2.0)  # its task ends: nothing is held for it
        return stuck

    assert asyncio.run(scenario()).received == []


def test_openapi_lists_the_api_routes(client):
    paths = set(client.get("/openapi.json").json()["paths"])
    assert {
        "/api/state",
        "/api/camera.jpg",
        "/api/estop",
        "/api/trials",
        "/api/trials/{name}",
        "/api/trials/{name}/frames",
        "/api/trials/{name}/frames/{index}.jpg",
        "/api/trials/{name}/frames/{index}/detections",
    } <= paths


# ---------------------------------------------------------------------------------------------
# Security.


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20", "nao-lab.local", "::"])
def test_a_network_bind_needs_a_token(tmp_path, host):
    assert not is_loopback_host(host)
    with pytest.raises(ConfigError, match="token"):
        DashboardSettings(host=host, trials_dir=tmp_path)
    settings = DashboardSettings(host="127.0.0.1", trials_dir=tmp_path)
    settings.host = host  # the factory checks again
    with pytest.raises(ConfigError, match="token"):
        create_app(settings)
    with pytest.raises(ConfigError, match="at least"):
        check_bind(host, "short")
    check_bind(host, TOKEN)


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "::1", "127.0.1.1"])
def test_loopback_needs_no_token(host):
    assert is_loopback_host(host)
    check_bind(host, None)


@pytest.fixture
def network_client(tmp_path, estop):
    app = create_app(DashboardSettings(host="0.0.0.0", token=TOKEN, trials_dir=tmp_path), LiveState(), estop)
    with TestClient(app, base_url="http://192.168.1.20:8765") as test_client:
        yield test_client


#: One of each kind of route: pages, static files, the API, its document.
EVERY_KIND_OF_ROUTE = (
    "/",
    "/trials",
    "/trials/no-such-trial",
    "/static/style.css",
    "/static/safety.js",
    "/static/vendor/uplot/uPlot.iife.min.js",
    "/api/health",
    "/api/state",
    "/api/estop",
    "/api/camera.jpg",
    "/api/trials",
    "/api/trials/no-such-trial",
    "/openapi.json",
)


def test_a_network_bind_refuses_every_route_and_websocket_without_the_token(network_client):
    for path in EVERY_KIND_OF_ROUTE:
        missing = network_client.get(path)
        assert missing.status_code == 401 and "Bearer" in missing.headers["www-authenticate"], path
        assert b"nao-lab" not in missing.content or b"token" in missing.content, path  # no page, only the refusal
        assert network_client.get(path, headers={"Authorization": "Bearer wrong-token-here"}).status_code == 403, path
    for path in ("/ws", "/ws/status"):
        with pytest.raises(WebSocketDisconnect):
            with network_client.websocket_connect(f"ws://192.168.1.20:8765{path}") as ws:
                ws.receive_json()
        with pytest.raises(WebSocketDisconnect):
            with network_client.websocket_connect(f"ws://192.168.1.20:8765{path}?token=wrong-token-here") as ws:
                ws.receive_json()


def test_a_network_bind_accepts_the_token_as_header_query_or_cookie(network_client):
    expected = {"/trials/no-such-trial": 404, "/api/camera.jpg": 404, "/api/trials/no-such-trial": 404}
    for path in EVERY_KIND_OF_ROUTE:
        want = expected.get(path, 200)
        assert network_client.get(path, headers={"Authorization": f"Bearer {TOKEN}"}).status_code == want, path
        assert network_client.get(path, headers={"X-Nao-Lab-Token": TOKEN}).status_code == want, path
    network_client.cookies.clear()
    page = network_client.get("/", params={"token": TOKEN})  # the URL an operator opens
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    cookie = page.headers["set-cookie"]
    assert cookie.startswith(f"nao_lab_token_8765={TOKEN};") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    # the page's scripts, styles, API calls and WebSocket then need nothing more: the cookie
    assert network_client.get("/static/safety.js").status_code == 200
    assert network_client.get("/api/state").json()["type"] == "snapshot"
    with network_client.websocket_connect("ws://192.168.1.20:8765/ws/status") as ws:
        assert ws.receive_json()["type"] == "status"
    network_client.cookies.clear()
    assert network_client.get("/static/safety.js").status_code == 401
    with network_client.websocket_connect(f"ws://192.168.1.20:8765/ws?token={TOKEN}") as ws:
        assert ws.receive_json()["type"] == "snapshot"
    network_client.cookies.set("nao_lab_token_8765", "wrong-token-here")
    assert network_client.get("/api/state").status_code == 403


def test_with_a_token_posts_need_it(network_client, estop):
    missing = network_client.post("/api/estop")
    assert missing.status_code == 401 and "Bearer" in missing.headers["www-authenticate"]
    assert network_client.post("/api/estop", headers={"Authorization": "Bearer wrong-token-here"}).status_code == 403
    assert network_client.post("/api/estop", headers={"X-Nao-Lab-Token": "é-not-ascii".encode()}).status_code == 403
    assert not estop.is_set()
    assert network_client.post("/api/estop", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
    assert estop.is_set()
    assert network_client.post("/api/estop", headers={"X-Nao-Lab-Token": TOKEN}).status_code == 200


def test_a_token_on_loopback_guards_the_estop_only(tmp_path, estop):
    app = create_app(DashboardSettings(token=TOKEN, trials_dir=tmp_path), LiveState(), estop)
    with TestClient(app, base_url=LOOPBACK) as local:
        assert local.get("/").status_code == 200 and local.get("/api/state").status_code == 200
        assert local.post("/api/estop").status_code == 401 and not estop.is_set()
        assert local.post("/api/estop", params={"token": TOKEN}).status_code == 200 and estop.is_set()


def test_every_state_changing_method_is_guarded(network_client):
    for method in ("POST", "PUT", "PATCH", "DELETE"):
        assert network_client.request(method, "/api/state").status_code == 401
        assert network_client.request(method, "/api/state", headers={"X-Nao-Lab-Token": TOKEN}).status_code == 405


@pytest.mark.parametrize("origin", ["http://evil.example", "http://127.0.0.1:9999", "http://127.0.0.1", "http://localhost:8765", "null", "garbage"])
def test_cross_site_posts_are_refused_on_loopback(client, estop, origin):
    assert client.post("/api/estop", headers={"Origin": origin}).status_code == 403
    assert not estop.is_set()


def test_same_origin_posts_pass(client, estop):
    assert client.post("/api/estop", headers={"Origin": LOOPBACK, "Sec-Fetch-Site": "same-origin"}).status_code == 200
    assert estop.is_set()


def test_a_cross_site_fetch_is_refused_even_without_origin(client):
    assert client.post("/api/estop", headers={"Sec-Fetch-Site": "cross-site"}).status_code == 403


def test_cross_site_websocket_is_refused(client):
    with pytest.raises(WebSocketDisconnect):
        with client.websocket_connect(WS_URL, headers={"Origin": "http://evil.example"}) as ws:
            ws.receive_json()
    with client.websocket_connect(WS_URL, headers={"Origin": LOOPBACK}) as ws:
        assert ws.receive_json()["type"] == "snapshot"


@pytest.mark.parametrize("foreign", ["evil.example", "127.0.0.1.evil.example", "localhost.evil.example:8765"])
def test_a_foreign_host_name_on_loopback_is_refused_on_every_route(tmp_path, foreign):
    # DNS rebinding: evil.example resolved to 127.0.0.1 would make the page same-origin
    app = create_app(DashboardSettings(trials_dir=tmp_path))
    with TestClient(app, base_url=f"http://{foreign}") as rebound:
        for path in EVERY_KIND_OF_ROUTE:
            answer = rebound.get(path)
            assert answer.status_code == 400 and "Host" in answer.json()["detail"], path
        assert rebound.post("/api/estop", headers={"Origin": f"http://{foreign}"}).status_code == 400
        for path in ("/ws", "/ws/status"):
            with pytest.raises(WebSocketDisconnect):
                with rebound.websocket_connect(f"ws://{foreign}{path}", headers={"Origin": f"http://{foreign}"}) as ws:
                    ws.receive_json()
    for local_name in ("localhost:8765", "127.0.0.1:8765", "[::1]:8765"):
        with TestClient(app, base_url=f"http://{local_name}") as local:
            assert local.get("/api/state").status_code == 200, local_name


def test_a_network_bind_accepts_only_hosts_that_name_this_machine(tmp_path):
    wildcard = create_app(DashboardSettings(host="0.0.0.0", token=TOKEN, trials_dir=tmp_path))
    auth = {"Authorization": f"Bearer {TOKEN}"}
    for host, status in ((socket.gethostname(), 200), ("10.1.2.3", 200), ("localhost", 200), ("evil.example", 400)):
        with TestClient(wildcard, base_url=f"http://{host}:8765") as client:
            assert client.get("/api/health", headers=auth).status_code == status, host
            if status == 400:  # the token does not make a foreign name this server
                assert client.get("/", params={"token": TOKEN}).status_code == 400
    one_address = create_app(DashboardSettings(host="192.168.1.20", token=TOKEN, trials_dir=tmp_path))
    for host, status in (("192.168.1.20", 200), ("10.1.2.3", 400), ("evil.example", 400)):
        with TestClient(one_address, base_url=f"http://{host}:8765") as client:
            assert client.get("/api/health", headers=auth).status_code == status, host


def test_there_is_no_swagger_ui_loading_from_a_cdn(client):
    assert client.get("/docs").status_code == 404 and client.get("/redoc").status_code == 404
    assert client.get("/openapi.json").status_code == 200


def test_settings_validate_the_port(tmp_path):
    for port in (-1, 65536, "8765", True):
        with pytest.raises(ConfigError, match="port"):
            DashboardSettings(port=port, trials_dir=tmp_path)  # type: ignore[arg-type]
    assert DashboardSettings(port=0, trials_dir=str(tmp_path)).trials_dir == Path(tmp_path)
