"""Who may talk to the dashboard, and which files it may serve.

The dashboard can stop a robot, so a request that changes state (the e-stop, any POST, PUT,
PATCH or DELETE) must come from someone who may do it:

* **Bind.** On a loopback address only this machine reaches the server. Any other address
  (``0.0.0.0``, a LAN address, a host name) needs a token; :func:`check_bind` refuses to build
  or start a server without one.
* **Token.** When a token is set, a state-changing request carries it as
  ``Authorization: Bearer <token>`` or ``X-Nao-Lab-Token: <token>``: 401 without it, 403 with a
  wrong one, compared in constant time (:func:`hmac.compare_digest`). Reading (GET, the
  WebSocket) needs no token.
* **Origin.** A browser tells where a request comes from. A state-changing request or a
  WebSocket whose ``Origin`` is another site than the ``Host`` it was sent to is refused with
  403 on every bind, loopback included: a page on the web must not press the e-stop or read
  the camera through a browser on the lab's machine.
* **Host.** On a loopback bind the ``Host`` header must name a loopback host (``localhost``,
  ``127.x.y.z``, ``::1``), else 400: this closes DNS rebinding, where a foreign name resolves to
  127.0.0.1 and the browser takes the dashboard for that site's own.

Trial files are served from the trials directory only: :func:`trial_file` accepts plain names
(:data:`TRIAL_NAME_PATTERN`) that, with symbolic links followed, stay inside it.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import re
from collections.abc import Awaitable, Callable, MutableMapping
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from nao_lab.errors import ConfigError

#: A trial's name: the log's file name without ``.mcap`` (with it also accepted). No path
#: separator, no leading dot, so no ``..`` and no absolute path can get through.
TRIAL_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,199}")
#: Methods that only read.
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Header that carries the token for clients that cannot set ``Authorization``.
TOKEN_HEADER = "x-nao-lab-token"
#: Shortest token accepted on a non-loopback bind [characters].
MIN_TOKEN_LENGTH = 8

_DEFAULT_PORTS = {"http": 80, "ws": 80, "https": 443, "wss": 443}


class TrialNotFound(LookupError):
    """A trial name that is not a log in the trials directory, or not a plain name.

    Attributes:
        name: The name asked for.
        reason: Why it is refused.
    """

    def __init__(self, name: str, reason: str):
        self.name = name
        self.reason = reason
        super().__init__(f"no trial '{name:.80}': {reason}")


def is_loopback_host(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``, without port) only reaches this machine."""
    host = host.strip().strip("[]").lower()
    if host == "localhost" or host.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def check_bind(host: str, token: str | None) -> None:
    """Refuse a bind that would let the network press the e-stop without a token.

    Raises:
        ConfigError: A non-loopback ``host`` without a token, or with a short one.
    """
    if not isinstance(host, str) or not host.strip():
        raise ConfigError("the dashboard host must be an address such as 127.0.0.1", field="--dashboard-host")
    if token is not None and (not isinstance(token, str) or not token or token != token.strip()):
        raise ConfigError("the dashboard token must be a non-empty string without surrounding spaces", field="--token")
    if is_loopback_host(host):
        return
    hint = "make one with: python -c \"import secrets; print(secrets.token_urlsafe())\""
    if token is None:
        raise ConfigError(
            f"the dashboard on {host} would be reachable from the network, and its e-stop with it: "
            f"give a token (--token) or bind to 127.0.0.1; {hint}",
            field="--token",
        )
    if len(token) < MIN_TOKEN_LENGTH:
        raise ConfigError(f"a token for a network bind needs at least {MIN_TOKEN_LENGTH} characters; {hint}", field="--token")


def _split_host_port(value: str, default_port: int) -> tuple[str, int] | None:
    """``host[:port]`` of a Host header (IPv6 in brackets), lower-cased; None when malformed."""
    try:
        parts = urlsplit("//" + value)
        port = parts.port
    except ValueError:
        return None
    if parts.hostname is None or parts.username is not None or parts.path:
        return None
    return parts.hostname.lower(), default_port if port is None else port


def _origin_host_port(origin: str) -> tuple[str, int] | None:
    try:
        parts = urlsplit(origin)
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in _DEFAULT_PORTS or parts.hostname is None:
        return None
    return parts.hostname.lower(), _DEFAULT_PORTS[parts.scheme] if port is None else port


def _request_token(headers: dict[str, str]) -> str | None:
    authorization = headers.get("authorization", "")
    scheme, _, value = authorization.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    token = headers.get(TOKEN_HEADER, "").strip()
    return token or None


class RequestGuard:
    """ASGI middleware that applies the Host, Origin and token rules to every request.

    It is plain ASGI, not Starlette's ``BaseHTTPMiddleware``, so that it sees WebSocket
    handshakes too and does not buffer streamed answers.

    Args:
        app: The application it guards.
        bind_host: The address the server listens on.
        token: The token state-changing requests must carry, or None (loopback only).
    """

    def __init__(self, app: Callable[..., Awaitable[None]], bind_host: str, token: str | None):
        check_bind(bind_host, token)
        self.app = app
        self.loopback = is_loopback_host(bind_host)
        self.bind_host = bind_host.strip().strip("[]").lower()
        self._token = None if token is None else token.encode()

    async def __call__(self, scope: MutableMapping[str, Any], receive: Callable[..., Any], send: Callable[..., Any]) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        refusal = self.refusal(scope)
        if refusal is None:
            await self.app(scope, receive, send)
            return
        status, detail = refusal
        if scope["type"] == "websocket":
            # closing before accepting makes the server answer the handshake with 403
            await send({"type": "websocket.close", "code": 1008, "reason": detail[:120]})
            return
        body = json.dumps({"detail": detail}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        if status == 401:
            headers.append((b"www-authenticate", b'Bearer realm="nao-lab dashboard"'))
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})

    def refusal(self, scope: MutableMapping[str, Any]) -> tuple[int, str] | None:
        """(status, why) when the request must be refused, else None."""
        headers: dict[str, str] = {}
        for key, value in scope.get("headers", ()):
            headers[key.decode("latin-1").lower()] = value.decode("latin-1")
        scheme = scope.get("scheme", "http")
        host = _split_host_port(headers.get("host", ""), _DEFAULT_PORTS.get(scheme, 80))
        if self.loopback and (host is None or not (is_loopback_host(host[0]) or host[0] == self.bind_host)):
            return 400, "the Host header must name this machine (localhost, 127.0.0.1 or ::1): the dashboard listens on loopback only"
        changes_state = scope["type"] == "websocket" or scope.get("method", "GET").upper() not in SAFE_METHODS
        if not changes_state:
            return None
        cross = self._cross_site(headers, host)
        if cross is not None:
            return 403, cross
        if scope["type"] == "http" and self._token is not None:
            given = _request_token(headers)
            if given is None:
                return 401, "this request needs the dashboard token: Authorization: Bearer <token> or X-Nao-Lab-Token: <token>"
            if not hmac.compare_digest(given.encode(), self._token):
                return 403, "wrong dashboard token"
        return None

    @staticmethod
    def _cross_site(headers: dict[str, str], host: tuple[str, int] | None) -> str | None:
        if headers.get("sec-fetch-site", "").lower() == "cross-site":
            return "cross-site request refused"
        origin = headers.get("origin")
        if origin is None:
            return None  # not a browser (curl, scripts): the token rule still applies
        if host is None:
            return "cross-site request refused: no valid Host header to compare the Origin with"
        if _origin_host_port(origin) != host:
            return f"cross-site request refused: Origin {origin[:80]!r} is not this dashboard"
        return None


def trial_file(trials_dir: Path, name: str, suffix: str = ".mcap") -> Path:
    """The resolved path of trial ``name``'s file with ``suffix``, inside ``trials_dir``.

    Args:
        trials_dir: The trials directory.
        name: The trial's name (its log's file name, with or without ``.mcap``).
        suffix: Which of its files: ``.mcap`` (the log) or ``.json`` (its summary).

    Raises:
        TrialNotFound: A name that is not plain, or whose file is missing or lies outside
            ``trials_dir`` (a symbolic link out of it).
    """
    if not isinstance(name, str) or not TRIAL_NAME_PATTERN.fullmatch(name) or ".." in name:
        raise TrialNotFound(str(name), "a trial name is a log's file name: letters, digits, '_', '.', '-'")
    stem = name.removesuffix(".mcap")
    root = trials_dir.resolve()
    try:
        path = (root / f"{stem}{suffix}").resolve()
        if not path.is_relative_to(root):
            raise TrialNotFound(name, "it lies outside the trials directory")
        if not path.is_file():
            raise TrialNotFound(name, f"no {stem}{suffix} in the trials directory")
    except (OSError, RuntimeError) as error:  # RuntimeError: a loop of symbolic links
        raise TrialNotFound(name, f"it cannot be opened ({error})") from None
    return path
