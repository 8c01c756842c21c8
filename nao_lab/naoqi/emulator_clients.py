"""The emulator's clients, seen from outside qi: who is connected to its port, and when the
last one leaves.

Clients are seen by polling the established TCP connections to the emulator's port
(``/proc/net/tcp`` and ``/proc/net/tcp6``: Linux; elsewhere nothing is seen).
"""

from __future__ import annotations

import ipaddress
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

_LOG = logging.getLogger(__name__)

#: How often the emulator looks at its clients' connections [s] (20 Hz).
CLIENT_POLL_S = 0.05

#: The connection table is read at least this often, even when no socket of the emulator
#: opened or closed [s].
CONNECTION_TABLE_PERIOD_S = 1.0


@dataclass(frozen=True)
class ConnectionEvent:
    """A client connected to or disconnected from the emulator.

    Attributes:
        kind: "connected" or "disconnected".
        address: The client's address, ``HOST:PORT`` (``[HOST]:PORT`` for IPv6).
        clients: Clients connected after the event.
        world_reset: The last client left after the world was used, and the world was reset
            to its start.
        world_kept: The last client left after the world was used, and the world was kept
            (``keep_world``).
    """

    kind: str
    address: str
    clients: int
    world_reset: bool = False
    world_kept: bool = False


def watch_clients(
    host: str,
    port: int,
    poll_s: float,
    stop: threading.Event,
    commands_seen: Callable[[], int],
    last_client_left: Callable[[int], tuple[bool, bool]],
    report: Callable[[ConnectionEvent], None],
) -> None:
    """Report every client that connects to or leaves ``host:port``, until ``stop`` is set.

    When the last client leaves, ``last_client_left(commands_seen)`` decides the world's fate,
    (world_reset, world_kept), given the count of commands when the table was read.

    Reading the kernel's connection table costs milliseconds of kernel time (it walks every
    hash bucket), which delays loopback replies on a small machine; so it is read when a
    socket of this process opened or closed (cheap to see in ``/proc/self/fd``), and at least
    every ``CONNECTION_TABLE_PERIOD_S``.
    """
    ipv6 = not _is_ipv4(host)
    known: set[str] = set()
    sockets: frozenset[str] | None = None
    read_s = -math.inf
    while not stop.wait(poll_s):
        now_sockets = _own_sockets()
        if now_sockets is not None and now_sockets == sockets and time.monotonic() - read_s < CONNECTION_TABLE_PERIOD_S:
            continue
        sockets, read_s = now_sockets, time.monotonic()
        # counted before the table is read: a client that commands the robot after this
        # was connected when the table was read, or keeps the world from being reset
        seen = commands_seen()
        clients = established_clients(port, ipv6=ipv6)
        if clients is None:
            _LOG.warning("cannot see the clients' connections (no /proc/net/tcp): the world is never reset")
            return
        for address in sorted(clients - known):
            report(ConnectionEvent("connected", address, len(clients)))
        gone = sorted(known - clients)
        known = clients
        for k, address in enumerate(gone):
            last = not clients and k == len(gone) - 1
            reset, kept = last_client_left(seen) if last else (False, False)
            report(ConnectionEvent("disconnected", address, len(clients), world_reset=reset, world_kept=kept))


def established_clients(port: int, ipv6: bool = True) -> set[str] | None:
    """The remote addresses (``HOST:PORT``) of the established TCP connections to local
    ``port``, from ``/proc/net/tcp`` (and ``/proc/net/tcp6`` with ``ipv6``); None where those
    cannot be read (not Linux)."""
    found: set[str] = set()
    readable = False
    for path in ("/proc/net/tcp", "/proc/net/tcp6") if ipv6 else ("/proc/net/tcp",):
        try:
            with open(path, encoding="ascii") as table:
                rows = table.read().splitlines()[1:]
        except OSError:
            continue
        readable = True
        for row in rows:
            fields = row.split()
            # sl, local address, remote address, state (01: ESTABLISHED), ...
            if len(fields) < 4 or fields[3] != "01":
                continue
            try:
                local_port = int(fields[1].rsplit(":", 1)[1], 16)
                if local_port != port:
                    continue
                remote_host, remote_port = fields[2].rsplit(":", 1)
                found.add(_address(remote_host, int(remote_port, 16)))
            except ValueError:
                continue
    return found if readable else None


def _own_sockets() -> frozenset[str] | None:
    """This process's open sockets (``socket:[inode]``), or None where /proc cannot tell."""
    try:
        entries = os.listdir("/proc/self/fd")
    except OSError:
        return None
    found = set()
    for entry in entries:
        try:
            target = os.readlink(f"/proc/self/fd/{entry}")
        except OSError:
            continue  # closed meanwhile
        if target.startswith("socket:"):
            found.add(target)
    return frozenset(found)


def _is_ipv4(host: str) -> bool:
    """Whether ``host`` is an IPv4 address (a server there has no IPv6 connections)."""
    try:
        return isinstance(ipaddress.ip_address(host), ipaddress.IPv4Address)
    except ValueError:
        return False


def _address(host_hex: str, port: int) -> str:
    """``HOST:PORT`` of a /proc/net/tcp address: IPv4 as one little-endian word, IPv6 as four."""
    raw = bytes.fromhex(host_hex)
    if len(raw) == 4:
        return f"{ipaddress.IPv4Address(raw[::-1])}:{port}"
    address = ipaddress.IPv6Address(b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))
    if address.ipv4_mapped is not None:
        return f"{address.ipv4_mapped}:{port}"
    return f"[{address}]:{port}"
