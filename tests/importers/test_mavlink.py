"""MAVLink .tlog reader on a .tlog the harness itself wrote (its telemetry message builders
and TlogWriter), checked against pymavlink's own mavlogdump."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.flight.analytic import circular_turn_truth
from harness.importers import ImportOptions, load_log
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import GnssConfig
from harness.vehicle import Vehicle

LAT, LON = math.radians(47.0), math.radians(8.0)


@pytest.fixture(scope="module")
def tlog(tmp_path_factory):
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from harness.telemetry import messages as msg
    from harness.telemetry.tlog import TlogWriter

    truth = circular_turn_truth(LAT, LON, 500.0, 30.0, math.radians(10.0), 60.0, 100.0)
    veh = Vehicle("t", "aircraft", "")
    s = emulate_sensors(truth, veh, "tactical", GnssConfig(rate_hz=5.0), seed=1,
                        imu_rate_hz=50.0)
    path = tmp_path_factory.mktemp("tlog") / "flight.tlog"
    enc = mav.MAVLink(None, 1, 1)
    w = TlogWriter(path)
    unix0 = 1_700_000_000_000_000
    events = [(t, 0, r) for t, r in zip(s.imu.index, s.imu.to_dict("records"))]
    events += [(t, 1, r) for t, r in zip(s.gnss.index, s.gnss.to_dict("records"))]
    for t, kind, r in sorted(events, key=lambda e: (e[0], e[1])):
        r = {**r, "t_s": t}
        tr = truth.iloc[int(round(t * 100))]
        air = {"p_static_pa": 95461.0, "cas_m_s": 30.0, "alt_pressure_m": 500.0}  # ISA 500 m
        m = msg.highres_imu(r, air) if kind == 0 else msg.gps_raw_int(r)
        w.write(unix0 + int(t * 1e6), m.pack(enc))
        if kind == 1:
            nav = {**tr.to_dict(), "t_s": t, "gps_week": r["gps_week"], "gps_tow_s": r["gps_tow_s"]}
            w.write(unix0 + int(t * 1e6), msg.system_time(nav).pack(enc))
            w.write(unix0 + int(t * 1e6), msg.global_position_int(nav, 500.0).pack(enc))
    w.close()
    return path, s


def mavlogdump_count(path: Path, msg_type: str) -> int:
    exe = Path(sys.executable).with_name("mavlogdump.py")
    out = subprocess.run([sys.executable, str(exe), "--types", msg_type, str(path)],
                         capture_output=True, text=True, check=True).stdout
    return sum(1 for ln in out.splitlines() if msg_type in ln)


def test_counts_against_mavlogdump(tlog):
    path, s = tlog
    log = load_log([path], "auto", ImportOptions())
    assert len(log.imu) == mavlogdump_count(path, "HIGHRES_IMU") == len(s.imu)
    assert len(log.gnss) == mavlogdump_count(path, "GPS_RAW_INT") == len(s.gnss)


def test_rates_units_span_and_values(tlog):
    path, s = tlog
    log = load_log([path], "tlog", ImportOptions())
    assert log.timing["imu"]["rate_hz"] == pytest.approx(50.0, rel=1e-3)
    assert log.timing["gnss"]["rate_hz"] == pytest.approx(5.0, rel=1e-3)
    span = s.imu.index[-1] - s.imu.index[0]
    assert log.imu.index[-1] - log.imu.index[0] == pytest.approx(span, abs=2e-6)  # us stamps
    # HIGHRES_IMU carries float32 m/s^2 and rad/s: the values come back to float32 precision
    assert np.allclose(log.imu.f_ib_b_z_m_s2.to_numpy(), s.imu.f_ib_b_z_m_s2.to_numpy(),
                       rtol=1e-6)
    assert np.allclose(log.imu.w_ib_b_x_rad_s.to_numpy(), s.imu.w_ib_b_x_rad_s.to_numpy(),
                       rtol=1e-6, atol=1e-9)
    ok = s.gnss.fix_type.to_numpy() >= 3
    # degE7 quantisation: 1e-7 deg = 1.7e-9 rad
    assert np.allclose(log.gnss.lat_rad.to_numpy()[ok], s.gnss.lat_rad.to_numpy()[ok], atol=2e-9)
    # h_acc = hypot(sigma_n, sigma_e) in mm on the way out, split evenly on the way in: the
    # horizontal RMS survives to the millimetre
    assert np.allclose(np.hypot(log.gnss.sigma_n_m, log.gnss.sigma_e_m).to_numpy()[ok],
                       np.hypot(s.gnss.sigma_n_m, s.gnss.sigma_e_m).to_numpy()[ok], atol=1e-3)
    # GPS time from SYSTEM_TIME: the fixes' own time of week to the millisecond
    assert np.allclose(log.gnss.gps_tow_s.to_numpy(), s.gnss.gps_tow_s.to_numpy(), atol=2e-3)


def test_tlog_processes_end_to_end(tlog, tmp_path):
    from harness.cli import main

    path, _ = tlog
    out = tmp_path / "run"
    assert main(["process", str(path), "--imu", "tactical", "--scheme", "loose",
                 "--init", "gnss", "--out", str(out)]) == 0
    assert (out / "nav.parquet").is_file() and (out / "onboard.parquet").is_file()
    import json

    m = json.loads((out / "metrics.json").read_text())
    # GLOBAL_POSITION_INT here carries the truth, but the reader cannot know it: it is
    # labelled as the onboard estimate and compared as such (mm quantised, cm/s velocity)
    assert m["vs_onboard"]["label"] == "onboard estimate, not truth"
    assert m["vs_onboard"]["epochs"] > 250
    assert m["vs_onboard"]["position"]["rms_h_m"] < 10.0
