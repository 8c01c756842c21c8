"""What the live page costs the laptop it shares with the trial, in a real browser.

Counts and structure only, never milliseconds (the machine is shared): the page's plot series
stay bounded through a 30 min trial and keep its newest ticks whole; it draws only when news
came; with ``?camera=off`` it is sent no camera frame, with ``?camera=2`` two a second, by
default five;
hidden, it is sent none and draws nothing while its link and E-STOP keep working; and it
shows DEGRADED, with why, when the trial's ticks say so.

Two servers: the application in a thread of this process, fed by folding messages into its
:class:`LiveState` directly (exact control of what the page gets), and the real
:class:`DashboardServer` fed by the fake trial of ``test_browser.py`` (camera frames at their
rate, and an e-stop that reaches the trial).
"""

from __future__ import annotations

import contextlib
import threading
import time

import pytest

from nao_lab import status as messages
from nao_lab.dashboard.app import DashboardSettings, create_app
from nao_lab.dashboard.live_state import LiveState
from tests.dashboard.test_browser import CHROMIUM, FakeTrial, LivePage, free_port, wait_until

#: slow (a trial through a browser, an emulator, a physics robot or a recording): .ci/run runs it after the default suite
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not CHROMIUM.exists(), reason="the browser tests drive Debian's chromium: apt-get install -y chromium")]

#: The page's bound on a plot series (static/live.js MAX_POINTS), and its newest half.
MAX_POINTS = 2000
RECENT = MAX_POINTS // 2
#: 30 min at 50 Hz.
LONG_TRIAL_TICKS = 90_000
PERIOD_S = 0.02


def tick(t_s: float, **extra) -> dict:
    """A complete tick message at ``t_s`` (the fields of messages.tick, written out: ``extra``
    adds the ones a newer trial sends)."""
    return {
        "type": "tick",
        "t_s": t_s,
        "duration_s": 1800.0,
        "x_b_m": 0.03 * t_s,
        "x_d_m": 0.03 * t_s,
        "y_b_m": 0.0,
        "y_d_m": 0.0,
        "error_m": 0.0,
        "s": 0.5,
        "stance": "left",
        "step": int(2 * t_s),
        "theta_source": "vision",
        "estimate_mode": "tracked",
        "lost_ticks": 0,
        "overruns": 0,
        "lateness_ms": 0.2,
        "frame_share": 1.0,
        "link": {"state": "n/a", "latency_ms": None},
        "safety": {"state": "ok", "estop": False},
        **extra,
    }


def walking(live: LiveState, ticks: int = 0) -> None:
    """A trial that walks, with ``ticks`` ticks so far."""
    live.fold(messages.trial("kinematic", "fake", "synthetic", (640, 480), 1800.0, 50.0, [], "fake"))
    live.fold(messages.state("walk"))
    for k in range(ticks):
        live.fold(tick(PERIOD_S * k))


@contextlib.contextmanager
def app_in_a_thread(trials_dir, live: LiveState):
    """The dashboard application served from a thread of this process: its URL and e-stop."""
    import uvicorn

    port = free_port()
    estop = threading.Event()
    app = create_app(DashboardSettings(port=port, trials_dir=trials_dir), live, estop)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", access_log=False, lifespan="off"))
    thread = threading.Thread(target=server.run, name="dashboard-app", daemon=True)
    thread.start()
    try:
        wait_until(lambda: server.started, 10.0, "the dashboard answers")
        yield f"http://127.0.0.1:{port}/", estop
    finally:
        server.should_exit = True
        thread.join(timeout=5.0)


def cost(page: LivePage) -> dict:
    """What the page says it has cost so far (window.naoLabLive.cost())."""
    return page.page.evaluate("window.naoLabLive.cost()")


def series_times(page: LivePage) -> list[float]:
    return page.page.evaluate("window.naoLabLive.series.t")


def assert_newest_whole(times: list[float], last_index: int) -> None:
    """The newest RECENT ticks are all there, up to the tick ``last_index``."""
    assert times[-RECENT:] == pytest.approx([PERIOD_S * k for k in range(last_index - RECENT + 1, last_index + 1)])


class CameraFrames:
    """The camera frames the page's WebSocket received, as the browser saw them (binary
    messages; counted from before the page loads, over every socket it opens)."""

    def __init__(self, page: LivePage):
        self.page = page.page
        self.frames: list[int] = []
        page.page.on("websocket", self._watch)

    def _watch(self, socket) -> None:
        socket.on("framereceived", lambda payload: isinstance(payload, bytes) and self.frames.append(len(payload)))

    def count(self) -> int:
        """How many so far (Playwright hands Python a page's events while Python waits on it)."""
        self.page.wait_for_timeout(1)
        return len(self.frames)


def pause(page: LivePage, seconds: float) -> None:
    """Wait on the browser: Playwright hands the pages' events (their frames) to Python only
    while Python waits on it, a plain sleep would leave them uncounted."""
    page.page.wait_for_timeout(1000 * seconds)


def open_counting(browser, url: str) -> tuple[LivePage, CameraFrames]:
    page = LivePage(browser, "about:blank")
    requests = CameraFrames(page)
    page.page.goto(url)
    return page, requests


def set_hidden(page: LivePage, hidden: bool) -> None:
    """The page told it is hidden (another tab in front) or visible again, as a browser does."""
    page.page.evaluate(
        """(hidden) => {
            Object.defineProperty(document, "visibilityState", {configurable: true, get: () => hidden ? "hidden" : "visible"});
            Object.defineProperty(document, "hidden", {configurable: true, get: () => hidden});
            document.dispatchEvent(new Event("visibilitychange"));
        }""",
        hidden,
    )


# ---------------------------------------------------------------------------------------------
# bounded history


def test_a_30_min_trial_keeps_the_pages_series_bounded_and_its_newest_ticks_whole(browser, tmp_path):
    live = LiveState()
    walking(live, LONG_TRIAL_TICKS)
    with app_in_a_thread(tmp_path, live) as (url, _):
        page = LivePage(browser, url)
        try:
            wait_until(lambda: page.ticks() > 0, 10.0, "the page takes the snapshot")
            times = series_times(page)
            assert RECENT <= len(times) <= MAX_POINTS, len(times)
            assert times[0] == 0.0, "the plots still start at the trial's start"
            assert_newest_whole(times, LONG_TRIAL_TICKS - 1)
            # a minute more of the trial, live: the series stay bounded, the newest whole
            for k in range(LONG_TRIAL_TICKS, LONG_TRIAL_TICKS + 3000):
                live.fold(tick(PERIOD_S * k))
                if k % 250 == 0:
                    time.sleep(0.05)  # a few deltas, not one
            last = LONG_TRIAL_TICKS + 2999
            wait_until(lambda: series_times(page)[-1] == pytest.approx(PERIOD_S * last), 10.0, "the page takes the new ticks")
            times = series_times(page)
            assert len(times) <= MAX_POINTS and times == sorted(times) and times[0] == 0.0
            assert_newest_whole(times, last)
            wait_until(lambda: page.text("#elapsed") == f"{PERIOD_S * last:.1f}", 2.0, "the numbers follow")  # at the next frame
            assert not page.errors, page.errors
        finally:
            page.close()


class _SendsAll(LiveState):
    """The live state of a server that sends all it has, whatever a page asks for."""

    def snapshot(self, max_points=None):
        return super().snapshot()


def test_a_snapshot_of_90000_ticks_is_decimated_on_arrival(browser, tmp_path):
    live = _SendsAll()
    walking(live, LONG_TRIAL_TICKS)
    for k in range(20_000):  # 2 h of steps: more than the page keeps
        live.fold(messages.foothold("left" if k % 2 else "right", 0.01 * k, 0.05 if k % 2 else -0.05, 0.0, 0.5 * k))
    with app_in_a_thread(tmp_path, live) as (url, _):
        page = LivePage(browser, url)
        try:
            wait_until(lambda: page.ticks() > 0, 10.0, "the page takes the snapshot")
            assert page.page.evaluate("window.naoLabSafety.connections") == 1, "the page asked for the snapshot more than once"
            times = series_times(page)
            assert RECENT <= len(times) <= MAX_POINTS and times[0] == 0.0
            assert_newest_whole(times, LONG_TRIAL_TICKS - 1)
            assert page.page.evaluate("window.naoLabLive.tick.type") == "tick", "the last tick, complete, is the page's"
            sides = page.page.evaluate("window.naoLabLive.footholds.map((f) => f.side)")
            assert len(sides) <= 1000 and sides.count("left") == sides.count("right"), "both feet along the whole path"
            assert not page.errors, page.errors
        finally:
            page.close()


# ---------------------------------------------------------------------------------------------
# drawing on news only


def test_no_redraw_without_new_data(browser, tmp_path):
    live = LiveState()
    walking(live, 100)
    with app_in_a_thread(tmp_path, live) as (url, _):
        page = LivePage(browser, url)
        try:
            wait_until(lambda: page.ticks() == 100 and cost(page)["draws"] >= 1, 10.0, "the page draws the ticks")
            pause(page, 0.5)  # the first frames settle
            before = cost(page)
            pause(page, 1.5)  # a silent trial: heartbeats only
            after = cost(page)
            assert after["messages"] >= before["messages"] + 4, "the heartbeats arrive"
            assert (after["draws"], after["cameraDraws"]) == (before["draws"], before["cameraDraws"]), "drawn without news"
            live.fold(tick(PERIOD_S * 100))  # one tick: one plot redraw
            wait_until(lambda: page.ticks() == 101, 3.0, "the page takes the tick")
            wait_until(lambda: cost(page)["draws"] == before["draws"] + 1, 3.0, "the plots are redrawn")
            live.set_image(1, _jpeg())  # one frame: one camera redraw
            wait_until(lambda: cost(page)["cameraDraws"] == before["cameraDraws"] + 1, 3.0, "the camera is drawn")
            pause(page, 0.5)
            final = cost(page)
            assert (final["draws"], final["cameraDraws"], final["cameraReceived"]) == (before["draws"] + 1, before["cameraDraws"] + 1, 1)
            assert not page.errors, page.errors
        finally:
            page.close()


def _jpeg() -> bytes:
    import cv2
    import numpy as np

    return cv2.imencode(".jpg", np.full((480, 640, 3), 90, np.uint8))[1].tobytes()


# ---------------------------------------------------------------------------------------------
# the light modes


def test_camera_off_is_sent_no_frame_camera_2_two_a_second_and_the_default_five(browser, walking_server):
    """The camera is sent 15 frames a second (the fake trial's): each mode gets its rate."""
    off, off_requests = open_counting(browser, walking_server.url + "?camera=off")
    two, two_requests = open_counting(browser, walking_server.url + "?camera=2")
    five, five_requests = open_counting(browser, walking_server.url)  # the default
    try:
        for page in (off, two, five):
            wait_until(lambda page=page: page.phase() == "walk" and page.ticks() > 10, 10.0, "the page follows the trial")
        wait_until(lambda: two_requests.count() >= 1 and five_requests.count() >= 1, 5.0, "the 2 and 5 fps pages get a frame")
        frames_before = off.page.evaluate("window.naoLabLive.frame.index")
        start_two, start_five = two_requests.count(), five_requests.count()
        pause(two, 3.0)
        in_3_s = two_requests.count() - start_two
        five_in_3_s = five_requests.count() - start_five
        assert off.page.evaluate("window.naoLabLive.frame.index") > frames_before, "the server has new frames"
        assert off_requests.count() == 0, "camera off was sent camera frames"
        assert 4 <= in_3_s <= 7, f"camera 2 fps was sent {in_3_s} frames in 3 s"  # 6, and one the count may shift
        # 15 at 200 ms apart; a frame may go up to 25 ms early (half the server's push period)
        assert 13 <= five_in_3_s <= 18, f"the default camera (5 fps) was sent {five_in_3_s} frames in 3 s"
        # the modes, shown
        assert off.page.input_value("#camera-mode") == "off" and "off" in off.text("#camera-info")
        assert off.page.get_attribute("body", "data-camera") == "off" and off.frame_index() is None
        assert two.page.input_value("#camera-mode") == "2" and "2 fps" in two.text("#camera-info")
        assert five.page.input_value("#camera-mode") == "5" and "5 fps" in five.text("#camera-info")
        for page in (off, two, five):
            assert not page.errors, page.errors
    finally:
        off.close()
        two.close()
        five.close()


def test_at_10_fps_every_frame_shown_is_drawn_once(browser, walking_server):
    """The camera is sent 15 frames a second: the page shows 10 of them, decodes only those it
    draws, and draws each it decodes (the plots' turn once held every other frame back)."""
    page = LivePage(browser, walking_server.url + "?camera=full")
    try:
        wait_until(lambda: page.phase() == "walk" and cost(page)["framesShown"] > 5, 10.0, "the page shows the camera")
        before = cost(page)
        pause(page, 3.0)
        after = cost(page)
        shown = after["framesShown"] - before["framesShown"]
        drawn = after["cameraDraws"] - before["cameraDraws"]
        assert 24 <= shown <= 33, f"{shown} frames decoded in 3 s at 10 fps"
        # a frame decoded just before a count may await its draw (the next animation frame)
        assert shown - 1 <= drawn <= shown + 3, f"{shown} frames decoded, {drawn} camera draws"
        assert after["cameraReceived"] - before["cameraReceived"] >= shown
        assert not page.errors, page.errors
    finally:
        page.close()


def test_plots_out_of_the_window_are_not_redrawn_until_they_show(browser, walking_server):
    """At 1920x1080 the y plot and the footholds are below the fold: not redrawn while the trial
    walks, redrawn as soon as they are scrolled into view."""
    page = LivePage(browser, walking_server.url + "?camera=off", viewport={"width": 1920, "height": 1080})
    try:
        wait_until(lambda: page.phase() == "walk" and cost(page)["plotDraws"][0] > 2, 10.0, "the page plots the trial")
        before = cost(page)["plotDraws"]
        pause(page, 2.0)
        after = cost(page)["plotDraws"]
        x, _, y, feet = (a - b for a, b in zip(after, before))
        assert x >= 3, f"the x plot, on screen, redrawn {x} times in 2 s"
        assert (y, feet) == (0, 0), f"plots off screen redrawn: y {y}, footholds {feet}"
        page.page.evaluate("document.getElementById('plot-feet').scrollIntoView()")
        wait_until(lambda: cost(page)["plotDraws"][3] > after[3], 2.0, "the footholds are drawn once shown")
        assert not page.errors, page.errors
    finally:
        page.close()


def test_the_camera_mode_chosen_on_the_page_is_remembered_and_the_url_wins(browser, walking_server):
    page, requests = open_counting(browser, walking_server.url)
    try:
        assert page.page.input_value("#camera-mode") == "5"  # the default
        wait_until(lambda: requests.count() >= 3, 5.0, "the page is sent camera frames")
        page.page.select_option("#camera-mode", "off")
        pause(page, 0.3)  # one frame may be on its way
        asked = requests.count()
        pause(page, 1.0)
        assert requests.count() == asked, "camera frames sent after the camera was turned off"
        assert page.frame_index() is None and "off" in page.text("#camera-empty")
        page.page.reload()  # the same browser: its choice stays
        wait_until(lambda: page.ticks() > 10, 10.0, "the page follows the trial")
        assert page.page.input_value("#camera-mode") == "off" and requests.count() == asked
        page.page.goto(walking_server.url + "?camera=full")  # the URL names a mode: it wins
        wait_until(lambda: requests.count() > asked, 5.0, "the page is sent camera frames again")
        page.page.select_option("#camera-mode", "2")  # chosen on a page whose URL names a mode: the URL follows
        assert page.page.evaluate("new URLSearchParams(location.search).get('camera')") == "2"
        assert not page.errors, page.errors
    finally:
        page.close()


# ---------------------------------------------------------------------------------------------
# hidden


def test_a_hidden_page_is_sent_no_frame_and_draws_nothing_its_e_stop_works_and_it_resumes(browser, tmp_path):
    from nao_lab.dashboard.server import DashboardServer

    with DashboardServer(port=0, trials_dir=tmp_path) as server:
        trial = FakeTrial(server.feed)
        trial.start()
        page, requests = open_counting(browser, server.url)
        try:
            wait_until(lambda: page.phase() == "walk" and requests.count() >= 3 and cost(page)["draws"] >= 2, 10.0, "the page follows the trial")
            set_hidden(page, True)
            pause(page, 0.3)  # a frame on its way arrives
            before, asked, ticks = cost(page), requests.count(), page.ticks()
            pause(page, 1.5)
            hidden = cost(page)
            assert requests.count() == asked, "a hidden page was sent camera frames"
            assert (hidden["draws"], hidden["cameraDraws"]) == (before["draws"], before["cameraDraws"]), "a hidden page drew"
            assert page.ticks() > ticks and hidden["messages"] > before["messages"], "the hidden page's link went quiet"
            assert page.page.evaluate("window.naoLabSafety.connected") and hidden["hidden"]
            set_hidden(page, False)  # shown again: drawn at once from what it kept, the camera back
            wait_until(lambda: cost(page)["draws"] > hidden["draws"] and requests.count() > asked, 3.0, "the page resumes")
            set_hidden(page, True)
            page.page.keyboard.press("Escape")  # the E-STOP of a hidden page
            wait_until(lambda: trial.abort_ns is not None, 3.0, "the e-stop of a hidden page reaches the trial")
            assert server.feed.estop.is_set()
            set_hidden(page, False)
            wait_until(lambda: page.phase() == "aborted", 3.0, "the page shows the trial's abort")
            assert not page.errors, page.errors
        finally:
            trial.stop_requested.set()
            page.close()


# ---------------------------------------------------------------------------------------------
# degraded


#: Counts, in the page, the animation frames from the one in which the page first has a tick
#: whose safety state is ``stop`` to the one in which #safety-state shows it.
FRAMES_TO_STOP_SHOWN = """() => {
    window.framesToStop = null;
    const has = () => window.naoLabLive.tick && window.naoLabLive.tick.safety.state === "stop";
    const shown = () => document.getElementById("safety-state").textContent === "STOP";
    const count = (n) => (shown() ? (window.framesToStop = n) : requestAnimationFrame(() => count(n + 1)));
    const watch = () => (has() ? count(1) : requestAnimationFrame(watch));
    requestAnimationFrame(watch);
}"""


def test_a_safety_stop_is_drawn_at_the_next_frame_not_at_the_numbers_turn(browser, tmp_path):
    """The numbers are drawn 2.5 times a second; a change of safety (or phase, e-stop, link)
    is drawn in the next animation frame. Counted in frames, not milliseconds: the numbers'
    next turn is 380 ms (some 20 frames) after the tick before."""
    live = LiveState()
    walking(live)
    with app_in_a_thread(tmp_path, live) as (url, _):
        page = LivePage(browser, url + "?camera=off")
        try:
            wait_until(lambda: page.ticks() == 0 and page.text("#trial-state") != "", 5.0, "the page follows the trial")
            live.fold(tick(0.0))
            wait_until(lambda: page.text("#elapsed") == "0.0", 5.0, "the numbers are drawn")
            page.page.evaluate(FRAMES_TO_STOP_SHOWN)
            live.fold(tick(0.02, safety={"state": "stop", "estop": False}))  # within the numbers' 400 ms
            wait_until(lambda: page.page.evaluate("window.framesToStop") is not None, 3.0, "the stop is shown")
            frames = page.page.evaluate("window.framesToStop")
            assert frames <= 3, f"the safety stop was drawn {frames} frames after the page had it"
            assert page.text("#safety-state") == "STOP"
            assert not page.errors, page.errors
        finally:
            page.close()


def test_the_degraded_badge_shows_its_reasons_only_while_a_tick_says_degraded(browser, tmp_path):
    live = LiveState()
    walking(live)
    with app_in_a_thread(tmp_path, live) as (url, _):
        page = LivePage(browser, url)
        try:
            live.fold(tick(0.0))  # no "degraded" field: an older trial's ticks
            wait_until(lambda: page.text("#elapsed") == "0.0" and page.ticks() == 1, 5.0, "the page takes the tick")
            assert not page.page.is_visible("#degraded")
            live.fold(tick(0.02, degraded=False, degraded_reasons=[]))
            wait_until(lambda: page.ticks() == 2, 5.0, "the page takes the tick")
            pause(page, 0.2)  # drawn at its next frame
            assert not page.page.is_visible("#degraded")
            live.fold(tick(0.04, degraded=True, degraded_reasons=["frames 72 % processed", "lost ticks 4 %"]))
            wait_until(lambda: page.page.is_visible("#degraded"), 3.0, "DEGRADED shows")
            assert page.text("#degraded .degraded-title") == "DEGRADED"
            assert page.text("#degraded-reasons") == "frames 72 % processed · lost ticks 4 %"
            live.fold(tick(0.06, degraded=False, degraded_reasons=[]))
            wait_until(lambda: not page.page.is_visible("#degraded"), 3.0, "DEGRADED goes")
            assert not page.errors, page.errors
        finally:
            page.close()
