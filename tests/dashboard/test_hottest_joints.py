"""The hottest joint motors and the refused landings, from the trial to the live page.

The trial's tick names the three hottest joints with NAOqi's temperature states, and the
page shows the hottest in its status bar, coloured by its state (a robot with no
temperatures says so), and the landings refused beside the step count."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab import status as messages
from nao_lab.dashboard.live_state import LiveState
from nao_lab.model.motor_model import HOT_TEMPERATURES_C
from nao_lab.robot.robot import JointState
from nao_lab.trial.outcome import TickStatus, hottest_joints
from tests.dashboard.test_browser import CHROMIUM, LivePage, browser, wait_until  # noqa: F401 - browser: a fixture, found by name
from tests.dashboard.test_page_cost import app_in_a_thread, tick, walking

NAMES = ("HeadYaw", "LHipRoll", "RHipRoll", "LKneePitch", "RAnkleRoll")


def reading(temperatures_c) -> JointState:
    return JointState(0, NAMES, np.zeros(len(NAMES)), temperatures_c=temperatures_c)


def test_the_three_hottest_joints_hottest_first_with_naoqis_states():
    hot_c = HOT_TEMPERATURES_C[0]
    hottest = hottest_joints(reading((30.0, hot_c + 1.0, 41.0, float("nan"), 55.5)))
    assert hottest == (("LHipRoll", hot_c + 1.0, 1), ("RAnkleRoll", 55.5, 0), ("RHipRoll", 41.0, 0))
    assert hottest_joints(reading(None)) == ()


def test_the_tick_message_carries_them():
    status = TickStatus(1.0, 30.0, 0.1, 0.1, 0.0, "left", 2, 0.5, "feedback", "vision", 0, 0.1, hottest_joints=(("LHipRoll", 81.0, 2),))
    message = messages.tick(status, 0.0, "n/a", None, "ok", False)
    assert message["hottest"] == [{"joint": "LHipRoll", "temperature_c": 81.0, "state": 2}]
    assert message["refused_landings"] == 0
    assert messages.tick(TickStatus(1.0, 30.0, 0.1, 0.1, 0.0, "left", 2, 0.5, "feedback", "vision", 0, 0.1), 0.0, "n/a", None, "ok", False)["hottest"] == []


@pytest.mark.slow
@pytest.mark.skipif(not CHROMIUM.exists(), reason="the browser tests drive Debian's chromium: apt-get install -y chromium")
def test_the_page_shows_the_hottest_joint_coloured_by_its_state(browser, tmp_path):  # noqa: F811 - the fixture
    live = LiveState()
    walking(live)
    with app_in_a_thread(tmp_path, live) as (url, _estop):
        page = LivePage(browser, url + "?camera=off")
        try:
            live.fold(tick(0.1))  # a robot without temperatures
            wait_until(lambda: page.text("#hot-joint") == "n/a", 5.0, "no temperatures shown as n/a")
            assert "no temperatures" in page.text("#hot-joints-detail")
            hottest = [{"joint": "LHipRoll", "temperature_c": 82.4, "state": 1}, {"joint": "RHipRoll", "temperature_c": 61.0, "state": 0}]
            live.fold(tick(0.12, hottest=hottest))
            wait_until(lambda: page.text("#hot-joint").startswith("LHipRoll"), 5.0, "the hottest joint shown")
            assert page.text("#hot-joint") == "LHipRoll 82 °C HOT"
            assert page.page.get_attribute("#hot-joint", "data-ok") == "warn"
            assert page.text("#hot-joints-detail") == "RHipRoll 61 °C"
            assert page.text("#refused-landings") == ""
            live.fold(tick(0.14, hottest=[{"joint": "LHipRoll", "temperature_c": 91.0, "state": 3}], refused_landings=2))
            wait_until(lambda: page.page.get_attribute("#hot-joint", "data-ok") == "no", 5.0, "a critically hot joint in red")
            assert page.text("#hot-joint") == "LHipRoll 91 °C CRITICAL"
            assert page.text("#refused-landings") == "2 landings refused"
            assert not page.errors, page.errors
        finally:
            page.close()
