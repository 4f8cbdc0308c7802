"""The free-inertial ("separate") scheme: strapdown alone from an initial state.

The navigation solution is delivered at the CG (like truth) and carries what a flight-test
record needs: position, velocity, attitude, body rates and angular accelerations, specific
force and load factors (sensor readings, corrected with the current error estimates; in
the free scheme there are none), time-tagged with GPS time as well as ``t_s``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from harness import conventions as c
from harness import frames
from harness.nav.kernels import at_epoch, gradient, nav_rows
from harness.nav.lever import truth_at_imu
from harness.nav.strapdown import InsTrajectory, integrate

NAV_COLS = (c.POSITION_COLS + c.VELOCITY_COLS + c.EULER_COLS + c.QUAT_COLS + c.RATE_COLS
            + c.ANG_ACCEL_COLS + c.SPECIFIC_FORCE_COLS + c.LOAD_FACTOR_COLS
            + ("gps_week", "gps_tow_s"))


@dataclass(frozen=True)
class InitialErrors:
    """Errors added to a truth initialisation, for controlled experiments (SI, NED)."""

    pos_n_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_n_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    att_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw errors


def truth_initial_state(truth: pd.DataFrame, t0: float, lever_b_m,
                        errors: InitialErrors = InitialErrors()):
    """(C_eb, v_e, r_e) of the IMU point at t0 from truth, plus the given errors."""
    row = truth.iloc[[int(np.argmin(np.abs(truth.index.to_numpy() - t0)))]]
    C, v, r = truth_at_imu(row, lever_b_m)
    lat, lon = row.lat_rad.iloc[0], row.lon_rad.iloc[0]
    C_en = frames.C_en(lat, lon)
    C_nb = C_en.T @ C[0]
    roll, pitch, yaw = frames.dcm_to_euler(C_nb)
    C_nb_err = frames.euler_to_dcm(roll + errors.att_rad[0], pitch + errors.att_rad[1],
                                   yaw + errors.att_rad[2])
    return (C_en @ C_nb_err, v[0] + C_en @ np.asarray(errors.vel_n_m_s),
            r[0] + C_en @ np.asarray(errors.pos_n_m))


def _at_epoch(mean: np.ndarray) -> np.ndarray:
    """x(t_k) ~ xbar_k + (xbar_k - xbar_{k-1}) / 2 for interval means xbar."""
    out = mean.copy()
    if len(mean) > 2:
        out[2:] += 0.5 * (mean[2:] - mean[1:-1])
    return out


def _at_epoch_rows(mean) -> np.ndarray:
    mean = np.ascontiguousarray(mean, dtype=float)
    out = np.empty_like(mean)
    at_epoch(mean, out)
    return out


def nav_frame(ins: InsTrajectory, imu: pd.DataFrame | None, lever_b_m, gps_week0: int = 2300,
              gps_tow0_s: float = 345600.0, w_ib_b=None, f_ib_b=None) -> pd.DataFrame:
    """Turn an IMU-point trajectory into the NavSolution DataFrame at the CG. Body rate and
    specific force are the IMU's (``imu`` columns) or the corrected ``w_ib_b``/``f_ib_b``
    interval means a filter gives."""
    lev = np.asarray(lever_b_m, dtype=float)
    t = ins.t_s
    # The IMU's rate and specific force are interval means, i.e. values at mid-interval
    # t_k - dt/2; extrapolate half an interval (causally) to the sample time t_k.
    # (compiled one-pass forms of _at_epoch and numpy.gradient: the same numbers, no
    # temporaries; an hour at 200 Hz is 720,000 rows per frame)
    w = _at_epoch_rows(c.vec(imu, c.RATE_COLS) if w_ib_b is None else w_ib_b)
    f = _at_epoch_rows(c.vec(imu, c.SPECIFIC_FORCE_COLS) if f_ib_b is None else f_ib_b)
    wdot = gradient(w, t) if len(t) > 2 else np.zeros_like(w)
    return solution_frame(t, ins.C_eb, ins.r_e, ins.v_e, w, wdot, f, lev, gps_week0,
                          gps_tow0_s)


def solution_frame(t, C_eb, r_e, v_e, w, wdot, f, lever_b_m, gps_week0: int = 2300,
                   gps_tow0_s: float = 345600.0) -> pd.DataFrame:
    """The NavSolution rows (NAV_COLS) at the CG from the IMU-point attitude, position and
    velocity and the body rate, angular acceleration and specific force at each epoch
    (shared by the batch :func:`nav_frame` and the live stream, so their rows are equal)."""
    n = len(t)
    cols = list(NAV_COLS)
    arr = np.empty((n, len(cols)), order="F")  # column blocks: no copy into pandas
    C_nb = np.empty((1, 3, 3))  # scratch: the frame does not keep C_nb
    nav_rows(np.ascontiguousarray(C_eb), np.ascontiguousarray(r_e),
             np.ascontiguousarray(v_e), np.ascontiguousarray(w), np.ascontiguousarray(wdot),
             np.ascontiguousarray(f), -np.asarray(lever_b_m, dtype=float), c.G0_M_S2, arr,
             C_nb)
    # arr columns 0..12: position, velocity, Euler angles, quaternion (NAV_COLS order)
    arr[:, 13:16] = w
    arr[:, 16:19] = wdot
    arr[:, 19:22] = f
    tow = gps_tow0_s + t
    arr[:, 25] = gps_week0 + np.floor(tow / 604800.0)
    arr[:, 26] = np.mod(tow, 604800.0)
    return pd.DataFrame(arr, columns=cols, index=pd.Index(t, name=c.INDEX), copy=False)


def run_free(truth: pd.DataFrame, imu: pd.DataFrame, lever_b_m,
             errors: InitialErrors = InitialErrors(), gravity: str = "jsbsim",
             init: str = "truth", fixes: pd.DataFrame | None = None,
             antenna_b_m=(0.0, 0.0, 0.0)) -> pd.DataFrame:
    """Free-inertial navigation from ``init``: "truth" (plus ``errors``) at imu's first
    epoch, or "gnss" (airborne start from the first valid fix: position, velocity, heading
    from the track; integration starts at that fix's time of validity)."""
    if init == "gnss":
        from harness.nav.alignment import airborne_init

        if fixes is None:
            raise ValueError("init 'gnss' needs the GNSS fixes")
        a = airborne_init(fixes, antenna_b_m)
        imu = imu.loc[float(fixes[fixes.fix_type >= 3].index[0]) - 1e-9:]
        C0, v0 = a.C_eb, a.v_e
        r0 = a.r_e + a.C_eb @ np.asarray(lever_b_m, float)  # CG -> IMU
    elif init == "truth":
        C0, v0, r0 = truth_initial_state(truth, float(imu.index[0]), lever_b_m, errors)
    else:
        raise ValueError(f"init {init!r} unknown; choose 'truth' or 'gnss'")
    ins = integrate(imu.index.to_numpy(), c.vec(imu, c.DTHETA_COLS), c.vec(imu, c.DV_COLS),
                    C0, v0, r0, gravity)
    return nav_frame(ins, imu, lever_b_m)
