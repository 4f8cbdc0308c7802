"""The DataFlash reader on a .BIN the harness did not write (tests/data/dataflash_signalviewer:
a third-party example log, synthetic; its README says why it is not a recorded flight),
checked against what pymavlink's mavlogdump.py reports about the same file."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.importers import ImportOptions, load_log
from harness.importers.common import GPS_WEEK_S, gps_seconds

BIN = Path(__file__).parents[1] / "data" / "dataflash_signalviewer" / "copter_flight.bin"


def _dump_csv(msg: str) -> dict[str, np.ndarray]:
    exe = Path(sys.executable).with_name("mavlogdump.py")
    out = subprocess.run([sys.executable, str(exe), "--format", "csv", "--types", msg,
                          str(BIN)], capture_output=True, text=True, check=True).stdout
    lines = out.strip().splitlines()
    head = lines[0].split(",")
    rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    return {k: rows[:, i] for i, k in enumerate(head)}


@pytest.fixture(scope="module")
def loaded():
    return load_log([BIN], "auto", ImportOptions()), _dump_csv("IMU"), _dump_csv("GPS")


def test_counts_span_and_rates_against_mavlogdump(loaded):
    log, imu, gps = loaded
    assert log.source["format"] == "dataflash"
    first = imu["I"] == imu["I"].min()  # the reader takes the first IMU instance
    t_imu, t_gps = imu["TimeUS"][first] / 1e6, gps["TimeUS"] / 1e6
    assert len(log.imu) == t_imu.size == 6150 and len(log.gnss) == t_gps.size == 615
    ti, tg = log.timing["imu"], log.timing["gnss"]
    # span and rate from the dump's own time stamps (1 us: TimeUS resolution)
    assert ti["span_s"] == pytest.approx(t_imu[-1] - t_imu[0], abs=1e-6)
    assert tg["span_s"] == pytest.approx(t_gps[-1] - t_gps[0], abs=1e-6)
    assert ti["rate_hz"] == pytest.approx(1.0 / np.median(np.diff(t_imu)), rel=1e-9)
    assert tg["rate_hz"] == pytest.approx(1.0 / np.median(np.diff(t_gps)), rel=1e-9)
    assert ti["gaps"] == 0 and ti["dropped_duplicates"] == 0
    assert log.onboard is None  # no POS in this log


def test_units_are_the_files_own(loaded):
    """IMU in m/s/s and rad/s, GPS in degrees (the file's UNIT / FMTU records, via
    mavlogdump): the frames carry them in SI unchanged (float32 in the file)."""
    log, imu, gps = loaded
    for ax in "xyz":
        assert np.array_equal(log.imu[f"f_ib_b_{ax}_m_s2"].to_numpy(), imu[f"Acc{ax.upper()}"])
        assert np.array_equal(log.imu[f"w_ib_b_{ax}_rad_s"].to_numpy(), imu[f"Gyr{ax.upper()}"])
    np.testing.assert_allclose(np.degrees(log.gnss.lat_rad.to_numpy()), gps["Lat"], rtol=1e-15)
    np.testing.assert_allclose(np.degrees(log.gnss.lon_rad.to_numpy()), gps["Lng"], rtol=1e-15)
    # a multirotor's specific force in m/s^2 is of order g (a unit slip would be 9.8x off)
    f = np.linalg.norm(log.imu[["f_ib_b_x_m_s2", "f_ib_b_y_m_s2", "f_ib_b_z_m_s2"]], axis=1)
    assert abs(np.median(f) / 9.80665 - 1.0) < 0.2


def test_gps_time_from_week_and_ms(loaded):
    """The run clock's GPS time equals each fix's GWk / GMS to the 1 ms of GMS."""
    log, _, gps = loaded
    ok = gps["GWk"] > 0
    t0 = gps_seconds(log.gps_week0, log.gps_tow0_s)
    fix_gps = gps["GWk"][ok] * GPS_WEEK_S + gps["GMS"][ok] / 1e3
    assert np.max(np.abs(t0 + log.gnss.index.to_numpy()[ok] - fix_gps)) < 1e-3 + 1e-6
    assert math.isfinite(t0)
