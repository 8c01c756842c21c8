"""Shared fixtures: one model per test module (pinocchio data is per user)."""

from __future__ import annotations

import contextlib

import pytest

from nao_lab.config import load_config
from nao_lab.model.nao_model import NaoModel


@pytest.fixture(scope="module")
def model() -> NaoModel:
    """The default V6 model."""
    return NaoModel()


@pytest.fixture(scope="module")
def default_config():
    """The embedded default config, loaded."""
    return load_config()


def stop_events(path) -> list[str]:
    """The names of the events that say how a trial's safe stop ended (exact names)."""
    from nao_lab.log.reader import read_log

    return [m.message["name"] for m in read_log(path).messages if m.topic == "/trial/events" and m.message["name"].startswith("nao_lab.trial.stop.")]


def assert_stands(world) -> None:
    """The robot's own world (a simulated robot's or the emulator's truth): both soles on the
    floor and flat."""
    import math

    for side in ("left", "right"):
        sole = world.transform_sole_to_world(side)
        assert abs(sole[2, 3]) < 0.003, f"the {side} sole is {1000 * sole[2, 3]:.1f} mm above the floor"
        assert math.degrees(math.acos(min(1.0, sole[2, 2]))) < 2.0, f"the {side} sole is tilted"


def start_naoqi_peer(script: str, *args: str):
    """Start one of tests/naoqi's NAOqi peers that are not our emulator (``minimal_almotion_peer.py``,
    ``documented_peer.py``) as a child process; (process, its tcp:// url)."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parent / "naoqi" / script
    process = subprocess.Popen([sys.executable, str(path), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return process, re.search(r"listening on (tcp://\S+)", process.stdout.readline()).group(1)


@contextlib.contextmanager
def naoqi_peer(script: str, *args: str):
    """:func:`start_naoqi_peer` for a ``with`` block: its url, and the peer ended after it."""
    process, url = start_naoqi_peer(script, *args)
    try:
        yield url
    finally:
        process.terminate()
        process.wait(10)
