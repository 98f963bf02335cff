"""The real-time runner that `boxfish sim` and `boxfish sitl` share: its scaled clock, its simulator
commands and the clean stop of its loop thread, on a real sim.Vehicle (no timing asserts: the clock is
checked by counting the ticks it owes, turn by turn)."""

from __future__ import annotations

import threading

import pytest

from groundstation.infra import protocol
from groundstation.vehicle.runner import RealTimeRunner, wait_until_stopped
from sim.vehicle import Vehicle


def runner(turn_s: float, speed: float = 1.0) -> RealTimeRunner:
    return RealTimeRunner(Vehicle(), lambda: None, turn_s=turn_s, speed=speed)


@pytest.mark.parametrize(("turn_s", "speed", "turns", "ticks"), [
    (1 / 50, 1.0, 50, 200),    # boxfish sim: 4 IMU ticks per 20 ms turn
    (1 / 50, 0.3, 100, 120),   # 1.2 ticks per turn: the fraction is carried, none lost
    (1 / 50, 10.0, 10, 400),
    (1 / 200, 1.0, 200, 200),  # boxfish sitl: one tick per 5 ms turn, though 200 * (1/200) is inexact
    (1 / 200, 0.1, 200, 20),
])
def test_the_clock_owes_speed_times_wall_time_in_whole_ticks(turn_s: float, speed: float, turns: int,
                                                            ticks: int) -> None:
    r = runner(turn_s, speed)
    owed = [r.owed_ticks() for _ in range(turns)]
    assert sum(owed) == ticks
    assert max(owed) - min(owed) <= 1  # evenly spread


def test_pause_resume_and_speed_act_on_the_clock_the_rest_on_the_vehicle() -> None:
    r = runner(1 / 50)
    r.sim_command(protocol.SimCommand(action="pause"))
    assert r.paused and [r.owed_ticks() for _ in range(5)] == [0] * 5
    r.sim_command(protocol.SimCommand(action="resume"))
    r.sim_command(protocol.SimCommand(action="speed", value=2.0))
    assert not r.paused and r.speed == 2.0 and r.owed_ticks() == 8
    with pytest.raises(ValueError):
        r.sim_command(protocol.SimCommand(action="speed", value=20.0))
    assert r.speed == 2.0
    r.vehicle.advance(0.5)
    r.sim_command(protocol.SimCommand(action="reset"))
    assert r.vehicle.t == 0.0


def test_a_speed_outside_the_contract_is_refused() -> None:
    with pytest.raises(ValueError, match="speed must be in"):
        runner(1 / 50, speed=0.05)


def test_the_loop_thread_turns_and_stops_cleanly_and_a_failing_turn_does_not_end_it() -> None:
    turns = threading.Semaphore(0)
    calls = []

    def turn() -> None:
        calls.append(r.owed_ticks())
        turns.release()
        if len(calls) == 2:
            raise RuntimeError("one bad turn")

    r = RealTimeRunner(Vehicle(), turn, turn_s=0.005, name="test-runner")
    r.start()
    try:
        for _ in range(5):
            assert turns.acquire(timeout=30.0)
        with pytest.raises(RuntimeError):
            r.start()
    finally:
        r.stop()
    assert not r.running and r.errors >= 1
    assert all(n >= 0 for n in calls)


def test_wait_until_stopped_returns_on_the_event_or_after_the_duration() -> None:
    stop = threading.Event()
    stop.set()
    wait_until_stopped(stop)  # returns at once
    wait_until_stopped(threading.Event(), 0.0)
    wait_until_stopped(threading.Event(), 0.05)
