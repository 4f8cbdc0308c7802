"""Navigation errors against truth and the metrics of one run (metrics.json)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from harness import conventions as c
from harness import frames


def align_truth(truth: pd.DataFrame, t_s: np.ndarray) -> pd.DataFrame:
    """Truth rows at the given epochs (epochs are integer ticks of commensurate rates)."""
    tt = truth.index.to_numpy()
    rate = 1.0 / np.median(np.diff(tt))
    k = np.rint((np.asarray(t_s) - tt[0]) * rate).astype(np.int64)
    if k.min() < 0 or k.max() >= len(tt) or np.max(np.abs(tt[k] - t_s)) > 1e-6:
        raise ValueError("navigation epochs do not fall on truth epochs (rates must divide)")
    return truth.iloc[k]


def nav_errors(nav: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    """Estimate minus truth: NED position (m), NED velocity, attitude (rad, from the
    quaternion difference, wrapped), body rates and specific force."""
    tr = align_truth(truth, nav.index.to_numpy())
    lat, lon = tr.lat_rad.to_numpy(), tr.lon_rad.to_numpy()
    r_t = frames.lla_to_ecef(lat, lon, tr.alt_m.to_numpy())
    r_e = frames.lla_to_ecef(nav.lat_rad.to_numpy(), nav.lon_rad.to_numpy(), nav.alt_m.to_numpy())
    d = np.einsum("nij,nj->ni", frames.C_ne(lat, lon), r_e - r_t)
    dq = frames.quat_mult(frames.quat_conj(c.vec(tr, c.QUAT_COLS)), c.vec(nav, c.QUAT_COLS))
    er, ep, ey = frames.quat_to_euler(dq)
    out = {"north_m": d[:, 0], "east_m": d[:, 1], "down_m": d[:, 2],
           "h_m": np.hypot(d[:, 0], d[:, 1])}
    for a, b in zip(("vn", "ve", "vd"), c.VELOCITY_COLS):
        out[f"{a}_m_s"] = nav[b].to_numpy() - tr[b].to_numpy()
    out.update({"roll_rad": frames.wrap_pi(er), "pitch_rad": frames.wrap_pi(ep),
                "yaw_rad": frames.wrap_pi(ey)})
    # NED small-angle attitude error: C_nb_nav C_nb_true^T = I + [psi_n x]
    dC = frames.quat_to_dcm(c.vec(nav, c.QUAT_COLS)) @ np.swapaxes(
        frames.quat_to_dcm(c.vec(tr, c.QUAT_COLS)), 1, 2)
    out.update({"psi_n_rad": 0.5 * (dC[:, 2, 1] - dC[:, 1, 2]),
                "psi_e_rad": 0.5 * (dC[:, 0, 2] - dC[:, 2, 0]),
                "psi_d_rad": 0.5 * (dC[:, 1, 0] - dC[:, 0, 1])})
    for col in c.RATE_COLS + c.SPECIFIC_FORCE_COLS:
        out[col] = nav[col].to_numpy() - tr[col].to_numpy()
    return pd.DataFrame(out, index=nav.index)


def _rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def metrics(err: pd.DataFrame, **info) -> dict:
    """The metrics of one run; ``info`` (imu, scheme, seed...) is copied in."""
    t = err.index.to_numpy()
    h = err.h_m.to_numpy()
    above = np.nonzero(h >= 100.0)[0]
    at100 = float(np.interp(100.0, t - t[0], h)) if t[-1] - t[0] >= 100.0 else None
    rates = err[list(c.RATE_COLS)].to_numpy()
    acc = err[list(c.SPECIFIC_FORCE_COLS)].to_numpy()
    deg = 180.0 / math.pi
    return {
        **info,
        "duration_s": float(t[-1] - t[0]),
        "position": {"rms_h_m": _rms(h), "max_h_m": float(h.max()), "final_h_m": float(h[-1]),
                     "rms_v_m": _rms(err.down_m)},
        "velocity": {"rms_h_m_s": _rms(np.hypot(err.vn_m_s, err.ve_m_s)),
                     "rms_v_m_s": _rms(err.vd_m_s)},
        "attitude": {"rms_roll_deg": _rms(err.roll_rad) * deg,
                     "rms_pitch_deg": _rms(err.pitch_rad) * deg,
                     "rms_yaw_deg": _rms(err.yaw_rad) * deg},
        "drift": {"h_err_at_100s_m": at100,
                  "time_to_100m_s": float(t[above[0]] - t[0]) if above.size else None},
        "rates": {"rms_deg_s": _rms(np.linalg.norm(rates, axis=1)) * deg},
        "accel": {"rms_m_s2": _rms(np.linalg.norm(acc, axis=1))},
    }


def h_error_at(err: pd.DataFrame, times_s) -> dict[str, float | None]:
    t = err.index.to_numpy() - err.index[0]
    return {f"{int(x)}s": (float(np.interp(x, t, err.h_m)) if t[-1] >= x else None)
            for x in times_s}



def outage_drift(err: pd.DataFrame, outages, kind: str = "outage") -> list[dict]:
    """Per GNSS outage (start_s, duration_s[, n_sats]): the largest horizontal error inside
    it and the largest change from its start (drift)."""
    out = []
    t = err.index.to_numpy()
    h = err.h_m.to_numpy()
    for start, dur, *rest in outages:
        inside = (t >= start) & (t <= start + dur)
        rec = {"kind": kind, "start_s": float(start), "duration_s": float(dur)}
        if rest:
            rec["n_sats"] = int(rest[0])
        if not inside.any():
            out.append({**rec, "max_h_m": None, "max_h_drift_m": None, "end_h_m": None})
            continue
        hh = h[inside]
        out.append({**rec, "max_h_m": float(hh.max()),
                    "max_h_drift_m": float(np.max(np.abs(hh - hh[0]))), "end_h_m": float(hh[-1])})
    return out


def _windows(err, cfg) -> list[dict]:
    return (outage_drift(err, getattr(cfg, "outages", ()))
            + outage_drift(err, getattr(cfg, "partial", ()), "partial"))


def run_metrics(result, err: pd.DataFrame, err_smoothed: pd.DataFrame | None, truth, sensors,
                **info) -> dict:
    """metrics.json of a run: the free-inertial metrics of ``err``, plus for filter schemes
    the smoothed solution's metrics, consistency against the filter's covariance and the
    GNSS bookkeeping (rejections, divergence), plus the outage drift table."""
    m = metrics(err, **info)
    m["outages"] = _windows(err, sensors.gnss_config)
    if err_smoothed is not None:
        sm = metrics(err_smoothed)
        m["smoothed"] = {k: sm[k] for k in ("position", "velocity", "attitude")}
        m["smoothed"]["outages"] = _windows(err_smoothed, sensors.gnss_config)
    if result.covariance is not None:
        from analysis.consistency import consistency

        m["consistency"] = consistency(err, result.covariance, "filtered", result.innovations)
        if err_smoothed is not None:
            m["smoothed"]["consistency"] = consistency(err_smoothed, result.covariance,
                                                       "smoothed")
    m.update({k: v for k, v in result.info.items()})
    return m
