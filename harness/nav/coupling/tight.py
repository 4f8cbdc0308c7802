"""tight: the error-state EKF on pseudoranges and range rates (Doppler) per satellite.

Extra states: the receiver clock bias and drift (m, m/s; the oscillator's PSDs), and, with
the receiver's multipath modelled, one Gauss-Markov pseudorange multipath state per PRN
(stationary sigma the DO-229 airborne value at the satellite's elevation, updated every
epoch). The clock states start from the first epoch's residuals. Measurement rows:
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
from harness.sensors.propagation import airborne_multipath_sigma_m

#: initial 1-sigma of the clock states at their initialisation from the residuals
CLOCK_INIT_SIGMA_M, CLOCK_DRIFT_INIT_SIGMA_M_S = 30.0, 2.0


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
            "elevation": raw["elevation_rad"].to_numpy(), "prn": raw["prn"].to_numpy()}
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

    @classmethod
    def state_layout(cls, scale_factors: bool, extra: bool = True) -> StateLayout:
        n = ins_states(scale_factors)
        clk, n = n, n + 2
        if extra:  # one multipath Gauss-Markov state per PRN after the clock
            return StateLayout(n + StateLayout.N_MP, scale_factors, -1, clk, n)
        return StateLayout(n, scale_factors, -1, clk)

    def layout(self, scale_factors: bool, sensors) -> StateLayout:
        return self.state_layout(scale_factors, sensors.gnss_config.multipath)

    def noise(self, sensors, base: NoiseModel) -> NoiseModel:
        from harness.sensors import clock

        s_f, s_g = clock.oscillator(sensors.gnss_config.oscillator).psd_m2()
        return dataclasses.replace(base, clock_sf=s_f, clock_sg=s_g)

    def setup(self, filt, P0) -> None:
        lay, em, cfg = filt.lay, filt.em, filt.sensors.gnss_config
        self.raw = raw_epochs(filt.sensors.gnss_raw)
        if lay.mp >= 0:
            em.mp_tau_s = cfg.multipath_corr_time_s
            sig_low = float(airborne_multipath_sigma_m(np.radians(10.0)))
            em.mp_sigma[:] = sig_low
            P0[lay.MP, lay.MP] = np.eye(lay.N_MP) * sig_low**2

    def before_predict(self, filt, t_valid_s: float) -> None:
        """The multipath states' stationary sigma at the satellites' elevations."""
        if filt.lay.mp >= 0 and t_valid_s in self.raw:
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
                           filt.sensors.gnss_config.multipath)]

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
        return {"sigma_clock_bias_m": sd[:, lay.clock],
                "sigma_clock_drift_m_s": sd[:, lay.clock + 1]}

    def state_columns(self, lay, x) -> dict:
        return {"clock_bias_m": x[:, lay.clock], "clock_drift_m_s": x[:, lay.clock + 1]}
