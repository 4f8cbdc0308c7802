"""deep: vector tracking with the EKF as the common loop (ultra-tight integration).

The coupling owns a tracking receiver's channel bank (harness.sensors.tracking, built on
the sensor side from the flight's signal; the filter never reads the truth). Per filter
epoch (the GNSS rate, 1 / rate_hz = M correlator epochs of T):
    1. the bank is stepped over the M epochs with NCO commands from the filter: the code
       NCO steered onto the predicted pseudorange at every boundary, the carrier NCO at the
       predicted range rate (INS antenna position / velocity + the clock states; predictions
       of harness.nav.coupling.deep_track, the strapdown between the epochs being the INS
       of the previous correction, as in a real-time receiver);
    2. the measurements are the discriminators pre-filtered over the M epochs: pseudorange
       = code NCO at the epoch + mean DLL output x chip, range rate = predicted rate + mean
       FLL output x lambda / 2 pi; rows, states (INS core + clock bias / drift) and gating
       as the tight scheme; noise from the C/N0 estimate (deep_track.sigmas);
    3. a channel whose C/N0 estimate falls below DeepConfig.cn0_min_db_hz is lost; it
       keeps being predicted and is re-acquired from the prediction (bank.reacquire) every
       reacq_interval_s while its satellite is above the elevation mask.
Before the filter's first epoch and until its clock states are initialised the channels
run on their scalar loops (a receiver starts in scalar mode).
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np
import pandas as pd

from harness.nav import measurements as meas
from harness.nav.coupling.base import CouplingBase, EpochState
from harness.nav.coupling.deep_track import (
    DeepConfig,
    SatTable,
    carrier_aided_pr,
    lock_summary,
    nco_commands,
    predict,
    sigmas,
)
from harness.nav.coupling.tight import TightCoupling
from harness.nav.error_model import NoiseModel, StateLayout
from harness.sensors.tracking_config import (
    L_CN0_EST,
    L_DISC_DLL,
    L_DISC_FLL,
    L_IP,
    L_QP,
    L_TRACKING,
    N_LOG,
    S_CODE,
    S_CODE_RATE,
    S_PHASE,
    S_TRACKING,
    S_X1,
    S_X2,
)
from harness.sensors.tracking_signal import CHIP_M, L1_WAVELENGTH_M


#: interval signal test: mean prompt power above noise by this many of its sds (noise
#: alone passes with probability ~0.3 %; a 14 dB-Hz signal, 2 (C/N0) T = 1.0, with ~70 %)
PROMPT_SIGMAS = 3.0


class DeepCoupling(CouplingBase):
    name: ClassVar[str] = "deep"
    needs: ClassVar[frozenset[str]] = frozenset({"imu", "gnss", "receiver"})
    fix_kinds: ClassVar[frozenset[str]] = frozenset({"pr"})

    def __init__(self, cfg: DeepConfig | None = None):
        self.cfg = cfg or DeepConfig()
        self.rx = self.bank = None
        self.deep_on = False
        self.clock = (0.0, 0.0, 0.0)
        self.kept: list = []      # (epoch, (C, N_LOG) row, used flags) every log_every
        self.attempts = 0
        self.stepped_deep = False
        self._open = 0            # first kept row without its interval's used flags

    @classmethod
    def state_layout(cls, scale_factors: bool, extra: bool = True) -> StateLayout:
        """INS core + clock bias and drift (code multipath: in R, DO-229 sigma)."""
        return TightCoupling.state_layout(scale_factors, extra=False)

    def layout(self, scale_factors: bool, sensors) -> StateLayout:
        return self.state_layout(scale_factors)

    def noise(self, sensors, base: NoiseModel) -> NoiseModel:
        return TightCoupling().noise(sensors, base)

    def epochs(self, sensors) -> pd.DataFrame:
        """The GNSS epochs, measured at their time of validity (no receiver latency: the
        filter is inside the receiver)."""
        table = sensors.gnss.copy()
        table["t_deliver_s"] = table.index.to_numpy(dtype=float)
        return table

    def setup(self, filt, P0) -> None:
        rx = getattr(filt.sensors, "receiver", None)
        if rx is None:
            raise ValueError("scheme 'deep' needs the tracking receiver: run with "
                             "--gnss-model tracking (GnssConfig.model = 'tracking')")
        self.rx = rx
        tcfg = dataclasses.replace(rx.tcfg, cn0_lost_db_hz=self.cfg.cn0_min_db_hz)
        self.bank = rx.bank.clone(tcfg)
        self.sats = SatTable.of(rx.sky)  # (live: the receiver's sky as it grows)
        n = self.bank.signal.n_channels
        self.block = int(round(tcfg.cn0_block_s / tcfg.t_int_s))
        # epochs tracked since (re)acquisition; channels tracking at the first epoch ran
        # before the record (the bank's start_locked: their C/N0 estimate is the signal's),
        # so they count as a full C/N0 block old and their first interval is usable
        self.since = np.where(self.bank.state[:, S_TRACKING] == 1.0, self.block, 0)
        self.last_try = np.full(n, -np.inf)

    # ------------------------------------------------------------------ helpers
    def _k(self, t: float) -> int:
        s = self.bank.signal
        return int(round((t - s.t0_s) / s.t_int_s))

    def _commands(self, filt, kmax: int, n: int):
        """(n, C) code / carrier rate commands for the epochs after the next n."""
        bank, T = self.bank, self.bank.signal.t_int_s
        if not self.deep_on:
            nan = np.full((n, bank.signal.n_channels), np.nan)
            return nan, nan
        t0 = bank.signal.t0_s + (bank.k + 1) * T
        tb = t0 + np.arange(n + 1) * T
        pr_b, _ = predict(filt.ins, kmax, filt.lever, self.sats, tb, self.clock)
        _, rr_m = predict(filt.ins, kmax, filt.lever, self.sats, tb[:-1] + 0.5 * T, self.clock)
        st = bank.state
        code_next = st[:, S_CODE] + st[:, S_CODE_RATE] * T
        return nco_commands(pr_b, rr_m, code_next, T)

    def _step_to(self, filt, t: float, kmax: int) -> np.ndarray:
        """Advance the bank to the boundary at t; the log rows of the epochs stepped."""
        n = min(self._k(t), self.bank.signal.n_epochs) - self.bank.k
        if n <= 0:
            return np.zeros((0, self.bank.signal.n_channels, N_LOG))
        k0 = self.bank.k
        self.stepped_deep = self.deep_on
        rows = self.bank.advance(*self._commands(filt, kmax, n))
        for r in rows:
            self.since = np.where(r[:, L_TRACKING] == 1.0, self.since + 1, 0)
        self._keep(k0, rows)
        return rows

    def _keep(self, k0, rows) -> None:
        every = self.rx.log_every
        for i in np.flatnonzero((k0 + np.arange(len(rows))) % every == 0):
            self.kept.append([k0 + i, rows[i].copy(), None])  # (a view keeps all rows)

    # ------------------------------------------------------------------ hooks
    def measurements(self, filt, ep: EpochState) -> list:
        kv = int(np.searchsorted(filt.t, ep.t_valid_s + 1e-6, side="right") - 1)
        rows = self._step_to(filt, ep.t_valid_s, max(kv, 1))
        if len(rows) == 0:
            return []
        used = self._usable(rows)
        for item in self.kept[self._open:]:
            item[2] = used
        self._open = len(self.kept)
        if not used.any():
            return []
        sats = self._sats(rows, used, ep, filt)
        args = (ep.C_eb, ep.v_e_m_s, ep.r_e_m, ep.w_ib_b_rad_s, ep.lever_b_m)
        if filt.counts["clock_initialised_s"] is None:
            TightCoupling._init_clock(filt, meas.clock_guess(*args, sats), ep.t_valid_s)
        return [meas.tight(filt.lay, *args, sats, filt.opts.use_doppler,
                           filt.sensors.gnss_config.multipath)]

    def _usable(self, rows) -> np.ndarray:
        """Channels tracking through the interval, with a full C/N0 block between their
        (re)acquisition and the interval, the last block at or above the threshold, finite
        discriminators and a prompt power above the noise."""
        last = rows[-1]
        # a measured C/N0 block before the interval: its discriminators were normalised
        # with it (after a re-acquisition the first block runs on an assumed C/N0)
        ok = np.all(rows[:, :, L_TRACKING] == 1.0, axis=0)
        ok &= self.since >= self.block + len(rows)
        ok &= np.nan_to_num(last[:, L_CN0_EST], nan=-np.inf) >= self.cfg.cn0_min_db_hz
        ok &= np.all(np.isfinite(rows[:, :, L_DISC_DLL]), axis=0)
        # signal present over this interval (the 1 s C/N0 block lags a sudden loss, e.g.
        # the airframe shading a satellite in a bank): the mean prompt power of unit-
        # variance arms is 2 + 2 (C/N0) T, noise alone 2 with sd 2 / sqrt(M); keep the
        # channel when it exceeds noise by PROMPT_SIGMAS of that sd
        p = np.nan_to_num(rows[:, :, L_IP] ** 2 + rows[:, :, L_QP] ** 2).mean(axis=0)
        ok &= p > 2.0 + PROMPT_SIGMAS * 2.0 / np.sqrt(len(rows))
        return ok

    def _sats(self, rows, used, ep, filt) -> dict:
        """The tight rows' inputs from the pre-filtered discriminators of the used channels."""
        o = int(np.clip(np.searchsorted(self.sats.t, ep.t_valid_s - 1e-6), 0,
                        len(self.sats.t) - 1))
        eps = rows[:, :, L_DISC_DLL].mean(axis=0)
        fll = rows[1:, :, L_DISC_FLL].mean(axis=0) if len(rows) > 1 else rows[0, :, L_DISC_FLL]
        kv = int(np.searchsorted(filt.t, ep.t_valid_s + 1e-6, side="right") - 1)
        clock = (float(filt.kf.x[filt.lay.clock, 0]), float(filt.kf.x[filt.lay.clock + 1, 0]),
                 ep.t_valid_s) if filt.counts["clock_initialised_s"] is not None else self.clock
        if self.stepped_deep:  # the carrier NCO ran at the prediction
            _, rr_nco = predict(filt.ins, max(kv, 1), filt.lever, self.sats,
                                np.array([ep.t_valid_s]), clock)
            rr_nco = rr_nco[0]
        else:  # scalar loops: their filtered rate at the boundary
            st = self.bank.state
            rr_nco = st[:, S_X2] - 0.5 * self.bank.cfg.t_int_s * st[:, S_X1]
        st = self.bank.state
        pr = carrier_aided_pr(rows, st[:, S_CODE], st[:, S_PHASE], self.bank.cfg.t_int_s,
                              CHIP_M, L1_WAVELENGTH_M) if self.cfg.carrier_aided else (
            st[:, S_CODE] + eps * CHIP_M)
        rr = rr_nco + fll * L1_WAVELENGTH_M / (2.0 * np.pi)
        tc = self.bank.cfg
        s_pr, s_rr = sigmas(rows[-1, :, L_CN0_EST], len(rows), tc.t_int_s, tc.spacing_chips,
                            tc.dll_discriminator, self.cfg)
        e = self.sats.epoch(o)
        u = np.flatnonzero(used)
        return {"pos": e["pos"][u], "vel": e["vel"][u], "pr": pr[u], "rr": rr[u],
                "sat_clock": e["sat_clock_m"][u], "sat_clock_drift": e["sat_clock_drift_m_s"][u],
                "iono": e["iono_m"][u], "tropo": e["tropo_m"][u], "sigma_pr": s_pr[u],
                "sigma_rr": s_rr[u], "elevation": e["elevation_rad"][u],
                "prn": self.sats.prn(o, self.rx.alm.prn)[u].astype(float),
                "channels": [f"G{int(p):02d}" for p in self.sats.prn(o, self.rx.alm.prn)[u]]}

    def after_epoch(self, filt, j: int) -> None:
        """Keep the posterior clock for the next interval's predictions; switch to vector
        tracking once the clock is known; re-acquire lost channels from the prediction."""
        if filt.counts["clock_initialised_s"] is None or self.bank is None:
            return
        lay, k = filt.lay, filt.ins.k
        t = float(filt.t[k])
        self.clock = (float(filt.kf.x[lay.clock, 0]), float(filt.kf.x[lay.clock + 1, 0]), t)
        self.deep_on = True
        if self._k(t) != self.bank.k:
            return
        lost = self.bank.state[:, S_TRACKING] == 0.0
        o = int(np.clip(np.searchsorted(self.sats.t, t - 1e-6), 0, len(self.sats.t) - 1))
        up = self.sats.elevation(o) >= filt.sensors.gnss_config.elevation_mask_rad
        due = lost & up & (t - self.last_try >= self.cfg.reacq_interval_s - 1e-9)
        if not due.any():
            return
        pr, rr = predict(filt.ins, k, filt.lever, self.sats, np.array([t]), self.clock)
        ch = np.flatnonzero(due)
        self.bank.reacquire(ch, pr[0, ch], rr[0, ch], cn0_db_hz=self.cfg.cn0_min_db_hz)
        self.last_try[ch] = t
        self.since[ch] = 0
        self.attempts += len(ch)

    # ------------------------------------------------------------------ outputs
    def tracking_frame(self) -> pd.DataFrame | None:
        """tracking.parquet of the deep receiver: code_lock = the channel is in vector
        tracking with its measurements used (harness.sensors.tracking._frame columns)."""
        from harness.sensors.tracking import TrackingLog, _frame

        if not self.kept:
            return None
        epoch = np.array([k for k, _, _ in self.kept])
        log = np.stack([r for _, r, _ in self.kept]).copy()
        n = log.shape[1]
        used = np.stack([u if u is not None else np.zeros(n, bool) for _, _, u in self.kept])
        log[:, :, L_TRACKING] = np.where(used, 1.0, 0.0)
        s = self.bank.signal
        tl = TrackingLog(epoch, s.t0_s + epoch * s.t_int_s, log)
        sky = self.rx.sky
        prn = sky.prn(sky.sat[np.minimum(epoch // self.rx.M, sky.n_out - 1)])
        return _frame(tl, prn, self.rx.log_every)

    def extra_info(self) -> dict:
        from harness.sensors.tracking import lock_events

        frame = self.tracking_frame()
        if frame is None:
            return {}
        return {"tracking": {"receiver": "deep", **lock_summary(lock_events(frame)),
                             "cn0_min_db_hz": self.cfg.cn0_min_db_hz,
                             "reacquisition_attempts": int(self.attempts)}}

    def extra_frames(self) -> dict:
        frame = self.tracking_frame()
        return {} if frame is None else {"tracking": frame}

    def sigma_columns(self, lay, sd) -> dict:
        return TightCoupling().sigma_columns(lay, sd)

    def state_columns(self, lay, x) -> dict:
        return TightCoupling().state_columns(lay, x)
