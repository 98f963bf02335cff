"""What the replayer republishes, without a bus: a recorded sample on a contract key is decoded and validated
like any bus payload (also one the recorder kept verbatim because it was no canonical contract message), and
only telemetry on a key outside the contract goes out as recorded bytes."""

from __future__ import annotations

import math

import msgspec
import pytest

from groundstation.infra import protocol as P
from groundstation.offline.recording import encode_for_storage
from groundstation.offline.recording.reader import RecordedMessage
from groundstation.offline.recording.replay import _retarget

T0 = 1_700_000_000_000_000_000
TOPIC = "boxfish/u1/tel/state"


def _recorded(topic: str, payload: bytes) -> RecordedMessage:
    st = encode_for_storage(topic, payload)  # what the recorder writes
    return RecordedMessage(topic, st.encoding, T0, T0, 0, st.data)


def _state(roll: float) -> P.State:
    return P.State(vid="u1", source="sim", seq=1, t=0.02, stamp_ns=T0, mode="roll_hold", roll=roll, pitch=0.0,
                   yaw=0.0, p=0.1, q=0.2, r=0.3, u=0.25)


def test_an_invalid_state_kept_verbatim_is_refused_not_sent_raw() -> None:
    m = _recorded(TOPIC, P.encode(_state(math.inf), check=False))
    assert m.encoding == "msgpack" and m.message() is None  # stored verbatim, no JSON message to read back
    with pytest.raises(P.ProtocolError, match="roll"):
        _retarget(m, {"u1": "u1"})


def test_a_valid_but_non_canonical_state_is_decoded_and_sent_as_a_message() -> None:
    m = _recorded(TOPIC, P.encode(_state(1), check=False))  # an int where the contract has a float
    assert m.encoding == "msgpack"
    topic, msg = _retarget(m, {"u1": "r9"})
    assert topic == "boxfish/r9/tel/state" and isinstance(msg, P.State)
    assert msg.roll == 1.0 and msg.source == "replay" and msg.vid == "r9"
    P.validate(msg)


def test_a_canonical_state_is_replayed_as_the_replay_source() -> None:
    topic, msg = _retarget(_recorded(TOPIC, P.encode(_state(0.5))), {"u1": "u1"})
    assert topic == TOPIC and isinstance(msg, P.State) and msg.source == "replay" and msg.roll == 0.5


def test_telemetry_outside_the_contract_goes_out_as_recorded() -> None:
    payload = msgspec.msgpack.encode({"hello": [1, 2.5]})
    topic, out = _retarget(_recorded("boxfish/u1/tel/custom", payload), {"u1": "r9"})
    assert topic == "boxfish/r9/tel/custom" and out == payload
