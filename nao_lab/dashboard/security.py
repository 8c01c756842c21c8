"""Who may talk to the dashboard, and which files it may serve.

The dashboard can stop a robot and shows the lab's camera, so every request passes
:class:`RequestGuard`:

* **Bind.** On a loopback address only this machine reaches the server. Any other address
  (``0.0.0.0``, a LAN address, a host name) needs a token; :func:`check_bind` refuses to build
  or start a server without one.
* **Token.** On a non-loopback bind *every* request (pages, static files, the API, the
  WebSocket) carries the token: 401 without it, 403 with a wrong one, compared in constant
  time (:func:`hmac.compare_digest`). It travels as ``Authorization: Bearer <token>``,
  ``X-Nao-Lab-Token: <token>``, a ``?token=<token>`` query parameter (the URL an operator
  opens) or the cookie the server sets on an answer to a request with the query parameter
  (:func:`token_cookie_name`; HttpOnly, SameSite=Strict), so that the page's own scripts,
  styles and WebSocket need nothing more. On a loopback bind a token, when set, guards the
  state-changing requests only (the e-stop, any POST, PUT, PATCH or DELETE): reading needs
  none there, this machine's users could read the trial's log anyway.
* **Origin.** A browser tells where a request comes from. A state-changing request or a
  WebSocket whose ``Origin`` is another site than the ``Host`` it was sent to is refused with
  403 on every bind, loopback included: a page on the web must not press the e-stop or read
  the camera through a browser on the lab's machine.
* **Host.** The ``Host`` header must name this server, else 400, on every bind: this closes
  DNS rebinding, where a foreign name resolves to the dashboard's address and the browser
  takes the dashboard for that site's own. Loopback names (``localhost``, ``127.x.y.z``,
  ``::1``) are always accepted, and the bind address; off loopback also the machine's names
  (:func:`socket.gethostname`, its fully qualified name and ``<name>.local``) and, on a
  wildcard bind (``0.0.0.0``, ``::``), any address literal (a rebinding needs a name).

Trial files are served from the trials directory only: :func:`trial_file` accepts plain names
(:data:`TRIAL_NAME_PATTERN`) that, with symbolic links followed, stay inside it.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import re
import socket
from collections.abc import Awaitable, Callable, MutableMapping
from http.cookies import CookieError, SimpleCookie
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from nao_lab.errors import ConfigError

#: A trial's name: the log's file name without ``.mcap`` (with it also accepted). No path
#: separator, no leading dot, so no ``..`` and no absolute path can get through.
TRIAL_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,199}")
#: Methods that only read.
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Header that carries the token for clients that cannot set ``Authorization``.
TOKEN_HEADER = "x-nao-lab-token"
#: Query parameter that carries the token in a URL an operator opens.
TOKEN_PARAMETER = "token"
#: Shortest token accepted on a non-loopback bind [characters].
MIN_TOKEN_LENGTH = 8

_DEFAULT_PORTS = {"http": 80, "ws": 80, "https": 443, "wss": 443}
_WILDCARD_HOSTS = frozenset({"0.0.0.0", "::", ""})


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
        raise ConfigError("the dashboard host must be an address such as 127.0.0.1", field="--host")
    if token is not None and (not isinstance(token, str) or not token or token != token.strip()):
        raise ConfigError("the dashboard token must be a non-empty string without surrounding spaces", field="--token")
    if is_loopback_host(host):
        return
    hint = 'make one with: python -c "import secrets; print(secrets.token_urlsafe())"'
    if token is None:
        raise ConfigError(
            f"the dashboard on {host} would be reachable from the network, and its e-stop with it: give a token (--token) or bind to 127.0.0.1; {hint}",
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


def token_cookie_name(port: int) -> str:
    """The token cookie's name for the server on ``port``: cookies are shared by every port of a
    host, and two dashboards on one machine must not overwrite each other's."""
    return f"nao_lab_token_{int(port)}"


def _bearer_or_header_token(headers: dict[str, str]) -> str | None:
    authorization = headers.get("authorization", "")
    scheme, _, value = authorization.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    token = headers.get(TOKEN_HEADER, "").strip()
    return token or None


def _query_token(scope: MutableMapping[str, Any]) -> str | None:
    values = parse_qs(scope.get("query_string", b"").decode("latin-1")).get(TOKEN_PARAMETER)
    return values[0] if values else None


def _cookie_token(headers: dict[str, str], name: str) -> str | None:
    cookies: SimpleCookie = SimpleCookie()
    try:
        cookies.load(headers.get("cookie", ""))
    except CookieError:
        return None
    morsel = cookies.get(name)
    return morsel.value if morsel is not None else None


def _machine_names() -> frozenset[str]:
    """The names this machine answers to on the network (lower case)."""
    names = {socket.gethostname(), socket.getfqdn()}
    names |= {f"{name.split('.')[0]}.local" for name in set(names) if name}
    return frozenset(name.lower() for name in names if name)


class RequestGuard:
    """ASGI middleware that applies the Host, Origin and token rules to every request.

    It is plain ASGI, not Starlette's ``BaseHTTPMiddleware``, so that it sees WebSocket
    handshakes too and does not buffer streamed answers.

    Args:
        app: The application it guards.
        bind_host: The address the server listens on.
        token: The token requests must carry (see the module's docstring), or None (loopback only).
    """

    def __init__(self, app: Callable[..., Awaitable[None]], bind_host: str, token: str | None):
        check_bind(bind_host, token)
        self.app = app
        self.loopback = is_loopback_host(bind_host)
        self.bind_host = bind_host.strip().strip("[]").lower()
        self._token = None if token is None else token.encode()
        self._names = frozenset({"localhost", self.bind_host}) | (frozenset() if self.loopback else _machine_names())

    async def __call__(self, scope: MutableMapping[str, Any], receive: Callable[..., Any], send: Callable[..., Any]) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        refusal, set_cookie = self.check(scope)
        if refusal is None:
            if set_cookie is not None and scope["type"] == "http":
                send = _with_header(send, b"set-cookie", set_cookie)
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

    def check(self, scope: MutableMapping[str, Any]) -> tuple[tuple[int, str] | None, bytes | None]:
        """(the refusal or None, the Set-Cookie value that gives the browser the token, or None)."""
        headers: dict[str, str] = {}
        for key, value in scope.get("headers", ()):
            headers[key.decode("latin-1").lower()] = value.decode("latin-1")
        scheme = scope.get("scheme", "http")
        host = _split_host_port(headers.get("host", ""), _DEFAULT_PORTS.get(scheme, 80))
        if host is None or not self.names_this_server(host[0]):
            where = "localhost, 127.0.0.1 or ::1" if self.loopback else f"its address or this machine's name ({', '.join(sorted(self._names))})"
            return (400, f"the Host header must name this dashboard: {where}"), None
        changes_state = scope["type"] == "websocket" or scope.get("method", "GET").upper() not in SAFE_METHODS
        if changes_state:
            cross = self._cross_site(headers, host)
            if cross is not None:
                return (403, cross), None
        needs_token = self._token is not None and (not self.loopback or (changes_state and scope["type"] == "http"))
        if not needs_token:
            return None, None
        cookie_name = token_cookie_name(host[1] if scope.get("server") is None else scope["server"][1])
        in_url = _query_token(scope)
        given = _bearer_or_header_token(headers) or in_url or _cookie_token(headers, cookie_name)
        if given is None:
            how = "Authorization: Bearer <token>, X-Nao-Lab-Token: <token> or ?token=<token> in the URL"
            return (401, f"this request needs the dashboard token: {how}"), None
        if not hmac.compare_digest(given.encode("utf-8", "surrogateescape"), self._token):
            return (403, "wrong dashboard token"), None
        if given != in_url:
            return None, None
        # a URL an operator opened: the page's own scripts, styles and WebSocket then carry
        # the token without being told (scripts that send headers get no cookie)
        return None, f"{cookie_name}={self._token.decode()}; Path=/; HttpOnly; SameSite=Strict".encode()

    def names_this_server(self, host: str) -> bool:
        """Whether a Host header's ``host`` (lower case, without port) names this server."""
        if is_loopback_host(host) or host in self._names:
            return True
        try:
            ipaddress.ip_address(host)
        except ValueError:
            return False
        return self.bind_host in _WILDCARD_HOSTS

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


def _with_header(send: Callable[..., Any], name: bytes, value: bytes) -> Callable[..., Awaitable[None]]:
    """``send`` with one header added to the response's start."""

    async def sending(message: MutableMapping[str, Any]) -> None:
        if message["type"] == "http.response.start":
            message = dict(message, headers=[*message.get("headers", ()), (name, value)])
        await send(message)

    return sending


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
