"""Scoring a navigation track against a recorded reference (no attitude truth needed).

Errors are computed at the reference epochs, with the track interpolated to them (linear in
lat/lon/alt and velocity; at 100+ Hz navigation output and walking / driving speeds the
interpolation error is below a millimetre). A reference epoch is scored only when the two
track samples around it are at most ``max_gap_s`` apart (so a track with an outage is not
interpolated across it). Attitude errors are NaN unless the reference has Euler angles.

Consistency without attitude truth: the 6-state position/velocity NEES
    NEES = e^T (P + R_ref)^-1 e      (chi-square, 6 degrees of freedom when consistent)
at the filter epochs, e = nav - reference (reference interpolated to the filter epoch, its
own sigmas in R_ref when it has them), P the filter's NED position/velocity covariance
(Bar-Shalom, Li & Kirubarajan, 5.4.2).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy.stats import chi2

from harness import frames

ERR6 = ("north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s")
RECOVERY_S = 30.0
#: the end of an outage window as scored: an error epoch closer than this to the window's
#: end may already carry the first returning fix's correction (the navigation at a reference
#: epoch is interpolated from the IMU samples around it, and the sample the returning update
#: is applied at is already corrected; walk_0827's reference epochs sit 1 ms before the fix
#: epochs). 50 ms is one IMU interval at 20 Hz, so it covers every IMU rate we read.
END_GUARD_S = 0.05


def _interp(track: pd.DataFrame, t: np.ndarray, cols, max_gap_s: float) -> np.ndarray:
    tt = track.index.to_numpy(dtype=float)
    k = np.searchsorted(tt, t)
    ok = (k > 0) & (k < tt.size)
    kk = np.clip(k, 1, max(tt.size - 1, 1))
    gap = tt[kk] - tt[kk - 1]
    exact = (k < tt.size) & (np.abs(tt[np.clip(k, 0, tt.size - 1)] - t) < 1e-9)
    ok = (ok & (gap <= max_gap_s)) | exact
    out = np.full((t.size, len(cols)), np.nan)
    for j, col in enumerate(cols):
        out[ok, j] = np.interp(t[ok], tt, track[col].to_numpy(dtype=float))
    return out


def track_errors(track: pd.DataFrame, ref: pd.DataFrame, max_gap_s: float = 0.6) -> pd.DataFrame:
    """Track minus reference at the reference epochs: NED position, horizontal, NED
    velocity, attitude (NaN without reference attitude). Rows outside the track: dropped."""
    t = ref.index.to_numpy(dtype=float)
    pos = _interp(track, t, ("lat_rad", "lon_rad", "alt_m"), max_gap_s)
    vel = _interp(track, t, ("vn_m_s", "ve_m_s", "vd_m_s"), max_gap_s)
    ok = np.isfinite(pos).all(axis=1)
    t, pos, vel, r = t[ok], pos[ok], vel[ok], ref[ok]
    lat, lon = r.lat_rad.to_numpy(), r.lon_rad.to_numpy()
    d = np.einsum("nij,nj->ni", frames.C_ne(lat, lon),
                  frames.lla_to_ecef(pos[:, 0], pos[:, 1], pos[:, 2])
                  - frames.lla_to_ecef(lat, lon, r.alt_m.to_numpy()))
    rv = r[["vn_m_s", "ve_m_s", "vd_m_s"]].to_numpy(dtype=float)
    out = {"north_m": d[:, 0], "east_m": d[:, 1], "down_m": d[:, 2],
           "h_m": np.hypot(d[:, 0], d[:, 1]),
           "vn_m_s": vel[:, 0] - rv[:, 0], "ve_m_s": vel[:, 1] - rv[:, 1],
           "vd_m_s": vel[:, 2] - rv[:, 2]}
    out.update(_attitude_errors(track, r, t, max_gap_s))
    return pd.DataFrame(out, index=pd.Index(t, name="t_s"))


QUAT = ("q_nb_w", "q_nb_x", "q_nb_y", "q_nb_z")


def _attitude_errors(track, r, t, max_gap_s) -> dict:
    """Euler and NED small-angle attitude errors from the quaternions (track quaternion
    interpolated component-wise and renormalised: at 100 Hz the chord error is ~1e-9 rad),
    as in analysis.scoring.nav_errors; NaN when the reference has no attitude."""
    names = ("roll_rad", "pitch_rad", "yaw_rad", "psi_n_rad", "psi_e_rad", "psi_d_rad")
    if not (all(k in r for k in QUAT) and all(k in track for k in QUAT)):
        return {k: np.full(t.size, np.nan) for k in names}
    q = _interp(track, t, QUAT, max_gap_s)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    qr = r[list(QUAT)].to_numpy(dtype=float)
    er, ep, ey = frames.quat_to_euler(frames.quat_mult(frames.quat_conj(qr), q))
    dC = frames.quat_to_dcm(q) @ np.swapaxes(frames.quat_to_dcm(qr), 1, 2)
    return {"roll_rad": frames.wrap_pi(er), "pitch_rad": frames.wrap_pi(ep),
            "yaw_rad": frames.wrap_pi(ey), "psi_n_rad": 0.5 * (dC[:, 2, 1] - dC[:, 1, 2]),
            "psi_e_rad": 0.5 * (dC[:, 0, 2] - dC[:, 2, 0]),
            "psi_d_rad": 0.5 * (dC[:, 1, 0] - dC[:, 0, 1])}


def _rms(x) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def error_metrics(err: pd.DataFrame) -> dict:
    """The same position/velocity/attitude keys as a simulated run's metrics.json."""
    h = err.h_m.to_numpy()
    deg = 180.0 / math.pi
    att = {f"rms_{a}_deg": (None if _rms(err[f"{a}_rad"]) is None else _rms(err[f"{a}_rad"]) * deg)
           for a in ("roll", "pitch", "yaw")}
    t = err.index.to_numpy(dtype=float)
    above = np.nonzero(h >= 100.0)[0]
    drift = {"h_err_at_100s_m": (float(np.interp(100.0, t - t[0], h))
                                 if h.size and t[-1] - t[0] >= 100.0 else None),
             "time_to_100m_s": float(t[above[0]] - t[0]) if above.size else None}
    return {"epochs": int(h.size), "drift": drift,
            "position": {"rms_h_m": _rms(h), "max_h_m": float(h.max()) if h.size else None,
                         "final_h_m": float(h[-1]) if h.size else None,
                         "rms_v_m": _rms(err.down_m)},
            "velocity": {"rms_h_m_s": _rms(np.hypot(err.vn_m_s, err.ve_m_s)),
                         "rms_v_m_s": _rms(err.vd_m_s)},
            "attitude": att}


def outage_table(err: pd.DataFrame, outages, recovery_s: float = RECOVERY_S) -> list[dict]:
    """Per outage (start_s, duration_s): the largest horizontal error and drift (change
    from the error at the window's start) inside it, and the peak horizontal error in the
    ``recovery_s`` after it ends. "Inside" stops END_GUARD_S before the window's end, so
    the drift is never read from an epoch the returning fix has already corrected."""
    t, h = err.index.to_numpy(), err.h_m.to_numpy()
    out = []
    for start, dur, *_ in outages:
        rec = {"start_s": float(start), "duration_s": float(dur), "recovery_window_s": recovery_s}
        inside = (t >= start) & (t <= start + dur - END_GUARD_S)
        after = (t > start + dur) & (t <= start + dur + recovery_s)
        if inside.any():
            hh = h[inside]
            rec.update(max_h_m=float(hh.max()), max_h_drift_m=float(np.max(np.abs(hh - hh[0]))),
                       end_h_m=float(hh[-1]))
        else:
            rec.update(max_h_m=None, max_h_drift_m=None, end_h_m=None)
        rec["recovery_peak_h_m"] = float(h[after].max()) if after.any() else None
        out.append(rec)
    return out


def pos_vel_nees(nav: pd.DataFrame, ref: pd.DataFrame, covariance: dict, key: str) -> dict:
    """Position/velocity NEES at the filter epochs (see the module docstring)."""
    t = np.asarray(covariance["t_s"], dtype=float)
    P = np.asarray(covariance[key])[:, :6, :6]
    r_at = pd.DataFrame(_interp(ref, t, ("lat_rad", "lon_rad", "alt_m", "vn_m_s", "ve_m_s",
                                         "vd_m_s"), 0.6),
                        columns=["lat_rad", "lon_rad", "alt_m", "vn_m_s", "ve_m_s", "vd_m_s"],
                        index=pd.Index(t, name="t_s"))
    sig_cols = ("sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_vn_m_s", "sigma_ve_m_s",
                "sigma_vd_m_s")
    R = np.zeros((t.size, 6))
    for j, col in enumerate(sig_cols):
        if col in ref:
            R[:, j] = _interp(ref, t, (col,), 0.6)[:, 0] ** 2
    ok = np.isfinite(r_at.to_numpy()).all(axis=1)
    e = track_errors(nav, r_at[ok])
    keep = np.isin(t[ok], e.index.to_numpy())
    Pm = (P[ok][keep] + np.einsum("ni,ij->nij", np.nan_to_num(R[ok][keep]), np.eye(6)))
    ev = e[list(ERR6)].to_numpy()
    fin = np.isfinite(ev).all(axis=1)
    ev, Pm = ev[fin], Pm[fin]
    if not ev.shape[0]:
        return {"epochs": 0}
    nees = np.einsum("ni,ni->n", ev, np.linalg.solve(Pm, ev[..., None])[..., 0])
    ratio = np.sqrt(np.mean(ev**2 / np.diagonal(Pm, axis1=1, axis2=2), axis=0))
    return {"epochs": int(ev.shape[0]), "dof": 6, "nees_mean": float(nees.mean()),
            "nees_norm": float(nees.mean() / 6.0),
            "frac_in_95": float(np.mean(nees <= chi2.ppf(0.95, 6))),
            "rms_ratio": {k: float(v) for k, v in zip(("pos_n", "pos_e", "pos_d", "vel_n",
                                                       "vel_e", "vel_d"), ratio)}}
