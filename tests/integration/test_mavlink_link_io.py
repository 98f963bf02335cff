"""MAVLink links over real UDP sockets on loopback and a pty."""

from __future__ import annotations

import os
import socket
import time

from groundstation.vehicle.mavlink import dialect as d
from groundstation.vehicle.mavlink.framing import DatagramParser
from groundstation.vehicle.mavlink.link import MavLink
from tests.support.mavlink import encoder as _encoder
from tests.support.mavlink import frames as _frames


def _wait(link: MavLink, seconds: float, want: str | None = None) -> list:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out += link.poll(0.02)
        if want and any(r.msg.get_type() == want for r in out):
            break
    return out


def test_udpin_replies_only_to_authenticated_peers() -> None:
    key = os.urandom(32)
    server = MavLink("udpin:127.0.0.1:0", system_id=1, component_id=1, key=key)
    port = server.transport.local_address[1]
    good = MavLink(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190, key=key)
    forger = MavLink(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190, key=os.urandom(32))
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk.bind(("127.0.0.1", 0))
    try:
        forger.send(forger.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0))
        junk.sendto(os.urandom(100), ("127.0.0.1", port))
        assert _wait(server, 0.3) == []
        assert server.peers() == []
        good.send(good.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0))
        got = _wait(server, 2.0, "HEARTBEAT")
        assert [r.msg.get_type() for r in got] == ["HEARTBEAT"] and got[0].signed
        assert server.peers() == [good.transport.local_address]
        server.send(server.mav.heartbeat_encode(d.MAV_TYPE_SUBMARINE, 0, 0, 0, 0))
        assert any(r.msg.get_type() == "HEARTBEAT" for r in _wait(good, 2.0, "HEARTBEAT"))
        assert _wait(forger, 0.3) == []  # nothing was sent to the forger
        st = server.stats()
        assert st["bad_signature"] >= 1 and st["accepted"] == 1
    finally:
        for x in (server, good, forger):
            x.close()
        junk.close()


def test_udpout_drops_datagrams_from_other_addresses() -> None:
    server = MavLink("udpin:127.0.0.1:0", system_id=1, component_id=1)
    port = server.transport.local_address[1]
    client = MavLink(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190)
    stranger = MavLink(f"udpout:127.0.0.1:{client.transport.local_address[1]}", system_id=9, component_id=9)
    try:
        stranger.send(stranger.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0))
        client.send(client.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0))
        assert _wait(server, 2.0, "HEARTBEAT")
        server.send(server.mav.heartbeat_encode(d.MAV_TYPE_SUBMARINE, 0, 0, 0, 0))
        got = _wait(client, 2.0, "HEARTBEAT")
        assert {r.msg.get_srcSystem() for r in got} == {1}
        assert client.transport.foreign_dropped == 1
    finally:
        for x in (server, client, stranger):
            x.close()


def test_serial_link_over_a_pty() -> None:
    master, slave = os.openpty()
    link = MavLink(f"serial:{os.ttyname(slave)}:115200", system_id=1, component_id=1)
    try:
        frames = _frames(_encoder(sysid=255), 20)
        blob = b"".join(os.urandom(5) + f for f in frames)
        for i in range(0, len(blob), 50):
            os.write(master, blob[i : i + 50])
        got = []
        end = time.monotonic() + 3.0
        while time.monotonic() < end and len(got) < len(frames):
            got += link.poll(0.05)
        assert [(r.msg.get_type(), r.msg.get_seq()) for r in got] == [
            ("HEARTBEAT" if i % 2 == 0 else "ATTITUDE", i) for i in range(20)]
        link.send(link.mav.heartbeat_encode(d.MAV_TYPE_SUBMARINE, 0, 0, 0, 0))
        time.sleep(0.1)
        out = DatagramParser().parse(os.read(master, 1000))
        assert [f.msg.get_type() for f in out] == ["HEARTBEAT"]
    finally:
        link.close()
        os.close(master)
        os.close(slave)
