"""A small ArduPilot DataFlash (.BIN) writer: the log format ArduPilot writes, for tests of
the DataFlash reader (no recorded .BIN is in the shared data).

The format (ArduPilot libraries/AP_Logger, LogStructure.h; what pymavlink's DFReader reads):
every record is ``0xA3 0x95 <type id>`` and a little-endian packed payload. A record of
type 128 (FMT: Type B, Length B, Name n, Format N, Columns Z) defines each message type,
itself included; UNIT (id char -> unit label), MULT (id char -> multiplier) and FMTU
(message type -> one unit id and one multiplier id per field) make the log
self-describing. Field format characters: Q uint64, B uint8, b int8, H uint16, I uint32,
f float32, d float64, c int16 x 100, C uint16 x 100, e int32 x 100, L int32 x 1e7 (degrees),
n/N/Z char[4/16/64].

Messages written, with ArduPilot's field names, units and multipliers:
    IMU   TimeUS I GyrX GyrY GyrZ [rad/s] AccX AccY AccZ [m/s/s]
    GPS   TimeUS I Status GMS [ms] GWk NSats HDop Lat Lng [deg] Alt [m] Spd [m/s]
          GCrs [deg heading] VZ [m/s] Yaw U
    GPA   TimeUS I VDop HAcc VAcc [m] SAcc [m/s] VV SMS [ms] Delta [ms]
    XKF1  TimeUS C Roll Pitch [deg] Yaw [deg heading] VN VE VD dPD [m/s] PN PE PD [m]
          GX GY GZ [deg/s] OH [m]
    POS   TimeUS Lat Lng [deg] Alt RelHomeAlt RelOriginAlt [m]
Each message type's rows are packed at once through a numpy structured array; the records
are then interleaved in time order.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

HEAD = b"\xa3\x95"
_NP = {"Q": "<u8", "q": "<i8", "B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4",
       "i": "<i4", "f": "<f4", "d": "<f8", "c": "<i2", "C": "<u2", "e": "<i4", "E": "<u4",
       "L": "<i4", "n": "S4", "N": "S16", "Z": "S64"}
_SCALE = {"c": 100.0, "C": 100.0, "e": 100.0, "E": 100.0, "L": 1e7}
#: ArduPilot's unit and multiplier identifiers (AP_Logger/LogStructure.h)
UNITS = {"-": "", "#": "instance", "s": "s", "E": "rad/s", "o": "m/s/s", "D": "deglatitude",
         "U": "deglongitude", "m": "m", "n": "m/s", "h": "degheading", "d": "deg",
         "k": "deg/s", "S": "satellites"}
MULTS = {"-": 0.0, "0": 1.0, "B": 1e-2, "C": 1e-3, "F": 1e-6, "G": 1e-7}


@dataclass(frozen=True)
class MsgDef:
    type_id: int
    name: str
    fmt: str
    columns: str
    units: str = ""
    mults: str = ""

    @property
    def dtype(self) -> np.dtype:
        fields = [("h0", "u1"), ("h1", "u1"), ("t", "u1")]
        fields += [(c, _NP[f]) for c, f in zip(self.columns.split(","), self.fmt)]
        return np.dtype(fields)  # numpy packs structured dtypes without padding

    @property
    def length(self) -> int:
        return self.dtype.itemsize


FMT = MsgDef(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
UNIT = MsgDef(177, "UNIT", "QbZ", "TimeUS,Id,Label")
FMTU = MsgDef(178, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
MULT = MsgDef(179, "MULT", "Qbd", "TimeUS,Id,Mult")
IMU = MsgDef(130, "IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
             "s#EEEooo", "F-000000")
GPS = MsgDef(131, "GPS", "QBBIHBcLLeffffB",
             "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
             "s#-s-S-DUmnhnd-", "F--C-0BGGB000--")
GPA = MsgDef(132, "GPA", "QBCCCCBIH", "TimeUS,I,VDop,HAcc,VAcc,SAcc,VV,SMS,Delta",
             "s#-mmn-ss", "F-BBBB-CC")
XKF1 = MsgDef(133, "XKF1", "QBccCfffffffccce",
              "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH",
              "s#ddhnnnnmmmkkkm", "F-BBB0000000BBBB")
POS = MsgDef(134, "POS", "QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt", "sDUmmm",
             "FGG000")
MESSAGES = (IMU, GPS, GPA, XKF1, POS)


def pack(msg: MsgDef, n: int, values: dict) -> np.ndarray:
    """``n`` records of ``msg`` (fields not given are 0), scaled to their integer formats."""
    rec = np.zeros(n, msg.dtype)
    rec["h0"], rec["h1"], rec["t"] = HEAD[0], HEAD[1], msg.type_id
    for col, f in zip(msg.columns.split(","), msg.fmt):
        if col not in values:
            continue
        v = values[col]
        if f in _SCALE:
            v = np.round(np.asarray(v, float) * _SCALE[f])
        rec[col] = v
    return rec


def _header() -> list[bytes]:
    """FMT records (FMT itself first), the UNIT and MULT tables, then FMTU per message."""
    out = []
    for m in (FMT, UNIT, FMTU, MULT, *MESSAGES):
        out.append(pack(FMT, 1, {"Type": m.type_id, "Length": m.length,
                                 "Name": m.name.encode(), "Format": m.fmt.encode(),
                                 "Columns": m.columns.encode()}).tobytes())
    ids = list(UNITS)
    out.append(pack(UNIT, len(ids), {"Id": [ord(i) for i in ids],
                                     "Label": [UNITS[i].encode() for i in ids]}).tobytes())
    ids = list(MULTS)
    out.append(pack(MULT, len(ids), {"Id": [ord(i) for i in ids],
                                     "Mult": [MULTS[i] for i in ids]}).tobytes())
    for m in MESSAGES:
        out.append(pack(FMTU, 1, {"FmtType": m.type_id, "UnitIds": m.units.encode(),
                                  "MultIds": m.mults.encode()}).tobytes())
    return out


def write_dataflash(path: Path, streams: dict[str, dict]) -> dict[str, int]:
    """Write ``streams`` = {message name: {field: array}} (each with TimeUS) as a .BIN,
    records interleaved by TimeUS (stable: a tie keeps the order of MESSAGES). Returns the
    record count per message."""
    defs = {m.name: m for m in MESSAGES}
    recs, times, counts = [], [], {}
    for name, values in streams.items():
        if name not in defs:
            raise ValueError(f"DataFlash writer: message {name!r} unknown; choose from "
                             f"{', '.join(defs)}")
        n = len(values["TimeUS"])
        r = pack(defs[name], n, values)
        raw = r.tobytes()
        L = defs[name].length
        recs += [raw[i * L:(i + 1) * L] for i in range(n)]
        times.append(np.asarray(values["TimeUS"], np.uint64))
        counts[name] = n
    order = np.argsort(np.concatenate(times), kind="stable")
    body = b"".join(recs[i] for i in order)
    Path(path).write_bytes(b"".join(_header()) + body)
    return counts
