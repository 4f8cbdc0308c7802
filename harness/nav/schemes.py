"""One entry point for every navigation scheme: ``navigate(scheme, ...) -> NavResult``.

Schemes (the source paper's ways of combining the SINS and GNSS):
    free   separate / uncoupled: strapdown alone from the initial state
    loose  loosely coupled error-state EKF on GNSS position/velocity fixes (+ RTS smoother)
    tight  tightly coupled error-state EKF on pseudoranges and Doppler (+ RTS smoother)

Run-folder files written from a NavResult (see ``harness.pipeline.write_nav_outputs``):
    nav.parquet            NAV_COLS at the CG, IMU rate (forward filter for loose/tight)
    nav_smoothed.parquet   same columns, RTS-smoothed (filter schemes only)
    sigma.parquet          1-sigma of every filter state at the filter epochs, NED-resolved
                           (SIGMA_COLS; filter schemes only)
    innovations.parquet    one row per scalar measurement (INNOVATION_COLS)
    states.parquet         estimated sensor errors (biases, scale factors, clock) per epoch
"""
from __future__ import annotations

from dataclasses import dataclass, field

from harness.nav.coupling import COUPLINGS, coupling_class

#: the registered coupling schemes (harness.nav.coupling.COUPLINGS)
SCHEMES = tuple(COUPLINGS)

#: sigma.parquet columns (index t_s = filter epoch): position NED (m), velocity NED (m/s),
#: attitude roll/pitch/yaw (rad), accelerometer / gyro residual biases (body, SI).
SIGMA_COLS = ("sigma_n_m", "sigma_e_m", "sigma_d_m",
              "sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s",
              "sigma_roll_rad", "sigma_pitch_rad", "sigma_yaw_rad",
              "sigma_bax_m_s2", "sigma_bay_m_s2", "sigma_baz_m_s2",
              "sigma_bgx_rad_s", "sigma_bgy_rad_s", "sigma_bgz_rad_s")

#: innovations.parquet columns (RangeIndex): t_s (time of validity), t_update_s (when it
#: was applied), kind ("pos", "vel", "pr", "rr", "zupt"), channel ("n"/"e"/"d" or "G07"),
#: innovation (measured minus predicted, SI), sigma (sqrt of the innovation variance),
#: ratio (innovation / sigma), accepted (bool, False = rejected by the gate), weight (1 =
#: full update, 0 = rejected, between: Huber down-weighted), inflated (bool: this kind's
#: run of rejections widened the covariance at this epoch); see harness.nav.integrity.
INNOVATION_COLS = ("t_s", "t_update_s", "kind", "channel", "innovation", "sigma", "ratio",
                   "accepted", "weight", "inflated")


@dataclass(frozen=True)
class NavResult:
    scheme: str
    nav: pd.DataFrame
    nav_smoothed: pd.DataFrame | None = None
    sigma: pd.DataFrame | None = None
    sigma_smoothed: pd.DataFrame | None = None
    innovations: pd.DataFrame | None = None
    states: pd.DataFrame | None = None
    info: dict = field(default_factory=dict)  # filter bookkeeping for metrics.json
    #: {"t_s": (J,), "filtered": (J, 9, 9), "smoothed": (J, 9, 9)}: covariance of the NED
    #: position, NED velocity and NED small-angle attitude errors at the filter epochs
    covariance: dict | None = None
    #: extra run-folder tables of the scheme, {name: frame} -> name.parquet (e.g. the deep
    #: receiver's tracking log)
    frames: dict = field(default_factory=dict)


def check_scheme(name: str) -> str:
    coupling_class(name)  # ValueError naming the registered schemes
    return name
