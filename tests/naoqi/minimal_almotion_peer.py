"""A NAOqi peer that is not nao-lab's emulator: only ALMotion, with NAOqi's documented signatures, standing in StandInit.

ALMotion's joint arguments are ALValues (a name, a chain or a list), typed dynamic ("m") on the
wire: setAngles::(mmf)->v, getAngles::(mb)->[f], stiffnessInterpolation::(mmm)->v,
wakeUp::()->v, rest::()->v. Joints jump to their targets (no interpolation): the peer only has
to answer like NAOqi does. A second service, PeerLog, hands the received commands to the test.

Run: ``python minimal_almotion_peer.py``; it prints ``listening on tcp://...`` and serves until
SIGTERM.
"""

from __future__ import annotations

import threading
import time

import qi
from documented_peer import BODY, STAND_INIT, serve  # the script's own folder is on sys.path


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
    def setAngles(self, names, angles, fractionMaxSpeed):
        names = self._names(names)
        angles = [float(angles)] * len(names) if isinstance(angles, (int, float)) else [float(a) for a in angles]
        with self.lock:
            self.commands.append([time.monotonic_ns(), names, angles, float(fractionMaxSpeed)])
            for name, angle in zip(names, angles):
                self.angles[name] = angle

    @qi.bind(qi.List(qi.Float), [qi.Dynamic, qi.Bool])
    def getAngles(self, names, useSensors):
        with self.lock:
            return [self.angles[name] for name in self._names(names)]

    @qi.bind(qi.Void, [qi.Dynamic, qi.Dynamic, qi.Dynamic])
    def stiffnessInterpolation(self, names, stiffnessLists, timeLists):
        time.sleep(float(timeLists) if isinstance(timeLists, (int, float)) else 0.0)

    @qi.bind(qi.Void, [])
    def wakeUp(self):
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
    motion = ALMotion()
    serve({"ALMotion": motion, "PeerLog": PeerLog(motion)})


if __name__ == "__main__":
    main()
