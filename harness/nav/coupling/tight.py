"""tight: the error-state EKF on pseudoranges and range rates (Doppler) per satellite.

Extra states: the receiver clock bias and drift (m, m/s; the oscillator's PSDs), and, with
the receiver's multipath modelled, one Gauss-Markov pseudorange error state per PRN. With
the receiver's standard range-error budget (``GnssConfig.budget = "standard"`` and the
``sigma_corr_pr_m`` column, harness.sensors.budget) the per-PRN state is the slow
signal-in-space error, e_s = sigma_s g_s, sigma_s the reported ``sigma_corr_pr_m`` less the
airborne multipath (``budget.slow_sigma_m``), g_s a unit Gauss-Markov process of the
budget's documented time constant (1800 s), the state rescaled by sigma_new / sigma_old at
every epoch (exact for e = sigma(E) g); four common states follow it, the ionospheric
residual's value and north / east gradients and the tropospheric zenith error
(``budget.COMMON_TERMS``: unit variables, coefficients ``budget.common_sigmas_m``); the
multipath, which decorrelates in seconds, is white in R as in the fixes. Otherwise (budget
"multipath", or older recordings without the column) the state is the multipath alone
(DO-229 airborne sigma, the receiver's multipath time constant). The clock
states start from the first epoch's residuals. Measurement rows:
harness.nav.measurements.tight (numba kernel kernels.tight_rows).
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
from harness.sensors.propagation import airborne_multipath_sigma_m

#: initial 1-sigma of the clock states at their initialisation from the residuals
CLOCK_INIT_SIGMA_M, CLOCK_DRIFT_INIT_SIGMA_M_S = 30.0, 2.0



def _has_budget(raw) -> bool:
    """The raw table carries the receiver's budget with values (a recorded log's raw table
    has the column empty, NaN: then no per-satellite budget states)."""
    return budget.has_budget(raw) and bool(
        np.isfinite(raw["sigma_corr_pr_m"].to_numpy(float)).all())

def raw_epochs(raw: pd.DataFrame | None) -> dict:
    """gnss_raw grouped by epoch: {t_v: dict of arrays}."""
    if raw is None or raw.empty:
        return {}
    t = raw["t_s"].to_numpy()
    cols = {"pos": raw[["sat_x_m", "sat_y_m", "sat_z_m"]].to_numpy(),
            "vel": raw[["sat_vx_m_s", "sat_vy_m_s", "sat_vz_m_s"]].to_numpy(),
            "pr": raw["pseudorange_m"].to_numpy(), "rr": raw["range_rate_m_s"].to_numpy(),
            "sat_clock": raw["sat_clock_m"].to_numpy(),
            "sat_clock_drift": raw["sat_clock_drift_m_s"].to_numpy(),
            "iono": raw["iono_m"].to_numpy(), "tropo": raw["tropo_m"].to_numpy(),
            "sigma_pr": raw["sigma_pr_m"].to_numpy(), "sigma_rr": raw["sigma_rr_m_s"].to_numpy(),
            "elevation": raw["elevation_rad"].to_numpy(), "prn": raw["prn"].to_numpy(),
            "azimuth": raw["azimuth_rad"].to_numpy()}
    if _has_budget(raw):
        cols["sigma_corr"] = raw["sigma_corr_pr_m"].to_numpy()
    edges = np.flatnonzero(np.diff(t)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(t)]])
    labels = np.array([f"G{int(p):02d}" for p in range(0, 64)])[cols["prn"].astype(int) % 64]
    return {float(t[a]): {**{k: v[a:b] for k, v in cols.items()},
                          "channels": list(labels[a:b])} for a, b in zip(starts, ends)}


class TightCoupling(CouplingBase):
    name: ClassVar[str] = "tight"
    needs: ClassVar[frozenset[str]] = frozenset({"imu", "gnss", "gnss_raw"})
    fix_kinds: ClassVar[frozenset[str]] = frozenset({"pr"})

    def __init__(self):
        self.raw: dict = {}
        self.full_budget = False  # the per-PRN states carry the receiver's whole budget

    @classmethod
    def state_layout(cls, scale_factors: bool, extra: bool = True,
                     iono: bool = False) -> StateLayout:
        n = ins_states(scale_factors)
        clk, n = n, n + 2
        if extra:  # one Gauss-Markov state per PRN after the clock (+ the common ones:
            # ionosphere value and gradients, troposphere; budget.COMMON_TERMS)
            n_common = len(budget.COMMON_TERMS) * int(iono)
            return StateLayout(n + StateLayout.N_MP + n_common, scale_factors, -1, clk, n)
        return StateLayout(n, scale_factors, -1, clk)

    def layout(self, scale_factors: bool, sensors) -> StateLayout:
        cfg = sensors.gnss_config
        honest = budget.full(cfg) and _has_budget(sensors.gnss_raw)
        return self.state_layout(scale_factors, cfg.multipath or honest, honest)

    def noise(self, sensors, base: NoiseModel) -> NoiseModel:
        from harness.sensors import clock

        s_f, s_g = clock.oscillator(sensors.gnss_config.oscillator).psd_m2()
        return dataclasses.replace(base, clock_sf=s_f, clock_sg=s_g)

    def setup(self, filt, P0) -> None:
        lay, em, cfg = filt.lay, filt.em, filt.sensors.gnss_config
        self.raw = raw_epochs(filt.sensors.gnss_raw)
        self.full_budget = budget.full(cfg) and _has_budget(filt.sensors.gnss_raw)
        if lay.mp >= 0 and self.full_budget:
            # unit placeholder: the first epoch a PRN is seen rescales it to its budget
            em.mp_tau_s = budget.correlated_time_s(cfg, filt.sensors.gnss_raw)
            em.mp_sigma[:] = 1.0  # (the common iono / tropo states: unit variables, always)
            P0[lay.mp:, lay.mp:] = np.eye(lay.n - lay.mp)
        elif lay.mp >= 0:
            em.mp_tau_s = cfg.multipath_corr_time_s
            sig_low = float(airborne_multipath_sigma_m(np.radians(10.0)))
            em.mp_sigma[:] = sig_low
            P0[lay.MP, lay.MP] = np.eye(lay.N_MP) * sig_low**2

    def before_predict(self, filt, t_valid_s: float) -> None:
        """The per-PRN states' stationary sigma at the satellites' elevations (with the
        whole budget: and the states rescaled to it)."""
        if filt.lay.mp >= 0 and t_valid_s in self.raw and self.full_budget:
            sats = self.raw[t_valid_s]
            i = sats["prn"].astype(np.int64) - 1
            new = budget.slow_sigma_m(sats["sigma_corr"], sats["elevation"],
                                      filt.sensors.gnss_config.multipath)
            scale = np.ones(len(filt.em.mp_sigma))
            scale[i] = new / filt.em.mp_sigma[i]
            filt.em.mp_scale = scale
            filt.em.mp_sigma[i] = new
        elif filt.lay.mp >= 0 and t_valid_s in self.raw:
            sats = self.raw[t_valid_s]
            filt.em.mp_sigma[sats["prn"].astype(np.int64) - 1] = airborne_multipath_sigma_m(
                np.maximum(sats["elevation"], 0.0))

    def measurements(self, filt, ep: EpochState) -> list:
        sats = self.raw.get(ep.t_valid_s)
        if sats is None:
            return []
        args = (ep.C_eb, ep.v_e_m_s, ep.r_e_m, ep.w_ib_b_rad_s, ep.lever_b_m)
        if filt.counts["clock_initialised_s"] is None:
            self._init_clock(filt, meas.clock_guess(*args, sats), ep.t_valid_s)
        return [meas.tight(filt.lay, *args, sats, filt.opts.use_doppler,
                           filt.sensors.gnss_config.multipath, self.full_budget)]

    @staticmethod
    def _init_clock(filt, guess, tv) -> None:
        """Clock bias and drift from the first epoch's residuals, uncorrelated."""
        kf, i = filt.kf, filt.lay.clock
        kf.x[i, 0], kf.x[i + 1, 0] = guess
        kf.P[filt.lay.CLOCK, :] = 0.0
        kf.P[:, filt.lay.CLOCK] = 0.0
        kf.P[i, i], kf.P[i + 1, i + 1] = CLOCK_INIT_SIGMA_M**2, CLOCK_DRIFT_INIT_SIGMA_M_S**2
        filt.counts["clock_initialised_s"] = tv

    def sigma_columns(self, lay, sd) -> dict:
        out = {"sigma_clock_bias_m": sd[:, lay.clock],
               "sigma_clock_drift_m_s": sd[:, lay.clock + 1]}
        if lay.mp >= 0 and lay.n > lay.mp + lay.N_MP:
            for k, term in enumerate(budget.COMMON_TERMS):
                out[f"sigma_{term}_residual"] = sd[:, lay.mp + lay.N_MP + k]
        return out

    def state_columns(self, lay, x) -> dict:
        out = {"clock_bias_m": x[:, lay.clock], "clock_drift_m_s": x[:, lay.clock + 1]}
        if lay.mp >= 0 and lay.n > lay.mp + lay.N_MP:
            # unit variables: x the coefficients of budget.common_sigmas_m
            for k, term in enumerate(budget.COMMON_TERMS):
                out[f"{term}_residual"] = x[:, lay.mp + lay.N_MP + k]
        return out
