"""PX4 ULog reader on the real CubeOrange log, checked against pyulog's own ulog_info."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from importer_data import ULOG, need

from harness.importers import ImportOptions, load_log


def ulog_info_counts(path: Path) -> dict[tuple[str, int], int]:
    """(topic, multi id) -> number of data points, as printed by pyulog's ulog_info."""
    exe = Path(sys.executable).with_name("ulog_info")
    text = subprocess.run([str(exe), str(path)], capture_output=True, text=True,
                          check=True).stdout
    return {(m[1], int(m[2])): int(m[3])
            for m in re.finditer(r"^\s*(\w+) \((\d+), \d+\)\s+(\d+)\s+\d+$", text, re.M)}


@pytest.fixture(scope="module")
def log():
    return load_log([need(ULOG)], "auto", ImportOptions())


def test_counts_match_ulog_info(log):
    counts = ulog_info_counts(ULOG)
    assert len(log.imu) == counts[("sensor_combined", 0)]  # vehicle_imu has 12: too few
    assert log.timing["imu"]["topic"] == "sensor_combined"
    assert len(log.gnss) == counts[("vehicle_gps_position", 0)]


def test_rates_units_and_span(log):
    t = log.imu.index.to_numpy()
    # README: ~200 Hz sensor_combined over ~6.5 s; 5 Hz GPS
    assert log.timing["imu"]["rate_hz"] == pytest.approx(200.0, rel=0.05)
    assert t[-1] - t[0] == pytest.approx(6.5, abs=0.2)
    assert log.timing["gnss"]["rate_hz"] == pytest.approx(5.0, rel=0.01)
    # m/s^2 in the log: on the ground |f| is g within the vehicle's vibration
    f = log.imu[["f_ib_b_x_m_s2", "f_ib_b_y_m_s2", "f_ib_b_z_m_s2"]].to_numpy()
    assert np.linalg.norm(f.mean(axis=0)) == pytest.approx(9.81, rel=0.05)
    # increments are rate x interval (the importer's documented rectangle rule)
    dt = np.diff(t)
    assert np.allclose(log.imu.dtheta_b_x_rad.to_numpy()[1:],
                       log.imu.w_ib_b_x_rad_s.to_numpy()[1:] * dt)


def test_gps_time_and_fix_units(log):
    g = log.gnss
    # lat/lon in 1e-7 deg in the log: a latitude in radians is within +-pi/2
    assert np.all(np.abs(g.lat_rad) < np.pi / 2) and np.all(np.abs(g.lon_rad) < np.pi)
    assert log.gps_week0 > 2000  # a 2020s log: GPS week counted from 1980
    tow = g.gps_tow_s.to_numpy()
    assert np.allclose(np.diff(tow), np.diff(g.index.to_numpy()))  # one clock


def test_ulog_without_gps_is_refused(tmp_path, capsys):
    """A log cut before its first GPS message: exit 2 naming the file and the missing topic."""
    from harness.cli import main
    from harness.importers.ulog import read_ulog

    data = need(ULOG).read_bytes()
    lo, hi = 0, len(data)  # bisect for a prefix that has IMU data and no GPS message yet
    cut = None
    for _ in range(30):
        mid = (lo + hi) // 2
        p = tmp_path / "cut.ulg"
        p.write_bytes(data[:mid])
        try:
            u = read_ulog(p)
            names = {d.name for d in u.data_list}
        except ValueError:
            names = set()
        if "vehicle_gps_position" in names:
            hi = mid
        else:
            lo = mid
            if "sensor_combined" in names:
                cut = mid
    assert cut is not None
    p.write_bytes(data[:cut])
    out = tmp_path / "run"
    assert main(["process", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and "no GPS topic" in err
    assert not out.exists()
