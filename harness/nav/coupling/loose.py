"""loose: the error-state EKF on the receiver's position / velocity fixes.

Fix velocity as a window mean: a fix table may carry ``vel_window_s`` (per fix; absent or
0 = instantaneous). A receiver that reports the mean velocity over the measurement interval
(t - T, t] (time-differenced carrier phase / Doppler averaged over the epoch: u-blox
NAV-PVT at 4 Hz on walk_0827, see docs/real_data.md) reports the velocity of t - T/2 only
to second order (the mean of a linear velocity ramp): a motion of frequency f passes the
window with the gain sinc(pi f T), 0.57 for a walker's 2.2 Hz bounce at T = 0.25 s, where
the value at t - T/2 keeps all of it. So its rows are formed with the INS's own mean
velocity over (t - T, t] (:func:`window_mean`; the error state referred to t: first order,
like the delivery latency).

Extra states: the fix's correlated error as a first-order Gauss-Markov process per NED axis
(the receiver's reported correlated sigma and its time constant), when the receiver
reports one. R: the reported fix sigmas less that correlated part. Measurement rows:
harness.nav.measurements.loose (numba kernel kernels.loose_rows).
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np
import pandas as pd

from harness.nav import measurements as meas
from harness.nav.coupling.base import CouplingBase, EpochState, ins_states
from harness.nav.error_model import NoiseModel, StateLayout
from harness.sensors import budget

_FIX_SIGMA_COLS = ["sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_vn_m_s", "sigma_ve_m_s",
                   "sigma_vd_m_s"]
_CORR_COLS = ("sigma_corr_n_m", "sigma_corr_e_m", "sigma_corr_d_m")


def fix_error_model(fixes: pd.DataFrame, cfg, raw: pd.DataFrame | None = None
                    ) -> tuple[tuple[float, float, float], float]:
    """The correlated part of the fix error the filter models as a Gauss-Markov state: the
    receiver's reported correlated sigma (median over the fixes) and its time constant
    (for least-squares fixes the receiver budget's, harness.sensors.budget.correlated_time_s:
    a documented typical value, never the emulator's; the configured one for modelled
    fixes)."""
    ok = fixes["fix_type"].to_numpy() >= 3
    if not ok.any() or not all(col in fixes for col in _CORR_COLS):
        return (0.0, 0.0, 0.0), 1.0
    s = tuple(float(np.nanmedian(fixes[col].to_numpy()[ok])) for col in _CORR_COLS)
    tau = cfg.corr_time_s if cfg.fix_source == "model" else budget.correlated_time_s(cfg, raw)
    return s, tau


class LooseCoupling(CouplingBase):
    name: ClassVar[str] = "loose"
    needs: ClassVar[frozenset[str]] = frozenset({"imu", "gnss"})
    fix_kinds: ClassVar[frozenset[str]] = frozenset({"pos"})

    def __init__(self):
        self.gm_sigma, self.gm_tau = (0.0, 0.0, 0.0), 1.0
        self.sig_fix = np.zeros((0, 6))
        self.vel_half_window = np.zeros(0)

    @classmethod
    def state_layout(cls, scale_factors: bool, extra: bool = True) -> StateLayout:
        n = ins_states(scale_factors)
        if extra:  # the 3 NED fix-error states after the INS core
            return StateLayout(n + 3, scale_factors, n, -1)
        return StateLayout(n, scale_factors, -1, -1)

    def layout(self, scale_factors: bool, sensors) -> StateLayout:
        self.gm_sigma, self.gm_tau = fix_error_model(sensors.gnss, sensors.gnss_config,
                                                     sensors.gnss_raw)
        return self.state_layout(scale_factors, max(self.gm_sigma) > 0.0)

    def noise(self, sensors, base: NoiseModel) -> NoiseModel:
        return dataclasses.replace(base, gm_sigma_ned=tuple(self.gm_sigma),
                                   gm_tau_s=self.gm_tau)

    def setup(self, filt, P0) -> None:
        lay = filt.lay
        if lay.gnss_gm >= 0:
            P0[lay.GM, lay.GM] = np.diag(np.square(self.gm_sigma))
        self.sig_fix = self._fix_sigmas(filt.sensors.gnss, lay)
        g = filt.sensors.gnss
        w = g["vel_window_s"].to_numpy(float) if "vel_window_s" in g else np.zeros(len(g))
        self.vel_half_window = 0.5 * np.nan_to_num(w)

    @staticmethod
    def _fix_sigmas(fixes, lay: StateLayout) -> np.ndarray:
        """R of the fixes: the receiver's reported accuracy, less the correlated part the
        Gauss-Markov state carries (at least 30 % of the reported sigma stays white)."""
        sig = fixes[_FIX_SIGMA_COLS].to_numpy(dtype=float).copy()
        if lay.gnss_gm >= 0:
            corr = fixes[list(_CORR_COLS)].to_numpy(float)
            sig[:, :3] = np.sqrt(np.maximum(sig[:, :3] ** 2 - corr**2, (0.3 * sig[:, :3]) ** 2))
        return sig

    def measurements(self, filt, ep: EpochState) -> list:
        if not filt.fix_ok[ep.row]:
            return []
        return [meas.loose(filt.lay, ep.C_eb, self._velocity(filt, ep), ep.r_e_m,
                           ep.w_ib_b_rad_s, ep.lever_b_m, filt.fx[ep.row],
                           self.sig_fix[ep.row])]

    def _velocity(self, filt, ep: EpochState) -> np.ndarray:
        """The INS velocity the fix velocity is compared with: for a window mean over T the
        INS's own mean over the same window (t_v - T, t_v] (module docstring), else the
        velocity at t_v."""
        half = self.vel_half_window[ep.row] if len(self.vel_half_window) else 0.0
        if half <= 0.0:
            return ep.v_e_m_s
        t0 = ep.t_valid_s - 2.0 * half
        k0 = int(np.searchsorted(filt.t, t0, side="right")) - 1
        if k0 < getattr(filt, "k_start", 0):
            # the window starts before the INS does (the first epochs after a ground
            # alignment): no INS state there; the velocity at t_v is the best one held
            return ep.v_e_m_s
        v0 = filt.state_at_validity(k0, max(0.0, t0 - filt.t[k0]))[1]
        return window_mean(filt.t, filt.ins.v_out, t0, v0, ep.t_valid_s, ep.v_e_m_s)

    def sigma_columns(self, lay, sd) -> dict:
        if lay.gnss_gm < 0:
            return {}
        return {f"sigma_gnss_err_{ax}_m": sd[:, lay.gnss_gm + i] for i, ax in enumerate("ned")}

    def state_columns(self, lay, x) -> dict:
        if lay.gnss_gm < 0:
            return {}
        return {f"gnss_err_{ax}_m": x[:, lay.gnss_gm + i] for i, ax in enumerate("ned")}


def window_mean(t: np.ndarray, v: np.ndarray, t0: float, v0, t1: float, v1) -> np.ndarray:
    """Mean of the sampled velocity v (rows at times t, linear between samples) over
    (t0, t1], v0 / v1 its values at the ends: the trapezoidal integral / (t1 - t0)."""
    i0 = int(np.searchsorted(t, t0, side="right"))
    i1 = int(np.searchsorted(t, t1, side="left"))  # samples strictly inside (t0, t1)
    tt = np.concatenate(([t0], t[i0:i1], [t1]))
    vv = np.vstack((np.asarray(v0, float)[None], v[i0:i1], np.asarray(v1, float)[None]))
    h = np.diff(tt)[:, None]
    return (0.5 * h * (vv[1:] + vv[:-1])).sum(axis=0) / (t1 - t0)

