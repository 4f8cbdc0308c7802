"""The telemetry streams: which message, at what default rate, built from which rows; the
live rate table that SET_MESSAGE_INTERVAL / REQUEST_MESSAGE act on.

Rates are in run time (at ``--speed 10`` a 20 Hz stream goes out 200 times per wall
second) and at most the navigation rate (a faster request is served at the navigation
rate). GPS_RAW_INT goes out by default at each GNSS fix delivery (the receiver's rate);
given an interval, it repeats the latest delivered fix at that interval.

Rates are **per link**: each ground station link has its own :class:`StreamSet`, so one
station's SET_MESSAGE_INTERVAL changes what that station receives and nothing else
(:class:`LinkStreams`). HEARTBEAT cannot be disabled or slowed below 1 Hz of run time (a
ground station drops a vehicle whose heartbeat stops): such a request is DENIED and such a
``--rate`` is bad input. The navigation rate (the cap) and the GNSS rate are known from the
run's settings before the run is computed, so what a station is told during boot is what is
applied afterwards.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.telemetry import messages as m
from harness.telemetry.schedule import RateSchedule
from harness.telemetry.timeline import Epoch, Timeline


@dataclass(frozen=True)
class StreamDef:
    name: str
    msg_id: int
    default_hz: float  # 0 = off by default
    param: str  # read-only parameter that reports the rate
    build: Callable[[Epoch, "StreamSet"], object]


def _hb(e, s):
    return m.heartbeat(True)


STREAMS: tuple[StreamDef, ...] = (
    StreamDef("HEARTBEAT", 0, 1.0, "RATE_HEARTBEAT", _hb),
    StreamDef("SYS_STATUS", 1, 1.0, "RATE_SYS_STATUS",
              lambda e, s: m.sys_status(e.imu, e.fix, s.comm_errors())),
    StreamDef("SYSTEM_TIME", 2, 1.0, "RATE_SYSTEM_TIME", lambda e, s: m.system_time(e.nav)),
    StreamDef("ATTITUDE", 30, 20.0, "RATE_ATTITUDE", lambda e, s: m.attitude(e.nav)),
    StreamDef("ATTITUDE_QUATERNION", 31, 20.0, "RATE_ATT_QUAT",
              lambda e, s: m.attitude_quaternion(e.nav)),
    StreamDef("GLOBAL_POSITION_INT", 33, 10.0, "RATE_GLOBAL_POS",
              lambda e, s: m.global_position_int(e.nav, e.home["alt_m"])),
    StreamDef("VFR_HUD", 74, 4.0, "RATE_VFR_HUD", lambda e, s: m.vfr_hud(e.truth)),
    StreamDef("GPS_RAW_INT", 24, 0.0, "RATE_GPS_RAW",
              lambda e, s: m.gps_raw_int(e.fix) if e.fix is not None else None),
    StreamDef("HIGHRES_IMU", 105, 50.0, "RATE_HIGHRES_IMU",
              lambda e, s: m.highres_imu(e.imu, e.truth) if e.imu is not None else None),
    StreamDef("SCALED_PRESSURE", 29, 2.0, "RATE_SCALED_PRES",
              lambda e, s: m.scaled_pressure(e.truth)),
    StreamDef("HOME_POSITION", 242, 0.2, "RATE_HOME_POS", lambda e, s: m.home_position(e.home)),
    StreamDef("SIM_STATE", 108, 10.0, "RATE_SIM_STATE", lambda e, s: m.sim_state(e.truth)),
    StreamDef("ESTIMATOR_STATUS", 230, 1.0, "RATE_EST_STATUS",
              lambda e, s: m.estimator_status(e.t_s, e.filter)),
    StreamDef("EKF_STATUS_REPORT", 193, 1.0, "RATE_EKF_STATUS",
              lambda e, s: m.ekf_status_report(e.filter)),
    StreamDef("EXTENDED_SYS_STATE", 245, 1.0, "RATE_EXT_STATE",
              lambda e, s: m.extended_sys_state(e.truth)),
)
BY_NAME = {d.name: d for d in STREAMS}
BY_ID = {d.msg_id: d for d in STREAMS}
GPS = "GPS_RAW_INT"
HEARTBEAT = "HEARTBEAT"
HEARTBEAT_MIN_HZ = 1.0  # MAVLink's nominal heartbeat; never slower, never off


def parse_rates(items: list[str]) -> dict[str, float]:
    """``['ATTITUDE=50', 'sim_state=0']`` -> {'ATTITUDE': 50.0, 'SIM_STATE': 0.0} (Hz, 0 =
    off; for GPS_RAW_INT 0 = at each fix)."""
    out = {}
    for item in items:
        name, _, val = str(item).partition("=")
        name = name.strip().upper()
        if name not in BY_NAME:
            raise ValueError(f"--rate {item!r}: unknown message {name!r}; streams: "
                             f"{', '.join(BY_NAME)}")
        try:
            hz = float(val)
        except ValueError:
            hz = math.nan
        if not (math.isfinite(hz) and hz >= 0):
            raise ValueError(f"--rate {item!r}: expected NAME=HZ with HZ >= 0 (0 = off)")
        if name == HEARTBEAT and hz < HEARTBEAT_MIN_HZ:
            raise ValueError(f"--rate {item!r}: HEARTBEAT cannot be disabled or slower than "
                             f"{HEARTBEAT_MIN_HZ:g} Hz (ground stations drop a silent vehicle);"
                             f" expected HEARTBEAT=HZ with HZ >= {HEARTBEAT_MIN_HZ:g}")
        out[name] = hz
    return out


class StreamSet:
    """Live stream rates and the builders; the epoch the vehicle is at (for requests)."""

    def __init__(self, rates_hz: dict[str, float] | None = None,
                 comm_errors: Callable[[], int] = lambda: 0, gnss_rate_hz: float = 0.0,
                 nav_rate_hz: float = 0.0):
        """``gnss_rate_hz`` / ``nav_rate_hz``: the run's GNSS fix rate (what RATE_GPS_RAW
        reads while sent at each fix) and navigation rate (the cap on every stream), known
        from the run's settings before it is computed (0 = unknown until attach)."""
        rates = {d.name: d.default_hz for d in STREAMS}
        rates.update(rates_hz or {})
        self.configured_hz = dict(rates)
        self.comm_errors = comm_errors
        self.gps_on_fix = rates[GPS] == 0.0
        self.gps_disabled = False
        self.gnss_rate_hz = float(gnss_rate_hz)
        self.timeline: Timeline | None = None
        self.epoch: Epoch | None = None
        self.min_interval_s = 1.0 / nav_rate_hz if nav_rate_hz > 0 else 0.0
        rates = {n: (min(hz, nav_rate_hz) if nav_rate_hz > 0 and hz > 0 else hz)
                 for n, hz in rates.items()}
        self.schedule = RateSchedule({n: self._interval(hz) for n, hz in rates.items()
                                      if n != GPS or not self.gps_on_fix})
        if self.gps_on_fix:
            self.schedule.set_interval(GPS, None, 0.0)

    @staticmethod
    def _interval(hz: float) -> float | None:
        return None if hz <= 0 else 1.0 / hz

    def attach(self, timeline: Timeline) -> None:
        """Bind to a timeline: rates above its navigation rate are capped to it."""
        self.timeline = timeline
        self.min_interval_s = timeline.nav_period_s
        self.gnss_rate_hz = self.gnss_rate_hz or timeline.info.gnss_rate_hz
        for name in self.schedule.names():
            iv = self.schedule.interval(name)
            if iv is not None and iv < self.min_interval_s:
                self.schedule.set_interval(name, self.min_interval_s, timeline.t_start)
        self.schedule.restart(timeline.t_start)

    def set_epoch(self, epoch: Epoch) -> None:
        self.epoch = epoch

    def build(self, name: str, epoch: Epoch | None = None):
        e = epoch or self.epoch
        if e is None:
            return m.heartbeat(False) if name == "HEARTBEAT" else None
        return BY_NAME[name].build(e, self)

    def rate_hz(self, name: str) -> float:
        """Current rate (Hz; GPS_RAW_INT at each fix: the GNSS rate, 0 while unknown)."""
        if name == GPS and self.gps_on_fix and not self.gps_disabled:
            return self.gnss_rate_hz
        iv = self.schedule.interval(name)
        return 0.0 if iv is None else 1.0 / iv

    # ------------------------------------------------------------ ground-station requests
    def set_interval(self, msg_id: int, interval_us: float, t_now: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default, > 0 sets.
        HEARTBEAT: off or slower than 1 Hz is DENIED."""
        d = BY_ID.get(int(msg_id))
        if d is None or not math.isfinite(interval_us) or interval_us < -1:
            return mav.MAV_RESULT_DENIED
        if d.name == HEARTBEAT and (interval_us == -1
                                    or interval_us > 1e6 / HEARTBEAT_MIN_HZ + 0.5):
            return mav.MAV_RESULT_DENIED
        if interval_us == -1:
            self.schedule.set_interval(d.name, None, t_now)
            self.gps_disabled = d.name == GPS or self.gps_disabled
            return mav.MAV_RESULT_ACCEPTED
        if d.name == GPS:
            self.gps_disabled = False
        if interval_us == 0:
            hz = self.configured_hz[d.name]
            if d.name == GPS:
                self.gps_on_fix = hz == 0.0
            iv = self._interval(hz)
        else:
            if d.name == GPS:
                self.gps_on_fix = False
            iv = interval_us * 1e-6
        if iv is not None:
            iv = max(iv, self.min_interval_s)
        self.schedule.set_interval(d.name, iv, t_now)
        return mav.MAV_RESULT_ACCEPTED

    def get_interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 disabled, 0 not available, else the interval."""
        d = BY_ID.get(int(msg_id))
        if d is None:
            return 0
        hz = self.rate_hz(d.name)
        return -1 if hz <= 0 else int(round(1e6 / hz))


class LinkStreams:
    """One :class:`StreamSet` per ground-station link (keyed by the link object), built
    alike from the configured rates; the stream events of all links merged, each stream
    frame built once and sent to the links it is due on."""

    def __init__(self, links, make: Callable[[], StreamSet]):
        self._by_link = {id(lk): make() for lk in links}
        self._links = {id(lk): lk for lk in links}
        self._spare = make()  # for a vehicle with no link (a tlog only)

    def of(self, link) -> StreamSet:
        return self._by_link.get(id(link), self._spare) if link is not None else self._spare

    def sets(self) -> list[StreamSet]:
        return list(self._by_link.values()) or [self._spare]

    def attach(self, timeline: Timeline) -> None:
        for s in self.sets():
            s.attach(timeline)

    def set_epoch(self, epoch: Epoch) -> None:
        for s in self.sets():
            s.set_epoch(epoch)

    def next_due(self) -> float:
        return min(s.schedule.next_due() for s in self.sets())

    def pop_due(self, t: float) -> list[tuple[str, list]]:
        """(stream name, links it is due on) in table order; each schedule advances. With
        no link at all, the spare set's due streams with an empty link list (tlog only)."""
        due: dict[str, list] = {}
        if not self._by_link:
            return [(n, []) for n in self._spare.schedule.pop_due(t)]
        for key, s in self._by_link.items():
            for name in s.schedule.pop_due(t):
                due.setdefault(name, []).append(self._links[key])
        return [(d.name, due[d.name]) for d in STREAMS if d.name in due]

    def gps_on_fix_links(self) -> list:
        """Links that get GPS_RAW_INT at each fix delivery."""
        if not self._by_link:
            s = self._spare
            return [None] if s.gps_on_fix and not s.gps_disabled else []
        return [self._links[k] for k, s in self._by_link.items()
                if s.gps_on_fix and not s.gps_disabled]
