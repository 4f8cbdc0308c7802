"""RTKLIB-style logger folder: ``imu_*.csv`` with its ``.tag`` time tag, the u-blox
``.ubx`` stream (with its ``.tag``) and an RTKLIB ``.pos`` solution.

Time tag (RTKLIB str2str ``-t``): a 64-byte header whose last 4 bytes hold the logger's
tick at open, then the open time as uint32 seconds + float64 fraction (GPS time counted in
Unix-epoch seconds), then records (uint32 tick ms since open, uint32 byte count written so
far). The byte counts refer to the stream as logged with CRLF line endings; a copy with
LF endings is mapped back by adding one byte per preceding line.

IMU CSV (no header): accel x, y, z [g], gyro x, y, z [deg/s], sensor counter [ms], in the
sensor axes; the vehicle's mounting rotates them into body axes. Sample times: the sensor
counter (regular, the sensor's own clock) mapped to GPS time by a straight-line fit of the
lines' arrival times from the tag, shifted to the earliest arrival (arrival = sampling +
a latency that is never negative).
"""
from __future__ import annotations

import datetime as _dt
import io
from pathlib import Path

import numpy as np
import pandas as pd

from harness import conventions as c
from harness.importers import common as cm

UNIX_TO_GPS_S = 315964800.0  # 1980-01-06 minus 1970-01-01 (no leap seconds in GPS time)
IMU_FIELDS = ("ax_g", "ay_g", "az_g", "wx_deg_s", "wy_deg_s", "wz_deg_s", "counter_ms")


def read_tag(path: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """(GPS seconds at open, tick seconds since open (N,), bytes written (N,))."""
    b = path.read_bytes()
    if len(b) < 76 or not b.startswith(b"TIMETAG RTKLIB"):
        raise ValueError(f"{path}: not an RTKLIB time tag (no 'TIMETAG RTKLIB' header or "
                         f"shorter than 76 bytes: {len(b)})")
    t_open = float(np.frombuffer(b, "<u4", 1, 64)[0]) + float(np.frombuffer(b, "<f8", 1, 68)[0])
    body = b[76:]
    for size, dt in ((8, [("tick", "<u4"), ("fpos", "<u4")]),
                     (12, [("tick", "<u4"), ("fpos", "<u8")])):
        n = len(body) // size
        rec = np.frombuffer(body[:n * size], dtype=np.dtype(dt))
        if n and np.all(np.diff(rec["fpos"].astype(np.int64)) >= 0) and np.all(
                np.diff(rec["tick"].astype(np.int64)) >= 0):
            return (t_open - UNIX_TO_GPS_S, rec["tick"] / 1000.0,
                    rec["fpos"].astype(np.int64))
    raise ValueError(f"{path}: time tag records are not increasing (corrupt tag)")


def _lines(data: bytes) -> tuple[list[bytes], np.ndarray]:
    """Lines of the file and each line's end offset in the CRLF original: a CRLF file's own
    offsets, an LF copy's plus one byte per line up to and including it."""
    nl = np.flatnonzero(np.frombuffer(data, np.uint8) == 10)
    crlf = nl.size > 0 and nl[0] > 0 and data[nl[0] - 1] == 13
    ends = nl + 1 if crlf else nl + np.arange(1, nl.size + 1) + 1  # past '\r\n'
    if len(data) and (nl.size == 0 or nl[-1] != len(data) - 1):
        ends = np.append(ends, len(data) + (0 if crlf else nl.size))  # last line, no newline
    return data.splitlines(), ends


def read_imu_csv(path: Path, tag: Path | None, opts: cm.ImportOptions):
    """(GPS seconds per kept sample, raw (N, 7) values, timing dict)."""
    data = path.read_bytes()
    lines, ends = _lines(data)
    df = pd.read_csv(io.BytesIO(data), header=None, names=list(IMU_FIELDS),
                     skip_blank_lines=False, on_bad_lines="skip", engine="c",
                     dtype=float, na_filter=True) if data else pd.DataFrame()
    vals = df.to_numpy(float) if len(df) == len(lines) else _strict(lines)
    ok = np.isfinite(vals).all(axis=1)
    if ok.sum() < 10:
        raise ValueError(f"{path}: fewer than 10 complete IMU lines ({int(ok.sum())}); expected "
                         f"{len(IMU_FIELDS)} comma-separated fields: {', '.join(IMU_FIELDS)}")
    info = {"incomplete_lines": int((~ok).sum())}
    vals, ends = vals[ok], ends[: len(ok)][ok]
    counter_s = vals[:, 6] / 1000.0
    if tag is None:
        raise ValueError(f"{path}: no time tag {path.name}.tag beside it: the IMU counter "
                         "cannot be tied to GPS time (give the tag, or use the CSV contract)")
    t_open, tick, fpos = read_tag(tag)
    k = np.searchsorted(fpos, ends)
    inside = k < fpos.size
    if not inside.any():
        raise ValueError(f"{tag}: the tag covers none of the {path.name} lines (byte counts end "
                         f"at {fpos[-1]}, lines end at {ends[-1]})")
    arrival = t_open + tick[np.minimum(k, fpos.size - 1)]
    A = np.stack([np.ones(inside.sum()), counter_s[inside] - counter_s[0]], axis=1)
    coef, *_ = np.linalg.lstsq(A, arrival[inside], rcond=None)
    resid = arrival[inside] - A @ coef
    t = coef[0] + resid.min() + coef[1] * (counter_s - counter_s[0]) + opts.time_offset_s
    info.update({"clock": "sensor counter fitted to the tag's arrival times",
                 "counter_drift_ppm": float((coef[1] - 1.0) * 1e6),
                 "arrival_latency_s": {"median": float(np.median(resid - resid.min())),
                                       "max": float(np.max(resid - resid.min()))}})
    return t, vals, info


def _strict(lines: list[bytes]) -> np.ndarray:
    """Per-line parse when the fast reader disagrees on the line count (damaged lines)."""
    out = np.full((len(lines), len(IMU_FIELDS)), np.nan)
    for i, ln in enumerate(lines):
        parts = ln.split(b",")
        if len(parts) == len(IMU_FIELDS):
            try:
                out[i] = [float(x) for x in parts]
            except ValueError:
                pass
    return out


def _one(folder: Path, pattern: str, what: str, required: bool = True) -> Path | None:
    found = sorted(p for p in folder.glob(pattern) if not p.name.endswith(".tag"))
    if not found:
        if required:
            raise ValueError(f"{folder}: no {what} ({pattern}) in the folder")
        return None
    return found[0]


def _files(paths: list[Path]) -> dict:
    if len(paths) == 1 and paths[0].is_dir():
        d = paths[0]
        return {"imu": _one(d, "imu*.csv", "IMU CSV"), "ubx": _one(d, "*.ubx", "", False),
                "pos": _one(d, "*.pos", "", False)}
    out = {"imu": None, "ubx": None, "pos": None}
    for p in paths:
        key = {".csv": "imu", ".ubx": "ubx", ".pos": "pos"}.get(p.suffix)
        if key:
            out[key] = p
    if out["imu"] is None:
        raise ValueError(f"inputs {', '.join(map(str, paths))}: no IMU CSV")
    return out


def _gnss_week(t_gps_s: float) -> int:
    return int(t_gps_s // cm.GPS_WEEK_S)


def _fixes_from_ubx(path: Path, t0: float, week: int):
    from harness.importers import ubx

    u = ubx.read_ubx(path)
    if u["pvt"]["iTOW"].size == 0:
        raise ValueError(f"{path}: no UBX-NAV-PVT messages (the receiver's fixes)")
    gps, cols = ubx.pvt_columns(u["pvt"], week)
    keep, dup, back = cm.monotonic(gps)
    cols = {k: np.asarray(v)[keep] for k, v in cols.items()}
    geoid = (u["pvt"]["height"] - u["pvt"]["hMSL"])[keep] / 1000.0
    return cm.fixes_frame(gps[keep] - t0, cols), cm.timing_report(gps[keep] - t0, dup, back), \
        u, float(np.median(geoid))


class RtklibImporter:
    name = "rtklib"

    def detect(self, paths: list[Path]) -> bool:
        try:
            f = _files(paths)
        except ValueError:
            return False
        return Path(str(f["imu"]) + ".tag").is_file() and (f["ubx"] or f["pos"]) is not None

    def load(self, paths: list[Path], opts: cm.ImportOptions) -> cm.RecordedLog:
        f = _files(paths)
        tag = Path(str(f["imu"]) + ".tag")
        t_gps, vals, info = read_imu_csv(f["imu"], tag if tag.is_file() else None, opts)
        keep, dup, back = cm.monotonic(t_gps)
        t_gps, vals = t_gps[keep], vals[keep]
        where = str(f["imu"])
        au = opts.accel_unit if opts.accel_unit != "auto" else "g"
        gu = opts.gyro_unit if opts.gyro_unit != "auto" else "deg_s"
        if opts.accel_unit == "auto" and cm.detect_accel_unit(vals[:, :3], where) != au:
            raise ValueError(f"{where}: accelerometer columns are not in g (median |f| = "
                             f"{np.median(np.linalg.norm(vals[:, :3], axis=1)):.3g})")
        f_s = vals[:, :3] * cm.ACCEL_UNITS[au]
        w_s = vals[:, 3:6] * cm.GYRO_UNITS[gu]
        t0 = float(np.floor(t_gps[0]))
        week = _gnss_week(t0)
        imu = cm.imu_frame(t_gps - t0, opts.vehicle.C_bs, w=w_s, f=f_s)
        timing = {"imu": {**cm.timing_report(imu.index.to_numpy(), dup, back), **info}}
        source = {"format": "rtklib", "files": {k: str(v) for k, v in f.items() if v},
                  "fixes": None}
        raw = cm.empty_raw()
        if f["ubx"] is not None:
            gnss, timing["gnss"], u, geoid = _fixes_from_ubx(f["ubx"], t0, week)
            source.update(fixes="UBX-NAV-PVT", geoid_separation_m=geoid,
                          ubx_counts={"NAV-PVT": int(u["pvt"]["iTOW"].size),
                                      "RXM-RAWX": len(u["rawx"]), "RXM-SFRBX": len(u["sfrbx"]),
                                      "unparsable": u["errors"]})
            if u["rawx"]:
                from harness.importers import rawx

                raw, source["raw"] = rawx.raw_frame(u["rawx"], u["sfrbx"], t0, gnss)
        elif f["pos"] is not None:
            from harness.importers import pos

            ref = pos.to_reference(pos.read_pos(f["pos"]), t0)
            gnss = pos_as_fixes(ref)
            timing["gnss"] = cm.timing_report(gnss.index.to_numpy())
            source["fixes"] = f"RTKLIB .pos {f['pos'].name}"
        return cm.RecordedLog(imu, gnss, raw, week, t0 - week * cm.GPS_WEEK_S,
                              timing=timing, source=source)


def pos_as_fixes(ref) -> "pd.DataFrame":
    cols = {k: ref[k].to_numpy() for k in ref.columns if k != "Q"}
    cols["fix_type"] = np.full(len(ref), 3)
    return cm.fixes_frame(ref.index.to_numpy(), cols)


IMPORTER = RtklibImporter()
