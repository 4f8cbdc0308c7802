"""Column-name constants of the sensor DataFrames (candidates to move to conventions.py).

ImuSamples (``imu.parquet``), indexed by ``t_s`` (output epochs ``k * dt_out``):
    increments over (t_{k-1}, t_k] and the matching interval-mean rates (rate = increment /
    dt), all *measured* (errors included), plus saturation flags. The first row's increments
    are zeros; its rates are the error model applied to the truth's instantaneous rates.

GnssFixes (``gnss.parquet``), indexed by ``t_s`` = time of validity of the fix:
    antenna position/velocity (NED velocity at the antenna), reported 1-sigma values,
    delivery time, GPS time, fix type, satellites used, DOPs, receiver clock.
    Rows without a fix (``fix_type == 0``) carry NaN position/velocity/sigma/DOP; use
    :func:`harness.sensors.gnss.valid_fixes` before ``conventions.validate``.

GnssRaw (``gnss_raw.parquet``), long format with a RangeIndex, one row per tracked
satellite and epoch (sorted by ``t_s`` then ``prn``).
"""
from __future__ import annotations

from harness.conventions import (
    DTHETA_COLS,
    DV_COLS,
    POSITION_COLS,
    RATE_COLS,
    SPECIFIC_FORCE_COLS,
    VELOCITY_COLS,
)

# ------------------------------------------------------------------------------ IMU
IMU_FLAG_COLS = ("gyro_saturated", "accel_saturated")
IMU_COLS = DTHETA_COLS + DV_COLS + RATE_COLS + SPECIFIC_FORCE_COLS + IMU_FLAG_COLS

# ------------------------------------------------------------------------------ GNSS fixes
GNSS_TIME_COLS = ("t_deliver_s", "gps_week", "gps_tow_s")
GNSS_SIGMA_COLS = (
    "sigma_n_m", "sigma_e_m", "sigma_d_m",
    "sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s",
)
#: the part of the reported position sigma that is time-correlated (least-squares fixes:
#: the slow terms of the receiver's range-error budget, harness.sensors.budget, in the
#: honest world, the multipath in the known world; modelled fixes: the Gauss-Markov part):
#: a filter models it as a state
GNSS_CORR_SIGMA_COLS = ("sigma_corr_n_m", "sigma_corr_e_m", "sigma_corr_d_m")
GNSS_QUALITY_COLS = ("fix_type", "num_sats", "hdop", "vdop", "pdop")
GNSS_CLOCK_COLS = ("clock_bias_m", "clock_drift_m_s")
GNSS_FIX_COLS = (
    GNSS_TIME_COLS + POSITION_COLS + VELOCITY_COLS + GNSS_SIGMA_COLS + GNSS_CORR_SIGMA_COLS
    + GNSS_QUALITY_COLS
    + GNSS_CLOCK_COLS
)
#: fix_type values (u-blox style): no fix, 3-D fix.
FIX_NONE = 0
FIX_3D = 3

# ------------------------------------------------------------------------------ GNSS raw
SAT_POS_COLS = ("sat_x_m", "sat_y_m", "sat_z_m")  # ECEF at transmit time (broadcast frame)
SAT_VEL_COLS = ("sat_vx_m_s", "sat_vy_m_s", "sat_vz_m_s")
ANT_POS_COLS = ("ant_x_m", "ant_y_m", "ant_z_m")  # true antenna ECEF at receive time
GNSS_RAW_COLS = (
    ("t_s", "gps_week", "gps_tow_s", "prn")
    + SAT_POS_COLS
    + SAT_VEL_COLS
    + (
        "pseudorange_m",
        "range_rate_m_s",
        "doppler_hz",
        "cn0_db_hz",
        "elevation_rad",
        "azimuth_rad",
        "sigma_pr_m",
        "sigma_rr_m_s",
        # the receiver's correlated range-error budget (harness.sensors.budget), 1-sigma
        "sigma_corr_pr_m",
        # modelled error terms (truth, for tests and for tightly coupled filters' models)
        "iono_m",
        "tropo_m",
        "sat_clock_m",
        "sat_clock_drift_m_s",
        "multipath_m",
        "transit_time_s",
        "range_m",
        "range_rate_geom_m_s",
    )
    + GNSS_CLOCK_COLS
    + ANT_POS_COLS
)
