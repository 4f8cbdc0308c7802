"""Time stamps, units, mounting, vehicles and the outage table: the shared importer pieces."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.reference import outage_table, track_errors
from harness import frames
from harness.config import list_aircraft
from harness.importers import common as cm
from harness.vehicle import Vehicle, load_vehicle


def test_duplicates_and_backward_steps_are_dropped_and_counted():
    t = np.array([0.0, 0.01, 0.01, 0.02, 0.015, 0.03, 0.07, 0.08])
    keep, dup, back = cm.monotonic(t)
    assert t[keep].tolist() == [0.0, 0.01, 0.02, 0.03, 0.07, 0.08]
    assert (dup, back) == (1, 1)
    rep = cm.timing_report(t[keep], dup, back)
    # steps 10,10,10,40,10 ms: median 10 ms -> 100 Hz; one gap (40 ms), the largest step
    assert rep["rate_hz"] == pytest.approx(100.0)
    assert rep["gaps"] == 1 and rep["max_gap_s"] == pytest.approx(0.04)
    assert rep["dropped_duplicates"] == 1 and rep["dropped_backwards"] == 1


def test_jittery_stamps_are_kept_not_resampled():
    rng = np.random.default_rng(0)
    t = np.arange(1000) * 0.005 + rng.uniform(-1e-4, 1e-4, 1000)
    w = np.tile([0.0, 0.0, 0.1], (1000, 1))
    f = np.tile([0.0, 0.0, -9.8], (1000, 1))
    imu = cm.imu_frame(t, np.eye(3), w=w, f=f)
    assert np.array_equal(imu.index.to_numpy(), t)
    # increment = rate x the actual interval, so the sum is rate x span exactly
    assert imu.dtheta_b_z_rad.sum() == pytest.approx(0.1 * (t[-1] - t[0]), rel=1e-12)


def test_mounting_rotation_takes_sensor_axes_to_body_axes():
    """roll 180 deg: sensor z up -> body z down; yaw -90 then maps sensor x, y."""
    v = Vehicle("h", "handheld", "", imu_mounting_rpy_rad=(math.pi, 0.0, -math.pi / 2))
    f_s = np.array([[0.0, 0.0, 9.8]])  # at rest with the sensor's z axis up
    imu = cm.imu_frame(np.array([0.0, 0.01]), v.C_bs, w=np.zeros((2, 3)),
                       f=np.repeat(f_s, 2, axis=0))
    assert imu.f_ib_b_z_m_s2.iloc[0] == pytest.approx(-9.8)
    C = v.C_bs
    assert np.allclose(C @ C.T, np.eye(3)) and np.linalg.det(C) == pytest.approx(1.0)
    assert np.allclose(C, frames.euler_to_dcm(math.pi, 0.0, -math.pi / 2))


def test_unit_detection():
    g = np.tile([0.01, 0.0, -1.0], (100, 1))
    assert cm.detect_accel_unit(g, "x") == "g"
    assert cm.detect_accel_unit(g * 9.80665, "x") == "m_s2"
    with pytest.raises(ValueError, match="neither about 1"):
        cm.detect_accel_unit(g * 3.0, "x")
    w = np.tile([0.0, 0.0, 30.0], (100, 1))
    assert cm.detect_gyro_unit(w) == "deg_s"
    assert cm.detect_gyro_unit(np.radians(w)) == "rad_s"


@pytest.mark.parametrize("name", list_aircraft())
def test_aircraft_tomls_are_vehicles(name):
    v = load_vehicle(name)
    assert v.kind == "aircraft" and v.imu_mounting_rpy_rad == (0.0, 0.0, 0.0)
    assert len(v.imu_lever_arm_b_m) == 3


def test_bad_vehicle_kind(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text('name = "x"\nkind = "boat"\n')
    with pytest.raises(ValueError, match="kind"):
        load_vehicle(str(p))


def test_outage_table_drift_and_recovery():
    """Error 0.1 m outside, growing 1 m/s inside a 10 s window from 20 s, decaying after.
    The reference epochs sit 1 ms before the fix grid (walk_0827's .pos), so the epoch at
    29.999 s already carries the first returning fix's correction (here: back to 0.1 m);
    the drift is the error before it, 29.749 s (END_GUARD_S)."""
    t = np.arange(0.0, 60.0, 0.25) - 0.001
    h = np.where((t >= 20) & (t < 29.9), 0.1 + (t - 20.0), 0.1)
    after = (t > 30) & (t < 40)
    h[after] = 10.1 * np.exp(-(t[after] - 30.0))
    err = pd.DataFrame({"h_m": h}, index=pd.Index(t, name="t_s"))
    (row,) = outage_table(err, [(20.0, 10.0)])
    assert row["max_h_drift_m"] == pytest.approx(29.749 - 20.249)
    assert row["max_h_m"] == pytest.approx(0.1 + 29.749 - 20.0)
    assert row["end_h_m"] == pytest.approx(row["max_h_m"])
    assert row["recovery_peak_h_m"] == pytest.approx(10.1 * math.exp(-0.249))


def test_track_errors_interpolates_to_reference_epochs():
    """A track moving north at 10 m/s sampled at 100 Hz, reference at 4 Hz offset by 1 ms:
    linear interpolation of a straight track is exact."""
    lat0, lon0 = math.radians(45.0), 0.0
    rn = 6.37e6  # a radius to turn metres into latitude; both tracks use the same one
    t = np.arange(0.0, 10.0, 0.01)
    track = pd.DataFrame({"lat_rad": lat0 + 10 * t / rn, "lon_rad": lon0, "alt_m": 0.0,
                          "vn_m_s": 10.0, "ve_m_s": 0.0, "vd_m_s": 0.0},
                         index=pd.Index(t, name="t_s"))
    tr = np.arange(0.001, 9.9, 0.25)
    ref = pd.DataFrame({"lat_rad": lat0 + 10 * tr / rn, "lon_rad": lon0, "alt_m": 0.0,
                        "vn_m_s": 10.0, "ve_m_s": 0.0, "vd_m_s": 0.0},
                       index=pd.Index(tr, name="t_s"))
    e = track_errors(track, ref)
    assert len(e) == len(tr)
    assert e.h_m.max() < 1e-6
