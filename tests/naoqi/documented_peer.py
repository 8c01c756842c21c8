"""A NAOqi peer that is not nao-lab's emulator: NAO's documented services, written from the API docs.

ALMotion, ALMemory, ALRobotPosture, ALBattery and ALSystem with NAOqi's documented signatures
(joint arguments are dynamic ALValues: a name, a chain or a list). It stands in StandInit with
the fall manager on; ALMemory publishes the joint sensors and the inertial unit's AngleX and
AngleY, and, like NAOqi, raises for a key it does not have (it has no FSR). Joints jump to
their targets: the peer only has to answer like NAOqi does. With ``--tip-after N`` it tips
over forward once it has received N setAngles commands: AngleY grows at 40 deg/s, and when
it will pass 30 deg is noted. ``PeerLog`` hands the commands, the stiffness
calls and that time to the test.

Run: ``python documented_peer.py [--tip-after N]``; it prints ``listening on tcp://...`` and
serves until SIGTERM.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time

import qi

BODY = (
    "HeadYaw",
    "HeadPitch",
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "LWristYaw",
    "LHand",
    "LHipYawPitch",
    "LHipRoll",
    "LHipPitch",
    "LKneePitch",
    "LAnklePitch",
    "LAnkleRoll",
    "RHipYawPitch",
    "RHipRoll",
    "RHipPitch",
    "RKneePitch",
    "RAnklePitch",
    "RAnkleRoll",
    "RShoulderPitch",
    "RShoulderRoll",
    "RElbowYaw",
    "RElbowRoll",
    "RWristYaw",
    "RHand",
)
CHAINS = {"Body": BODY, "LLeg": BODY[8:14], "RLeg": BODY[14:20], "Head": BODY[0:2], "LArm": BODY[2:8], "RArm": BODY[20:26]}
STAND_INIT = {
    "LShoulderPitch": 1.40,
    "LShoulderRoll": 0.30,
    "LElbowYaw": -1.39,
    "LElbowRoll": -1.00,
    "RShoulderPitch": 1.40,
    "RShoulderRoll": -0.30,
    "RElbowYaw": 1.39,
    "RElbowRoll": 1.00,
    "LHipPitch": -0.45,
    "LKneePitch": 0.70,
    "LAnklePitch": -0.35,
    "RHipPitch": -0.45,
    "RKneePitch": 0.70,
    "RAnklePitch": -0.35,
}
TIP_RATE_RAD_S = math.radians(40.0)
TIP_NOTED_RAD = math.radians(30.0)


class Body:
    """What the services share; every access holds ``lock``."""

    def __init__(self, tip_after: int | None):
        self.lock = threading.Lock()
        self.angles = {name: STAND_INIT.get(name, 0.0) for name in BODY}
        self.stiffness = {name: 0.0 for name in BODY}
        self.fall_manager = True
        self.commands: list[list] = []
        self.stiffness_calls: list[list] = []
        self.tip_after = tip_after
        self.tip_began_s: float | None = None
        self.tip_noted_ns = 0

    def names(self, names) -> list[str]:
        items = [names] if isinstance(names, str) else list(names)
        return [n for item in items for n in CHAINS.get(item, (item,))]

    def set_stiffness(self, names, value: float, method: str) -> None:
        for name in self.names(names):
            self.stiffness[name] = value
        self.stiffness_calls.append([time.time_ns(), method, self.names(names), value])

    def pitch_rad(self) -> float:
        if self.tip_began_s is None:
            return -0.1  # StandInit leans forward a little (AngleY about -0.1 rad)
        return min(math.pi / 2, TIP_RATE_RAD_S * (time.monotonic() - self.tip_began_s))


class ALMotion:
    def __init__(self, body: Body):
        self.body = body

    @qi.bind(qi.Void, [qi.Dynamic, qi.Dynamic, qi.Float])
    def setAngles(self, names, angles, fractionMaxSpeed):
        body = self.body
        names = body.names(names)
        angles = [float(angles)] * len(names) if isinstance(angles, (int, float)) else [float(a) for a in angles]
        with body.lock:
            body.commands.append([time.time_ns(), names, angles, float(fractionMaxSpeed)])
            for name, angle in zip(names, angles):
                body.angles[name] = angle
            if body.tip_after is not None and len(body.commands) >= body.tip_after and body.tip_began_s is None:
                body.tip_began_s = time.monotonic()
                # when AngleY will pass 30 deg, on the UTC clock the trial's log uses
                body.tip_noted_ns = time.time_ns() + int(TIP_NOTED_RAD / TIP_RATE_RAD_S * 1e9)

    @qi.bind(qi.List(qi.Float), [qi.Dynamic, qi.Bool])
    def getAngles(self, names, useSensors):
        with self.body.lock:
            return [self.body.angles[name] for name in self.body.names(names)]

    @qi.bind(qi.Void, [qi.Dynamic, qi.Dynamic])
    def setStiffnesses(self, names, stiffnesses):
        with self.body.lock:
            self.body.set_stiffness(names, float(stiffnesses) if isinstance(stiffnesses, (int, float)) else float(stiffnesses[0]), "setStiffnesses")

    @qi.bind(qi.List(qi.Float), [qi.Dynamic])
    def getStiffnesses(self, names):
        with self.body.lock:
            return [self.body.stiffness[name] for name in self.body.names(names)]

    @qi.bind(qi.Void, [qi.Dynamic, qi.Dynamic, qi.Dynamic])
    def stiffnessInterpolation(self, names, stiffnessLists, timeLists):
        value = float(stiffnessLists) if isinstance(stiffnessLists, (int, float)) else float(stiffnessLists[-1])
        with self.body.lock:
            self.body.set_stiffness(names, value, "stiffnessInterpolation")

    @qi.bind(qi.Void, [])
    def wakeUp(self):
        with self.body.lock:
            self.body.set_stiffness("Body", 1.0, "wakeUp")

    @qi.bind(qi.Void, [])
    def rest(self):
        with self.body.lock:
            self.body.set_stiffness("Body", 0.0, "rest")

    @qi.bind(qi.Bool, [])
    def robotIsWakeUp(self):
        with self.body.lock:
            return self.body.stiffness["LKneePitch"] > 0.0

    @qi.bind(qi.Void, [qi.Bool])
    def setFallManagerEnabled(self, enable):
        with self.body.lock:
            self.body.fall_manager = bool(enable)

    @qi.bind(qi.Bool, [])
    def getFallManagerEnabled(self):
        with self.body.lock:
            return self.body.fall_manager


class ALMemory:
    def __init__(self, body: Body):
        self.body = body

    def _value(self, key: str):
        body = self.body
        for name in BODY:
            if key == f"Device/SubDeviceList/{name}/Position/Sensor/Value":
                return body.angles[name]
            if key == f"Device/SubDeviceList/{name}/Temperature/Sensor/Value":
                return 38.0
            if key == f"Device/SubDeviceList/{name}/Temperature/Sensor/Status":
                return 0
        if key == "Device/SubDeviceList/InertialSensor/AngleX/Sensor/Value":
            return 0.0
        if key == "Device/SubDeviceList/InertialSensor/AngleY/Sensor/Value":
            return body.pitch_rad()
        if key == "Device/SubDeviceList/Battery/Charge/Sensor/Value":
            return 0.8
        if key == "Device/DeviceList/ChestBoard/BodyId":
            return "DOCUMENTED-PEER-1"
        raise RuntimeError(f"ALMemory::getData: the key '{key}' does not exist")

    @qi.bind(qi.Dynamic, [qi.String])
    def getData(self, key):
        with self.body.lock:
            return self._value(key)

    @qi.bind(qi.List(qi.Dynamic), [qi.List(qi.String)])
    def getListData(self, keys):
        with self.body.lock:
            return [self._value(key) for key in keys]


class ALRobotPosture:
    def __init__(self, body: Body):
        self.body = body

    @qi.bind(qi.Bool, [qi.String, qi.Float])
    def goToPosture(self, postureName, maxSpeedFraction):
        with self.body.lock:
            self.body.angles.update({name: STAND_INIT.get(name, 0.0) for name in BODY if name not in ("LHand", "RHand")})
            self.body.set_stiffness("Body", 1.0, "goToPosture")
        return True

    @qi.bind(qi.String, [])
    def getPosture(self):
        with self.body.lock:
            standing = all(abs(self.body.angles[n] - v) < 0.05 for n, v in STAND_INIT.items())
        return "StandInit" if standing else "Unknown"

    @qi.bind(qi.String, [])
    def getPostureFamily(self):
        return "Standing" if self.getPosture() == "StandInit" else "Unknown"


class ALBattery:
    @qi.bind(qi.Int32, [])
    def getBatteryCharge(self):
        return 80


class ALSystem:
    @qi.bind(qi.String, [])
    def systemVersion(self):
        return "2.8.6.23"

    @qi.bind(qi.String, [])
    def robotName(self):
        return "documented-peer"


class PeerLog:
    def __init__(self, body: Body):
        self.body = body

    @qi.bind(qi.List(qi.Dynamic), [])
    def commands(self):
        with self.body.lock:
            return list(self.body.commands)

    @qi.bind(qi.List(qi.Dynamic), [])
    def stiffnessCalls(self):
        with self.body.lock:
            return list(self.body.stiffness_calls)

    @qi.bind(qi.Int64, [])
    def tipNotedNs(self):
        with self.body.lock:
            return self.body.tip_noted_ns


def serve(services: dict[str, object]) -> None:
    """Serve ``services`` on a free loopback port; print the address; run until SIGTERM."""
    qi.logging.setLevel(qi.logging.ERROR)
    session = qi.Session()
    session.listenStandalone("tcp://127.0.0.1:0")
    for name, service in services.items():
        session.registerService(name, service)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"listening on {session.endpoints()[0]}", flush=True)
    stop.wait()
    session.close()
    sys.stdout.flush()
    # libqi can abort during interpreter teardown after serving clients; all is closed here.
    os._exit(0)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tip-after", type=int, help="tip over after this many setAngles commands")
    args = parser.parse_args()
    body = Body(args.tip_after)
    serve(
        {
            "ALMotion": ALMotion(body),
            "ALMemory": ALMemory(body),
            "ALRobotPosture": ALRobotPosture(body),
            "ALBattery": ALBattery(),
            "ALSystem": ALSystem(),
            "PeerLog": PeerLog(body),
        }
    )


if __name__ == "__main__":
    main()
