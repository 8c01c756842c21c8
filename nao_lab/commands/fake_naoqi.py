"""`nao-lab fake-naoqi`: a NAOqi emulator on loopback, backed by the kinematic mock robot."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import types

from nao_lab.errors import ConfigError
from nao_lab.naoqi.names import DEFAULT_PORT


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `fake-naoqi`."""
    parser = subparsers.add_parser(
        "fake-naoqi",
        help="run a NAOqi emulator (ALMotion, ALMemory, ...) backed by the kinematic mock",
        description=(
            "Run a NAOqi emulator speaking the real qi protocol, backed by the kinematic mock robot, "
            "so that `--robot naoqi` can be rehearsed without a robot. It prints the URL it listens on "
            "and runs until Ctrl-C or SIGTERM."
        ),
    )
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; 0 picks a free one)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: the emulator has no authentication)")
    parser.add_argument("--config", help="experiment config whose start posture and mock settings the robot takes (default: the embedded one)")
    parser.add_argument("--seed", type=int, help="seed of the mock's disturbances (default: the config's)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Start the emulator, print its URL, serve until interrupted."""
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port} is out of range 0..65535", field="--port")
    # Imported here: `nao-lab --help` must not need qi, pinocchio or the config machinery.
    from nao_lab.clock import MonotonicClock
    from nao_lab.config import load_config
    from nao_lab.naoqi.emulator import FakeNaoqi
    from nao_lab.trial.mock_robot import kinematic_mock_at_start

    loaded = load_config(args.config)
    clock = MonotonicClock()
    robot = kinematic_mock_at_start(loaded, clock, seed=args.seed)
    emulator = FakeNaoqi(robot, robot, host=args.host, port=args.port, robot_version=loaded.config.robot.version, clock=clock)
    # The emulator's cycle is a pure-Python thread beside qi's handler threads: a shorter GIL
    # switch interval keeps replies from waiting the default 5 ms behind a cycle.
    sys.setswitchinterval(0.0005)
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: types.FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        url = emulator.start()
        print(f"fake NAOqi listening on {url} (kinematic mock robot; Ctrl-C stops)", flush=True)
        stop.wait()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        emulator.stop()
    print("fake NAOqi stopped", flush=True)
    sys.stderr.flush()
    # libqi 3.1 can abort the process while the interpreter tears down after a server has had
    # clients ("terminate called without an active exception"). Everything is closed by now,
    # so leave without the teardown.
    os._exit(0)
