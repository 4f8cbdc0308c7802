"""MAVLink telemetry logs (.tlog) and ArduPilot DataFlash logs (.BIN), read with pymavlink.

.tlog mapping (MAVLink common message set):
    HIGHRES_IMU   time_usec [us since boot], x/y/zacc [m/s^2], x/y/zgyro [rad/s] (else
                  SCALED_IMU: mG and mrad/s, time_boot_ms)
    GPS_RAW_INT   time_usec, lat/lon [degE7], alt_ellipsoid [mm] (alt [mm, MSL] if absent),
                  vel [cm/s] along cog [cdeg] -> vn, ve; h_acc [mm] -> sigma_n = sigma_e =
                  h_acc / sqrt 2, v_acc [mm], vel_acc [mm/s]; eph/epv [DOP x 100] -> hdop/vdop;
                  fix_type >= 3 -> 3; satellites_visible
                  GPS_RAW_INT has no vertical velocity: vd is the central difference of the
                  height of the neighbouring fixes (derived, not measured; its sigma is
                  v_acc / dt, the difference of two heights of sigma v_acc over 2 dt)
    SYSTEM_TIME   time_unix_usec with time_boot_ms: the boot clock's GPS time (UTC + 18 s)
    GLOBAL_POSITION_INT  the onboard estimate, "onboard estimate, not truth": lat/lon degE7,
                  alt mm, vx/vy/vz cm/s
DataFlash (.BIN) mapping: IMU (TimeUS, GyrX/Y/Z rad/s, AccX/Y/Z m/s^2), GPS (TimeUS, Lat,
Lng deg, Alt m, Spd m/s, GCrs deg, VZ m/s, Status, NSats, HDop, GWk, GMS), GPA (HAcc, VAcc
m, SAcc m/s as sigmas), POS (onboard).
Not validated on a recorded .BIN (no ArduPilot log is in the shared data): tested on a .BIN
the harness writes in ArduPilot's format (harness.importers.dataflash_write, FMT / UNIT /
MULT / FMTU self-describing) against pymavlink's mavlogdump (tests/importers/test_dataflash.py)
and on a synthetic .BIN written by other software (tests/importers/test_dataflash_external.py;
docs/import.md says what was searched for a recorded one).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness import conventions as c
from harness.importers import common as cm

GPS_UTC_LEAP_S = 18.0
UNIX_TO_GPS_S = 315964800.0
_TLOG_TYPES = ["HIGHRES_IMU", "SCALED_IMU", "GPS_RAW_INT", "SYSTEM_TIME", "GLOBAL_POSITION_INT"]
_BIN_TYPES = ["IMU", "GPS", "GPA", "POS"]


def _collect(path: Path, types: list[str], dialect_kw: dict) -> dict[str, dict]:
    """{type: {field: array}} of every message of the given types (pymavlink reads one
    message per call; the per-message loop is pymavlink's, the arrays are built once)."""
    from pymavlink import mavutil

    try:
        conn = mavutil.mavlink_connection(str(path), **dialect_kw)
    except Exception as exc:  # pymavlink raises plain Exceptions on unreadable files
        raise ValueError(f"{path}: cannot open as a MAVLink log ({exc})") from exc
    rows: dict[str, list] = {t: [] for t in types}
    while True:
        try:
            m = conn.recv_match(type=types)
        except Exception as exc:
            raise ValueError(f"{path}: damaged MAVLink record ({exc})") from exc
        if m is None:
            break
        rows[m.get_type()].append(m.to_dict())
    return {t: {k: np.asarray([r[k] for r in v]) for k in v[0] if k != "mavpackettype"}
            for t, v in rows.items() if v}


def _vd_from_height(t: np.ndarray, h: np.ndarray, v_acc: np.ndarray):
    vd = np.full(t.size, np.nan)
    sig = np.full(t.size, np.nan)
    if t.size >= 3:
        dt2 = t[2:] - t[:-2]
        vd[1:-1] = -(h[2:] - h[:-2]) / dt2
        sig[1:-1] = v_acc[1:-1] / (0.5 * dt2)
        vd[0], vd[-1], sig[0], sig[-1] = vd[1], vd[-2], sig[1], sig[-2]
    return vd, sig


def _tlog_fixes(g: dict, t: np.ndarray) -> dict:
    alt = g["alt_ellipsoid"] if "alt_ellipsoid" in g and np.any(g["alt_ellipsoid"]) else g["alt"]
    h = alt / 1000.0
    cog = np.radians(g["cog"] / 100.0)
    vel = g["vel"] / 100.0
    v_acc = g.get("v_acc", np.full(t.size, np.nan)) / 1000.0
    vd, s_vd = _vd_from_height(t, h, v_acc)
    h_acc = g.get("h_acc", np.full(t.size, np.nan)) / 1000.0 / math.sqrt(2.0)
    s_v = g.get("vel_acc", np.full(t.size, np.nan)) / 1000.0
    dop = lambda x: np.where(x >= 65535, np.nan, x / 100.0)  # noqa: E731
    return {"lat_rad": g["lat"] * 1e-7 * c.DEG_TO_RAD, "lon_rad": g["lon"] * 1e-7 * c.DEG_TO_RAD,
            "alt_m": h, "vn_m_s": vel * np.cos(cog), "ve_m_s": vel * np.sin(cog), "vd_m_s": vd,
            "sigma_n_m": h_acc, "sigma_e_m": h_acc, "sigma_d_m": v_acc, "sigma_vn_m_s": s_v,
            "sigma_ve_m_s": s_v, "sigma_vd_m_s": s_vd,
            "fix_type": np.where(g["fix_type"] >= 3, 3, 0),
            "num_sats": g["satellites_visible"].astype(int), "hdop": dop(g["eph"]),
            "vdop": dop(g["epv"])}


def _imu_tlog(d: dict, path: Path):
    if "HIGHRES_IMU" in d:
        m = d["HIGHRES_IMU"]
        return (m["time_usec"] / 1e6, np.stack([m["xgyro"], m["ygyro"], m["zgyro"]], 1),
                np.stack([m["xacc"], m["yacc"], m["zacc"]], 1), "HIGHRES_IMU")
    if "SCALED_IMU" in d:
        m = d["SCALED_IMU"]
        return (m["time_boot_ms"] / 1e3,
                np.stack([m["xgyro"], m["ygyro"], m["zgyro"]], 1) / 1000.0,
                np.stack([m["xacc"], m["yacc"], m["zacc"]], 1) / 1000.0 * c.G0_M_S2, "SCALED_IMU")
    raise ValueError(f"{path}: no IMU message (HIGHRES_IMU or SCALED_IMU)")


def _gps_zero(d: dict) -> float | None:
    st = d.get("SYSTEM_TIME")
    if st is None:
        return None
    ok = st["time_unix_usec"] > 0
    if not ok.any():
        return None
    gps = st["time_unix_usec"][ok] / 1e6 + GPS_UTC_LEAP_S - UNIX_TO_GPS_S
    return float(np.median(gps - st["time_boot_ms"][ok] / 1e3))


def _assemble(path, t_imu, w, f, t_gps, cols, off, onboard, topic, opts, fmt):
    t_imu = t_imu + opts.time_offset_s
    keep, dup, back = cm.monotonic(t_imu)
    t_imu, w, f = t_imu[keep], w[keep], f[keep]
    t0 = float(np.floor(t_imu[0]))
    imu = cm.imu_frame(t_imu - t0, opts.vehicle.C_bs, w=w, f=f)
    gk, gdup, gback = cm.monotonic(t_gps)
    cols = {k: np.asarray(v)[gk] for k, v in cols.items()}
    tg = t_gps[gk] - t0
    week0, tow0 = 0, 0.0
    if off is not None:
        week0, tow0 = int((t0 + off) // cm.GPS_WEEK_S), float((t0 + off) % cm.GPS_WEEK_S)
        cols.update(gps_week=np.full(tg.size, week0), gps_tow_s=tow0 + tg)
    gnss = cm.fixes_frame(tg, cols)
    if onboard is not None:
        onboard = onboard.set_axis(onboard.index - t0, axis=0)
    timing = {"imu": {**cm.timing_report(imu.index.to_numpy(), dup, back), "message": topic},
              "gnss": cm.timing_report(tg, gdup, gback)}
    return cm.RecordedLog(imu, gnss, cm.empty_raw(), week0, tow0, None, "", onboard, timing,
                          {"format": fmt, "files": {fmt: str(path)},
                           "onboard_label": "onboard estimate, not truth"})


class TlogImporter:
    name = "tlog"

    def detect(self, paths: list[Path]) -> bool:
        return len(paths) == 1 and paths[0].suffix == ".tlog"

    def load(self, paths: list[Path], opts: cm.ImportOptions) -> cm.RecordedLog:
        path = paths[0]
        d = _collect(path, _TLOG_TYPES, {})
        t_imu, w, f, topic = _imu_tlog(d, path)
        if "GPS_RAW_INT" not in d:
            raise ValueError(f"{path}: no GPS_RAW_INT message: the log has no GNSS fixes")
        g = d["GPS_RAW_INT"]
        t_gps = g["time_usec"] / 1e6
        cols = _tlog_fixes(g, t_gps)
        onboard = None
        if "GLOBAL_POSITION_INT" in d:
            p = d["GLOBAL_POSITION_INT"]
            v = np.stack([p["vx"], p["vy"], p["vz"]], 1) / 100.0
            onboard = cm.reference_frame(p["time_boot_ms"] / 1e3, p["lat"] * 1e-7 * c.DEG_TO_RAD,
                                         p["lon"] * 1e-7 * c.DEG_TO_RAD, p["alt"] / 1000.0, v)
            k, _, _ = cm.monotonic(onboard.index.to_numpy())
            onboard = onboard.iloc[k]
        return _assemble(path, t_imu, w, f, t_gps, cols, _gps_zero(d), onboard, topic, opts,
                         "tlog")


class DataflashImporter:
    name = "dataflash"

    def detect(self, paths: list[Path]) -> bool:
        return len(paths) == 1 and paths[0].suffix.lower() == ".bin"

    def load(self, paths: list[Path], opts: cm.ImportOptions) -> cm.RecordedLog:
        path = paths[0]
        d = _collect(path, _BIN_TYPES, {})
        if "IMU" not in d:
            raise ValueError(f"{path}: no IMU message in the DataFlash log")
        if "GPS" not in d:
            raise ValueError(f"{path}: no GPS message in the DataFlash log")
        m, g = d["IMU"], d["GPS"]
        if "I" in m:  # first IMU instance only
            sel = m["I"] == np.min(m["I"])
            m = {k: v[sel] for k, v in m.items()}
        w = np.stack([m["GyrX"], m["GyrY"], m["GyrZ"]], 1)
        f = np.stack([m["AccX"], m["AccY"], m["AccZ"]], 1)
        t_gps = g["TimeUS"] / 1e6
        crs = np.radians(g["GCrs"])
        ones = np.full(t_gps.size, np.nan)
        cols = {"lat_rad": np.radians(g["Lat"]), "lon_rad": np.radians(g["Lng"]),
                "alt_m": g["Alt"], "vn_m_s": g["Spd"] * np.cos(crs),
                "ve_m_s": g["Spd"] * np.sin(crs), "vd_m_s": g.get("VZ", ones),
                "fix_type": np.where(g["Status"] >= 3, 3, 0), "num_sats": g["NSats"].astype(int),
                "hdop": g.get("HDop", ones)}
        if "GPA" in d:  # accuracies, matched to the GPS rows by time
            a = d["GPA"]
            ta = a["TimeUS"] / 1e6
            h = np.interp(t_gps, ta, a["HAcc"]) / math.sqrt(2.0)
            sv = np.interp(t_gps, ta, a["SAcc"])
            cols.update(sigma_n_m=h, sigma_e_m=h, sigma_d_m=np.interp(t_gps, ta, a["VAcc"]),
                        sigma_vn_m_s=sv, sigma_ve_m_s=sv, sigma_vd_m_s=sv)
        off = None
        if "GWk" in g and np.any(g["GWk"] > 0):
            ok = g["GWk"] > 0
            off = float(np.median(g["GWk"][ok] * cm.GPS_WEEK_S + g["GMS"][ok] / 1e3 - t_gps[ok]))
        onboard = None
        if "POS" in d:
            p = d["POS"]
            onboard = cm.reference_frame(p["TimeUS"] / 1e6, np.radians(p["Lat"]),
                                         np.radians(p["Lng"]), p["Alt"])
        return _assemble(path, m["TimeUS"] / 1e6, w, f, t_gps, cols, off, onboard, "IMU", opts,
                         "dataflash")


TLOG = TlogImporter()
DATAFLASH = DataflashImporter()
