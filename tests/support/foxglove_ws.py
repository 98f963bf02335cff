"""A plain websocket client speaking Foxglove's `foxglove.sdk.v1` subprotocol, for tests and benchmarks.

Written from the protocol, not from the SDK: JSON text frames for the control plane (serverInfo,
advertise, subscribe, parameters, status), binary frames for data (server -> client opcode 1: subscription
id u32 LE, log time u64 LE, payload; client -> server opcode 1: client channel id u32 LE, payload). So a
test of `boxfish foxglove` checks what a Foxglove app would receive, byte for byte.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOL = "foxglove.sdk.v1"
JsonObject = dict[str, Any]  # a decoded control message: its shape is the protocol's, checked by the tests
MESSAGE_DATA = 1  # binary opcode, both directions


@dataclass
class Data:
    """One message of a subscribed channel."""

    topic: str
    log_time: int
    payload: bytes
    received: float  # time.time_ns() / 1e9 at arrival

    def json(self) -> Any:  # a message's JSON: whatever its schema says
        return json.loads(self.payload)


@dataclass
class FoxClient:
    """One connection: what the server advertised, statuses, and the data of the subscriptions."""

    ws: ClientConnection
    channels: dict[int, JsonObject] = field(default_factory=dict)  # server channel id -> advertisement
    statuses: list[JsonObject] = field(default_factory=list)
    texts: list[JsonObject] = field(default_factory=list)  # every other control message
    unadvertised: list[int] = field(default_factory=list)
    seen: dict[str, list[Data]] = field(default_factory=dict)  # every data message by topic, oldest first
    _subs: dict[int, str] = field(default_factory=dict)  # subscription id -> topic
    _next: int = 1

    @classmethod
    def open(cls, port: int, host: str = "127.0.0.1") -> FoxClient:
        ws = connect(f"ws://{host}:{port}", subprotocols=[Subprotocol(SUBPROTOCOL)], max_size=None,
                     open_timeout=30)
        return cls(ws)

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> FoxClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- receiving --------------------------------------------------------------------------------------------
    def _take(self, raw: str | bytes) -> Data | JsonObject:
        if isinstance(raw, bytes):
            if raw[0] != MESSAGE_DATA:
                return {"op": f"binary {raw[0]}"}
            sub, log_time = struct.unpack_from("<IQ", raw, 1)
            data = Data(self._subs.get(sub, "?"), log_time, raw[13:], time.time_ns() / 1e9)
            self.seen.setdefault(data.topic, []).append(data)
            return data
        msg = json.loads(raw)
        if msg.get("op") == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["id"]] = ch
        elif msg.get("op") == "unadvertise":
            for cid in msg["channelIds"]:
                self.channels.pop(cid, None)
                self.unadvertised.append(cid)
        elif msg.get("op") == "status":
            self.statuses.append(msg)
        else:
            self.texts.append(msg)
        return msg

    def pump(self, until: Callable[[Data | JsonObject], bool], timeout: float) -> Data | JsonObject | None:
        """Receive until `until(message)` holds (that message) or `timeout` s pass (None)."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            try:
                raw = self.ws.recv(timeout=left)
            except TimeoutError:
                return None
            msg = self._take(raw)
            if until(msg):
                return msg
        return None

    def topics(self) -> dict[str, JsonObject]:
        return {ch["topic"]: ch for ch in self.channels.values()}

    def wait_topics(self, topics: set[str], timeout: float) -> bool:
        self.pump(lambda _m: topics <= set(self.topics()), timeout)
        return topics <= set(self.topics())

    # -- subscribing ------------------------------------------------------------------------------------------
    def subscribe(self, topic: str) -> int:
        cid = self.topics()[topic]["id"]
        sid = self._next
        self._next += 1
        self._subs[sid] = topic
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sid, "channelId": cid}]}))
        return sid

    def next_data(self, topic: str, timeout: float) -> Data | None:
        """The next message on `topic` from now on."""
        msg = self.pump(lambda m: isinstance(m, Data) and m.topic == topic, timeout)
        return msg if isinstance(msg, Data) else None

    def any_data(self, topic: str, timeout: float) -> Data | None:
        """The first message received on `topic` (already received, or the next one)."""
        if self.seen.get(topic):
            return self.seen[topic][0]
        return self.next_data(topic, timeout)

    # -- parameters -------------------------------------------------------------------------------------------
    def _request(self, op: str, body: JsonObject, timeout: float) -> list[JsonObject] | None:
        rid = f"r{self._next}"
        self._next += 1
        self.ws.send(json.dumps({"op": op, **body, "id": rid}))
        msg = self.pump(lambda m: isinstance(m, dict) and m.get("op") == "parameterValues" and m.get("id") == rid,
                        timeout)
        return None if not isinstance(msg, dict) else list(msg["parameters"])

    def get_parameters(self, names: list[str], timeout: float = 20.0) -> list[JsonObject] | None:
        return self._request("getParameters", {"parameterNames": names}, timeout)

    def set_parameters(self, params: list[JsonObject], timeout: float = 20.0) -> list[JsonObject] | None:
        return self._request("setParameters", {"parameters": params}, timeout)

    # -- client publish ---------------------------------------------------------------------------------------
    def advertise(self, topic: str, encoding: str = "json", schema_name: str = "boxfish.Setpoint") -> int:
        cid = self._next
        self._next += 1
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": cid, "topic": topic, "encoding": encoding, "schemaName": schema_name}]}))
        return cid

    def publish(self, channel_id: int, payload: bytes) -> None:
        self.ws.send(struct.pack("<BI", MESSAGE_DATA, channel_id) + payload)
