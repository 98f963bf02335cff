"""One MAVLink endpoint: transport + per-datagram parsing + signing + authenticated peers.

What a received frame must pass before anyone sees it: it parses on its own (framing.py), its CRC
and length are right, it is a known message, and, when a signing key is set, its signature and
timestamp verify (signing.py). Only then may it change link state: be returned by `poll`, refresh a
peer's address, move the signing clock. A refused frame is counted and has no other effect, so a
forger cannot redirect our replies, feign a heartbeat or lock the legitimate peer out.

Replies: on `udpin` they go to the peers that sent accepted frames within `peer_timeout`; on
`udpout` and serial to the configured remote.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import NamedTuple

from groundstation.vehicle.mavlink import dialect
from groundstation.vehicle.mavlink.framing import DatagramParser, Frame, StreamParser
from groundstation.vehicle.mavlink.signing import Verdict, Verifier
from groundstation.vehicle.mavlink.transport import Address, Endpoint, SerialTransport, UdpTransport, open_transport

MAX_BATCH_BYTES = 1400  # keep batched datagrams under a typical MTU
MAX_PEERS = 8


class Received(NamedTuple):
    msg: dialect.MAVLink_message
    addr: Address
    t: float  # time.monotonic() at reception
    signed: bool  # True when a signing key is set and the frame verified


@dataclass
class LinkCounters:
    accepted: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale: int = 0
    sent_frames: int = 0
    sent_datagrams: int = 0


class MavLink:
    """A MAVLink 2 endpoint speaking as (system_id, component_id).

    Thread safety: `poll` from one thread; `send`/`encoder` from any thread.
    """

    def __init__(
        self,
        endpoint: Endpoint | str,
        *,
        system_id: int,
        component_id: int,
        key: bytes | None = None,
        link_id: int = 0,
        peer_timeout: float = 10.0,
    ) -> None:
        self.transport: UdpTransport | SerialTransport = open_transport(endpoint)
        self.endpoint = self.transport.endpoint
        self.parser = DatagramParser() if self.transport.datagram else StreamParser()
        self.counters = LinkCounters()
        self.peer_timeout = peer_timeout
        self._peers: dict[Address, float] = {}
        self._lock = threading.Lock()
        self.mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.verifier: Verifier | None = None
        if key is not None:
            self.verifier = Verifier(key)
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = self.verifier.local_timestamp()

    # -- receiving ----------------------------------------------------------------------------
    def poll(self, timeout: float = 0.0) -> list[Received]:
        """Accepted messages that arrived within `timeout` seconds (all that are queued)."""
        out: list[Received] = []
        for data, addr in self.transport.receive(timeout):
            if isinstance(self.parser, DatagramParser):
                frames = self.parser.parse(data)
            else:
                frames = self.parser.feed(data)
            now = time.monotonic()
            for fr in frames:
                if self._admit(fr):
                    self._touch_peer(addr, now)
                    out.append(Received(fr.msg, addr, now, self.verifier is not None))
        return out

    def _admit(self, fr: Frame) -> bool:
        c = self.counters
        if self.verifier is not None:
            verdict = self.verifier.check(fr.raw)
            if verdict is not Verdict.OK:
                if verdict is Verdict.UNSIGNED:
                    c.unsigned += 1
                elif verdict is Verdict.BAD_SIGNATURE:
                    c.bad_signature += 1
                elif verdict is Verdict.REPLAY:
                    c.replayed += 1
                else:
                    c.stale += 1
                return False
        c.accepted += 1
        return True

    def _touch_peer(self, addr: Address, now: float) -> None:
        if self.transport.remote is not None:
            return  # fixed remote (udpout, serial)
        with self._lock:
            self._peers[addr] = now
            if len(self._peers) > MAX_PEERS:
                oldest = min(self._peers, key=self._peers.__getitem__)
                del self._peers[oldest]

    def peers(self) -> list[Address]:
        """Where `send` goes right now."""
        if self.transport.remote is not None:
            return [self.transport.remote]
        now = time.monotonic()
        with self._lock:
            for a in [a for a, t in self._peers.items() if now - t > self.peer_timeout]:
                del self._peers[a]
            return list(self._peers)

    # -- sending --------------------------------------------------------------------------------
    def pack(self, *msgs: dialect.MAVLink_message) -> list[bytes]:
        """Encode (and sign) messages into datagram-sized byte batches."""
        batches: list[bytes] = []
        cur = bytearray()
        with self._lock:
            if self.verifier is not None:
                self.mav.signing.timestamp = max(self.mav.signing.timestamp, self.verifier.local_timestamp())
            for m in msgs:
                buf = m.pack(self.mav)
                self.mav.seq = (self.mav.seq + 1) % 256
                if cur and len(cur) + len(buf) > MAX_BATCH_BYTES:
                    batches.append(bytes(cur))
                    cur = bytearray()
                cur += buf
            self.counters.sent_frames += len(msgs)
        if cur:
            batches.append(bytes(cur))
        return batches

    def send(self, *msgs: dialect.MAVLink_message, to: Address | None = None) -> None:
        """Send messages, batched into as few datagrams as fit, to `to` or to every peer."""
        if not msgs:
            return
        targets = [to] if to is not None else self.peers()
        if not targets:
            return
        for data in self.pack(*msgs):
            for addr in targets:
                self.transport.send(data, addr)
                self.counters.sent_datagrams += 1

    def send_raw(self, data: bytes, to: Address | None = None) -> None:
        for addr in [to] if to is not None else self.peers():
            self.transport.send(data, addr)

    # -- bookkeeping ------------------------------------------------------------------------------
    def stats(self) -> dict[str, int]:
        p, c, t = self.parser.stats, self.counters, self.transport
        return {
            "chunks": p.chunks, "frames": p.frames, "malformed": p.malformed,
            "garbage_bytes": p.garbage_bytes, "unknown": p.unknown, "accepted": c.accepted,
            "unsigned": c.unsigned, "bad_signature": c.bad_signature, "replayed": c.replayed,
            "stale": c.stale, "foreign": t.foreign_dropped, "sent_frames": c.sent_frames,
            "sent_datagrams": c.sent_datagrams, "send_errors": t.send_errors,
        }

    def close(self) -> None:
        self.transport.close()
