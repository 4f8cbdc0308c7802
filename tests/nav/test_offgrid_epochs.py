"""GNSS fixes whose time of validity falls between IMU samples (recorded logs).

The same simulated takeoff, the same emulated sensors and the same fix errors, once with
the fixes on the IMU grid (t_v = whole seconds, 100 Hz IMU) and once moved half an IMU
interval earlier (t_v - 5 ms, the truth's 200 Hz sample before): the off-grid fixes carry
the truth antenna motion over those 5 ms, so they are as true at their new time as the
originals at theirs. The filter then uses the IMU sample at or before t_v and carries the
residual dt into the measurement (harness.nav.filter._Pass.state_at_validity).
"""
from __future__ import annotations

import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.scoring import nav_errors
from harness import frames
from harness.config import load_aircraft
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors
from harness.sensors.gnss import antenna_state
from harness.sensors.gnss_config import GnssConfig

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402

AC = load_aircraft("c172x")


def truth():
    return flown("takeoff_short", "c172x").truth


def _ned_vel(a):
    return np.einsum("kij,kj->ki", frames.C_ne(a.lat, a.lon), a.v_e)


def _shifted(sensors, truth_df):
    """The fixes one truth sample (dt) earlier, moved with the truth antenna."""
    t = truth_df.index.to_numpy(dtype=float)
    fx = sensors.gnss.iloc[1:]  # the fix at t = 0 precedes the IMU (never used)
    rows = np.searchsorted(t, fx.index.to_numpy(dtype=float) - 1e-9)
    assert np.allclose(t[rows], fx.index.to_numpy()) and rows.min() > 0
    a0, a1 = (antenna_state(truth_df, AC.gnss_antenna_b_m, r) for r in (rows, rows - 1))
    dt = t[rows] - t[rows - 1]
    off = fx.copy()
    off["lat_rad"] += a1.lat - a0.lat
    off["lon_rad"] += a1.lon - a0.lon
    off["alt_m"] += a1.alt - a0.alt
    dv = _ned_vel(a1) - _ned_vel(a0)
    for i, col in enumerate(("vn_m_s", "ve_m_s", "vd_m_s")):
        off[col] += dv[:, i]
    off.index = pd.Index(fx.index.to_numpy() - dt, name=fx.index.name)
    off["t_deliver_s"] -= dt
    return off, float(dt[0])


@lru_cache(maxsize=None)
def runs():
    tr = truth()
    s = emulate_sensors(tr, AC, "tactical", GnssConfig(), 1, 100.0)
    off, dt = _shifted(s, tr)
    t_imu = s.imu.index.to_numpy()
    assert np.min(np.abs(off.index.to_numpy()[:, None] - t_imu[None, :]), axis=1).min() > 1e-3
    on = navigate("loose", tr, s, AC)
    s_off = type(s)(s.imu, off, s.gnss_raw, s.imu_spec, s.imu_instance, s.gnss_config, s.seed)
    return on, navigate("loose", tr, s_off, AC), dt


def on_fixes():
    return emulate_sensors(truth(), AC, "tactical", GnssConfig(), 1, 100.0).gnss


def _bound_m(dt, fixes):
    """The model error of one off-grid fix and its effect on the estimate.
    Position: r(t_v) ~ r_k + v_k dt errs by |a| dt^2 / 2, and the antenna lever term uses
    the attitude of sample k: |w| dt |l|. Velocity: the linear interpolation of v errs by
    |jerk| h dt / 2 (h the IMU interval) and the lever term by |wdot| dt |l|.
    A position perturbation e_p reaches the position estimate with a gain of at most 1 (the
    steady-state gain from a position fix to the position estimate); a velocity
    perturbation e_v is integrated over the filter's position memory T_c = sigma_pos /
    sigma_vel of the fixes (how long position fixes need to overrule velocity fixes):
    |d pos| <= max e_p + T_c max(mean of e_v over T_c). Maxima over the flight, from the
    truth (uncorrected, the fix would be off by |v| dt, 0.2 m at 42 m/s: well above)."""
    tr = truth()
    t = tr.index.to_numpy(dtype=float)
    v = tr[["vn_m_s", "ve_m_s", "vd_m_s"]].to_numpy()
    a = np.gradient(v, t, axis=0)
    jerk = np.linalg.norm(np.gradient(a, t, axis=0), axis=1)
    w = np.linalg.norm(tr[[f"w_ib_b_{ax}_rad_s" for ax in "xyz"]].to_numpy(), axis=1)
    wdot = np.linalg.norm(tr[[f"wdot_ib_b_{ax}_rad_s2" for ax in "xyz"]].to_numpy(), axis=1)
    lever = float(np.linalg.norm(np.subtract(AC.gnss_antenna_b_m, AC.imu_lever_arm_b_m)))
    h = 0.01  # the IMU interval (100 Hz)
    e_p = float(np.max(np.linalg.norm(a, axis=1) * dt**2 / 2 + w * dt * lever))
    e_v = jerk * h * dt / 2 + wdot * dt * lever
    T_c = float(fixes["sigma_n_m"].median() / fixes["sigma_vn_m_s"].median())
    n = int(T_c / np.median(np.diff(t)))
    return e_p + T_c * float(pd.Series(e_v).rolling(n, min_periods=1).mean().max())


def test_off_grid_fixes_agree_with_on_grid_within_the_model_error():
    on, off, dt = runs()
    assert abs(dt - 0.005) < 1e-9
    d = (on.nav[["lat_rad", "lon_rad", "alt_m"]] - off.nav[["lat_rad", "lon_rad", "alt_m"]])
    lat = on.nav["lat_rad"].to_numpy()
    r_m = 6.37e6
    dn, de = d["lat_rad"].to_numpy() * r_m, d["lon_rad"].to_numpy() * r_m * np.cos(lat)
    dpos = np.sqrt(dn**2 + de**2 + d["alt_m"].to_numpy() ** 2)
    bound = _bound_m(dt, on_fixes())
    assert np.max(dpos) < bound, (np.max(dpos), bound)
    # and both are as accurate as each other against the truth (same fix errors)
    e_on, e_off = (nav_errors(r.nav, truth()) for r in (on, off))
    h_on, h_off = (np.hypot(e["north_m"], e["east_m"]) for e in (e_on, e_off))
    assert abs(np.sqrt(np.mean(h_on**2)) - np.sqrt(np.mean(h_off**2))) < bound
    # every fix was used: none dropped for not falling on an IMU sample
    assert len(off.innovations) == len(on.innovations)


def test_a_non_uniform_imu_clock_is_accepted():
    """Jittered IMU timestamps (the increments unchanged): the filter runs, each fix is
    placed by its time, not by a rate."""
    on, _, _ = runs()
    tr = truth()
    s = emulate_sensors(tr, AC, "tactical", GnssConfig(), 1, 100.0)
    t = s.imu.index.to_numpy(dtype=float)
    rng = np.random.default_rng(3)
    tj = t + np.concatenate([[0.0], rng.uniform(-2e-3, 2e-3, len(t) - 1)])
    imu = s.imu.copy()
    imu.index = pd.Index(tj, name=s.imu.index.name)
    s_j = type(s)(imu, s.gnss, s.gnss_raw, s.imu_spec, s.imu_instance, s.gnss_config, s.seed)
    res = navigate("loose", tr, s_j, AC)
    assert len(res.innovations) == len(on.innovations)
    assert np.isfinite(res.nav["lat_rad"]).all()
