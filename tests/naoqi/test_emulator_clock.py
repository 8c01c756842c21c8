"""The emulator's ground truth on the trial's clock: the emulator stamps its world on its own
clock, the backend measures that clock's offset at connection and restamps every state, so
that the logged truth lines up with the trial's joint readings tick by tick, even from an
emulator whose clock is seconds off."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nao_lab.naoqi.wire import RemoteWorldState, clock_offset_ns, world_state_from_wire, world_state_to_wire
from nao_lab.world import WorldState

SKEWED_EMULATOR = Path(__file__).with_name("skewed_clock_emulator.py")
SKEW_NS = 7_000_000_000
TICK_NS = 20_000_000  # the default 50 Hz


def test_the_offset_is_the_middle_of_the_shortest_round_trip():
    now = [1_000_000_000]
    # (the way out, the way back) of each round trip [ns]: the third is the quickest
    trips = iter([(4_000_000, 1_000_000), (2_000_000, 2_500_000), (300_000, 300_000), (900_000, 5_000_000)])

    def peer_now_ns() -> int:
        out_ns, back_ns = next(trips)
        now[0] += out_ns
        peer = now[0] + SKEW_NS
        now[0] += back_ns
        return peer

    assert clock_offset_ns(peer_now_ns, lambda: now[0], samples=4) == SKEW_NS


def test_each_state_is_restamped_on_the_trial_clock():
    eye = np.eye(4)
    reply = world_state_to_wire(WorldState(SKEW_NS + 123, eye, eye, eye, "left"))
    world = RemoteWorldState(lambda: None, lambda: reply, lambda call, ok: None, offset_ns=SKEW_NS)
    assert world.world_state().stamp_ns == 123


def test_a_mujoco_worlds_physics_crosses_the_wire_and_a_kinematic_worlds_has_none():
    eye = np.eye(4)
    qpos, qvel = np.linspace(-1.0, 1.0, 33), np.linspace(0.5, -0.5, 32)
    physical = world_state_from_wire(world_state_to_wire(WorldState(5, eye, eye, eye, "right", physics=(qpos, qvel))))
    assert np.array_equal(physical.physics[0], qpos) and np.array_equal(physical.physics[1], qvel)
    assert world_state_from_wire(world_state_to_wire(WorldState(5, eye, eye, eye, "right"))).physics is None


@pytest.fixture()
def skewed_emulator():
    """`fake-naoqi` on a clock 7 s ahead of the trial's."""
    pytest.importorskip("qi")
    process = subprocess.Popen([sys.executable, str(SKEWED_EMULATOR), "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = None
        for line in process.stdout:
            found = re.search(r"listening on (tcp://\S+)", line)
            if found:
                url = found.group(1)
                break
        assert url, "the emulator did not start"
        yield url
    finally:
        process.terminate()
        process.wait(10)


def _stamps_as_recorded(path: Path, topics: tuple[str, ...]) -> list[tuple[str, int]]:
    """(topic, stamp [ns]) of each message in the order the trial recorded them (the MCAP
    sequence; a reader yields them by stamp)."""
    from mcap.reader import NonSeekingReader

    with path.open("rb") as stream:
        rows = [(message.sequence, channel.topic, message.log_time) for _, channel, message in NonSeekingReader(stream).iter_messages(topics=list(topics))]
    return [(topic, stamp_ns) for _, topic, stamp_ns in sorted(rows)]


@pytest.mark.slow  # a trial against an emulator: .ci/run runs it after the default suite
def test_the_logged_truth_agrees_with_the_joint_readings_within_a_tick(skewed_emulator, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "nao_lab.cli", "run-trial", "--robot", "naoqi", "--naoqi-url", skewed_emulator, "--duration", "2"]
        + ["--no-dashboard", "--output", str(tmp_path), "--json"],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert result.returncode == 0, result.stderr
    log_path = Path(json.loads(result.stdout)["log_path"])
    # each tick logs its joint reading, then the truth it read beside it
    differences_ns, reading_ns = [], None
    for topic, stamp_ns in _stamps_as_recorded(log_path, ("/robot/joint_states", "/sim/ground_truth")):
        if topic == "/robot/joint_states":
            reading_ns = stamp_ns
        elif reading_ns is not None:
            differences_ns.append(stamp_ns - reading_ns)
    differences_ns = np.abs(np.array(differences_ns))
    assert differences_ns.size >= 2 * 50
    # the reading is requested a few ms before the tick, the truth at it, each of the last 20 ms
    # cycle of the emulator: they agree within a tick (95 % within 17 ms at a load of 10 on 2
    # cores); a world reply not there within 5 ms leaves the previous truth for that tick (the
    # first tick's is the pre-trial checklist's, about 0.5 s older); unrestamped, they were 7 s apart
    spread = np.percentile(differences_ns, [50, 90, 100])
    assert np.median(differences_ns) < TICK_NS / 2 and np.mean(differences_ns <= TICK_NS) >= 0.9, spread
