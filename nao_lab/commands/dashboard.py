"""`nao-lab dashboard`: the browser dashboard on its own, to browse the recorded trials.

A running trial serves its own live dashboard; this command serves the trials directory
between trials: no trial feeds it, so its E-STOP is shown disabled ("no trial running") and
its e-stop route refuses a press. It prints its URL and runs until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import signal
import threading
import types
from pathlib import Path

from nao_lab.dashboard.security import is_loopback_host
from nao_lab.errors import ConfigError

#: Environment variable read when --token is not given (a token on the command line is
#: visible to every user of the machine in the process list).
TOKEN_ENVIRONMENT = "NAO_LAB_DASHBOARD_TOKEN"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `dashboard`."""
    parser = subparsers.add_parser(
        "dashboard",
        description=(
            "Serve the browser dashboard on its own to browse the recorded trials (their metrics, plots and "
            "camera frames with the detections). It prints its URL and runs until Ctrl-C or SIGTERM. "
            "No trial feeds it: its E-STOP is disabled. Any host but loopback needs a token, and every "
            "request then carries it (open the printed URL with ?token=TOKEN)."
        ),
    )
    parser.add_argument("--trials", default="trials", metavar="DIR", help="directory of the trial logs (default: trials/)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; others need --token)")
    parser.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0 picks a free one)")
    parser.add_argument("--token", help=f"the dashboard's token (default: ${TOKEN_ENVIRONMENT}); required off loopback, where every request needs it")
    parser.set_defaults(run=run)


def _trials_dir(value: str) -> Path:
    """The trials directory; created when missing and its parent exists (a typo deep in a path
    is an error, not a new tree)."""
    path = Path(value).expanduser()
    if path.is_dir():
        return path
    if path.exists():
        raise ConfigError(f"--trials {value} is not a directory", field="--trials")
    if not path.parent.is_dir():
        raise ConfigError(f"--trials {value}: neither it nor its parent directory exists", field="--trials")
    try:
        path.mkdir()
    except OSError as error:
        raise ConfigError(f"--trials {value}: cannot create it ({error.strerror or error})", field="--trials") from None
    return path


def run(args: argparse.Namespace) -> int:
    """Serve until interrupted; exit 0."""
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port} is out of range 0..65535", field="--port")
    token = args.token if args.token is not None else os.environ.get(TOKEN_ENVIRONMENT) or None
    trials_dir = _trials_dir(args.trials)
    from nao_lab.dashboard.server import DashboardServer  # FastAPI only when serving

    server = DashboardServer(host=args.host, port=args.port, token=token, trials_dir=trials_dir, live=False, port_flag="--port")
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: types.FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with server:
            if token is None:
                guarded = "loopback only"
            elif is_loopback_host(args.host):
                guarded = "state-changing requests need the token"
            else:
                guarded = "every request needs the token: add ?token=TOKEN to the URL"
            print(f"dashboard on {server.url} (trials from {trials_dir}; {guarded}; Ctrl-C stops)", flush=True)
            while not stop.wait(0.5):
                if not server.running:
                    raise ConfigError("the dashboard server process ended unexpectedly")
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    print("dashboard stopped", flush=True)
    return 0
