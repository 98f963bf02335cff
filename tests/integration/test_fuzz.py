"""Fuzzing the command surface: 10,000 malformed payloads on cmd/setpoint, cmd/sim and
parameter sets, sent from this process to `boxfish sim` in a child process.

Each payload is checked here to be malformed before it is sent (it fails `protocol.decode`, or names
an unknown parameter, or is out of the parameter's range), so "the rejection counter equals what was
sent" is exact. Meanwhile the sim must keep publishing tel/state at rate, without gaps, and nothing
may be acted on (no command counted, mode, speed, pause state and parameters unchanged).
"""

from __future__ import annotations

import math
import random
import time

import msgspec
import pytest
import zenoh

from groundstation.infra import protocol as P
from tests.support.bus import StateLog, client, start_sim
from tests.support.ports import free_port

VID = "fish-z"
N_TOTAL = 10_000
N_PARAM = 1_500  # parameter sets are queries (a round trip each); the rest are cmd/* samples
ENC = msgspec.msgpack.encode

JUNK_VALUES: list[object] = ["x", "", [1, 2], {"a": 1}, True, None, b"\x00\x01", -1, 2**64 - 1, [], {}]
BAD_FLOATS = [math.nan, math.inf, -math.inf]


def good_setpoint(rng: random.Random) -> dict[str, object]:
    return {"v": 1, "seq": rng.randrange(1000), "gs_id": "fuzzer", "mode": rng.choice(["roll_hold", "idle"]),
            "roll_ref": rng.uniform(-1.0, 1.0), "yaw_ref": 0.0, "sine_amp": 1.0, "sine_freq": 0.2,
            "excitation_sigma": 0.0, "ttl_s": 0.0, "stamp_ns": 1}


def good_sim(rng: random.Random) -> dict[str, object]:
    return rng.choice([{"v": 1, "action": "pause"}, {"v": 1, "action": "speed", "value": 2.0},
                       {"v": 1, "action": "kick", "value": 1.0}, {"v": 1, "action": "reset"},
                       {"v": 1, "action": "preset", "preset": "bottom_heavy"}])


def good_paramset(rng: random.Random) -> dict[str, object]:
    return {"v": 1, "value": 0.5, "gs_id": "fuzzer"}


def mutate(rng: random.Random, base: dict[str, object], out_of_range: dict[str, list[object]]) -> bytes:
    """One malformed payload derived from a well-formed map `base`."""
    kind = rng.randrange(12)
    d = dict(base)
    fields = [k for k in d if k != "v"]
    if kind == 0:  # random bytes
        return rng.randbytes(rng.randrange(0, 64))
    if kind == 1:  # wrong schema version (or none)
        if rng.random() < 0.2:
            d.pop("v")
        else:
            d["v"] = rng.choice([0, 2, 3, 99, -1, 2**31, "1", 1.0, None, True])
    elif kind == 2:  # wrong type in one field
        d[rng.choice(fields)] = rng.choice(JUNK_VALUES)
    elif kind == 3:  # NaN / inf in a float field
        floats = [k for k, v in d.items() if isinstance(v, float)] or fields
        d[rng.choice(floats)] = rng.choice(BAD_FLOATS)
    elif kind == 4:  # huge
        return ENC({**d, "gs_id": "x" * rng.randrange(P.MAX_PAYLOAD, 3 * P.MAX_PAYLOAD)})
    elif kind == 5:  # out of range / unknown enum value
        key = rng.choice(sorted(out_of_range))
        d[key] = rng.choice(out_of_range[key])
    elif kind == 6:  # unknown field
        d[rng.choice(["extra", "mode2", "V", "cmd"])] = 1
    elif kind == 7:  # truncated
        data = ENC(d)
        return data[: rng.randrange(0, len(data))]
    elif kind == 8:  # another message's payload
        return P.encode(P.State(vid="b1", source="sim", seq=1, t=0.0, stamp_ns=1, mode="idle"))
    elif kind == 9:  # deep nesting
        return b"\x91" * rng.randrange(100, 3000) + b"\x01"
    elif kind == 10:  # not a map
        return ENC(rng.choice([[1, "roll_hold", 0.1], 1, "setpoint", None, 1.5]))
    else:  # two faults at once
        d["v"] = 2
        d[rng.choice(fields)] = math.nan
    return ENC(d)


def malformed_cmds(rng: random.Random, n: int) -> list[tuple[str, bytes]]:
    sp_bad = {"mode": ["flip", "", "ROLL_HOLD", "x" * 50], "roll_ref": [2.0, -2.0, 1e300],
              "sine_freq": [-0.1, 50.0], "ttl_s": [-1.0, 1e6], "seq": [-5], "gs_id": ["bad id", "g" * 40]}
    sim_bad = {"action": ["explode", "", "RESET", "aoa2"], "value": [1e9, -1e9]}
    out = []
    for i in range(n):
        if i % 2 == 0:
            key, cls, payload = P.setpoint_key(VID), P.Setpoint, mutate(rng, good_setpoint(rng), sp_bad)
        else:
            base = good_sim(rng)
            bad = dict(sim_bad)
            if base["action"] in ("pause", "reset"):
                bad["preset"] = ["neutral"]  # preset on a non-preset action
            payload = mutate(rng, base, bad)
            key, cls = P.sim_cmd_key(VID), P.SimCommand
        if is_valid(payload, cls):
            continue  # a mutation that happens to be well formed is not sent
        out.append((key, payload))
    return out


def is_valid(payload: bytes, cls: type) -> bool:
    try:
        P.decode(payload, cls)
    except P.ProtocolError:
        return False
    return True


def malformed_param_sets(rng: random.Random, n: int, specs: dict[str, object]) -> list[tuple[str, bytes]]:
    out = []
    names = sorted(specs)
    while len(out) < n:
        r = rng.random()
        if r < 0.15:  # well-formed payload, unknown parameter
            out.append((rng.choice(["NOPE", "ROLL_KX", "A", "FAILSAFE_SS"]),
                        P.encode(P.ParamSet(value=rng.uniform(0, 1)))))
        elif r < 0.35:  # well-formed payload, out of range
            name = rng.choice(names)
            s = specs[name]
            value = rng.choice([s.maximum + 1.0 + rng.random() * 100, s.minimum - 1.0 - rng.random() * 100])
            out.append((name, ENC({"v": 1, "value": value})))
        else:
            payload = mutate(rng, good_paramset(rng), {"value": [math.nan, math.inf, "1.0"]})
            if not is_valid(payload, P.ParamSet):
                out.append((rng.choice(names), payload))
    return out


@pytest.fixture(scope="module")
def sim():
    port = free_port()
    child = start_sim(port, vid=VID)
    bus = client(port)
    log = StateLog(bus, VID)
    try:
        assert log.wait(lambda s: not s.flags & P.Flags.CALIBRATING, 30.0) is not None, child.output()
        yield child, bus, log
    finally:
        bus.close()
        child.close()


def params(bus) -> dict[str, float]:
    replies = bus.get(P.param_list_selector(VID), timeout=5.0)
    return {v.name: v.value for v in (r.decode(P.ParamValue) for r in replies)}


def test_fuzz_nothing_acted_on_everything_counted_rate_kept(sim) -> None:
    child, bus, log = sim
    specs = {v.name: v for v in (r.decode(P.ParamValue) for r in bus.get(P.param_list_selector(VID)))}
    assert len(specs) >= 10
    rng = random.Random(20240601)
    param_sets = malformed_param_sets(rng, N_PARAM, specs)
    cmds = malformed_cmds(rng, N_TOTAL - N_PARAM + 200)[: N_TOTAL - N_PARAM]
    assert len(cmds) + len(param_sets) == N_TOTAL

    params0 = params(bus)
    start = log.latest()
    assert start is not None and start.rejected == 0 and start.commands == 0

    pubs = {k: bus.publisher(k, congestion_control=zenoh.CongestionControl.BLOCK)
            for k in (P.setpoint_key(VID), P.sim_cmd_key(VID))}
    errors: list[str] = []
    w0 = time.time_ns()
    cmd_iter = iter(cmds)
    for i, (name, payload) in enumerate(param_sets):
        replies = bus.get(P.param_key(VID, name), payload=payload, timeout=10.0)
        assert len(replies) == 1 and not replies[0].ok, (name, payload[:40], replies)
        errors.append(replies[0].error or "")
        for _ in range(6 if i < len(param_sets) - 1 else len(cmds)):  # interleave the cmd/* samples
            item = next(cmd_iter, None)
            if item is None:
                break
            pubs[item[0]].put_raw(item[1])
    assert next(cmd_iter, None) is None
    w1 = time.time_ns()

    done = log.wait(lambda s: s.rejected >= N_TOTAL, 30.0)
    assert done is not None, f"rejected={log.latest().rejected} of {N_TOTAL}"  # type: ignore[union-attr]
    time.sleep(0.5)
    end = log.latest()
    assert end is not None
    assert end.rejected == N_TOTAL
    assert end.commands == 0 and end.last_cmd_from == ""
    assert end.mode == "idle" and not end.flags & (P.Flags.PAUSED | P.Flags.FAILSAFE | P.Flags.LINK_LOST)
    assert params(bus) == params0
    assert all(e for e in errors)

    # telemetry went on at rate, without gaps, at real-time speed, while it was being fuzzed; counted
    # by the publish stamps (this process is busy sending, so its arrival times lag)
    during = [s for _, s in log.snapshot() if w0 <= s.stamp_ns <= w1]
    span = (w1 - w0) * 1e-9
    rate = len(during) / span
    print(f"fuzz: {N_TOTAL} payloads in {span:.2f} s, tel/state at {rate:.1f} Hz meanwhile")
    # at least 47 Hz over the fuzz, whatever its length (a quiet machine sends it all in under a second):
    # one sample of slack for where the window's edges fall between two 20 ms states
    assert span > 0.2 and len(during) >= 47.0 * span - 1.0, (len(during), span)
    seqs = [s.seq for _, s in log.snapshot()]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    speed = (end.t - start.t) / ((end.stamp_ns - start.stamp_ns) * 1e-9)
    assert 0.8 < speed < 1.2, speed  # no "speed" command got through
    assert child.proc.poll() is None


def test_generators_produce_only_malformed_payloads() -> None:
    """The fuzz corpus check itself: every category is present and fails decoding."""
    rng = random.Random(1)
    cmds = malformed_cmds(rng, 2000)
    assert len(cmds) > 1900
    assert all(not is_valid(p, P.Setpoint if k.endswith("setpoint") else P.SimCommand) for k, p in cmds)
    sizes = [len(p) for _, p in cmds]
    assert max(sizes) > P.MAX_PAYLOAD and min(sizes) == 0
    assert is_valid(ENC(good_setpoint(rng)), P.Setpoint)  # the bases are valid: mutations make the difference
    assert is_valid(ENC(good_sim(rng)), P.SimCommand) and is_valid(ENC(good_paramset(rng)), P.ParamSet)
