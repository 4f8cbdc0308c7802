"""Filter consistency against truth: are the errors the size the covariance says?

For the filter epochs (the rows of sigma.parquet) with errors e (NED position, NED velocity,
NED small-angle attitude psi_n) and the filter's 9x9 covariance P of the same quantities:
    ratio_i  = RMS(e_i / sigma_i) per channel (1 for a consistent filter)
    NEES     = e^T P^-1 e, chi-square with 9 degrees of freedom when consistent:
               mean 9, and 95 % of the epochs below chi2.ppf(0.95, 9) = 16.9
    NIS      = (innovation / its sigma)^2 per scalar measurement: mean 1
(Bar-Shalom, Li & Kirubarajan, Estimation with Applications to Tracking and Navigation,
5.4.2.) ``nees_mean`` is reported divided by 9 as well (``nees_norm``, 1 when consistent).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.stats import chi2

ERR_COLS = ("north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
            "psi_n_rad", "psi_e_rad", "psi_d_rad")
CHANNELS = ("pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_d", "att_n", "att_e", "att_d")


def epoch_errors(err: pd.DataFrame, t_s) -> np.ndarray:
    """Rows of ``err`` at the filter epochs (exact index match within 1 us)."""
    idx = err.index.to_numpy()
    k = np.clip(np.searchsorted(idx, np.asarray(t_s) - 1e-6), 0, len(idx) - 1)
    ok = np.abs(idx[k] - t_s) < 1e-6
    e = err[list(ERR_COLS)].to_numpy()[k]
    e[~ok] = np.nan
    return e


def consistency(err: pd.DataFrame, covariance: dict, key: str = "filtered",
                innovations: pd.DataFrame | None = None, skip_s: float = 0.0) -> dict:
    t = np.asarray(covariance["t_s"])
    P = covariance[key]
    e = epoch_errors(err, t)
    use = np.isfinite(e).all(axis=1) & (t >= t[0] + skip_s)
    e, P = e[use], P[use]
    sig = np.sqrt(np.diagonal(P, axis1=1, axis2=2))
    ratio = np.sqrt(np.mean((e / sig) ** 2, axis=0))
    nees = np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0])
    out = {"epochs": int(use.sum()),
           "rms_ratio": {ch: float(r) for ch, r in zip(CHANNELS, ratio)},
           "nees_mean": float(nees.mean()), "nees_norm": float(nees.mean() / 9.0),
           "frac_in_95": float(np.mean(nees <= chi2.ppf(0.95, 9)))}
    if innovations is not None and len(innovations):
        r2 = innovations["ratio"].to_numpy() ** 2
        out["nis_mean"] = float(r2.mean())
        out["nis_n"] = int(r2.size)
    return out
