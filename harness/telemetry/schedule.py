"""Scheduling on absolute times: message intervals on fixed grids of run time, and pacing of
run time against a wall clock.

Nothing here sleeps "for a period": every deadline is computed from the start
(``wall0 + (t - t0) / speed``), so oversleeping, slow sends or a busy machine delay single
messages but never accumulate into drift. The clock and the wait function are injected, so
the scheduler is tested on a fake clock.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable

EPS_S = 1e-9


#: the default link budget, bytes/s per link. Measured with MAVProxy 1.8 (`watch
#: GLOBAL_POSITION_INT`) on a 2-core machine at load 6: it lost 71% of the positions at
#: `--speed max` unthrottled (~230 kB/s), half at 146 kB/s, 3-13% at 50-73 kB/s and none
#: at 30 kB/s (twice). 30 kB/s is ~4x real time for the default streams (7.3 kB/s).
DEFAULT_LINK_BUDGET_B_S = 30_000.0
RADIO_BITS_PER_BYTE = 10  # a serial radio sends 8N1: start + 8 data + stop bits per byte


def parse_link_budget(text: str) -> float:
    """'50000' -> 50000 bytes/s per link; '57600baud' -> a serial radio at that baud rate
    (8N1: baud / 10 bytes/s). Use ``--unthrottled`` for no budget."""
    s = str(text).strip().lower()
    baud = s.endswith("baud")
    try:
        v = float(s[:-4] if baud else s)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"--link-budget {text!r}: expected bytes per second > 0 (e.g. "
                         f"50000) or a radio's baud rate (e.g. 57600baud)")
    return v / RADIO_BITS_PER_BYTE if baud else v


class LinkBudget:
    """At most ``bytes_per_s`` on any link, averaged from the start: the next event may go
    out once ``wall0 + bytes_sent / bytes_per_s`` is reached (an absolute deadline again,
    so slow sends never accumulate into a lower rate). One event's frames go out together,
    so a link runs ahead of the budget by at most one event's bytes."""

    def __init__(self, bytes_per_s: float, clock: Callable[[], float] = time.monotonic):
        if not (math.isfinite(bytes_per_s) and bytes_per_s > 0):
            raise ValueError(f"link budget must be > 0 bytes/s, got {bytes_per_s!r}")
        self.bytes_per_s, self.clock = float(bytes_per_s), clock
        self._wall0 = None
        self._bytes0 = 0
        self.waited_s = 0.0

    def start(self, bytes_sent: int = 0) -> None:
        self._wall0, self._bytes0 = self.clock(), bytes_sent

    def ready_at(self, bytes_sent: int) -> float:
        if self._wall0 is None:
            raise RuntimeError("LinkBudget.start() first")
        return self._wall0 + (bytes_sent - self._bytes0) / self.bytes_per_s

    def wait(self, bytes_sent: int, wait: Callable[[float], object]) -> None:
        """Return once the link may send again (calling ``wait(remaining_s)``)."""
        target = self.ready_at(bytes_sent)
        t_in = self.clock()
        while True:
            remaining = target - self.clock()
            if remaining <= 0:
                break
            wait(remaining)
        self.waited_s += max(self.clock() - t_in, 0.0)


def parse_speed(text: str) -> float | None:
    """'1', '10', '2.5' -> that factor of real time; 'max' -> None (as fast as possible)."""
    s = str(text).strip().lower()
    if s == "max":
        return None
    try:
        v = float(s)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"--speed {text!r}: expected a positive factor of real time "
                         f"(1 = real time, 10) or 'max' (as fast as possible)")
    return v


class RateSchedule:
    """Per-stream intervals (run-time seconds; None = disabled), each on an absolute grid
    ``t0 + k * interval`` from the start of the timeline, so a stream at 20 Hz always goes
    out at whole multiples of 50 ms of run time. A stream that falls behind skips the missed
    slots rather than bursting to catch up."""

    def __init__(self, intervals_s: dict[str, float | None], t0: float = 0.0):
        self._order: list[str] = []
        self._iv: dict[str, float | None] = {}
        self._k: dict[str, int] = {}
        self.t0 = t0
        for name, iv in intervals_s.items():
            self.set_interval(name, iv, t0)

    def names(self) -> list[str]:
        return list(self._order)

    def interval(self, name: str) -> float | None:
        return self._iv[name]

    def set_interval(self, name: str, interval_s: float | None, t_now: float) -> None:
        """Change a stream's interval; it next goes out at the first slot of its new grid at
        or after ``t_now``."""
        if interval_s is not None and not (math.isfinite(interval_s) and interval_s > 0):
            raise ValueError(f"{name}: interval must be > 0 s or None, got {interval_s!r}")
        if name not in self._iv:
            self._order.append(name)
        self._iv[name] = interval_s
        self._k[name] = 0 if interval_s is None else max(
            int(math.ceil((t_now - self.t0 - EPS_S) / interval_s)), 0)

    def restart(self, t0: float) -> None:
        """Re-anchor every grid at ``t0`` (the start of the timeline)."""
        self.t0 = t0
        for name in self._order:
            self._k[name] = 0

    def next_time(self, name: str) -> float:
        iv = self._iv[name]
        return math.inf if iv is None else self.t0 + self._k[name] * iv

    def next_due(self) -> float:
        return min((self.next_time(n) for n in self._order), default=math.inf)

    def pop_due(self, t: float) -> list[str]:
        """Streams due at or before ``t`` (in table order); each advances past ``t``."""
        due = []
        for name in self._order:
            iv = self._iv[name]
            if iv is None or self.next_time(name) > t + EPS_S:
                continue
            due.append(name)
            self._k[name] = int(math.floor((t + EPS_S - self.t0) / iv)) + 1
        return due


class Pacer:
    """Maps run time to wall time: ``wall(t) = wall0 + (t - t0) / speed``.

    ``wait_until(t)`` returns once the wall clock has reached ``wall(t)``, calling
    ``wait(remaining_s)`` (which may return early, e.g. to serve a ground station request)
    as often as needed. ``speed=None`` never waits. ``clock`` must be monotonic."""

    def __init__(self, speed: float | None, clock: Callable[[], float] = time.monotonic,
                 wait: Callable[[float], object] = time.sleep):
        self.speed, self.clock, self.wait = speed, clock, wait
        self._wall0 = self._t0 = None
        self.max_late_s = 0.0
        self.max_late_at_s = None  # the run time of the latest event
        self.sum_late_s = 0.0
        self.n = 0

    def start(self, t0: float) -> None:
        self._wall0, self._t0 = self.clock(), t0

    def wall_at(self, t: float) -> float:
        if self._wall0 is None:
            raise RuntimeError("Pacer.start() first")
        if self.speed is None:
            return self._wall0
        return self._wall0 + (t - self._t0) / self.speed

    def wait_until(self, t: float) -> float:
        """Block until wall(t); return how late we are then (s, >= 0)."""
        target = self.wall_at(t)
        if self.speed is not None:
            while True:
                remaining = target - self.clock()
                if remaining <= 0:
                    break
                self.wait(remaining)
        late = max(self.clock() - target, 0.0) if self.speed is not None else 0.0
        if late > self.max_late_s:
            self.max_late_s, self.max_late_at_s = late, t
        self.sum_late_s += late
        self.n += 1
        return late

    def elapsed_s(self) -> float:
        return self.clock() - self._wall0 if self._wall0 is not None else 0.0


def events(schedule: RateSchedule, extra: Iterable[float], t_end: float) -> Iterable[float]:
    """The event times up to ``t_end`` of a schedule plus a sorted stream of extra times
    (a helper for tests and dry runs; the driver interleaves the same way)."""
    extra = iter(extra)
    nxt = next(extra, math.inf)
    while True:
        t = min(schedule.next_due(), nxt)
        if t > t_end + EPS_S:
            return
        yield t
        schedule.pop_due(t)
        while nxt <= t + EPS_S:
            nxt = next(extra, math.inf)
