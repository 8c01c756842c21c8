"""The shipped Foxglove / Lichtblick layout: well formed, installed with the package, and every
topic and message path it names present in a real trial's log, so that a schema change cannot
leave it silently showing nothing."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import tomllib

from nao_lab.log.foxglove import FOXGLOVE_LAYOUT_NAME, foxglove_layout_path
from nao_lab.log.reader import LogFile, read_log
from nao_lab.log.schemas import TOPICS

ROOT = Path(__file__).resolve().parents[2]
# The message path syntax the layout uses: /topic.field.field (no filters, slices or variables).
_PATH = re.compile(r"^(/[A-Za-z0-9_/]+?)((?:\.[A-Za-z_][A-Za-z0-9_]*)+)$")


@pytest.fixture(scope="module")
def layout() -> dict:
    return json.loads(foxglove_layout_path().read_text())


@pytest.fixture(scope="module")
def trial_log(trial_log_path: Path) -> LogFile:
    """The shared 2 s trial's log, read."""
    return read_log(trial_log_path)


def _panel_ids(node: dict | str) -> list[str]:
    """The panel ids at the leaves of a mosaic tree."""
    if isinstance(node, str):
        return [node]
    assert set(node) >= {"direction", "first", "second"} and node["direction"] in ("row", "column"), node
    return _panel_ids(node["first"]) + _panel_ids(node["second"])


def _message_paths(layout: dict) -> list[str]:
    return [path["value"] for config in layout["configById"].values() for path in config.get("paths", [])]


def _topics(layout: dict) -> dict[str, str]:
    """Every topic the layout names: topic -> the panel that names it."""
    named = {}
    for panel_id, config in layout["configById"].items():
        for path in config.get("paths", []):
            named[_PATH.match(path["value"]).group(1)] = panel_id
        if "imageTopic" in config.get("imageMode", {}):
            named[config["imageMode"]["imageTopic"]] = panel_id
        for topic in config.get("topics", {}):
            named[topic] = panel_id
        if "topicToRender" in config:
            named[config["topicToRender"]] = panel_id
    return named


def test_the_layout_is_a_foxglove_layout(layout: dict) -> None:
    assert set(layout) == {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    panels = _panel_ids(layout["layout"])
    assert len(panels) == len(set(panels)) and set(panels) == set(layout["configById"])
    assert all(re.fullmatch(r"[A-Za-z0-9]+![a-z0-9]+", panel) for panel in panels)
    kinds = sorted(panel.split("!")[0] for panel in panels)
    assert kinds == ["3D", "Image", "Plot", "Plot", "Plot", "Plot", "RosOut"]
    for config in layout["configById"].values():
        for path in config.get("paths", []):
            assert path["enabled"] is True and path["timestampMethod"] == "receiveTime" and _PATH.match(path["value"]), path


def test_it_ships_with_the_package(layout: dict) -> None:
    assert foxglove_layout_path().name == FOXGLOVE_LAYOUT_NAME and foxglove_layout_path().is_file()
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["nao_lab"]
    assert f"log/{FOXGLOVE_LAYOUT_NAME}" in package_data or "log/*.json" in package_data


def test_it_shows_what_a_trial_needs(layout: dict) -> None:
    topics = _topics(layout)
    assert {"/camera/image", "/tf", "/footprints", "/trial/events"} <= set(topics)
    assert topics["/camera/image"].startswith("Image!") and topics["/trial/events"].startswith("RosOut!")
    assert topics["/footprints"].startswith("3D!") and topics["/tf"].startswith("3D!")
    paths = set(_message_paths(layout))
    assert {"/control/error.x_b_m", "/control/error.x_d_m", "/control/error.x_error_m", "/control/phase.s"} <= paths
    assert any(path.endswith(".y") or ".y_b" in path for path in paths)


def test_every_topic_is_a_trial_topic_with_its_expected_schema(layout: dict) -> None:
    for topic in _topics(layout):
        assert topic in TOPICS, f"{topic} is not in nao_lab.log.schemas.TOPICS"
    assert TOPICS["/camera/image"].schema_name == "foxglove.CompressedImage"
    assert TOPICS["/footprints"].schema_name == "foxglove.PosesInFrame"
    assert TOPICS["/tf"].schema_name == "foxglove.FrameTransforms"
    assert TOPICS["/trial/events"].schema_name == "foxglove.Log"


def test_every_message_path_is_a_field_of_a_real_message(layout: dict, trial_log: LogFile) -> None:
    for value in _message_paths(layout):
        topic, fields = _PATH.match(value).groups()
        messages = trial_log.topic(topic)
        assert messages, f"{value}: the trial logged nothing on {topic}"
        node = messages[-1].message
        for name in fields.lstrip(".").split("."):
            assert isinstance(node, dict) and name in node, f"{value}: no field {name!r} in a {topic} message"
            node = node[name]
        assert isinstance(node, (int, float)) and not isinstance(node, bool), f"{value} is not a number to plot"


def test_the_3d_panel_follows_a_frame_of_the_transforms(layout: dict, trial_log: LogFile) -> None:
    frames = {
        frame
        for message in trial_log.topic("/tf")
        for transform in message.message["transforms"]
        for frame in (transform["parent_frame_id"], transform["child_frame_id"])
    }
    for panel_id, config in layout["configById"].items():
        if panel_id.startswith("3D!"):
            assert config["followTf"] in frames
            assert config["layers"]["grid"]["frameId"] in frames
    assert {message.message["frame_id"] for message in trial_log.topic("/footprints")} <= frames
