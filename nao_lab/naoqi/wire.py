"""The emulator's ground truth on the qi wire, and the client that reads it without waiting.

Only an emulated robot publishes its world (the ``NaoLabWorld`` service); the synthetic camera
on the trial's side renders the emulated feet from it, and the trial scores itself against it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from nao_lab.naoqi.calls import CallInFlight
from nao_lab.world import WorldState

#: Name of the emulator's ground-truth service.
WORLD_SERVICE = "NaoLabWorld"

#: Longest a control tick waits for the world's reply [s]: a late one is used next time.
WORLD_WAIT_S = 0.005

#: Round trips that measure the emulator's clock against the trial's (the shortest one counts).
CLOCK_SAMPLES = 5


def clock_offset_ns(peer_now_ns: Callable[[], int], now_ns: Callable[[], int], samples: int = CLOCK_SAMPLES) -> int:
    """The peer's clock minus ours [ns], as NTP measures it: the peer read its clock about the
    middle of the round trip that asked for it; of ``samples`` trips the shortest was held up
    least either way, so its middle is the surest.

    Args:
        peer_now_ns: Asks the peer for its clock [ns] (a blocking call).
        now_ns: Our clock [ns].
        samples: Round trips to make.
    """
    best: tuple[int, int] | None = None
    for _ in range(samples):
        sent_ns = now_ns()
        peer_ns = int(peer_now_ns())
        received_ns = now_ns()
        if best is None or received_ns - sent_ns < best[0]:
            best = (received_ns - sent_ns, peer_ns - (sent_ns + received_ns) // 2)
    return best[1]


def world_state_to_wire(state: WorldState) -> dict[str, Any]:
    """Encode a WorldState as plain qi-transportable values (row-major 4x4 poses; a MuJoCo
    world's qpos and qvel too, for a client's rendered camera)."""
    wire: dict[str, Any] = {
        "stamp_ns": int(state.stamp_ns),
        "torso": [float(v) for v in np.asarray(state.transform_torso_to_world, dtype=float).ravel()],
        "left_sole": [float(v) for v in np.asarray(state.transform_left_sole_to_world, dtype=float).ravel()],
        "right_sole": [float(v) for v in np.asarray(state.transform_right_sole_to_world, dtype=float).ravel()],
        "stance": str(state.stance),
    }
    if state.physics is not None:
        wire["qpos"], wire["qvel"] = ([float(v) for v in np.asarray(values, dtype=float)] for values in state.physics)
    return wire


def world_state_from_wire(reply: dict[str, Any]) -> WorldState:
    """Decode :func:`world_state_to_wire`'s encoding."""
    return WorldState(
        stamp_ns=int(reply["stamp_ns"]),
        transform_torso_to_world=np.array(reply["torso"], dtype=float).reshape(4, 4),
        transform_left_sole_to_world=np.array(reply["left_sole"], dtype=float).reshape(4, 4),
        transform_right_sole_to_world=np.array(reply["right_sole"], dtype=float).reshape(4, 4),
        stance=str(reply["stance"]),
        physics=(np.array(reply["qpos"], dtype=float), np.array(reply["qvel"], dtype=float)) if "qpos" in reply else None,
    )


class RemoteWorldState:
    """The emulator's ground truth (a WorldStateProvider) that never holds up a tick.

    Each call asks for the world anew and waits at most ``WORLD_WAIT_S`` for the reply; when
    the emulator is slow (a stalled link, in a test) it returns the newest state it has and
    collects the reply later. Only the very first call waits for one.

    The emulator stamps a state on its own clock, at the cycle that made it; each is restamped
    on the trial's by the offset between the two clocks, measured once at connection
    (:func:`clock_offset_ns`). Not stamped on receipt instead: a reply may be collected a tick
    late, or held up by the link (the emulator delays and stalls replies on request), and it
    carries the state of the emulator's last cycle, up to a cycle older, so a receipt stamp
    would age each truth by a delay that varies. The offset holds for a trial: both clocks run
    at the monotonic clock's rate (on two machines, within crystal tolerances: microseconds
    over a trial).

    Args:
        start_call: Issues ``NaoLabWorld.worldState`` without waiting.
        call: The same call, blocking (for the first state).
        record: Records a finished call (its latency) for the trial log.
        offset_ns: The emulator's clock minus the trial's [ns].
    """

    def __init__(
        self,
        start_call: Callable[[], CallInFlight],
        call: Callable[[], dict[str, Any]],
        record: Callable[[CallInFlight, bool], None],
        offset_ns: int = 0,
    ):
        self._start_call = start_call
        self._call = call
        self._record = record
        self.offset_ns = int(offset_ns)
        self._in_flight: CallInFlight | None = None
        self._latest: WorldState | None = None

    def _on_trial_clock(self, reply: dict[str, Any]) -> WorldState:
        state = world_state_from_wire(reply)
        return dataclasses.replace(state, stamp_ns=state.stamp_ns - self.offset_ns)

    def world_state(self) -> WorldState:
        """The emulated robot's true world state, stamped on the trial's clock [ns]."""
        if self._latest is None:
            self._latest = self._on_trial_clock(self._call())
            return self._latest
        if self._in_flight is None:
            self._in_flight = self._start_call()
        call = self._in_flight
        if call.wait(WORLD_WAIT_S):
            self._in_flight = None
            self._record(call, call.on_time())
            if not call.future.hasError():
                self._latest = self._on_trial_clock(call.future.value())
        return self._latest
