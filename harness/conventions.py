"""Frames, units and column names used everywhere in the harness.

Read this module first: every other stage relies on what is written here.

Frames (Groves' letters)
------------------------
- ``i``  Earth-centred inertial. Coincides with ``e`` at ``t_s = 0`` and turns with
  respect to it about z at the WGS-84 Earth rate.
- ``e``  Earth-centred Earth-fixed, WGS-84.
- ``n``  local geodetic North-East-Down at the point of interest.
- ``b``  body: x forward, y right wing, z down; origin at the centre of gravity (CG).

Names carry the frame and the unit: ``vel_n_m_s``, ``pos_e_m``, ``f_ib_b_m_s2`` (specific
force of b with respect to i, resolved in b), ``w_ib_b_rad_s``. ``C_nb`` maps b-frame vectors
into n (``v_n = C_nb @ v_b``). ``q_nb`` is the quaternion of the same rotation, scalar first.
Euler angles are 3-2-1 (yaw, pitch, roll) of b relative to n.

Units: SI inside. Degrees, feet, knots and g appear only at the edges (TOML keys carry the
unit, e.g. ``bank_deg``). ``alt_m`` is height above the WGS-84 ellipsoid.

Time: one float64 clock ``t_s``, seconds from the start of the run. Sample epochs are integer
ticks times the period (``t_s = k * dt``), so epochs from different streams match exactly.

Increments: the row at ``t_k`` of ``dtheta_b_*_rad`` / ``dv_b_*_m_s`` holds the integral of
``w_ib_b`` / ``f_ib_b`` over ``(t_{k-1}, t_k]`` (what a real IMU delivers at ``t_k``). The
first row holds zeros.

Noise densities are root-PSD in SI (rad/s/sqrt(Hz), m/s^2/sqrt(Hz)).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

# --------------------------------------------------------------------------------------
# Unit conversions (exact by definition where a definition exists)
# --------------------------------------------------------------------------------------
FT_TO_M = 0.3048
M_TO_FT = 1.0 / FT_TO_M
KT_TO_M_S = 1852.0 / 3600.0
M_S_TO_KT = 1.0 / KT_TO_M_S
LBF_TO_N = 4.4482216152605
SLUG_TO_KG = 14.593902937206364
PSF_TO_PA = LBF_TO_N / FT_TO_M**2
DEG_TO_RAD = np.pi / 180.0
RAD_TO_DEG = 180.0 / np.pi
G0_M_S2 = 9.80665  # standard gravity, only for expressing load factors in g
FPM_TO_M_S = FT_TO_M / 60.0

INDEX = "t_s"

# --------------------------------------------------------------------------------------
# Column sets
# --------------------------------------------------------------------------------------
POSITION_COLS = ("lat_rad", "lon_rad", "alt_m")
VELOCITY_COLS = ("vn_m_s", "ve_m_s", "vd_m_s")
EULER_COLS = ("roll_rad", "pitch_rad", "yaw_rad")
QUAT_COLS = ("q_nb_w", "q_nb_x", "q_nb_y", "q_nb_z")
RATE_COLS = ("w_ib_b_x_rad_s", "w_ib_b_y_rad_s", "w_ib_b_z_rad_s")
SPECIFIC_FORCE_COLS = ("f_ib_b_x_m_s2", "f_ib_b_y_m_s2", "f_ib_b_z_m_s2")
DTHETA_COLS = ("dtheta_b_x_rad", "dtheta_b_y_rad", "dtheta_b_z_rad")
DV_COLS = ("dv_b_x_m_s", "dv_b_y_m_s", "dv_b_z_m_s")
ECEF_POS_COLS = ("pos_e_x_m", "pos_e_y_m", "pos_e_z_m")
ECEF_VEL_COLS = ("vel_e_x_m_s", "vel_e_y_m_s", "vel_e_z_m_s")
ANG_ACCEL_COLS = ("wdot_ib_b_x_rad_s2", "wdot_ib_b_y_rad_s2", "wdot_ib_b_z_rad_s2")
AIR_DATA_COLS = (
    "tas_m_s",
    "cas_m_s",
    "alpha_rad",
    "beta_rad",
    "p_static_pa",
    "alt_pressure_m",
    "mach",
)
WIND_COLS = ("wind_n_m_s", "wind_e_m_s", "wind_d_m_s")
CONTROL_COLS = (
    "elevator_cmd_norm",
    "aileron_cmd_norm",
    "rudder_cmd_norm",
    "throttle_cmd_norm",
    "elevator_pos_rad",
    "aileron_pos_rad",
    "rudder_pos_rad",
)
LOAD_FACTOR_COLS = ("nx_g", "ny_g", "nz_g")
MANEUVER_COL = "maneuver"

TRUTH_REQUIRED = (
    POSITION_COLS
    + VELOCITY_COLS
    + EULER_COLS
    + QUAT_COLS
    + RATE_COLS
    + SPECIFIC_FORCE_COLS
    + DTHETA_COLS
    + DV_COLS
)
TRUTH_COLS = (
    TRUTH_REQUIRED
    + ECEF_POS_COLS
    + ECEF_VEL_COLS
    + ANG_ACCEL_COLS
    + LOAD_FACTOR_COLS
    + AIR_DATA_COLS
    + WIND_COLS
    + CONTROL_COLS
    + ("on_ground",)
)

#: Columns that may hold non-float data (excluded from the finiteness check).
NON_NUMERIC_COLS = (MANEUVER_COL,)


def validate(df: pd.DataFrame, required: Sequence[str], name: str = "dataset") -> pd.DataFrame:
    """Check a harness DataFrame and return it unchanged.

    Checks that the index is named ``t_s``, is strictly increasing and finite, that every
    column in ``required`` is present, and that numeric columns hold finite values.
    Raises ValueError naming the dataset, the column and what is wrong.
    """
    import pandas as pd  # (here: the module is imported by light callers, e.g. the stream's sender)

    if not isinstance(df, pd.DataFrame):
        raise ValueError(f"{name}: expected a pandas DataFrame, got {type(df).__name__}")
    if df.index.name != INDEX:
        raise ValueError(f"{name}: index must be named '{INDEX}', found {df.index.name!r}")
    t = np.asarray(df.index, dtype=float)
    if t.size and not np.all(np.isfinite(t)):
        raise ValueError(f"{name}: index '{INDEX}' has non-finite values")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        bad = int(np.argmax(~(np.diff(t) > 0)))
        raise ValueError(
            f"{name}: index '{INDEX}' must be strictly increasing; "
            f"t[{bad}]={t[bad]!r} is followed by {t[bad + 1]!r}"
        )
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise ValueError(f"{name}: missing required columns {missing}")
    for col in df.columns:
        if col in NON_NUMERIC_COLS:
            continue
        values = df[col].to_numpy()
        if values.dtype.kind in "fc" and not np.all(np.isfinite(values)):
            first = int(np.argmax(~np.isfinite(values)))
            raise ValueError(
                f"{name}: column '{col}' has a non-finite value at t_s={t[first]!r}"
            )
    return df


def vec(df: pd.DataFrame, cols: Iterable[str]) -> np.ndarray:
    """Return the given columns as an (N, k) float64 array (a copy-free view when possible)."""
    return df.loc[:, list(cols)].to_numpy(dtype=np.float64)
