"""Byte transports for MAVLink: UDP (one datagram at a time) and serial.

Endpoint strings follow mavutil's spelling where it is sound:
- `udpin:HOST:PORT`  listen on HOST:PORT; replies go to peers the link has authenticated (link.py),
  never to every address that ever sent a datagram;
- `udpout:HOST:PORT` send to HOST:PORT from an ephemeral port; datagrams from any other address
  are dropped (counted), so only the configured peer can talk to us;
- `serial:DEVICE[:BAUD]` or `DEVICE[,BAUD]` (e.g. `/dev/ttyUSB0,57600`), default 57600 baud.
"""

from __future__ import annotations

import select
import socket
from dataclasses import dataclass

Address = tuple[str, int] | str  # UDP (host, port), or the serial device path
MAX_DATAGRAM = 65535
DEFAULT_BAUD = 57600


@dataclass(frozen=True)
class Endpoint:
    kind: str  # "udpin" | "udpout" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(text: str) -> Endpoint:
    """Parse an endpoint string (see the module docstring); ValueError with the accepted forms."""
    kind, sep, rest = text.partition(":")
    if sep and kind in ("udpin", "udpout", "udp"):
        host, sep2, port = rest.rpartition(":")
        if not sep2 or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ValueError(f"bad UDP endpoint {text!r}: use udpin:HOST:PORT or udpout:HOST:PORT")
        if kind == "udpout" and int(port) == 0:
            raise ValueError(f"udpout needs a port: {text!r}")
        return Endpoint("udpin" if kind == "udp" else kind, host=host or "127.0.0.1", port=int(port))
    if sep and kind == "serial":
        device, sep2, baud = rest.rpartition(":")
        if not sep2 or not baud.isdigit():
            device, baud = rest, str(DEFAULT_BAUD)
        return Endpoint("serial", device=device, baud=int(baud))
    if text.startswith("/dev/") or text.upper().startswith("COM"):
        device, _, baud = text.partition(",")
        return Endpoint("serial", device=device, baud=int(baud) if baud.isdigit() else DEFAULT_BAUD)
    raise ValueError(f"bad MAVLink endpoint {text!r}: use udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE[:BAUD]")


def _resolve(host: str, port: int) -> tuple[str, int]:
    info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    addr = info[0][4]
    return str(addr[0]), int(addr[1])


def _source_address_for(remote: tuple[str, int]) -> str:
    """The local address the kernel routes `remote` from (127.0.0.1 for a loopback peer): udpout
    binds only that interface, never every one."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.connect(remote)  # UDP connect sends nothing; it only picks the route
        return str(probe.getsockname()[0])


class UdpTransport:
    """A UDP socket; `receive` returns whole datagrams, drained up to a bound per call."""

    datagram = True

    def __init__(self, ep: Endpoint, max_batch: int = 256) -> None:
        self.endpoint = ep
        self._max_batch = max_batch
        self.foreign_dropped = 0  # udpout: datagrams from an address other than the peer
        self.send_errors = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if ep.kind == "udpin":
            self.sock.bind(_resolve(ep.host, ep.port))
            self.remote: tuple[str, int] | None = None
        else:
            self.remote = _resolve(ep.host, ep.port)
            self.sock.bind((_source_address_for(self.remote), 0))
        self.sock.setblocking(False)

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self, timeout: float) -> list[tuple[bytes, Address]]:
        out: list[tuple[bytes, Address]] = []
        if timeout > 0:
            ready, _, _ = select.select([self.sock], [], [], timeout)
            if not ready:
                return out
        for _ in range(self._max_batch):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            peer = (str(addr[0]), int(addr[1]))
            if self.remote is not None and peer != self.remote:
                self.foreign_dropped += 1
                continue
            out.append((data, peer))
        return out

    def send(self, data: bytes, addr: Address) -> None:
        try:
            self.sock.sendto(data, addr)
        except OSError:  # peer gone (ICMP unreachable) or buffer full: UDP is lossy anyway
            self.send_errors += 1

    def close(self) -> None:
        self.sock.close()


class SerialTransport:
    """A serial port through pyserial; chunks are whatever bytes have arrived."""

    datagram = False

    def __init__(self, ep: Endpoint) -> None:
        import serial  # pyserial, only needed for serial links

        self.endpoint = ep
        self.remote = ep.device
        self.send_errors = 0
        self.foreign_dropped = 0
        self.port = serial.Serial(ep.device, ep.baud, timeout=0, write_timeout=0.5)

    def fileno(self) -> int:
        return int(self.port.fileno())

    def receive(self, timeout: float) -> list[tuple[bytes, Address]]:
        if timeout > 0:
            ready, _, _ = select.select([self.port.fileno()], [], [], timeout)
            if not ready:
                return []
        data = self.port.read(self.port.in_waiting or 1)
        return [(bytes(data), self.endpoint.device)] if data else []

    def send(self, data: bytes, addr: Address) -> None:
        try:
            self.port.write(data)
        except Exception:  # serial.SerialTimeoutException / OSError: count, the link layer copes
            self.send_errors += 1

    def close(self) -> None:
        self.port.close()


def open_transport(ep: Endpoint | str) -> UdpTransport | SerialTransport:
    if isinstance(ep, str):
        ep = parse_endpoint(ep)
    if ep.kind == "serial":
        return SerialTransport(ep)
    return UdpTransport(ep)
