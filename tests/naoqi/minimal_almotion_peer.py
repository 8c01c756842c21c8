"""A NAOqi peer that is not nao-lab's emulator: only ALMotion, with NAOqi's documented signatures, standing in StandInit.

ALMotion's joint arguments are ALValues (a name, a chain or a list), typed dynamic ("m") on the
wire: setAngles::(mmf)->v, getAngles::(mb)->[f], stiffnessInterpolation::(mmm)->v,
wakeUp::()->v, rest::()->v. Joints jump to their targets (no interpolation): the peer only has
to answer like NAOqi does. A second service, PeerLog, hands the received commands to the test.

Run: ``python minimal_almotion_peer.py``; it prints ``listening on tcp://...`` and serves until
SIGTERM.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import qi

BODY = (
    "HeadYaw", "HeadPitch", "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw", "LHand",
    "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
    "RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll",
    "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand",
)  # fmt: skip


STAND_INIT = {
    "LShoulderPitch": 1.40, "LShoulderRoll": 0.30, "LElbowYaw": -1.39, "LElbowRoll": -1.00,
    "RShoulderPitch": 1.40, "RShoulderRoll": -0.30, "RElbowYaw": 1.39, "RElbowRoll": 1.00,
    "LHipPitch": -0.45, "LKneePitch": 0.70, "LAnklePitch": -0.35,
    "RHipPitch": -0.45, "RKneePitch": 0.70, "RAnklePitch": -0.35,
}  # fmt: skip


class ALMotion:
    """The ALMotion subset a position-streaming client needs."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.angles = {name: 0.0 for name in BODY}
        # It stands in StandInit, as a NAO does after wakeUp (NAOqi's posture library, to a degree).
        self.angles.update(STAND_INIT)
        self.commands: list[list] = []

    def _names(self, names) -> list[str]:
        items = [names] if isinstance(names, str) else list(names)
        return list(BODY) if items == ["Body"] else items

    @qi.bind(qi.Void, [qi.Dynamic, qi.Dynamic, qi.Float])
    def setAngles(self, names, angles, fractionMaxSpeed):  # noqa: N802,N803
        names = self._names(names)
        angles = [float(angles)] * len(names) if isinstance(angles, (int, float)) else [float(a) for a in angles]
        with self.lock:
            self.commands.append([time.monotonic_ns(), names, angles, float(fractionMaxSpeed)])
            for name, angle in zip(names, angles):
                self.angles[name] = angle

    @qi.bind(qi.List(qi.Float), [qi.Dynamic, qi.Bool])
    def getAngles(self, names, useSensors):  # noqa: N802,N803
        with self.lock:
            return [self.angles[name] for name in self._names(names)]

    @qi.bind(qi.Void, [qi.Dynamic, qi.Dynamic, qi.Dynamic])
    def stiffnessInterpolation(self, names, stiffnessLists, timeLists):  # noqa: N802,N803
        time.sleep(float(timeLists) if isinstance(timeLists, (int, float)) else 0.0)

    @qi.bind(qi.Void, [])
    def wakeUp(self):  # noqa: N802
        pass

    @qi.bind(qi.Void, [])
    def rest(self):
        pass


class PeerLog:
    """The received setAngles commands, as [stamp_ns, names, angles, fraction] rows."""

    def __init__(self, motion: ALMotion):
        self._motion = motion

    @qi.bind(qi.List(qi.Dynamic), [])
    def commands(self):
        with self._motion.lock:
            return list(self._motion.commands)


def main() -> None:
    qi.logging.setLevel(qi.logging.ERROR)
    session = qi.Session()
    session.listenStandalone("tcp://127.0.0.1:0")
    motion = ALMotion()
    session.registerService("ALMotion", motion)
    session.registerService("PeerLog", PeerLog(motion))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"listening on {session.endpoints()[0]}", flush=True)
    stop.wait()
    session.close()
    sys.stdout.flush()
    # libqi can abort during interpreter teardown after serving clients; all is closed here.
    os._exit(0)


if __name__ == "__main__":
    main()
