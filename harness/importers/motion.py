"""Stationary start-up detection from the IMU data (for ``--init ground`` on real logs).

In windows of ``window_s`` the standard deviations of |f| and |w| are compared with what
the sensor noise alone gives: sigma_f = VRW * sqrt(rate), sigma_w = ARW * sqrt(rate)
(white noise of root-PSD N sampled at rate r has sigma N sqrt(r)). The quietest window of
the log sets a floor for sensors noisier than their class, so the threshold is
``k_sigma`` times the larger of the two. The start-up window is the run of quiet windows
from the start of the log.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from harness import conventions as c

K_SIGMA = 4.0  # a still window's std lies within 4 sigma of the noise with overwhelming odds


@dataclass(frozen=True)
class StillStart:
    still_s: float          # stationary time from the first sample
    windows: int
    threshold_f_m_s2: float
    threshold_w_rad_s: float


def stationary_start(imu: pd.DataFrame, spec, window_s: float = 1.0,
                     k_sigma: float = K_SIGMA) -> StillStart:
    t = imu.index.to_numpy(dtype=float)
    rate = 1.0 / float(np.median(np.diff(t)))
    f = np.linalg.norm(c.vec(imu, c.SPECIFIC_FORCE_COLS), axis=1)
    w = np.linalg.norm(c.vec(imu, c.RATE_COLS), axis=1)
    idx = np.floor((t - t[0]) / window_s).astype(np.int64)
    n = int(idx[-1]) + 1
    sf, sw = _window_std(f, idx, n), _window_std(w, idx, n)
    thr_f = k_sigma * max(spec.vrw_m_s2_rt_hz * np.sqrt(rate), np.nanmin(sf))
    thr_w = k_sigma * max(spec.arw_rad_s_rt_hz * np.sqrt(rate), np.nanmin(sw))
    quiet = (sf <= thr_f) & (sw <= thr_w)
    run = int(np.argmin(quiet)) if not quiet.all() else n
    return StillStart(run * window_s, run, float(thr_f), float(thr_w))


def _window_std(x: np.ndarray, idx: np.ndarray, n: int) -> np.ndarray:
    cnt = np.bincount(idx, minlength=n).astype(float)
    s1 = np.bincount(idx, x, minlength=n)
    s2 = np.bincount(idx, x * x, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        var = s2 / cnt - (s1 / cnt) ** 2
    var[cnt < 5] = np.nan
    return np.sqrt(np.maximum(var, 0.0))
