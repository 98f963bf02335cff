"""Same-origin websocket guard: the policy, and a real viser server refusing raw foreign handshakes."""

from __future__ import annotations

import socket

import pytest
import viser
from websockets.datastructures import Headers

from groundstation.ground.ui.origin_guard import OriginGuard, make_server
from tests.support.ports import free_port


def H(**kw: str) -> Headers:
    return Headers({k.replace("_", "-"): v for k, v in kw.items()})


WS = {"Upgrade": "websocket"}


def test_same_origin_websocket_is_accepted():
    g = OriginGuard("127.0.0.1")
    assert g.refusal(H(Host="127.0.0.1:8080", Origin="http://127.0.0.1:8080", **WS)) is None
    assert g.refusal(H(Host="localhost:8080", Origin="http://localhost:8080", **WS)) is None
    assert g.refusal(H(Host="[::1]:8080", Origin="http://[::1]:8080", **WS)) is None


@pytest.mark.parametrize("origin", [
    "http://evil.example", "http://127.0.0.1:8081", "http://localhost:8080", "null", "file://", "chrome-extension://x",
])
def test_foreign_origins_are_refused(origin: str):
    g = OriginGuard("127.0.0.1")
    assert g.refusal(H(Host="127.0.0.1:8080", Origin=origin, **WS)) is not None


def test_missing_origin_and_rebinding_hosts_are_refused():
    g = OriginGuard("127.0.0.1")
    assert "Origin" in g.refusal(H(Host="127.0.0.1:8080", **WS))
    # DNS rebinding: an attacker's name resolving to 127.0.0.1 is consistent, but not this dashboard.
    assert "host" in g.refusal(H(Host="evil.example:8080", Origin="http://evil.example:8080", **WS))
    assert g.refusal(H(Host="evil.example:8080")) is not None  # plain HTTP too (page content)
    assert g.refusal(H(Host="127.0.0.1:8080")) is None


def test_repeated_headers_are_refused():
    g = OriginGuard("127.0.0.1")
    h = Headers([("Host", "127.0.0.1:8080"), ("Origin", "http://127.0.0.1:8080"),
                 ("Origin", "http://evil.example"), ("Upgrade", "websocket")])
    assert "repeated" in g.refusal(h)


def test_lan_binding_accepts_ip_literals_and_named_hosts_only_when_allowed():
    g = OriginGuard("0.0.0.0", allowed_hosts=("fishlab.local",))
    assert g.refusal(H(Host="192.168.1.20:8080", Origin="http://192.168.1.20:8080", **WS)) is None
    assert g.refusal(H(Host="fishlab.local:8080", Origin="http://fishlab.local:8080", **WS)) is None
    assert g.refusal(H(Host="other.local:8080", Origin="http://other.local:8080", **WS)) is not None
    assert OriginGuard("127.0.0.1").refusal(H(Host="192.168.1.20:8080")) is not None


def raw_handshake(port: int, host: str, origin: str | None) -> bytes:
    """A hand-written websocket upgrade (so Host and Origin are exactly what a browser would send)."""
    lines = ["GET / HTTP/1.1", f"Host: {host}", "Upgrade: websocket", "Connection: Upgrade",
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13",
             f"Sec-WebSocket-Protocol: viser-v{viser.__version__}"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
        c.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        return c.recv(4096).split(b"\r\n", 1)[0]


def http_get(port: int, host: str) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
        c.sendall(f"GET / HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n".encode())
        return c.recv(64).split(b"\r\n", 1)[0]


@pytest.fixture(scope="module")
def server():
    s = make_server("127.0.0.1", free_port(), verbose=False)
    try:
        yield s
    finally:
        s.stop()


def test_real_server_refuses_foreign_origin_and_accepts_its_own(server):
    port = server.get_port()
    own = f"127.0.0.1:{port}"
    before = server.origin_guard.refused
    assert b"101" in raw_handshake(port, own, f"http://{own}")
    assert b"403" in raw_handshake(port, own, "http://evil.example")
    assert b"403" in raw_handshake(port, own, None)
    assert b"403" in raw_handshake(port, f"evil.example:{port}", f"http://evil.example:{port}")
    assert server.origin_guard.refused == before + 3
    assert b"200" in http_get(port, own)
    assert b"403" in http_get(port, f"rebind.example:{port}")


def test_share_url_requests_are_not_served(server):
    from viser import _messages

    handlers = server._websock_server._incoming_handlers
    assert _messages.ShareUrlRequest not in handlers and _messages.ShareUrlDisconnect not in handlers
