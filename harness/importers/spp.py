"""Standalone single-point (SPP) fixes computed by the harness from a log's raw observables.

A u-blox log's NAV-PVT is the receiver's own solution (on walk_0827 an RTK one, equal to
the folder's .pos reference); to grade a filter against that reference it needs fixes that
are not the reference: these, from RXM-RAWX pseudoranges / Doppler and the RXM-SFRBX
broadcast ephemerides (harness.importers.rawx), solved epoch by epoch by the receiver
model's own weighted least squares (harness.sensors.pvt: Gauss-Newton on
p_s = |R3 r_s - x| + b with the broadcast satellite clock, Klobuchar when logged and the
Saastamoinen troposphere; velocity and clock drift from the range rates).

The iteration starts at the Earth's centre, so the fix owes nothing to NAV-PVT (the only
use of NAV-PVT left is the elevation of each satellite for the troposphere mapping, in
rawx.py: a metre of receiver position changes it by ~1e-7 rad, nothing at the fix's level).

Reported sigmas: the solver's DOP x range sigma, where the range sigma also carries the
unmodelled ionosphere when the log has no Klobuchar page: L1 vertical delay
IONO_VERTICAL_M (1 sigma, a mid-latitude daytime figure: 2-10 m, Klobuchar 1987 / Misra &
Enge 2nd ed. 5.3) times the thin-shell obliquity factor (IS-GPS-200 20.3.3.5.2.5:
F = 1 + 16 (0.53 - E/pi)^3, E in semicircles). With four satellites the solution is exactly
determined: the weights change the sigmas, not the fix.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from harness.importers import common as cm
from harness.sensors.pvt import least_squares_fixes

IONO_VERTICAL_M = 5.0
_ARRAYS = ("sat_x_m", "sat_y_m", "sat_z_m", "sat_vx_m_s", "sat_vy_m_s", "sat_vz_m_s",
           "pseudorange_m", "range_rate_m_s", "sat_clock_m", "sat_clock_drift_m_s",
           "iono_m", "tropo_m", "sigma_pr_m", "sigma_rr_m_s", "elevation_rad", "azimuth_rad")


def obliquity(el_rad: np.ndarray) -> np.ndarray:
    """Thin-shell ionosphere slant factor (IS-GPS-200 20.3.3.5.2.5)."""
    e = np.asarray(el_rad, float) / np.pi
    return 1.0 + 16.0 * (0.53 - e) ** 3


def _epoch_arrays(raw: pd.DataFrame):
    """(epoch times, {name: (N, S) array}, used (N, S)) from the long raw table."""
    t, row = np.unique(raw["t_s"].to_numpy(float), return_inverse=True)
    prns, col = np.unique(raw["prn"].to_numpy(), return_inverse=True)
    used = np.zeros((t.size, prns.size), bool)
    used[row, col] = True
    arrs = {}
    for k in _ARRAYS:
        a = np.zeros((t.size, prns.size))
        a[row, col] = raw[k].to_numpy(float)
        arrs[k] = a
    arrs["sigma_pr_m"] = np.where(used, arrs["sigma_pr_m"], 1.0)
    arrs["sigma_rr_m_s"] = np.where(used, arrs["sigma_rr_m_s"], 1.0)
    return t, arrs, used


def spp_fixes(log, iono_vertical_m: float = IONO_VERTICAL_M) -> pd.DataFrame:
    """GnssFixes (GNSS_FIX_COLS) solved from ``log.gnss_raw``; epochs with fewer than four
    satellites are fix_type 0. ValueError when the log has no raw observables."""
    raw = log.gnss_raw
    if raw is None or raw.empty:
        raise ValueError(f"--fixes spp: {log.source.get('files')} holds no raw GNSS "
                         "observables with satellite positions (RXM-RAWX + RXM-SFRBX in a "
                         "u-blox stream); use --fixes receiver")
    t, a, used = _epoch_arrays(raw)
    zero = np.zeros((t.size, 3))
    white = least_squares_fixes(a, used, zero, zero, iterations=10)
    sol, corr = white, np.zeros((t.size, 3))
    if not np.any(a["iono_m"]):  # no ionosphere model in the log: its size goes to sigma,
        slant = iono_vertical_m * obliquity(a["elevation_rad"])  # as the correlated share
        a = {**a, "sigma_pr_m": np.sqrt(a["sigma_pr_m"] ** 2 + slant**2)}
        sol = least_squares_fixes(a, used, zero, zero, iterations=10)
        corr = np.sqrt(np.clip(sol.sigma_ned**2 - white.sigma_ned**2, 0.0, None))
    ok = sol.ok & np.isfinite(sol.lat)
    week0, tow0 = int(log.gps_week0), float(log.gps_tow0_s)
    gps = cm.gps_seconds(week0, tow0) + t
    cols = {"lat_rad": sol.lat, "lon_rad": sol.lon, "alt_m": sol.alt,
            "vn_m_s": sol.v_n[:, 0], "ve_m_s": sol.v_n[:, 1], "vd_m_s": sol.v_n[:, 2],
            "sigma_n_m": sol.sigma_ned[:, 0], "sigma_e_m": sol.sigma_ned[:, 1],
            "sigma_d_m": sol.sigma_ned[:, 2], "sigma_corr_n_m": corr[:, 0],
            "sigma_corr_e_m": corr[:, 1], "sigma_corr_d_m": corr[:, 2],
            "sigma_vn_m_s": sol.sigma_v_ned[:, 0],
            "sigma_ve_m_s": sol.sigma_v_ned[:, 1], "sigma_vd_m_s": sol.sigma_v_ned[:, 2],
            "fix_type": np.where(ok, 3, 0), "num_sats": used.sum(axis=1),
            "gps_week": (gps // cm.GPS_WEEK_S).astype(np.int64),
            "gps_tow_s": gps % cm.GPS_WEEK_S, "clock_bias_m": sol.clock_bias_m,
            "clock_drift_m_s": sol.clock_drift_m_s}
    return cm.fixes_frame(t, cols)
