"""What the dashboard calls the robot: an emulated NAO (it says so) is EMULATOR, never REAL
ROBOT, on the live page (the trial's message) and in the recorded trials (the log's metadata)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from nao_lab import status
from nao_lab.dashboard.trials import TrialLibrary
from nao_lab.log.recorder import Recorder

STATIC = Path(status.__file__).parent / "dashboard" / "static"


@pytest.mark.parametrize(
    ("backend", "emulated", "kind"),
    [("kinematic", False, "mock"), ("mujoco", False, "simulation"), ("naoqi", False, "real"), ("naoqi", True, "emulator"), ("other", False, "real")],
)
def test_the_kind_follows_the_backend_and_what_the_robot_reports(backend, emulated, kind):
    assert status.robot_kind(backend, emulated) == kind


def test_the_live_trial_message_names_an_emulator():
    message = status.trial("naoqi", "NAOLAB-EMULATOR-0001", "synthetic", (1920, 1080), 30.0, 50.0, [[0.0, 0.0]], "default", emulated=True)
    assert message["robot"]["kind"] == status.EMULATOR_KIND
    assert status.trial("naoqi", "P0000074A03S94500015", "0", (1920, 1080), 30.0, 50.0, [[0.0, 0.0]], "default")["robot"]["kind"] == "real"


def _log(directory: Path, name: str, robot: dict[str, str]) -> None:
    with Recorder(directory / f"20250101T000000Z_{name}.mcap", metadata={"robot": robot}):
        pass


def test_a_recorded_emulator_trial_is_listed_as_an_emulator(tmp_path):
    _log(tmp_path, "emulated", {"backend": "naoqi", "body_id": "NAOLAB-EMULATOR-0001", "emulated": "true"})
    _log(tmp_path, "nao", {"backend": "naoqi", "body_id": "P0000074A03S94500015", "emulated": "false"})
    _log(tmp_path, "older", {"backend": "naoqi", "body_id": "P0000074A03S94500015"})  # a log from before the field
    kinds = {row["name"].split("_", 1)[1]: row["robot_kind"] for row in TrialLibrary(tmp_path).rows()}
    assert kinds == {"emulated": "emulator", "nao": "real", "older": "real"}


def test_the_pages_label_and_colour_every_kind():
    labels = dict(re.findall(r'(\w+): "([A-Z ]+)"', re.search(r"const KIND_LABEL = \{([^}]*)\}", (STATIC / "common.js").read_text()).group(1)))
    kinds = {*status.ROBOT_KINDS.values(), status.EMULATOR_KIND}
    assert kinds <= set(labels) and labels[status.EMULATOR_KIND] == "EMULATOR"
    css = (STATIC / "style.css").read_text()
    assert all(f'.banner[data-kind="{kind}"]' in css and f'.kind-tag[data-kind="{kind}"]' in css for kind in kinds)
