"""PX4 ULog (parsed by pyulog).

Mapping (PX4 uORB message definitions; PX4 body axes are FRD = the harness's b):
    IMU   vehicle_imu (delta_angle [rad], delta_velocity [m/s] over delta_*_dt [us]) when it
          has at least 50 samples, else sensor_combined (gyro_rad [rad/s],
          accelerometer_m_s2 [m/s^2], averages over gyro_integral_dt [us]); instance 0
          (PX4's primary) unless the log holds only others
    GNSS  vehicle_gps_position (or sensor_gps): lat, lon [1e-7 deg], alt_ellipsoid [mm],
          vel_n/e/d_m_s, eph/epv [m] as the horizontal (per axis eph/sqrt 2) and vertical
          sigma, s_variance_m_s (a speed standard deviation despite its name), fix_type,
          satellites_used, hdop, vdop
    onboard estimate (not truth): vehicle_global_position when logged, else
          vehicle_local_position (x, y, z from ref_lat / ref_lon / ref_alt; vx, vy, vz)
Clock: the log's boot-time microseconds; GPS time from the GNSS messages' time_utc_usec
(UTC + 18 leap seconds = GPS time), as the median offset to the boot clock.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness import conventions as c
from harness import earth
from harness.importers import common as cm

GPS_UTC_LEAP_S = 18.0
UNIX_TO_GPS_S = 315964800.0
_TOPICS = ["sensor_combined", "vehicle_imu", "vehicle_gps_position", "sensor_gps",
           "vehicle_global_position", "vehicle_local_position"]


def _topic(ulog, name: str):
    found = sorted((d for d in ulog.data_list if d.name == name), key=lambda d: d.multi_id)
    return found[0] if found else None


def _vec(d, base: str) -> np.ndarray:
    return np.stack([d.data[f"{base}[{i}]"].astype(float) for i in range(3)], axis=1)


def read_ulog(path: Path):
    from pyulog import ULog

    try:
        return ULog(str(path), _TOPICS)
    except Exception as exc:  # pyulog raises bare Exceptions on damaged files
        raise ValueError(f"{path}: not a readable ULog ({type(exc).__name__}: {exc})") from exc


def _imu(ulog, path, C_bs):
    vi, sc = _topic(ulog, "vehicle_imu"), _topic(ulog, "sensor_combined")
    if vi is not None and len(vi.data["timestamp"]) >= 50:
        t = vi.data["timestamp_sample"] / 1e6
        return t, "vehicle_imu", dict(dtheta=_vec(vi, "delta_angle"), dv=_vec(vi, "delta_velocity"))
    if sc is None:
        raise ValueError(f"{path}: no IMU topic (sensor_combined or vehicle_imu)")
    return sc.data["timestamp"] / 1e6, "sensor_combined", dict(
        w=_vec(sc, "gyro_rad"), f=_vec(sc, "accelerometer_m_s2"))


def _gps(ulog, path):
    g = _topic(ulog, "vehicle_gps_position") or _topic(ulog, "sensor_gps")
    if g is None or len(g.data["timestamp"]) == 0:
        raise ValueError(f"{path}: no GPS topic (vehicle_gps_position or sensor_gps): the log "
                         "has no GNSS fixes to aid the navigation")
    return g


def _gps_offset(g) -> float | None:
    """GPS seconds minus boot seconds (median over the fixes with a UTC time)."""
    utc = g.data["time_utc_usec"].astype(float)
    ok = utc > 0
    if not ok.any():
        return None
    gps = utc[ok] / 1e6 + GPS_UTC_LEAP_S - UNIX_TO_GPS_S
    return float(np.median(gps - g.data["timestamp"][ok] / 1e6))


def _fix_cols(g) -> dict:
    d = g.data
    alt = d["alt_ellipsoid"] if "alt_ellipsoid" in d else d["alt"]
    h = d["eph"].astype(float) / math.sqrt(2.0)
    s = d["s_variance_m_s"].astype(float)
    return {"lat_rad": d["lat"] * 1e-7 * c.DEG_TO_RAD, "lon_rad": d["lon"] * 1e-7 * c.DEG_TO_RAD,
            "alt_m": alt / 1000.0, "vn_m_s": d["vel_n_m_s"], "ve_m_s": d["vel_e_m_s"],
            "vd_m_s": d["vel_d_m_s"], "sigma_n_m": h, "sigma_e_m": h,
            "sigma_d_m": d["epv"].astype(float), "sigma_vn_m_s": s, "sigma_ve_m_s": s,
            "sigma_vd_m_s": s, "fix_type": np.where(d["fix_type"] >= 3, 3, 0),
            "num_sats": d["satellites_used"].astype(int), "hdop": d["hdop"], "vdop": d["vdop"]}


def _onboard(ulog, t0_boot: float):
    gp = _topic(ulog, "vehicle_global_position")
    if gp is not None:
        d = gp.data
        return cm.reference_frame(d["timestamp"] / 1e6 - t0_boot, d["lat"] * c.DEG_TO_RAD,
                                  d["lon"] * c.DEG_TO_RAD, d["alt"])
    lp = _topic(ulog, "vehicle_local_position")
    if lp is None or not lp.data["xy_global"].any():
        return None
    d = lp.data
    lat0, lon0 = d["ref_lat"] * c.DEG_TO_RAD, d["ref_lon"] * c.DEG_TO_RAD
    rn, re = earth.radii(lat0)  # small-offset map of the local NED frame (x north, y east)
    lat = lat0 + d["x"] / (rn + d["ref_alt"])
    lon = lon0 + d["y"] / ((re + d["ref_alt"]) * np.cos(lat0))
    v = np.stack([d["vx"], d["vy"], d["vz"]], axis=1)
    return cm.reference_frame(d["timestamp"] / 1e6 - t0_boot, lat, lon, d["ref_alt"] - d["z"], v)


class UlogImporter:
    name = "ulog"

    def detect(self, paths: list[Path]) -> bool:
        return len(paths) == 1 and paths[0].suffix == ".ulg"

    def load(self, paths: list[Path], opts: cm.ImportOptions) -> cm.RecordedLog:
        path = paths[0]
        ulog = read_ulog(path)
        t_boot, topic, imu_data = _imu(ulog, path, opts.vehicle.C_bs)
        g = _gps(ulog, path)
        off = _gps_offset(g)
        t_boot = t_boot + opts.time_offset_s
        keep, dup, back = cm.monotonic(t_boot)
        t_boot = t_boot[keep]
        t0_boot = float(np.floor(t_boot[0]))
        imu = cm.imu_frame(t_boot - t0_boot, opts.vehicle.C_bs,
                           **{k: v[keep] for k, v in imu_data.items()})
        tg = g.data["timestamp"] / 1e6 - t0_boot
        gk, gdup, gback = cm.monotonic(tg)
        cols = {k: np.asarray(v)[gk] for k, v in _fix_cols(g).items()}
        week0, tow0 = 0, 0.0
        if off is not None:
            gps0 = t0_boot + off
            week0, tow0 = int(gps0 // cm.GPS_WEEK_S), float(gps0 % cm.GPS_WEEK_S)
            cols["gps_week"] = np.full(gk.size, week0)
            cols["gps_tow_s"] = tow0 + tg[gk]
        gnss = cm.fixes_frame(tg[gk], cols)
        timing = {"imu": {**cm.timing_report(imu.index.to_numpy(), dup, back), "topic": topic},
                  "gnss": cm.timing_report(tg[gk], gdup, gback)}
        onboard = _onboard(ulog, t0_boot)
        return cm.RecordedLog(imu, gnss, cm.empty_raw(), week0, tow0, None, "", onboard, timing,
                              {"format": "ulog", "files": {"ulog": str(path)},
                               "fixes": g.name, "onboard_label": "onboard estimate, not truth"})


IMPORTER = UlogImporter()
