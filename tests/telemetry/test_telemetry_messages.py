"""The message builders: unit scaling per the MAVLink definitions, checked after a real
pack / parse round trip through pymavlink."""
from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pandas as pd
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.earth import geoid_height_egm96
from harness.nav.schemes import NavResult
from harness.telemetry import messages as m
from harness.telemetry.timeline import AIDING_TIMEOUT_S, RunInfo, Timeline

INFO = RunInfo("p", "c172x", "tactical", "loose", 1, 200.0, 1.0, 200.0)


def roundtrip(msg):
    """Pack as system 1:1 and decode with a separate pymavlink parser."""
    tx = mav.MAVLink(None, 1, 1)
    rx = mav.MAVLink(None)
    out = rx.parse_buffer(msg.pack(tx))
    assert out and len(out) == 1 and out[0].get_type() == msg.get_type()
    return out[0]


def nav_row(**kw):
    row = {"t_s": 12.345, "lat_rad": math.radians(45.123456789), "lon_rad": math.radians(-6.5),
           "alt_m": 1234.5678, "vn_m_s": 10.004, "ve_m_s": -52.126, "vd_m_s": 1.23,
           "roll_rad": 0.5, "pitch_rad": -0.1, "yaw_rad": math.radians(-90.0),
           "q_nb_w": 0.9, "q_nb_x": 0.1, "q_nb_y": -0.2, "q_nb_z": 0.3873,
           "w_ib_b_x_rad_s": 0.01, "w_ib_b_y_rad_s": -0.02, "w_ib_b_z_rad_s": 0.03,
           "gps_week": 2300.0, "gps_tow_s": 345612.345}
    row.update(kw)
    return row


def test_global_position_int_scaling():
    r = nav_row()
    g = roundtrip(m.global_position_int(r, home_alt_m=1000.0))
    assert g.time_boot_ms == 12345
    assert abs(g.lat * 1e-7 - 45.123456789) <= 0.5e-7
    assert abs(g.lon * 1e-7 - (-6.5)) <= 0.5e-7
    # alt is MSL: ellipsoid height minus the EGM96 undulation (tests/test_earth.py checks
    # the geoid itself against NGA's points); relative_alt stays ellipsoidal above home.
    n_m = geoid_height_egm96(r["lat_rad"], r["lon_rad"])
    assert g.alt == round((1234.5678 - n_m) * 1000) and g.relative_alt == 234568  # mm
    assert (g.vx, g.vy, g.vz) == (1000, -5213, 123)  # cm/s, NED (vz positive down)
    assert g.hdg == 27000  # yaw -90 deg -> 270.00 deg in cdeg


@pytest.mark.parametrize("yaw_deg, cdeg", [(0.0, 0), (359.996, 0), (359.994, 35999),
                                           (-0.004, 0), (180.0, 18000), (45.5, 4550)])
def test_heading_wraps_to_0_35999(yaw_deg, cdeg):
    assert m.cdeg_heading(math.radians(yaw_deg)) == cdeg


def test_attitude_and_quaternion_are_rad_and_rad_s():
    r = nav_row()
    a = roundtrip(m.attitude(r))
    for got, want in ((a.roll, 0.5), (a.pitch, -0.1), (a.yaw, -math.pi / 2),
                      (a.rollspeed, 0.01), (a.pitchspeed, -0.02), (a.yawspeed, 0.03)):
        assert abs(got - want) < 1e-6
    q = roundtrip(m.attitude_quaternion(r))
    assert np.allclose([q.q1, q.q2, q.q3, q.q4], [0.9, 0.1, -0.2, 0.3873], atol=1e-7)


def test_velocity_fields_saturate_instead_of_wrapping():
    g = m.global_position_int(nav_row(vn_m_s=400.0, ve_m_s=-400.0), 0.0)
    assert (g.vx, g.vy) == (32767, -32768)


def truth_row(**kw):
    row = {"t_s": 3.0, "lat_rad": math.radians(45.0), "lon_rad": math.radians(6.0),
           "alt_m": 1500.0, "vn_m_s": 30.0, "ve_m_s": 40.0, "vd_m_s": -2.5,
           "roll_rad": 0.1, "pitch_rad": 0.05, "yaw_rad": math.radians(370.0),
           "q_nb_w": 1.0, "q_nb_x": 0.0, "q_nb_y": 0.0, "q_nb_z": 0.0,
           "w_ib_b_x_rad_s": 0.1, "w_ib_b_y_rad_s": 0.2, "w_ib_b_z_rad_s": 0.3,
           "f_ib_b_x_m_s2": 0.5, "f_ib_b_y_m_s2": -0.1, "f_ib_b_z_m_s2": -9.8,
           "cas_m_s": 51.4, "p_static_pa": 84556.0, "alt_pressure_m": 1500.0,
           "throttle_cmd_norm": 0.634}
    row.update(kw)
    return row


def test_vfr_hud_from_truth_air_data():
    v = roundtrip(m.vfr_hud(truth_row()))
    assert abs(v.airspeed - 51.4) < 1e-5 and abs(v.groundspeed - 50.0) < 1e-5
    assert v.heading == 10 and v.throttle == 63
    n_m = geoid_height_egm96(math.radians(45.0), math.radians(6.0))
    assert abs(v.alt - (1500.0 - n_m)) < 1e-3 and abs(v.climb - 2.5) < 1e-6  # MSL


def test_sim_state_is_the_truth_with_int_lat_lon():
    s = roundtrip(m.sim_state(truth_row()))
    assert s.lat_int == 450000000 and s.lon_int == 60000000
    assert abs(s.lat - 45.0) < 1e-5 and abs(s.alt - 1500.0) < 1e-3
    assert (s.vn, s.ve, s.vd) == (30.0, 40.0, -2.5)
    assert abs(s.zacc + 9.8) < 1e-6 and abs(s.zgyro - 0.3) < 1e-7
    assert s.std_dev_horz == 0.0


def test_impact_pressure_and_isa_temperature():
    # qc = q (1 + M^2/4 + M^4/40 + ...) for subsonic flow (compressible Bernoulli)
    v = 100.0
    q = 0.5 * 1.225 * v ** 2
    mach = v / 340.294
    assert m.impact_pressure_pa(v) == pytest.approx(q * (1 + mach**2 / 4 + mach**4 / 40),
                                                    rel=2e-3)
    assert m.impact_pressure_pa(0.0) == 0.0
    assert m.isa_temperature_c(0.0) == pytest.approx(15.0)
    assert m.isa_temperature_c(11000.0) == pytest.approx(-56.5)
    assert m.isa_temperature_c(15000.0) == pytest.approx(-56.5)


def test_scaled_pressure_and_highres_imu_units():
    t = truth_row()
    p = roundtrip(m.scaled_pressure(t))
    assert abs(p.press_abs - 845.56) < 1e-3  # hPa
    assert abs(p.press_diff - m.impact_pressure_pa(51.4) / 100) < 1e-3
    assert p.temperature == round(m.isa_temperature_c(1500.0) * 100)  # cdegC
    imu = {"t_s": 3.005, "f_ib_b_x_m_s2": 0.1, "f_ib_b_y_m_s2": 0.2, "f_ib_b_z_m_s2": -9.7,
           "w_ib_b_x_rad_s": 0.001, "w_ib_b_y_rad_s": -0.002, "w_ib_b_z_rad_s": 0.5}
    h = roundtrip(m.highres_imu(imu, t))
    assert h.time_usec == 3005000
    assert abs(h.zacc + 9.7) < 1e-6 and abs(h.zgyro - 0.5) < 1e-7 and h.xmag == 0.0
    assert h.fields_updated == 0x1E3F  # acc, gyro, pressures, p-alt, temperature; no mag


def fix_row(**kw):
    row = {"t_s": 7.0, "t_deliver_s": 7.1, "lat_rad": math.radians(45.0),
           "lon_rad": math.radians(6.0), "alt_m": 1000.25, "vn_m_s": 0.0, "ve_m_s": 50.0,
           "vd_m_s": 0.0, "sigma_n_m": 1.5, "sigma_e_m": 2.0, "sigma_d_m": 3.0,
           "sigma_vn_m_s": 0.05, "sigma_ve_m_s": 0.08, "fix_type": 3.0, "num_sats": 9.0,
           "hdop": 1.117, "vdop": 1.66}
    row.update(kw)
    return row


def test_gps_raw_int_from_a_fix():
    g = roundtrip(m.gps_raw_int(fix_row()))
    assert g.time_usec == 7000000 and g.fix_type == mav.GPS_FIX_TYPE_3D_FIX
    n_m = geoid_height_egm96(math.radians(45.0), math.radians(6.0))
    assert g.lat == 450000000 and g.lon == 60000000
    assert g.alt == round((1000.25 - n_m) * 1000)  # MSL (EGM96)
    assert g.alt_ellipsoid == 1000250
    assert (g.eph, g.epv) == (112, 166)  # DOP x 100
    assert g.vel == 5000 and g.cog == 9000 and g.satellites_visible == 9
    assert g.h_acc == 2500 and g.v_acc == 3000  # mm: hypot(1.5, 2.0) and sigma_d
    assert g.vel_acc == 80  # along the track (east): sigma_ve, mm/s
    assert g.hdg_acc == round(math.degrees(0.08 / 50.0) * 1e5)


def test_gps_raw_int_without_fix():
    nan = float("nan")
    g = roundtrip(m.gps_raw_int(fix_row(fix_type=0.0, lat_rad=nan, lon_rad=nan, alt_m=nan,
                                        hdop=nan, vdop=nan, num_sats=2.0)))
    assert g.fix_type == mav.GPS_FIX_TYPE_NO_FIX and g.lat == 0 and g.satellites_visible == 2
    assert g.eph == g.epv == g.vel == g.cog == 65535


def test_system_time_is_utc_of_the_gps_time():
    s = roundtrip(m.system_time(nav_row()))
    want = (dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc)
            + dt.timedelta(weeks=2300, seconds=345612.345 - 18))
    assert s.time_unix_usec == round(want.timestamp() * 1e6)
    assert s.time_boot_ms == 12345


def test_heartbeat_and_sys_status():
    h = roundtrip(m.heartbeat(True))
    assert (h.type, h.autopilot) == (mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_GENERIC)
    assert h.system_status == mav.MAV_STATE_ACTIVE and h.base_mode & 128
    assert roundtrip(m.heartbeat(False)).system_status == mav.MAV_STATE_BOOT
    imu = {"gyro_saturated": False, "accel_saturated": True}
    s = roundtrip(m.sys_status(imu, fix_row(fix_type=0.0), errors_comm=70000))
    gyro, acc, gps = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO, mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                      mav.MAV_SYS_STATUS_SENSOR_GPS)
    assert s.onboard_control_sensors_present & (gyro | acc | gps) == gyro | acc | gps
    assert s.onboard_control_sensors_health & gyro
    assert not s.onboard_control_sensors_health & (acc | gps)
    assert s.errors_comm == 65535 and s.voltage_battery == 65535


# ------------------------------------------------------------------ estimator messages
def synthetic_filter_result(run_frames) -> NavResult:
    """A filter-shaped NavResult on the real 60 s run: sigma at 1 Hz; one GNSS update per
    second (pos n/e/d, vel n/e/d) with known ratios; the update at 20 s rejects a position;
    no update between 30 and 45 s (an outage)."""
    nav = run_frames["nav"]
    t = np.arange(0.0, 61.0)
    sigma = pd.DataFrame({c: 0.0 for c in ("sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s",
                                           "sigma_roll_rad", "sigma_pitch_rad",
                                           "sigma_yaw_rad", "sigma_bax_m_s2", "sigma_bay_m_s2",
                                           "sigma_baz_m_s2", "sigma_bgx_rad_s",
                                           "sigma_bgy_rad_s", "sigma_bgz_rad_s")}, index=t)
    sigma["sigma_n_m"], sigma["sigma_e_m"], sigma["sigma_d_m"] = 3.0, 4.0, 6.0 + t / 10
    sigma.index.name = "t_s"
    rows = []
    for k in range(1, 61):
        if 30 <= k < 45:
            continue
        for kind, chan, ratio in (("pos", "n", 1.0), ("pos", "e", -2.0), ("pos", "d", 0.5),
                                  ("vel", "n", 0.2), ("vel", "e", -1.5), ("vel", "d", 0.1)):
            rows.append({"t_s": k - 0.1, "t_update_s": float(k), "kind": kind, "channel": chan,
                         "innovation": ratio, "sigma": 1.0, "ratio": ratio,
                         "accepted": not (k == 20 and kind == "pos" and chan == "e")})
    innov = pd.DataFrame(rows)
    return NavResult("loose", nav, sigma=sigma, innovations=innov)


def test_estimator_status_and_ekf_report_scale_sigma_and_ratios(run_frames):
    res = synthetic_filter_result(run_frames)
    tl = Timeline(res.nav, run_frames["truth"], run_frames["imu"], run_frames["gnss"], INFO,
                  sigma=res.sigma, innovations=res.innovations)
    f = tl.filter_at(10.5)
    e = roundtrip(m.estimator_status(10.5, f))
    assert e.time_usec == 10500000
    assert e.pos_horiz_accuracy == pytest.approx(5.0)  # hypot(3, 4)
    assert e.pos_vert_accuracy == pytest.approx(7.0)  # sigma_d at the 10 s epoch
    assert e.pos_horiz_ratio == pytest.approx((2.0 / m.GATE_SIGMA) ** 2)
    assert e.pos_vert_ratio == pytest.approx((0.5 / m.GATE_SIGMA) ** 2)
    assert e.vel_ratio == pytest.approx((1.5 / m.GATE_SIGMA) ** 2)
    abs_pos = mav.ESTIMATOR_POS_HORIZ_ABS | mav.ESTIMATOR_POS_VERT_ABS
    assert e.flags & abs_pos == abs_pos and not e.flags & mav.ESTIMATOR_GPS_GLITCH
    r = roundtrip(m.ekf_status_report(f))
    assert r.pos_horiz_variance == pytest.approx(2.0 / m.GATE_SIGMA)
    assert r.velocity_variance == pytest.approx(1.5 / m.GATE_SIGMA)
    assert r.flags & mav.EKF_POS_HORIZ_ABS and not r.flags & mav.EKF_UNINITIALIZED
    # the update at 20 s rejected a measurement: GPS glitch flags
    f20 = tl.filter_at(20.0)
    assert roundtrip(m.estimator_status(20.0, f20)).flags & mav.ESTIMATOR_GPS_GLITCH
    assert roundtrip(m.ekf_status_report(f20)).flags & mav.EKF_GPS_GLITCHING
    # outage: more than AIDING_TIMEOUT_S without an accepted position -> coasting flags only
    f_out = tl.filter_at(29.0 + AIDING_TIMEOUT_S + 1.0)
    e_out = roundtrip(m.estimator_status(35.0, f_out))
    assert not e_out.flags & mav.ESTIMATOR_POS_HORIZ_ABS
    assert e_out.flags & mav.ESTIMATOR_PRED_POS_HORIZ_ABS
    assert not roundtrip(m.ekf_status_report(f_out)).flags & mav.EKF_POS_HORIZ_ABS


def test_free_inertial_fallbacks(run_frames):
    tl = Timeline(run_frames["nav"], run_frames["truth"], run_frames["imu"],
                  run_frames["gnss"], INFO)
    f = tl.filter_at(30.0)
    assert not f.has_filter
    e = roundtrip(m.estimator_status(30.0, f))
    assert (e.pos_horiz_accuracy, e.pos_vert_accuracy, e.vel_ratio) == (0.0, 0.0, 0.0)
    assert e.flags == (mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_HORIZ
                       | mav.ESTIMATOR_VELOCITY_VERT | mav.ESTIMATOR_PRED_POS_HORIZ_ABS)
    r = roundtrip(m.ekf_status_report(f))
    assert r.flags == mav.EKF_UNINITIALIZED and r.velocity_variance == 0.0
