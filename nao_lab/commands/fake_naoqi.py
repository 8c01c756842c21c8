"""`nao-lab fake-naoqi`: a NAOqi emulator on loopback, backed by the kinematic mock robot.

The robot waits as a NAO that has just booted: in StandInit, joints free, where the config's
trial would start. Each client's connection and disconnection is printed; when the last
client leaves after it moved the robot, the robot is put back in StandInit (a fresh mock), so
that every trial starts alike, unless ``--keep-world``.
"""

from __future__ import annotations

import argparse
import contextlib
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
        description=(
            "Run a NAOqi emulator speaking the real qi protocol, backed by the kinematic mock robot, "
            "so that `--robot naoqi` can be rehearsed without a robot. The robot starts as a NAO that has "
            "just booted (StandInit, stiffness 0, fall manager on, Autonomous Life on), standing where the "
            "config's trial starts. It prints the URL it listens on and every client that connects or "
            "disconnects, puts the robot back in StandInit when the last client leaves (unless --keep-world), "
            "and runs until Ctrl-C or SIGTERM."
        ),
    )
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; 0 picks a free one)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: the emulator has no authentication)")
    parser.add_argument("--config", help="experiment config whose start posture and mock settings the robot takes (default: the embedded one)")
    parser.add_argument("--seed", type=int, help="seed of the mock's disturbances (default: the config's)")
    parser.add_argument(
        "--world",
        choices=("kinematic", "mujoco"),
        default="kinematic",
        help="the robot behind the services: the kinematic mock (default), or the MuJoCo physics NAO, which waits awake "
        "(stiffness on: at stiffness 0 it would slump to the floor)",
    )
    parser.add_argument(
        "--keep-world",
        action="store_true",
        help="keep the robot as the last client left it (default: back to StandInit when the last client disconnects)",
    )
    parser.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop when the process that started this one ends (for programs and tests that start the emulator: "
        "one that dies without stopping it leaves no emulator behind)",
    )
    parser.set_defaults(run=run)


#: How often ``--exit-with-parent`` looks whether the parent is still there [s].
PARENT_POLL_S = 0.5


def _stop_when_parent_ends(stop: threading.Event) -> None:
    """Set ``stop`` when this process's parent ends (the process is then re-parented)."""
    parent_pid = os.getppid()
    while not stop.wait(PARENT_POLL_S):
        if os.getppid() != parent_pid:
            stop.set()
            with contextlib.suppress(OSError):  # the parent's end of a pipe is gone with it
                print("the process that started the emulator has ended; stopping", flush=True)


def run(args: argparse.Namespace) -> int:
    """Start the emulator, print its URL, serve until interrupted."""
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port} is out of range 0..65535", field="--port")
    # Imported here: `nao-lab --help` must not need qi, pinocchio or the config machinery.
    from nao_lab.clock import MonotonicClock
    from nao_lab.config import load_config
    from nao_lab.naoqi.emulator import FakeNaoqi
    from nao_lab.trial.mock_robot import kinematic_mock_in_stand_init, stand_init_placement

    loaded = load_config(args.config)
    clock = MonotonicClock()

    def make_robot():
        if args.world == "mujoco":
            from nao_lab.trial.physics_robot import physics_robot

            joints_rad, transform_stance_sole_to_world = stand_init_placement(loaded)
            return physics_robot(
                loaded, clock, loaded.config.trial.seed if args.seed is None else args.seed, joints_rad, loaded.gait.stance, transform_stance_sole_to_world
            )
        return kinematic_mock_in_stand_init(loaded, clock, seed=args.seed)

    robot = make_robot()
    emulator = FakeNaoqi(
        robot,
        robot,
        robot_factory=make_robot,
        keep_world=args.keep_world,
        on_connection=_print_connection,
        host=args.host,
        port=args.port,
        robot_version=loaded.config.robot.version,
        clock=clock,
        boot_awake=args.world == "mujoco",
    )
    # The emulator's cycle is a pure-Python thread beside qi's handler threads: a shorter GIL
    # switch interval keeps replies from waiting the default 5 ms behind a cycle.
    sys.setswitchinterval(0.0005)
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: types.FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    if args.exit_with_parent:
        threading.Thread(target=_stop_when_parent_ends, args=(stop,), name="fake-naoqi-lifeline", daemon=True).start()
    try:
        url = emulator.start()
        world = "; the world is kept between clients" if args.keep_world else ""
        robot_name = "MuJoCo physics robot awake" if args.world == "mujoco" else "kinematic mock robot"
        print(f"fake NAOqi listening on {url} ({robot_name} in StandInit{world}; Ctrl-C stops)", flush=True)
        stop.wait()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        emulator.stop()
    with contextlib.suppress(OSError):  # stdout may be a pipe whose reader has ended
        print("fake NAOqi stopped", flush=True)
        sys.stderr.flush()
    # libqi 3.1 can abort the process while the interpreter tears down after a server has had
    # clients ("terminate called without an active exception"). Everything is closed by now,
    # so leave without the teardown.
    os._exit(0)


def _print_connection(event) -> None:
    """One line per client that connects or disconnects (the emulator's monitor thread)."""
    if event.kind == "connected":
        print(f"client connected from {event.address}", flush=True)
        return
    if event.world_reset:
        after = "; world reset to StandInit"
    elif event.world_kept:
        after = "; world kept (--keep-world)"
    else:
        after = ""
    print(f"client disconnected from {event.address}{after}", flush=True)
