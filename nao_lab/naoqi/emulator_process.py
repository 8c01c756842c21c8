"""The NAOqi emulator from outside: ``nao-lab fake-naoqi`` as a child process, and a client of
its ``NaoLabEmulator`` control service (received commands, fault injection, the world).

qi is imported when a control client connects, never at import.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from typing import Any

from nao_lab.errors import RobotConnectionError
from nao_lab.naoqi.qi_sdk import load_qi
from nao_lab.naoqi.services import CONTROL_SERVICE, ReceivedCommand


class FakeNaoqiProcess:
    """``nao-lab fake-naoqi`` in a child process: start it, learn its URL, stop or kill it.

    A separate process is how the emulator is meant to run (a robot is another machine) and
    what a test of a dying link needs. It ends with the process that started it
    (``--exit-with-parent``), so that a killed test run leaves no emulator using the CPU.

    Args:
        port: TCP port; 0 picks a free one.
        host: Address to listen on.
        extra_args: More ``fake-naoqi`` arguments (``--config``, ``--seed``).
        startup_timeout_s: Time allowed until the emulator prints its URL [s].
        keep_world: Pass ``--keep-world``: the world is not reset when the last client leaves.
    """

    def __init__(
        self,
        port: int = 0,
        host: str = "127.0.0.1",
        extra_args: tuple[str, ...] = (),
        startup_timeout_s: float = 30.0,
        keep_world: bool = False,
    ):
        self._command = [sys.executable, "-m", "nao_lab.cli", "fake-naoqi", "--port", str(port), "--host", host, "--exit-with-parent", *extra_args]
        if keep_world:
            self._command.append("--keep-world")
        self._startup_timeout_s = startup_timeout_s
        self._process: subprocess.Popen[str] | None = None
        self._url: str | None = None
        self._output: list[str] = []
        self._output_changed = threading.Condition()

    @property
    def url(self) -> str:
        """The emulator's address, ``tcp://HOST:PORT``."""
        if self._url is None:
            raise RuntimeError("the emulator process is not started")
        return self._url

    @property
    def pid(self) -> int:
        """Process id of the emulator."""
        if self._process is None:
            raise RuntimeError("the emulator process is not started")
        return self._process.pid

    @property
    def output(self) -> str:
        """What the emulator printed so far (stdout and stderr)."""
        with self._output_changed:
            return "".join(self._output)

    def start(self) -> str:
        """Start the process and wait for its URL.

        Raises:
            RobotConnectionError: The emulator exited or printed no URL in time.
        """
        self._process = subprocess.Popen(self._command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        found = threading.Event()
        stream = self._process.stdout
        assert stream is not None  # stdout=PIPE

        def _drain() -> None:
            # Keep reading after the URL, or a chatty emulator blocks on a full pipe.
            for line in stream:
                with self._output_changed:
                    self._output.append(line)
                    self._output_changed.notify_all()
                match = re.search(r"listening on (tcp://\S+)", line)
                if match and self._url is None:
                    self._url = match.group(1)
                    found.set()
            found.set()

        threading.Thread(target=_drain, name="fake-naoqi-output", daemon=True).start()
        if not found.wait(self._startup_timeout_s) or self._url is None:
            self.kill()
            raise RobotConnectionError(f"the NAOqi emulator did not start; it printed: {self.output.strip() or 'nothing'}")
        return self._url

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the emulator to stop (SIGTERM); kill it if it does not within ``timeout_s``."""
        if self._process is None or self._process.poll() is not None:
            return
        self._process.terminate()
        try:
            self._process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()

    def kill(self) -> None:
        """Kill the emulator at once (SIGKILL), as a crash or a pulled cable would end it."""
        if self._process is None or self._process.poll() is not None:
            return
        self._process.kill()
        self._process.wait()

    def __enter__(self) -> FakeNaoqiProcess:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()


class FakeNaoqiControl:
    """Client of the emulator's ``NaoLabEmulator`` service: received commands, fault injection.

    Args:
        url: The emulator's address.
        timeout_s: Connect and call timeout [s].
    """

    def __init__(self, url: str, timeout_s: float = 5.0):
        qi = load_qi()
        self._timeout_ms = int(timeout_s * 1000)
        self._session = qi.Session()
        try:
            self._session.connect(url, _async=True).value(self._timeout_ms)
            self._service = self._session.service(CONTROL_SERVICE, _async=True).value(self._timeout_ms)
        except RuntimeError as error:
            self._session.close()
            raise RobotConnectionError(f"cannot reach the emulator's {CONTROL_SERVICE} service: {error}", url) from None

    def _call(self, method: str, *args: Any) -> Any:
        return getattr(self._service, method)(*args, _async=True).value(self._timeout_ms)

    def received_commands(self, clear: bool = False) -> list[ReceivedCommand]:
        """Joint commands the emulator received, oldest first."""
        return [
            ReceivedCommand(int(row[0]), str(row[1]), tuple(row[2]), tuple(float(v) for v in row[3]), float(row[4]))
            for row in self._call("commandLog", bool(clear))
        ]

    def set_joint_temperature(self, joint: str, temperature_c: float, state: int) -> None:
        """What ALMemory reports for ``joint``'s temperature [deg C] and state (0..3)."""
        self._call("setJointTemperature", joint, float(temperature_c), int(state))

    def simulate_fall(self) -> None:
        """Trigger the emulated fall manager."""
        self._call("simulateFall")

    def tip_over(self, rate_rad_s: float, axis: str = "pitch") -> None:
        """Make the emulated robot topple about its stance sole's edge at ``rate_rad_s``
        ("pitch": forward; "roll": sideways, outward)."""
        self._call("tipOver", float(rate_rad_s), str(axis))

    def set_reply_delay(self, delay_s: float) -> None:
        """Delay every ALMotion, ALMemory and DCM reply by ``delay_s`` [s] (0 ends it)."""
        self._call("setReplyDelay", float(delay_s))

    def delay_next_replies(self, delay_s: float, count: int = 1) -> None:
        """Delay only the next ``count`` ALMotion, ALMemory and DCM replies by ``delay_s`` [s]."""
        self._call("delayNextReplies", float(delay_s), int(count))

    def stall(self, duration_s: float) -> None:
        """The link stops answering for ``duration_s`` [s]: every ALMotion, ALMemory and DCM
        reply waits until then."""
        self._call("stall", float(duration_s))

    def reset_world(self) -> None:
        """Put the emulated robot back to its start, as when the last client leaves."""
        self._call("resetWorld")

    def stiffnesses(self) -> list[float]:
        """The emulated joints' stiffness, in the backing robot's joint order."""
        return [float(v) for v in self._call("stiffnesses")]

    def close(self) -> None:
        """Close the session. Idempotent."""
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self) -> FakeNaoqiControl:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
