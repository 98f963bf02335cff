"""Same-origin guard for the dashboard's websocket (viser has no Origin check of its own).

Why: the dashboard commands a real robot. Every web page the user visits could otherwise open a
websocket to http://127.0.0.1:8080 and move the fins (cross-site websocket hijacking), and a DNS
rebinding page could even make its own origin look local. So every HTTP request and websocket
upgrade is checked during the opening handshake, before viser sees it:

- the Host header must name this server: a loopback name, the address it is bound to, an IP
  literal when bound to all interfaces, or a host explicitly allowed (--allow-host);
- a websocket upgrade must carry an Origin whose host and port equal the Host header (the page's
  own origin); anything else, including a missing Origin, gets HTTP 403.

Hook: viser's infra module calls ``websockets.asyncio.server.serve(..., process_request=...)``.
We give that one module (``viser.infra._infra``) a view of the ``websockets`` package whose
``serve`` composes our check in front of viser's own ``process_request``; nothing else in the
process is affected and viser is not forked. `make_server` creates a ViserServer with a policy.
"""

from __future__ import annotations

import inspect
import ipaddress
import logging
import threading
import types
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from http import HTTPStatus
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

if TYPE_CHECKING:
    from websockets.asyncio.server import ServerConnection
    from websockets.http11 import Request, Response

    # websockets' process_request hook: an HTTP response refuses the handshake, None lets it go on
    ProcessRequest = Callable[[ServerConnection, Request], Awaitable[Response | None] | Response | None]

log = logging.getLogger(__name__)

LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain", "ip6-localhost"})


def is_all_interfaces(host: str) -> bool:
    """True for a bind address that means every interface (the unspecified IPv4/IPv6 address, or "")."""
    if not host:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_unspecified
    except ValueError:
        return False


def _split_host_port(netloc: str, default_port: int | None) -> tuple[str, int | None]:
    """'Host:port' / '[::1]:port' -> (lower-case host, port)."""
    try:
        parts = urlsplit("//" + netloc.strip())
        host = (parts.hostname or "").lower()
        port = parts.port if parts.port is not None else default_port
    except ValueError:
        return "", None
    return host, port


def _single(headers: Mapping[str, str], name: str) -> str | None:
    """The one value of a header, None if absent; a repeated header is refused (smuggling)."""
    get_all = getattr(headers, "get_all", None)
    values = list(get_all(name)) if get_all is not None else [v for v in [headers.get(name)] if v is not None]
    if len(values) > 1:
        raise ValueError(f"repeated {name} header")
    return values[0] if values else None


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def _is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class OriginGuard:
    """Policy plus counters. `refusal(headers)` returns None (accept) or the reason for a 403."""

    bind_host: str = "127.0.0.1"
    allowed_hosts: tuple[str, ...] = ()
    refused: int = 0
    accepted_ws: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def host_allowed(self, host: str) -> bool:
        host = host.lower()
        if not host:
            return False
        if _is_loopback(host) or host in (h.lower() for h in self.allowed_hosts):
            return True
        if host == self.bind_host.lower():
            return True
        # Bound to every interface: LAN users reach it by IP literal (never by a DNS name that
        # an attacker could rebind).
        return is_all_interfaces(self.bind_host) and _is_ip(host)

    def refusal(self, headers: Mapping[str, str]) -> str | None:
        try:
            host_header = _single(headers, "Host")
            origin = _single(headers, "Origin")
            upgrade = _single(headers, "Upgrade")
        except ValueError as exc:
            return str(exc)
        host_header = host_header or ""
        host, port = _split_host_port(host_header, 80)
        if not self.host_allowed(host):
            return f"host {host_header!r} is not this dashboard"
        if (upgrade or "").lower() != "websocket":
            return None
        if not origin:
            return "websocket without Origin header"
        parts = urlsplit(origin.strip())
        if parts.scheme not in ("http", "https"):
            return f"origin {origin!r} is not a web page of this dashboard"
        o_host, o_port = _split_host_port(parts.netloc, 443 if parts.scheme == "https" else 80)
        if (o_host, o_port) != (host, port):
            return f"cross-origin websocket from {origin!r} (page is http://{host_header})"
        return None

    def count(self, refused: bool) -> None:
        with self._lock:
            if refused:
                self.refused += 1
            else:
                self.accepted_ws += 1


# ---------------------------------------------------------------------------------------------
# The hook into viser's websocket server
# ---------------------------------------------------------------------------------------------

_install_lock = threading.Lock()
_construct_lock = threading.Lock()
_pending: OriginGuard | None = None
_installed = False


def _guarded_process_request(guard: OriginGuard, inner: ProcessRequest | None) -> ProcessRequest:
    def check(connection: ServerConnection, request: Request) -> Response | None:
        reason = guard.refusal(request.headers)
        is_ws = any(v.lower() == "websocket" for v in request.headers.get_all("Upgrade"))
        if reason is not None:
            guard.count(refused=True)
            log.warning("refused %s %s: %s", "websocket" if is_ws else "request", request.path, reason)
            return connection.respond(HTTPStatus.FORBIDDEN, f"Forbidden: {reason}\n")
        if is_ws:
            guard.count(refused=False)
        return None

    if inner is not None and inspect.iscoroutinefunction(inner):

        async def guarded_async(connection: ServerConnection, request: Request) -> Response | None:
            response = check(connection, request)
            return response if response is not None else await inner(connection, request)

        return guarded_async

    def guarded(connection: ServerConnection, request: Request) -> Awaitable[Response | None] | Response | None:
        response = check(connection, request)
        if response is not None or inner is None:
            return response
        return inner(connection, request)

    return guarded


class _Delegate(types.SimpleNamespace):
    """Attribute view of a module with a few names overridden."""

    def __init__(self, real: object, **overrides: object) -> None:
        super().__init__(**overrides)
        object.__setattr__(self, "_real", real)

    def __getattr__(self, name: str) -> Any:  # whatever the real module has: a dynamic view
        return getattr(object.__getattribute__(self, "_real"), name)


def install() -> None:
    """Give viser's infra module a `websockets` whose `serve` applies the pending guard (idempotent)."""
    global _installed
    with _install_lock:
        if _installed:
            return
        import websockets
        import websockets.asyncio.server as ws_server
        from viser.infra import _infra

        real_serve = ws_server.serve

        def serve(handler: Callable[[ServerConnection], Awaitable[None]], host: str | None = None,
                  port: int | None = None, *args: Any, **kwargs: Any) -> ws_server.serve:  # serve's own arguments
            guard = _pending if _pending is not None else OriginGuard(bind_host=str(host or ""))
            kwargs["process_request"] = _guarded_process_request(guard, kwargs.get("process_request"))
            return real_serve(handler, host, port, *args, **kwargs)

        server_view = _Delegate(ws_server, serve=serve)
        asyncio_view = _Delegate(websockets.asyncio, server=server_view)
        _infra.websockets = _Delegate(websockets, asyncio=asyncio_view)  # type: ignore[assignment]
        _installed = True


def make_server(host: str, port: int, guard: OriginGuard | None = None, **kwargs: Any) -> Any:
    """A `viser.ViserServer` whose websocket only accepts same-origin pages (see module doc).

    Also drops viser's share-URL handlers: the dashboard must never open a public tunnel.
    """
    import viser
    from viser import _messages

    install()
    global _pending
    guard = guard or OriginGuard(bind_host=host)
    with _construct_lock:
        _pending = guard
        try:
            server = viser.ViserServer(host=host, port=port, **kwargs)
        finally:
            _pending = None
    ws = getattr(server, "_websock_server", None)
    for msg in (getattr(_messages, "ShareUrlRequest", None), getattr(_messages, "ShareUrlDisconnect", None)):
        if ws is not None and msg is not None:
            try:
                ws.unregister_handler(msg)
            except (AssertionError, KeyError, ValueError):
                pass
    server.origin_guard = guard
    return server
