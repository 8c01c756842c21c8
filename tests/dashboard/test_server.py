"""The dashboard server in its own process (real uvicorn), the trial's feed into it, and the
`nao-lab dashboard` command."""

from __future__ import annotations

import contextlib
import http.client
import json
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from nao_lab import status as messages
from nao_lab.cli import main
from nao_lab.dashboard.feed import DashboardFeed
from nao_lab.dashboard.server import DashboardServer
from nao_lab.errors import ConfigError

JPEG = b"\xff\xd8\xff\xe0" + bytes(50_000) + b"\xff\xd9"


def _tick(t_s: float) -> dict:
    return {
        "type": "tick",
        "t_s": t_s,
        "duration_s": 10.0,
        "x_b_m": 0.001,
        "x_d_m": 0.0,
        "y_b_m": 0.0,
        "y_d_m": 0.0,
        "error_m": 0.001,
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
        "safety": {"state": "ok", "estop": False},
    }


def _get(url: str) -> tuple[int, bytes, dict]:
    try:
        with urllib.request.urlopen(url, timeout=5) as response:
            return response.status, response.read(), {k.lower(): v for k, v in response.headers.items()}
    except urllib.error.HTTPError as error:
        return error.code, error.read(), {k.lower(): v for k, v in error.headers.items()}


def _post(url: str, headers: dict | None = None) -> int:
    request = urllib.request.Request(url, method="POST", data=b"{}", headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=5) as response:
            return response.status
    except urllib.error.HTTPError as error:
        return error.code


def _until(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped) counts as gone
    with contextlib.suppress(OSError), open(f"/proc/{pid}/stat") as stat:
        return stat.read().split(")")[-1].split()[0] != "Z"
    return True


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with DashboardServer(port=0, trials_dir=tmp_path_factory.mktemp("trials")) as running:
        yield running


def test_start_gives_the_url_and_the_server_answers(server):
    assert server.url == f"http://127.0.0.1:{server.port}/"
    status, body, _ = _get(server.url + "api/health")
    assert status == 200 and json.loads(body)["ok"] is True
    assert _get(server.url + "api/trials")[:2] == (200, b"[]")
    assert _get(server.url)[0] == 200


def test_what_the_trial_publishes_reaches_the_pages(server):
    feed = server.feed
    feed.publish(messages.trial("kinematic", "kinematic-mock", "synthetic", (640, 480), 10.0, 50.0, [], "default"))
    feed.publish(messages.state("walk"))
    for k in range(10):
        feed.publish(_tick(0.02 * k))
    feed.publish_image(1_700_000_000_000_000_000, JPEG)

    def arrived() -> bool:
        state = json.loads(_get(server.url + "api/state")[1])
        return len(state["ticks"]) == 10 and state["frame"] is not None

    assert _until(arrived)
    state = json.loads(_get(server.url + "api/state")[1])
    assert state["state"]["state"] == "walk" and state["trial"]["robot"]["kind"] == "mock"
    status, body, headers = _get(server.url + "api/camera.jpg")
    assert status == 200 and body == JPEG and headers["content-type"] == "image/jpeg"
    assert feed.dropped == 0


def test_the_estop_pressed_in_the_browser_reaches_the_trial(server):
    assert not server.feed.estop.is_set()
    assert _post(server.url + "api/estop", {"Origin": "http://evil.example"}) == 403
    assert not server.feed.estop.is_set()
    began = time.monotonic()
    assert _post(server.url + "api/estop") == 200
    assert server.feed.estop.is_set()  # set in the server's process, seen in this one
    assert time.monotonic() - began < 1.0
    assert json.loads(_get(server.url + "api/estop")[1])["estop"] is True


def test_raw_traversal_paths_are_refused_by_the_real_server(server):
    # http.client sends the path as it is (no ".." resolution, unlike browsers and httpx)
    for path in (
        "/api/trials/../../etc/passwd",
        "/api/trials/..%2F..%2Fetc%2Fpasswd",
        "/api/trials/%2e%2e%2f%2e%2e%2fetc%2fpasswd",
        "/api/trials/%2e%2e",
        "/static/../app.py",
        "/static/%2e%2e/app.py",
        "/static/..%2fapp.py",
        "/trials/..",
        "//etc/passwd",
    ):
        connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
        try:
            connection.request("GET", path)
            response = connection.getresponse()
            body = response.read()
        finally:
            connection.close()
        assert response.status in (400, 404), (path, response.status)
        assert b"root:" not in body and b"def create_app" not in body


def test_a_taken_port_names_itself_and_the_flag(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        began = time.monotonic()
        with pytest.raises(ConfigError, match=rf"port {port}.*in use.*--dashboard-port"):
            DashboardServer(port=port, trials_dir=tmp_path).start()
        assert time.monotonic() - began < 10


@pytest.mark.parametrize("seen_free", [pytest.param(True, id="taken-after-the-look", marks=pytest.mark.slow), pytest.param(False, id="taken")])
def test_run_trial_gives_way_to_a_free_port_when_the_default_is_taken(tmp_path, monkeypatch, seen_free):
    import argparse

    from nao_lab.commands import run_trial

    if seen_free:  # another trial takes the port between run-trial's look and its server's bind
        monkeypatch.setattr(run_trial, "_port_free", lambda port: True)
    with socket.socket() as taken:
        # the default port is taken (by this socket, or by whatever holds it already)
        with contextlib.suppress(OSError):
            taken.bind(("127.0.0.1", run_trial.DEFAULT_DASHBOARD_PORT))
            taken.listen(1)
        server = run_trial._dashboard(argparse.Namespace(dashboard_port=None), tmp_path)
        try:
            assert server.port not in (None, run_trial.DEFAULT_DASHBOARD_PORT)
            with urllib.request.urlopen(f"{server.url}api/health", timeout=5) as response:
                assert response.status == 200
        finally:
            server.close()


def test_a_network_bind_without_token_refuses_to_start(tmp_path):
    with pytest.raises(ConfigError, match="token"):
        DashboardServer(host="0.0.0.0", trials_dir=tmp_path)


def test_the_token_guards_every_route_on_a_network_bind(tmp_path):
    with DashboardServer(host="0.0.0.0", port=0, token="a-long-enough-token", trials_dir=tmp_path) as networked:
        url = f"http://127.0.0.1:{networked.port}/"
        for path in ("", "trials", "static/safety.js", "api/health", "api/state", "openapi.json"):
            assert _get(url + path)[0] == 401, path
            assert _get(url + path + "?token=a-long-enough-token")[0] == 200, path
        status, _, headers = _get(url + "?token=a-long-enough-token")
        assert status == 200 and f"nao_lab_token_{networked.port}=a-long-enough-token" in headers["set-cookie"]
        assert _post(url + "api/estop") == 401
        assert _post(url + "api/estop", {"Authorization": "Bearer wrong-token-value"}) == 403
        assert not networked.feed.estop.is_set()
        assert _post(url + "api/estop", {"Authorization": "Bearer a-long-enough-token"}) == 200
        assert networked.feed.estop.is_set()


def test_close_is_idempotent_and_stops_the_process(tmp_path):
    server = DashboardServer(port=0, trials_dir=tmp_path)
    server.start()
    pid = server.pid
    assert server.running and _alive(pid)
    server.close()
    server.close()
    assert not server.running and _until(lambda: not _alive(pid), 2.0)
    with pytest.raises(ConfigError):
        DashboardServer(port=0, trials_dir=tmp_path).feed  # noqa: B018 - not started


def test_publishing_to_a_dead_server_never_blocks_and_counts_drops(tmp_path):
    server = DashboardServer(port=0, trials_dir=tmp_path)
    server.start()
    try:
        feed = server.feed
        os.kill(server.pid, signal.SIGKILL)
        calls_s = []
        for k in range(20_000):
            began = time.perf_counter()
            feed.publish(_tick(0.02 * k))
            if k % 10 == 0:
                feed.publish_image(k, JPEG)
            calls_s.append(time.perf_counter() - began)
        # no call waits on the dead reader: a blocked one would hang, and a wait with a timeout
        # would hold up every call after the death. A busy machine may take one call's core
        # for a time slice or a steal of the host (274 ms seen once on an idle test machine):
        # that is the worst a single call may lose, not what calls take
        slowest = np.sort(calls_s)[::-1]
        assert slowest[20] < 0.02, f"the 20th slowest publish took {1e3 * slowest[20]:.1f} ms"
        assert slowest[0] < 1.0, f"a publish took {1e3 * slowest[0]:.0f} ms"
        # the feed finds the server gone at its next write after the death (the trial's loop
        # writes every tick); the loop above may have ended before the kill took effect
        assert _until(lambda: feed.publish(_tick(0.0)) or not feed.connected)
        before = feed.dropped
        feed.publish(_tick(0.0))
        assert feed.dropped == before + 1 and feed.dropped > 0
    finally:
        server.close()


def test_publishing_to_a_server_that_does_not_read_never_blocks():
    context = multiprocessing.get_context("spawn")
    reader, writer = context.Pipe(duplex=False)  # nobody reads: the pipe fills, then the queue
    feed = DashboardFeed(writer, context.Event(), max_pending=100)
    try:
        big = dict(_tick(0.0), note="x" * 20_000)
        worst = 0.0
        for k in range(5_000):
            began = time.perf_counter()
            feed.publish(big)
            feed.publish_image(k, JPEG)
            worst = max(worst, time.perf_counter() - began)
        assert worst < 0.05
        assert feed.dropped > 0 and feed.images_dropped > 0
    finally:
        feed.close(timeout_s=0.2)
        reader.close()


def test_publish_costs_microseconds(server):
    feed = server.feed
    tick = _tick(1.0)
    costs = []
    for _ in range(2000):
        began = time.perf_counter()
        feed.publish(tick)
        costs.append(time.perf_counter() - began)
        if len(costs) % 100 == 0:
            time.sleep(0.01)  # let the feeder drain: no drops, as in a trial
    costs.sort()
    assert costs[len(costs) // 2] < 50e-6, f"median publish {costs[len(costs) // 2] * 1e6:.1f} us"


def test_the_server_dies_with_its_parent(tmp_path):
    script = textwrap.dedent(f"""
        import os, sys
        from nao_lab.dashboard.server import DashboardServer
        if __name__ == "__main__":
            server = DashboardServer(port=0, trials_dir={str(tmp_path)!r})
            server.start()
            print(server.pid, flush=True)
            os.kill(os.getpid(), 9)  # a crashed trial: no close(), no atexit
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == -signal.SIGKILL, result.stderr
    pid = int(result.stdout.split()[0])
    assert _until(lambda: not _alive(pid), 5.0), "the dashboard outlived its parent"


# ---------------------------------------------------------------------------------------------
# `nao-lab dashboard`


def test_the_command_prints_its_url_and_serves_until_sigterm(tmp_path):
    trials = tmp_path / "trials"  # missing: created
    process = subprocess.Popen(
        [sys.executable, "-m", "nao_lab.cli", "dashboard", "--trials", str(trials), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = process.stdout.readline()
        assert "dashboard on http://127.0.0.1:" in line, line + process.stderr.read()
        url = line.split("dashboard on ")[1].split()[0]
        status, body, _ = _get(url + "api/trials")
        assert status == 200 and json.loads(body) == []
        assert json.loads(_get(url + "api/state")[1])["live"] is False
        assert trials.is_dir()
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0
        assert "Traceback" not in process.stderr.read()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--port", "70000"], "--port 70000 is out of range"),
        (["--host", "0.0.0.0"], "token"),
        (["--host", "0.0.0.0", "--token", "short"], "at least"),
        (["--trials", "/nonexistent/deeper/trials"], "neither it nor its parent"),
    ],
)
def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.delenv("NAO_LAB_DASHBOARD_TOKEN", raising=False)
    if "--trials" not in argv:
        argv = [*argv, "--trials", str(tmp_path)]
    assert main(["dashboard", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_the_command_names_its_own_flag_when_the_port_is_taken(tmp_path, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        assert main(["dashboard", "--port", str(port), "--trials", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"port {port}" in err and "--port" in err and "--dashboard-port" not in err and len(err.splitlines()) == 1
