"""DataFlash .BIN reader on a .BIN the harness itself wrote in ArduPilot's format
(harness.importers.dataflash_write: FMT/UNIT/MULT/FMTU self-describing records, IMU / GPS /
GPA / XKF1 / POS with ArduPilot's field names), checked against what pymavlink's
mavlogdump.py reports about the same file: counts, time span, rate and units."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.flight.analytic import circular_turn_truth
from harness.importers import ImportOptions, load_log
from harness.importers.dataflash_write import write_dataflash
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import GnssConfig
from harness.vehicle import Vehicle

LAT, LON = math.radians(47.0), math.radians(8.0)
BOOT_US = 12_345_678  # the logger's boot clock at the first IMU sample


@pytest.fixture(scope="module")
def binlog(tmp_path_factory):
    truth = circular_turn_truth(LAT, LON, 500.0, 30.0, math.radians(10.0), 60.0, 100.0)
    s = emulate_sensors(truth, Vehicle("t", "aircraft", ""), "tactical",
                        GnssConfig(rate_hz=5.0), seed=2, imu_rate_hz=100.0)
    imu, g = s.imu, s.gnss
    tu = BOOT_US + np.round(imu.index.to_numpy() * 1e6).astype(np.int64)
    streams = {"IMU": {"TimeUS": tu, "I": 0, **{
        f"{n}{ax.upper()}": imu[f"{col}_{ax}_{u}"].to_numpy()
        for n, col, u in (("Gyr", "w_ib_b", "rad_s"), ("Acc", "f_ib_b", "m_s2"))
        for ax in "xyz"}}}
    tg = BOOT_US + np.round(g.index.to_numpy() * 1e6).astype(np.int64)
    spd = np.hypot(g.vn_m_s, g.ve_m_s).to_numpy()
    streams["GPS"] = {"TimeUS": tg, "Status": 3, "GMS": np.round(g.gps_tow_s * 1e3),
                      "GWk": g.gps_week, "NSats": g.num_sats, "HDop": g.hdop,
                      "Lat": np.degrees(g.lat_rad), "Lng": np.degrees(g.lon_rad),
                      "Alt": g.alt_m, "Spd": spd,
                      "GCrs": np.degrees(np.arctan2(g.ve_m_s, g.vn_m_s)) % 360.0,
                      "VZ": g.vd_m_s}
    streams["GPA"] = {"TimeUS": tg, "VDop": g.vdop, "HAcc": np.hypot(g.sigma_n_m, g.sigma_e_m),
                      "VAcc": g.sigma_d_m, "SAcc": g.sigma_vn_m_s, "SMS": 0, "Delta": 200}
    tp = truth.iloc[::10]  # the onboard estimate at 10 Hz (here: the truth, rounded by POS)
    up = BOOT_US + np.round(tp.index.to_numpy() * 1e6).astype(np.int64)
    streams["POS"] = {"TimeUS": up, "Lat": np.degrees(tp.lat_rad), "Lng": np.degrees(tp.lon_rad),
                      "Alt": tp.alt_m}
    streams["XKF1"] = {"TimeUS": up, "Roll": np.degrees(tp.roll_rad),
                       "Pitch": np.degrees(tp.pitch_rad),
                       "Yaw": np.degrees(tp.yaw_rad) % 360.0, "VN": tp.vn_m_s,
                       "VE": tp.ve_m_s, "VD": tp.vd_m_s}
    path = tmp_path_factory.mktemp("bin") / "flight.BIN"
    counts = write_dataflash(path, streams)
    return path, s, counts, truth


def _dump(path: Path, *args) -> str:
    exe = Path(sys.executable).with_name("mavlogdump.py")
    return subprocess.run([sys.executable, str(exe), *args, str(path)], capture_output=True,
                          text=True, check=True).stdout


def _csv(path: Path, msg: str) -> np.ndarray:
    """mavlogdump --format csv of one message type -> its TimeUS column."""
    lines = _dump(path, "--format", "csv", "--types", msg).strip().splitlines()
    head = lines[0].split(",")
    i = head.index("TimeUS")
    return np.array([float(ln.split(",")[i]) for ln in lines[1:]])


def test_counts_span_and_rate_against_mavlogdump(binlog):
    path, s, counts, _ = binlog
    log = load_log([path], "auto", ImportOptions())
    t_imu, t_gps = _csv(path, "IMU"), _csv(path, "GPS")
    assert counts["IMU"] == t_imu.size == len(log.imu) == len(s.imu)
    assert counts["GPS"] == t_gps.size == len(log.gnss)
    assert len(log.onboard) == _csv(path, "POS").size
    rep = log.timing["imu"]
    assert rep["span_s"] == pytest.approx((t_imu[-1] - t_imu[0]) / 1e6, abs=1e-9)
    assert rep["rate_hz"] == pytest.approx(1e6 / np.median(np.diff(t_imu)), rel=1e-9)
    assert log.timing["gnss"]["rate_hz"] == pytest.approx(5.0, rel=1e-6)
    # GPS week / ms of week tie the boot clock to GPS time (GMS: 1 ms resolution)
    assert log.gps_week0 == int(s.gnss.gps_week.iloc[0])
    tow = log.gps_tow0_s + log.gnss.index.to_numpy()
    assert np.max(np.abs(tow - s.gnss.gps_tow_s.to_numpy())) <= 0.5e-3 + 1e-9


def test_units_as_mavlogdump_reads_them_from_fmtu(binlog):
    """The reader's SI conversions agree with the units the file declares (FMTU + UNIT +
    MULT), as mavlogdump --verbose prints them."""
    path = binlog[0]
    text = _dump(path, "--verbose", "--types", "IMU,GPS,GPA,POS")
    want = {"TimeUS": "µs", "GyrX": "rad/s", "AccX": "m/s/s", "Lat": "deglatitude",
            "Lng": "deglongitude", "Alt": "m", "Spd": "m/s", "GCrs": "degheading",
            "HAcc": "m", "SAcc": "m/s"}
    for field, unit in want.items():
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"{field}:"))
        assert line.split()[2] == unit, line


def test_values_round_trip_within_the_format_resolution(binlog):
    """IMU floats are float32 (relative 6e-8); Lat/Lng are int32 x 1e-7 deg (1.1 cm); Alt
    is int32 x 0.01 m; HAcc is uint16 x 0.01 m (split back into sigma_n = sigma_e by
    the reader as HAcc / sqrt 2)."""
    path, s, _, truth = binlog
    log = load_log([path], "auto", ImportOptions())
    w = log.imu[["w_ib_b_x_rad_s", "w_ib_b_y_rad_s", "w_ib_b_z_rad_s"]].to_numpy()
    w0 = s.imu[["w_ib_b_x_rad_s", "w_ib_b_y_rad_s", "w_ib_b_z_rad_s"]].to_numpy()
    assert np.allclose(w, w0, rtol=1e-6, atol=1e-9)
    g, g0 = log.gnss, s.gnss
    deg = 1e-7 * math.pi / 180.0
    assert np.max(np.abs(g.lat_rad.to_numpy() - g0.lat_rad.to_numpy())) <= 0.5 * deg + 1e-15
    assert np.max(np.abs(g.alt_m.to_numpy() - g0.alt_m.to_numpy())) <= 0.005 + 1e-9
    h = np.hypot(g0.sigma_n_m, g0.sigma_e_m).to_numpy() / math.sqrt(2.0)
    assert np.allclose(g.sigma_n_m.to_numpy(), h, atol=0.005 / math.sqrt(2.0) + 1e-9)
    # the onboard track (POS) is labelled, never truth
    assert log.source["onboard_label"] == "onboard estimate, not truth"
    ob = log.onboard
    shift = log.imu.index[0] - s.imu.index[0]  # the reader's clock minus the emulator's
    lat = np.interp(ob.index.to_numpy() - shift, truth.index.to_numpy(),
                    truth.lat_rad.to_numpy())
    # 1e-7 deg = 1.1 cm on the Earth's radius (6.37e6 m; its 0.3 % spread is immaterial)
    assert np.max(np.abs(ob.lat_rad.to_numpy() - lat)) * 6.37e6 < 0.5 * 1.2e-2
