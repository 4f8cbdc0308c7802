"""The run's settings as read-only MAVLink parameters.

MAVLink parameters are float32 with a type tag; integers are C-cast to float (exact below
2^24), the convention of a MAV_AUTOPILOT_GENERIC vehicle (not PX4's byte-wise encoding).
Strings cannot be parameters, so the IMU class and the scheme are indices into the tables
below (the names also go out once in a STATUSTEXT). PARAM_SET is refused by answering with
the unchanged value.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.nav.scheme_names import SCHEME_NAMES as SCHEMES
from harness.telemetry.streams import STREAMS, StreamSet
from harness.telemetry.timeline import RunInfo

#: HRN_IMU_CLASS values (a user TOML file is -1)
IMU_CLASSES = ("ideal", "nautical", "aircraft", "intermediate", "tactical", "automotive",
               "hg9900", "hg1700ag58", "adis16488a", "icm20602")

INT = mav.MAV_PARAM_TYPE_INT32
REAL = mav.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamDef:
    name: str  # at most 16 characters
    ptype: int
    value: Callable[..., float]  # fixed: value(); rates: value(stream_set)
    doc: str

    @property
    def is_rate(self) -> bool:
        return self.name.startswith("RATE_")


def _index(name: str, table: tuple[str, ...]) -> int:
    return table.index(name) if name in table else -1


class ParamTable:
    def __init__(self, info: RunInfo | None, streams: StreamSet, speed: float | None,
                 duration_s: float | None):
        self._info = info
        fixed = [
            ParamDef("HRN_SCHEME", INT, lambda: _index(self.info.scheme, SCHEMES),
                     "navigation scheme: " + ", ".join(f"{i} {s}" for i, s in
                                                       enumerate(SCHEMES))),
            ParamDef("HRN_IMU_CLASS", INT, lambda: _index(self.info.imu, IMU_CLASSES),
                     "IMU class: " + ", ".join(f"{i} {s}" for i, s in enumerate(IMU_CLASSES))
                     + ", -1 user file"),
            ParamDef("HRN_SEED", INT, lambda: self.info.seed, "run seed"),
            ParamDef("HRN_IMU_RATE_HZ", REAL, lambda: self.info.imu_rate_hz, "IMU rate, Hz"),
            ParamDef("HRN_GNSS_RATE_HZ", REAL, lambda: self.info.gnss_rate_hz,
                     "GNSS fix rate, Hz"),
            ParamDef("HRN_TRUTH_RATE", REAL, lambda: self.info.truth_rate_hz,
                     "truth sample rate, Hz"),
            ParamDef("HRN_SPEED", REAL, lambda: 0.0 if speed is None else speed,
                     "replay speed, x real time (0 = as fast as possible)"),
            ParamDef("HRN_DURATION_S", REAL, lambda: duration_s or 0.0,
                     "streamed duration limit, s (0 = whole run)"),
        ]
        self.streams = streams  # the default rate table (a link's own is passed per call)
        rates = [ParamDef(d.param, REAL, (lambda s, n=d.name: s.rate_hz(n)),
                          f"{d.name} rate, Hz of run time (0 = off)") for d in STREAMS]
        self.defs = tuple(fixed + rates)
        self._by_name = {p.name: i for i, p in enumerate(self.defs)}
        assert all(len(p.name) <= 16 for p in self.defs)

    @property
    def info(self) -> RunInfo:
        if self._info is None:
            return RunInfo("?", "?", "?", "?", 0, 0.0, 0.0, 0.0)
        return self._info

    def set_info(self, info: RunInfo) -> None:
        self._info = info

    def __len__(self) -> int:
        return len(self.defs)

    def index(self, name: str) -> int:
        return self._by_name.get(name.strip("\x00").strip(), -1)

    def value_message(self, i: int, streams: StreamSet | None = None) -> mav.MAVLink_message:
        """PARAM_VALUE of parameter ``i``; RATE_* read from ``streams`` (a link's own rate
        table) or the default one."""
        p = self.defs[i]
        v = p.value(streams or self.streams) if p.is_rate else p.value()
        return mav.MAVLink_param_value_message(p.name.encode("ascii"), float(v),
                                               p.ptype, len(self.defs), i)

    def rate_index(self, stream_name: str) -> int:
        """Index of the RATE_* parameter of a stream."""
        return self.index(next(d.param for d in STREAMS if d.name == stream_name))
