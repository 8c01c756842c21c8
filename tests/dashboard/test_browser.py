"""The dashboard in a real browser: Debian's chromium, driven by Playwright.

Two tests:

* a fast one against :class:`nao_lab.dashboard.server.DashboardServer` fed by a thread that
  publishes a fake trial through the server's feed: three pages update, the camera changes,
  the overlays are drawn, the e-stop (by the keyboard) reaches the trial, and every page shows
  the robot's stop;
* the end-to-end one: ``nao-lab run-trial --dashboard-port P`` in a subprocess, a screenshot
  of its page mid-trial (``docs/dashboard.png``), three pages on its dashboard, a click on
  the e-stop and the latency from the click to the abort stamped in the trial's log; then the
  recorded trial in the trials pages.

More, each a few seconds on a shared browser: the e-stop carries the page's token (and says
when it was refused); a page reconnects to a restarted server; the E-STOP is on screen at full
size and no number is cut from 360 px to 1366 px wide; a page whose server is killed says NO
CONNECTION: E-STOP UNAVAILABLE within 2 s; a dashboard with no trial shows its E-STOP
disabled; an ended trial's pages say how it ended and link its record.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from nao_lab import status as messages
from nao_lab.trial.browser_load import CHROMIUM_QUIET_FLAGS
from nao_lab.trial.outcome import TickStatus

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = list(CHROMIUM_QUIET_FLAGS)  # what the live-load bench launches it with
ROOT = Path(__file__).resolve().parents[2]
#: The README's picture of the page, taken by the end-to-end test when NAO_LAB_DOCS_SCREENSHOT=1
#: (otherwise into the test's own folder: a test run leaves the source tree as it was).
DOCS_SCREENSHOT = ROOT / "docs" / "dashboard.png"
VIEWPORT = {"width": 1600, "height": 1000}
#: Longest time from the e-stop's click to the abort in the trial's log [ms]: 10-45 ms idle,
#: 130 and 162 ms seen in suite runs of a busy 2-core machine (the dashboard server runs at
#: nice +10 on the vision's core, behind the browser; README, the dashboard's e-stop).
MAX_ESTOP_LATENCY_MS = 250.0

#: slow (a trial through a browser, an emulator, a physics robot or a recording): .ci/run runs it after the default suite
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not CHROMIUM.exists(), reason="the browser tests drive Debian's chromium: apt-get install -y chromium")]


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="pip install -e '.[test]' installs playwright")
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_until(predicate, timeout_s: float, what: str, period_s: float = 0.05):
    """The first truthy value of ``predicate()`` within ``timeout_s``; fails naming ``what``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: not within {timeout_s:.1f} s")
        time.sleep(period_s)


class LivePage:
    """One browser page on the live dashboard, with what the tests read from it."""

    def __init__(self, browser, url: str, viewport: dict | None = None):
        viewport = viewport or VIEWPORT
        # below desktop widths the browser behaves as a phone's or a tablet's does (the page's
        # viewport meta tag applies; a page wider than the screen would be zoomed out)
        small = viewport["width"] < 1000
        self.context = browser.new_context(viewport=viewport, is_mobile=small, has_touch=small)
        self.page = self.context.new_page()
        self.errors: list[str] = []
        self.page.on("pageerror", lambda error: self.errors.append(str(error)))
        self.page.goto(url)

    def text(self, selector: str) -> str:
        return (self.page.text_content(selector) or "").strip()

    def phase(self) -> str | None:
        """The trial's phase as the page shows it (its state name)."""
        return self.page.get_attribute("#trial-state", "data-state")

    def frame_index(self) -> str | None:
        return self.page.get_attribute("#camera", "data-frame-index")

    def ticks(self) -> int:
        return self.page.evaluate("window.naoLabLive ? window.naoLabLive.series.t.length : 0")

    def overlay_items(self) -> int:
        """Items of the overlay drawn over the camera image (markers, feet, base, path)."""
        return int(self.page.get_attribute("#camera", "data-overlay-items") or 0)

    def camera_shot(self) -> tuple[str | None, np.ndarray]:
        """(frame index, pixels) of the camera's canvas, read together in one script: the
        frame cannot change between the two (a screenshot takes longer than a frame lasts)."""
        index, width, height, data = self.page.evaluate(
            """() => {
                const canvas = document.getElementById("camera-picture");
                const small = document.createElement("canvas");
                small.width = 160; small.height = 90;
                small.getContext("2d").drawImage(canvas, 0, 0, 160, 90);
                const pixels = small.getContext("2d").getImageData(0, 0, 160, 90).data;
                return [document.getElementById("camera").dataset.frameIndex || null, 160, 90, Array.from(pixels)];
            }"""
        )
        return index, np.array(data, dtype=np.int16).reshape(height, width, 4)[:, :, :3]

    def estop_reachable(self) -> bool:
        """The e-stop is on screen and nothing covers its centre, wherever the page is scrolled."""
        return self.page.evaluate(
            """() => {
                const button = document.getElementById('estop');
                const results = [];
                for (const y of [0, document.body.scrollHeight]) {
                    window.scrollTo(0, y);
                    const r = button.getBoundingClientRect();
                    const inside = r.width >= 150 && r.height >= 80 && r.left >= 0 && r.top >= 0
                        && r.right <= window.innerWidth && r.bottom <= window.innerHeight;
                    const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
                    results.push(inside && hit !== null && button.contains(hit));
                }
                window.scrollTo(0, 0);
                return results.every(Boolean);
            }"""
        )

    def estop_centre(self) -> tuple[float, float]:
        """Where a finger presses the e-stop: its centre, checked to be the button itself."""
        box = self.page.locator("#estop").bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        assert self.page.evaluate("([x, y]) => document.getElementById('estop').contains(document.elementFromPoint(x, y))", [x, y])
        return x, y

    def pressed_ms(self) -> float | None:
        """When the page took the e-stop's press [ms since the epoch]."""
        return self.page.evaluate("window.naoLabSafety.pressedMs || null")

    def close(self) -> None:
        self.context.close()


def camera_rates(pages: list[LivePage], window_s: float = 2.0) -> list[tuple[float, float]]:
    """Per page, over the same ``window_s``: (frames it showed, frames the server had) per second."""

    def counts():
        return [page.page.evaluate("[window.naoLabLive.framesShown, window.naoLabLive.frame ? window.naoLabLive.frame.index : 0]") for page in pages]

    first = counts()
    time.sleep(window_s)
    return [((b[0] - a[0]) / window_s, (b[1] - a[1]) / window_s) for a, b in zip(first, counts())]


def assert_page_updates(page: LivePage) -> None:
    """Elapsed time and x_b change within 2 s; the camera's frame changes, and its pixels."""
    wait_until(lambda: page.text("#elapsed") not in ("", "0.0"), 10.0, "the elapsed time shows")
    elapsed, x_b = page.text("#elapsed"), page.text("#x-b")
    wait_until(lambda: page.text("#elapsed") != elapsed and page.text("#x-b") != x_b, 2.0, f"the elapsed time ({elapsed}) and x_b ({x_b}) change")
    wait_until(page.frame_index, 5.0, "a camera frame shows")
    first_index, before = page.camera_shot()
    wait_until(lambda: page.frame_index() not in (None, first_index), 2.0, "the camera frame changes")
    index, after = page.camera_shot()
    assert index != first_index
    assert before.shape == after.shape and np.abs(before - after).max() > 0, f"the camera's pixels did not change from frame {first_index} to {index}"
    assert page.overlay_items() > 0, "no overlay was drawn over the camera image"


# ---------------------------------------------------------------------------------------------
# the fast test: a fake trial through the server's feed


class FakeTrial(threading.Thread):
    """Publishes a trial's messages and camera images at their real rates through a feed, and
    stops with reason 'e-stop' at the first tick that sees the feed's e-stop set, as the
    runner does."""

    WIDTH, HEIGHT = 640, 480

    def __init__(self, feed, duration_s: float = 300.0, rate_hz: float = 50.0, fps: float = 15.0):
        super().__init__(name="fake-trial", daemon=True)
        self.feed, self.duration_s, self.rate_hz, self.fps = feed, duration_s, rate_hz, fps
        self.abort_ns: int | None = None
        self.stop_requested = threading.Event()

    @staticmethod
    def pixel(x_m: float, y_m: float) -> tuple[float, float]:
        return 80.0 + 500.0 * x_m, 240.0 - 500.0 * y_m

    def image(self, index: int, x_m: float, y_m: float) -> bytes:
        image = np.full((self.HEIGHT, self.WIDTH, 3), 70, np.uint8)
        u, v = self.pixel(x_m, y_m)
        cv2.circle(image, (int(u), int(v)), 28, (40, 160, 230), -1)
        cv2.putText(image, f"frame {index}", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
        return cv2.imencode(".jpg", image)[1].tobytes()

    def run(self) -> None:
        publish = self.feed.publish
        path = [self.pixel(x, 0.0) for x in np.linspace(0.0, 0.9, 10)]
        publish(messages.trial("kinematic", "fake", "synthetic", (self.WIDTH, self.HEIGHT), self.duration_s, self.rate_hz, path, "fake"))
        publish(messages.checklist([("calibration", True, "rms 0.3 px"), ("markers", True, "4 of 4"), ("foot tags", True, "2 of 2")]))
        publish(messages.state("walk"))
        start = time.monotonic()
        period = 1.0 / self.rate_hz
        frame_every = max(1, round(self.rate_hz / self.fps))
        tick = 0
        while not self.stop_requested.is_set():
            t_s = tick * period
            delay = start + t_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if self.feed.estop.is_set():
                self.abort_ns = time.time_ns()
                publish(messages.state("aborted", "e-stop", "e-stop pressed", standing=True, log="fake.mcap", exit_code=1))
                return
            if t_s >= self.duration_s:
                publish(messages.state("done", standing=True, log="fake.mcap", exit_code=0))
                return
            x_d = 0.03 * t_s
            x_b = x_d + 0.004 * math.sin(t_s)
            y_b = 0.02 * math.sin(math.pi * t_s)
            step = int(2 * t_s)
            status = TickStatus(
                t_s=t_s,
                duration_s=self.duration_s,
                x_base_m=x_b,
                x_desired_m=x_d,
                y_base_m=y_b,
                s=(2 * t_s) % 1.0,
                stance="left" if step % 2 else "right",
                step_index=step,
                theta_source="vision",
                estimate_mode="tracked",
                lost_ticks=0,
                overruns=0,
                lateness_ms=0.2,
                frame_share=1.0,
                degraded=(),
            )
            publish(messages.tick(status, 0.0, "n/a", None, "ok", False))
            if tick and int(2 * (t_s - period)) != step:
                side = "left" if step % 2 else "right"
                y = 0.05 if side == "left" else -0.05
                publish(messages.foothold(side, x_d + 0.02, y, y, t_s))
            if tick % frame_every == 0:
                stamp = time.time_ns()
                self.feed.publish_image(stamp, self.image(tick // frame_every, x_b, y_b))
                u, v = self.pixel(x_b, y_b)

                def square(cu, cv, r):
                    return [[cu - r, cv - r], [cu + r, cv - r], [cu + r, cv + r], [cu - r, cv + r]]

                markers = [(i, square(40 + 560 * (i % 2), 40 + 400 * (i // 2), 15)) for i in range(4)]
                publish(messages.detections(stamp, markers, [("left", 12, square(u, v - 30, 12)), ("right", 13, square(u, v + 30, 12))], (u, v)))
            tick += 1


def test_live_pages_follow_a_fake_trial_and_the_keyboard_e_stop_reaches_it(browser, tmp_path):
    from nao_lab.dashboard.server import DashboardServer

    with DashboardServer(port=0, trials_dir=tmp_path) as server:
        trial = FakeTrial(server.feed)
        trial.start()
        pages = [LivePage(browser, server.url) for _ in range(3)]
        try:
            for page in pages:
                wait_until(lambda page=page: page.phase() == "walk", 10.0, "the trial's phase shows walk")
                assert page.text("#trial-state") == "walking"
                assert page.text("#robot-kind") == "MOCK ROBOT"
                assert page.page.get_attribute("#banner", "data-kind") == "mock"
            for page in pages:
                assert_page_updates(page)
                assert page.ticks() > 10, "the plots have no history"
                assert page.page.locator("#plot-x canvas").count() >= 1, "uPlot drew no plot"
                assert page.estop_reachable(), "the e-stop is covered or off screen"
                assert page.page.locator("#checklist li.ok").count() == 3
            rates = camera_rates(pages)
            print("camera frames per second, shown / at the server, per page:", [f"{a:.1f} / {b:.1f}" for a, b in rates])
            # the default, 5 fps: 9-10 frames in the 2 s counted
            assert all(shown >= 4.0 for shown, _ in rates), f"a page shows fewer than 4 of its 5 camera frames a second: {rates}"
            # the keyboard e-stop, from the second page: Escape anywhere
            press_ns = time.time_ns()
            pages[1].page.keyboard.press("Escape")
            wait_until(lambda: trial.abort_ns is not None, 2.0, "the fake trial sees the e-stop")
            print(f"keyboard e-stop: {(trial.abort_ns - press_ns) / 1e6:.1f} ms from the key press to the trial's abort")
            assert (trial.abort_ns - press_ns) / 1e6 < MAX_ESTOP_LATENCY_MS
            for page in pages:  # every page shows the robot's stop, not just the one pressed
                wait_until(lambda page=page: page.page.get_attribute("#estop", "data-robot-stopped") == "true", 3.0, "the page shows the robot stopped")
                wait_until(
                    lambda page=page: "ended: aborted (e-stop) · robot standing (confirmed) · exit code 1" in page.text("#trial-reason"),
                    1.0,
                    "the page says how the trial ended",
                )  # drawn at its next frame
                assert page.phase() == "aborted" and page.text("#trial-state") == "aborted"
                assert "ended: aborted (e-stop)" in page.text("#estop-status")
                assert page.page.is_disabled("#estop"), "the E-STOP of an ended trial is disabled"
                assert page.page.get_attribute("#trial-record", "href") == "/trials/fake"
                assert not page.errors, page.errors
        finally:
            trial.stop_requested.set()
            for page in pages:
                page.close()


def test_the_e_stop_carries_the_pages_token_and_says_when_it_was_refused(browser, tmp_path):
    from nao_lab.dashboard.server import DashboardServer

    with DashboardServer(port=0, trials_dir=tmp_path, token="lab-token-1234") as server:
        refused = LivePage(browser, server.url)  # opened without the token
        refused.page.wait_for_function("window.naoLabSafety && window.naoLabSafety.connected")
        refused.page.keyboard.press("Escape")
        wait_until(lambda: "NOT SENT" in refused.text("#estop-status"), 3.0, "a refused e-stop says it was not sent")
        assert "401" in refused.text("#estop-status")
        assert not server.feed.estop.is_set()
        page = LivePage(browser, server.url + "?token=lab-token-1234")
        page.page.wait_for_function("window.naoLabSafety && window.naoLabSafety.connected")
        x, y = page.estop_centre()
        page.page.mouse.click(x, y)
        wait_until(server.feed.estop.is_set, 3.0, "the e-stop with the token reaches the trial")
        assert page.page.get_attribute("#trials-link", "href") == "/trials?token=lab-token-1234"
        for each in (refused, page):
            assert not each.errors, each.errors
            each.close()


def test_live_page_reconnects_when_its_server_comes_back(browser, tmp_path):
    from nao_lab.dashboard.server import DashboardServer

    port = free_port()
    with DashboardServer(port=port, trials_dir=tmp_path) as server:
        trial = FakeTrial(server.feed)
        trial.start()
        page = LivePage(browser, server.url)
        wait_until(lambda: page.phase() == "walk", 10.0, "the trial's phase shows walk")
        trial.stop_requested.set()
    try:
        wait_until(lambda: page.text("#ws-state") == "reconnecting", 5.0, "the page sees its server gone")
        assert page.page.is_visible("#no-connection")
        with DashboardServer(port=port, trials_dir=tmp_path) as server:
            trial = FakeTrial(server.feed)
            trial.start()
            try:
                wait_until(lambda: page.page.evaluate("window.naoLabSafety.connections") >= 2, 10.0, "the page reconnects")
                wait_until(lambda: page.text("#ws-state") == "live", 2.0, "the page shows its link live")
                assert not page.page.is_visible("#no-connection")
                wait_until(lambda: page.phase() == "walk", 1.0, "the page shows the trial's phase again")
                assert_page_updates(page)
            finally:
                trial.stop_requested.set()
        assert not page.errors, page.errors
    finally:
        page.close()


# ---------------------------------------------------------------------------------------------
# end to end: nao-lab run-trial and its dashboard


def _abort_events(log_path: Path) -> list:
    from nao_lab.log.reader import read_log
    from nao_lab.log.schemas import EVENTS_TOPIC

    return [
        entry for entry in read_log(log_path).messages if entry.topic == EVENTS_TOPIC and str(entry.message.get("message", "")).startswith("abort (e-stop)")
    ]


def test_run_trial_dashboard_end_to_end_with_e_stop_latency(browser, tmp_path):
    port = free_port()
    output = tmp_path / "trials"
    stdout, stderr = (tmp_path / "stdout.txt").open("w"), (tmp_path / "stderr.txt").open("w")
    command = [sys.executable, "-m", "nao_lab.cli", "run-trial", "--duration", "120", "--dashboard-port", str(port), "--json", "--output", str(output)]
    process = subprocess.Popen(command, stdout=stdout, stderr=stderr, cwd=tmp_path, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    url = f"http://127.0.0.1:{port}/"
    pages: list[LivePage] = []
    try:

        def answering() -> bool:
            if process.poll() is not None:
                pytest.fail(f"run-trial ended (exit {process.returncode}) before its dashboard answered: {(tmp_path / 'stderr.txt').read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(url + "api/health", timeout=0.5) as answer:
                    return answer.status == 200
            except OSError:
                return False

        wait_until(answering, 30.0, "the trial's dashboard answers", period_s=0.1)
        # the screenshot first, with one page, as a lab runs it
        main = LivePage(browser, url)
        pages.append(main)
        wait_until(lambda: main.phase() == "walk", 30.0, "the trial walks")
        assert main.text("#robot-kind") == "MOCK ROBOT", "the kinematic mock is shown as a mock robot"
        wait_until(
            lambda: main.ticks() > 250 and main.page.evaluate("window.naoLabLive.footholds.length") >= 3, 15.0, "the plots fill with ticks and footholds"
        )
        wait_until(lambda: main.page.get_attribute("#camera", "data-frame-index"), 5.0, "a camera frame shows")
        # the trial's own pre-trial checklist, every item ok on the embedded default
        assert main.page.locator("#checklist li.ok").count() == 6, main.text("#checklist")
        assert "6 of 6 visible" in main.text("#checklist")
        screenshot = DOCS_SCREENSHOT if os.environ.get("NAO_LAB_DOCS_SCREENSHOT") == "1" else tmp_path / "dashboard.png"
        main.page.screenshot(path=str(screenshot), full_page=True)
        assert screenshot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        # then three pages at once
        pages += [LivePage(browser, url) for _ in range(2)]
        for page in pages:
            wait_until(lambda page=page: page.phase() == "walk", 10.0, "the trial walks")
        for page in pages:
            assert_page_updates(page)
            assert page.estop_reachable(), "the e-stop is covered or off screen"
        # the trial's camera reaches the server at the live view's rate (10 a second, above the
        # log's 5), and every page keeps showing new frames. How many a page shows depends on
        # the machine (three pages and a trial share two cores here): that figure is the
        # benchmark's (nao-lab bench), not a pass mark of this test
        rates = camera_rates(pages)
        print("camera frames per second, shown / at the server, per page:", [f"{a:.1f} / {b:.1f}" for a, b in rates])
        for shown, served in rates:
            assert served >= 7.0, f"the server gets {served:.1f} camera frames a second of the live view's 10"
            assert shown >= 1.0, f"a page shows {shown:.1f} of the server's {served:.1f} camera frames a second: its camera froze"

        # a press on the button where it is, as a finger does (the pointer's down is the press;
        # Playwright's locator click would first spend its own round trips on actionability)
        x, y = main.estop_centre()
        print(f"the e-stop is pressed at t = {main.text('#elapsed')} s of the trial")
        click_ns = time.time_ns()
        main.page.mouse.click(x, y)
        wait_until(lambda: main.page.get_attribute("#estop", "data-robot-stopped") == "true", 5.0, "the page shows the robot stopped")
        pressed_ms = main.pressed_ms()
        for page in pages:
            wait_until(
                lambda page=page: "e-stop" in page.text("#estop-status"),
                5.0,
                f"every page shows the e-stop stop ({[(p.text('#trial-state'), p.text('#estop-status'), p.text('#ws-state')) for p in pages]})",
            )
        assert process.wait(timeout=30) == 1, "an e-stopped trial exits 1 (aborted)"
    finally:
        if process.poll() is None:
            process.terminate()
            process.wait(timeout=10)
        stdout.close()
        stderr.close()
    result = json.loads((tmp_path / "stdout.txt").read_text())
    assert result["abort_reason"] == "e-stop"
    aborts = _abort_events(Path(result["log_path"]))
    assert len(aborts) == 1, f"one 'abort (e-stop)' event in the log, got {aborts}"
    latency_ms = (aborts[0].stamp_ns - click_ns) / 1e6
    page_ms = None if pressed_ms is None else pressed_ms - click_ns / 1e6
    print(f"e-stop: {latency_ms:.1f} ms from the click to the abort in the trial's log (the page took the press after {page_ms:.1f} ms)")
    assert -1.0 < latency_ms <= MAX_ESTOP_LATENCY_MS, f"e-stop latency {latency_ms:.1f} ms"
    for page in pages:
        assert not page.errors, page.errors
        page.close()

    # the recorded trial, in the trials pages of a dashboard that serves the directory
    from nao_lab.dashboard.server import DashboardServer

    name = Path(result["log_path"]).stem
    with DashboardServer(port=0, trials_dir=output, live=False) as server:
        context = browser.new_context(viewport=VIEWPORT)
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.goto(server.url + "trials")
        row = page.locator(f'tr[data-name="{name}"]')
        row.wait_for(timeout=10_000)
        assert "e-stop" in row.text_content()
        row.locator("a").click()
        page.wait_for_url(f"**/trials/{name}")
        page.wait_for_function("window.naoLabTrial && window.naoLabTrial.frames.length > 2", timeout=10_000)
        page.wait_for_selector("#camera[data-frame-index]", timeout=10_000)
        first = page.get_attribute("#camera", "data-frame-index")
        cursor_first = page.evaluate("window.naoLabTrial.cursorT")
        frames = page.evaluate("window.naoLabTrial.frames.length")
        page.fill("#slider", str(frames - 1))
        page.wait_for_function(f"document.getElementById('camera').dataset.frameIndex !== '{first}'", timeout=10_000)
        assert page.evaluate("window.naoLabTrial.cursorT") > cursor_first, "the plots' cursor follows the frame's time"
        assert page.evaluate("window.naoLabTrial.series.t_s.length") > 100
        # the overlays of a recorded frame carry the base and the path, as live
        assert int(page.get_attribute("#camera", "data-overlay-items") or 0) >= 4
        # a live page opened after the trial shows how it ended, and leads to its record
        page.goto(server.url)
        page.wait_for_function("document.getElementById('trial-state').textContent === 'aborted'", timeout=10_000)
        assert name in page.text_content("#trial-reason") and "e-stop" in page.text_content("#trial-reason")
        page.click("#trial-record")
        page.wait_for_url(f"**/trials/{name}")
        assert not errors, errors
        context.close()


# ---------------------------------------------------------------------------------------------
# the E-STOP on every screen, and when it cannot stop anything

#: Phone, large phone, tablet, laptop.
SCREENS = [{"width": 360, "height": 740}, {"width": 390, "height": 844}, {"width": 768, "height": 1024}, {"width": 1366, "height": 768}]
#: The E-STOP at its full size: 240 x 168 px beside the page, 96 px high across a narrow screen.
ESTOP_MIN_WIDTH_PX, ESTOP_MIN_HEIGHT_PX = 200, 90
#: Formats of the big numbers: "+0.123" for metres, "-3.9" for millimetres, "16" for counts.
NUMBER_FORMATS = {
    "x-b": r"[+-]\d+\.\d{3}",
    "x-d": r"[+-]\d+\.\d{3}",
    "y-b": r"[+-]\d+\.\d{3}",
    "x-err": r"[+-]\d+\.\d",
    "phase-s": r"\d\.\d{2}",
    "steps": r"\d+",
    "loop-rate": r"\d+",
    "lateness": r"\d+\.\d",
    "frame-share": r"\d+",
}
ENDED_LOG = "20261221T183000Z_default.mcap"


@pytest.fixture(scope="module")
def walking_server(tmp_path_factory):
    """One server for the module's screens, fed by a walking fake trial."""
    from nao_lab.dashboard.server import DashboardServer

    with DashboardServer(port=0, trials_dir=tmp_path_factory.mktemp("trials")) as server:
        trial = FakeTrial(server.feed)
        trial.start()
        yield server
        trial.stop_requested.set()


def estop_box(page: LivePage) -> dict:
    return page.page.evaluate(
        """() => {
            const r = document.getElementById('estop').getBoundingClientRect();
            return {left: r.left, top: r.top, right: r.right, bottom: r.bottom, width: r.width, height: r.height,
                    innerWidth: window.innerWidth, innerHeight: window.innerHeight,
                    pageWidth: document.documentElement.scrollWidth};
        }"""
    )


@pytest.mark.parametrize("screen", SCREENS, ids=lambda s: f"{s['width']}x{s['height']}")
def test_the_e_stop_is_on_screen_at_full_size_and_no_number_is_cut(browser, walking_server, screen):
    page = LivePage(browser, walking_server.url, viewport=screen)
    try:
        wait_until(lambda: page.phase() == "walk" and page.text("#steps") not in ("--", "0"), 10.0, "the trial walks")
        box = estop_box(page)
        assert box["pageWidth"] <= box["innerWidth"], f"the page is {box['pageWidth']} px wide on a {screen['width']} px screen"
        assert 0 <= box["left"] and box["right"] <= box["innerWidth"] and 0 <= box["top"] and box["bottom"] <= box["innerHeight"], box
        assert box["width"] >= ESTOP_MIN_WIDTH_PX and box["height"] >= ESTOP_MIN_HEIGHT_PX, box
        assert page.estop_reachable(), "the e-stop is covered or off screen when the page is scrolled"
        # the phase, in words and big
        assert page.text("#trial-state") == "walking"
        assert page.page.evaluate("parseFloat(getComputedStyle(document.getElementById('trial-state')).fontSize)") >= 32
        cut = page.page.evaluate(
            "Array.from(document.querySelectorAll('.num .big, .num .mid')).filter((e) => e.scrollWidth > e.clientWidth)"
            ".map((e) => `${e.id}: '${e.textContent}' needs ${e.scrollWidth} px of ${e.clientWidth}`)"
        )
        assert cut == [], cut
        for element, pattern in NUMBER_FORMATS.items():
            shown = page.text(f"#{element}")
            assert re.fullmatch(pattern, shown), f"#{element} shows {shown!r}"
        if screen["width"] == 390:
            page.page.screenshot(path="/tmp/dashboard_live_390x844.png")
        if screen["width"] == 1366:
            page.page.screenshot(path="/tmp/dashboard_live_1366x768.png")
        assert not page.errors, page.errors
    finally:
        page.close()


def test_a_page_whose_server_is_killed_says_no_connection_within_2_s(browser, tmp_path):
    from nao_lab.dashboard.server import DashboardServer

    # no trial publishes: only the heartbeat keeps the pages connected
    with DashboardServer(port=0, trials_dir=tmp_path) as server:
        pages = [LivePage(browser, server.url), LivePage(browser, server.url + "trials")]
        try:
            for page in pages:
                page.page.wait_for_function("window.naoLabSafety && window.naoLabSafety.connected")
            time.sleep(1.5)  # longer than the page's 1 s of silence: the heartbeat holds it
            for page in pages:
                assert page.page.get_attribute("#estop", "data-state") == "ready" and not page.page.is_visible("#no-connection")
            killed = time.monotonic()
            os.kill(server.pid, signal.SIGKILL)
            for page in pages:
                wait_until(lambda page=page: page.page.is_visible("#no-connection"), 2.0 - (time.monotonic() - killed), "NO CONNECTION shows")
            print(f"NO CONNECTION on both pages {time.monotonic() - killed:.2f} s after the server was killed")
            for page in pages:
                assert page.text("#no-connection .no-connection-title") == "NO CONNECTION: E-STOP UNAVAILABLE"
                assert page.page.get_attribute("#estop", "data-state") == "unavailable"
                assert "UNAVAILABLE" in page.text("#estop-status")
            # the live page's claims are redrawn at its next frame (within 200 ms)
            wait_until(
                lambda: pages[0].text("#safety-state") == "UNKNOWN" and pages[0].text("#trial-state") == "no connection",
                0.5,
                "the live page claims neither a phase nor safety",
            )
            for page in pages:
                assert not page.errors, page.errors
        finally:
            for page in pages:
                page.close()


def test_the_no_trial_dashboard_shows_its_e_stop_disabled_and_refuses_a_press(browser, tmp_path):
    from nao_lab.dashboard.server import DashboardServer

    with DashboardServer(port=0, trials_dir=tmp_path, live=False) as server:
        pages = [LivePage(browser, server.url), LivePage(browser, server.url + "trials")]
        try:
            for page in pages:
                wait_until(lambda page=page: page.page.get_attribute("#estop", "data-state") == "disabled", 5.0, "the E-STOP shows disabled")
                assert page.text("#estop-status") == "no trial running"
                assert page.page.is_disabled("#estop")
                page.page.keyboard.press("Escape")  # nothing to stop: nothing is sent
            time.sleep(0.3)
            assert not server.feed.estop.is_set()
            assert pages[0].text("#estop-status") == "no trial running" and pages[0].phase() == "idle"
            answer = pages[0].page.evaluate("fetch('/api/estop', {method: 'POST', body: '{}'}).then(async (r) => [r.status, (await r.json()).detail])")
            assert answer[0] == 409 and "no trial running" in answer[1]
            assert not server.feed.estop.is_set()
            for page in pages:
                assert not page.errors, page.errors
        finally:
            for page in pages:
                page.close()


def test_an_ended_trials_pages_say_how_it_ended_and_link_its_record(browser, tmp_path):
    from nao_lab.dashboard.server import DashboardServer

    (tmp_path / ENDED_LOG).write_bytes(b"")  # the record's page exists for a log in the trials directory
    with DashboardServer(port=0, trials_dir=tmp_path) as server:
        feed = server.feed
        feed.publish(messages.trial("naoqi", "nao-7", "0", (640, 480), 30.0, 50.0, [], "lab"))
        feed.publish(messages.state("walk"))
        pages = [LivePage(browser, server.url), LivePage(browser, server.url + "trials")]
        try:
            for page in pages:  # while the trial runs, every page carries the armed E-STOP
                wait_until(lambda page=page: page.page.get_attribute("#estop", "data-state") == "ready", 5.0, "the E-STOP is armed")
                assert not page.page.is_disabled("#estop")
            feed.publish(messages.state("aborted", reason="tilt", message="torso tilt 31 deg", standing=False, log=ENDED_LOG, exit_code=1))
            for page in pages:
                wait_until(lambda page=page: page.page.get_attribute("#estop", "data-state") == "disabled", 3.0, "the E-STOP disables")
                assert page.page.is_disabled("#estop")
                assert page.text("#estop-status") == "no trial running · ended: aborted (tilt) · SAFE STOP FAILED: robot not confirmed standing"
            live = pages[0]
            ended = "ended: aborted (tilt) · SAFE STOP FAILED: robot not confirmed standing · exit code 1 · torso tilt 31 deg"
            wait_until(lambda: live.text("#trial-reason") == ended, 1.0, "the live page says how the trial ended")  # drawn at its next frame
            assert live.phase() == "aborted" and live.text("#trial-state") == "aborted"
            assert live.text("#safety-state") == "STOP FAILED"
            record = ENDED_LOG.removesuffix(".mcap")
            assert live.page.get_attribute("#trial-record", "href") == f"/trials/{record}"
            live.page.click("#trial-record")
            live.page.wait_for_url(f"**/trials/{record}")
            wait_until(lambda: live.page.get_attribute("#estop", "data-state") == "disabled", 3.0, "the record's page carries the E-STOP")
            assert not pages[1].errors, pages[1].errors
        finally:
            for page in pages:
                page.close()
