"""The scheduler on a fake clock: absolute deadlines, no drift over an hour."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.telemetry.schedule import Pacer, RateSchedule, events, parse_speed
from harness.telemetry.streams import StreamSet


class FakeClock:
    """Monotonic time that only moves when someone waits; every wait oversleeps by a
    random 0.2-3 ms (a real OS does), and the work between waits costs ``work_s``."""

    def __init__(self, seed: int = 0, work_s: float = 2e-4):
        self.now = 1000.0
        self.rng = np.random.default_rng(seed)
        self.work_s = work_s
        self.waits = 0

    def clock(self) -> float:
        self.now += self.work_s
        return self.now

    def sleep(self, dt: float) -> None:
        self.waits += 1
        self.now += max(dt, 0.0) + self.rng.uniform(2e-4, 3e-3)


def test_parse_speed():
    assert parse_speed("1") == 1.0 and parse_speed("10") == 10.0 and parse_speed("MAX") is None
    for bad in ("0", "-1", "fast", "nan", "inf", ""):
        with pytest.raises(ValueError, match="--speed"):
            parse_speed(bad)


def test_rate_grid_is_absolute_and_skips_missed_slots():
    s = RateSchedule({"A": 0.05, "B": 1.0, "OFF": None}, t0=0.0)
    assert s.next_due() == 0.0
    assert s.pop_due(0.0) == ["A", "B"]
    times = list(events(s, [], 1.0))
    assert len(times) == 20 and times[-1] == pytest.approx(1.0)
    assert all(abs(t - round(t / 0.05) * 0.05) < 1e-9 for t in times)  # on the grid
    s2 = RateSchedule({"A": 0.1}, t0=0.0)
    s2.pop_due(0.0)
    assert s2.pop_due(0.55) == ["A"]  # late: one send, then back on the grid
    assert s2.next_time("A") == pytest.approx(0.6)
    assert math.isinf(RateSchedule({"OFF": None}).next_due())


def test_set_interval_keeps_the_absolute_grid_and_disables():
    s = RateSchedule({"A": 1.0}, t0=0.0)
    s.pop_due(0.0)
    s.set_interval("A", 0.25, t_now=0.3)
    assert s.next_time("A") == pytest.approx(0.5)  # first slot of the 4 Hz grid after 0.3
    s.pop_due(0.5)
    assert s.next_time("A") == pytest.approx(0.75)
    s.set_interval("A", 0.25, t_now=1.0)
    assert s.next_time("A") == pytest.approx(1.0)  # on a slot: now
    s.set_interval("A", None, 1.1)
    assert math.isinf(s.next_due())
    with pytest.raises(ValueError):
        s.set_interval("A", 0.0, 0.0)


def test_one_hour_at_real_time_does_not_drift():
    """20 Hz for 3600 s at speed 1: every deadline is met within the oversleep of one wait
    (<= 3 ms + work), and the last event is at 3600 s of wall time after the first, while
    accumulating the same sleeps would drift by minutes."""
    fc = FakeClock()
    pacer = Pacer(1.0, clock=fc.clock, wait=fc.sleep)
    sched = RateSchedule({"ATTITUDE": 0.05, "HEARTBEAT": 1.0}, t0=0.0)
    pacer.start(0.0)
    wall0 = fc.now
    n = 0
    for t in events(sched, [], 3600.0):
        pacer.wait_until(t)
        n += 1
    assert n == 72001
    assert pacer.max_late_s < 4e-3
    assert abs((fc.now - wall0) - 3600.0) < 4e-3
    # the naive loop (sleep one period after each send) accumulates every oversleep
    naive = FakeClock()
    start = naive.now
    for _ in range(72000):
        naive.sleep(0.05)
    assert (naive.now - start) - 3600.0 > 60.0


def test_speed_10_and_max():
    fc = FakeClock(seed=1)
    pacer = Pacer(10.0, clock=fc.clock, wait=fc.sleep)
    pacer.start(5.0)
    wall0 = fc.now
    for t in np.arange(5.0, 605.0 + 1e-9, 0.1):
        pacer.wait_until(t)
    assert abs((fc.now - wall0) - 60.0) < 4e-3  # 600 s of run time in 60 s
    fm = FakeClock(seed=2)
    fast = Pacer(None, clock=fm.clock, wait=fm.sleep)
    fast.start(0.0)
    for t in np.arange(0.0, 3600.0, 0.01):
        fast.wait_until(t)
    assert fm.waits == 0


def test_waits_may_return_early_without_breaking_the_schedule():
    """The driver's wait serves the ground station and returns at the first datagram."""
    fc = FakeClock(seed=3)

    def early(dt):
        fc.sleep(min(dt, 0.003))
    pacer = Pacer(1.0, clock=fc.clock, wait=early)
    pacer.start(0.0)
    wall0 = fc.now
    for t in np.arange(0.0, 60.0 + 1e-9, 0.02):
        pacer.wait_until(t)
    assert abs((fc.now - wall0) - 60.0) < 4e-3 and pacer.max_late_s < 4e-3


def test_stream_rates_follow_set_message_interval():
    s = StreamSet()
    assert s.rate_hz("ATTITUDE") == 20.0 and s.gps_on_fix
    assert s.set_interval(30, 100000, t_now=1.0) == 0  # ATTITUDE at 10 Hz: ACCEPTED
    assert s.rate_hz("ATTITUDE") == pytest.approx(10.0)
    assert s.get_interval_us(30) == 100000
    assert s.set_interval(30, -1, 2.0) == 0 and s.get_interval_us(30) == -1
    assert s.set_interval(30, 0, 3.0) == 0 and s.rate_hz("ATTITUDE") == 20.0  # default
    assert s.set_interval(24, 500000, 3.0) == 0 and not s.gps_on_fix  # GPS_RAW_INT at 2 Hz
    assert s.set_interval(24, 0, 3.0) == 0 and s.gps_on_fix
    assert s.set_interval(99999, 1000, 3.0) == 2  # unknown message: DENIED
    assert s.get_interval_us(99999) == 0  # not available
