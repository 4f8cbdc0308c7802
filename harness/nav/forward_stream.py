"""The forward filter pass advanced chunk by chunk, for a live stream (loose, tight).

:func:`harness.nav.filter.forward` runs the closed-loop EKF over a whole IMU record: its
``_Pass`` holds the strapdown (``SegmentIntegrator``) over every sample, the epoch
schedule over every fix and a FilterPass of every epoch (for the smoother).
:class:`ForwardStream` drives the *same* ``_Pass`` methods (predict, measurements,
update, close_epoch: the numerics are not duplicated) over

- a window of IMU samples: the integrator's arrays hold the samples from shortly before
  the last epoch on (``MARGIN_S``, at least the rest detector's window); as chunks
  arrive the window is rebased (old samples dropped, every held sample index shifted)
  and extended. A fix epoch is stepped once the IMU has reached its delivery time (its
  indices k_valid / k_deliver are then those of the whole record, found the same way);
- the fix table so far (fixes are small: 3600 rows an hour), its per-fix inputs
  (position / velocity, validity, R) recomputed as it grows: each is a function of its
  own row, so every epoch sees the numbers the batch pass sees;
- one FilterPass slot: each epoch's posterior goes out at once as a sigma / states row
  (the functions of harness.nav.navigate that build the batch tables), the innovations
  per chunk. The RTS smoother is not run live (it needs every epoch: a post-run step).

Rows come out final: a navigation row once the strapdown is past it (a feedback only
changes the sample it is applied at, the newest), through
:class:`harness.live.SolutionRows`. The result equals the batch pass bit for bit (tested
on the 60 s profile) when the inputs the batch pass takes from the *whole* record are
the same from the first fixes: the loose scheme's Gauss-Markov fix-error sigma (the
median of the receiver's reported correlated sigma over all valid fixes, taken here over
the fixes received when the filter starts: identical for modelled fixes, whose reported
sigma is the configured constant; least-squares fixes report a sigma that varies with
the geometry, so there the live filter's differs slightly) and the median IMU interval
(the covariance sub-step count, an integer).

The tight scheme's raw observables are kept by epoch until stepped (its setup reads
the first ones: the layout and the budget's time constant depend on whether the raw
table carries the budget column, the same from the first epoch).

Any start (``start`` as harness.nav.navigate._start computes it: init truth, gnss or
ground, k0 the start sample): while the heading is not known (init "ground" with a class
that cannot gyrocompass) the next epoch may reset it, which rewrites the sample at its
fix's time of validity, so the rows from the first fix not yet stepped are held back
(:meth:`ForwardStream._final_end`; at most the fix latency). The indices the pass keeps
besides the integrator's (the start sample fp.k_epoch[0], the alignment ZARU's last
sample) are shifted with the window; the velocity-matching heading reset keeps its
window's seconds more IMU (:func:`margin_s`). Adaptive noise (harness.nav.adaptive) is
causal (windows of past epochs) and runs as in batch: its factors tag the innovations.
"""
from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pandas as pd

from harness import conventions as c

MARGIN_S = 2.0  # IMU time kept before the last epoch (fix latency, detector window)


def margin_s(opts) -> float:
    """IMU time kept before the last epoch: MARGIN_S, plus the velocity-matching heading
    reset's window (it reads the increments since the fixes of its last seconds)."""
    extra = (opts.heading_match_window_s if opts.heading_reset_mode == "velocity_match"
             else 0.0)
    return MARGIN_S + extra


def _rebased(a: np.ndarray, shift: int, new: np.ndarray | None, n_new: int, fill):
    """``a`` without its first ``shift`` rows, followed by ``new`` (or ``n_new`` rows of
    ``fill``: np.empty / np.zeros)."""
    keep = a[shift:]
    out = fill((len(keep) + n_new,) + a.shape[1:])
    out[:len(keep)] = keep
    if new is not None:
        out[len(keep):] = new
    return out


class ForwardStream:
    """One forward pass of a filter scheme fed IMU rows and fixes as they are produced
    (module docstring). :meth:`push` returns what the new data completed (nav, sigma,
    innovations, states rows); :meth:`finish` the rest at the end of the record."""

    def __init__(self, scheme, sensors, aircraft, start, opts, gravity: str = "jsbsim"):
        from harness.nav.filter import FilterPass, _Pass
        from harness.nav.integrity import InnovationLog
        from harness.live import SolutionRows

        self.p = p = _Pass(scheme, sensors.imu, sensors, aircraft, start, opts, gravity)
        self.sensors, self.table = sensors, sensors.gnss
        self.P0 = p.kf.P.copy()
        self.k0 = int(start[0])
        self.off = 0  # index in the whole record of the window's first sample
        self.next_row = 0  # first fix row not yet scheduled
        lay, n = p.lay, p.lay.n
        p.fp = FilterPass(lay, np.empty(2), np.empty(2, np.int64), np.zeros((2, n)),
                          np.empty((2, n, n)), np.zeros((2, n)), np.empty((2, n, n)),
                          np.empty((2, n, n)), np.zeros((2, 12)), p.ins, InnovationLog(),
                          coupling=p.coupling)
        p.fp.t_epoch[0], p.fp.k_epoch[0] = p.t[self.k0], self.k0  # (window index: rebased)
        self.margin = max(int(round(margin_s(opts) / float(np.median(np.diff(p.t))))),
                          p.cons.n_win + 2)
        imu = sensors.imu
        self.w0 = c.vec(imu.iloc[[0]], c.RATE_COLS)[0]  # row 0: the IMU's own (batch _rates)
        self.f0 = c.vec(imu.iloc[[0]], c.SPECIFIC_FORCE_COLS)[0]
        cfg = sensors.gnss_config
        self.rows = SolutionRows(aircraft.imu_lever_arm_b_m, cfg.start_gps_week,
                                 cfg.start_tow_s)
        self.k_emit = self.k0  # next navigation row (index in the record) to hand out
        ins = p.ins
        self._epochs = [(p.t[self.k0], self.P0.copy(), np.zeros(n), np.zeros(12),
                         ins.C_out[self.k0].copy(), ins.r_out[self.k0].copy())]
        self._add_fixes(None)

    # ------------------------------------------------------------------ inputs
    def _add_raw(self, raw: pd.DataFrame | None) -> None:
        """The tight scheme's raw observables by epoch: the new epochs added, the ones
        before the last stepped epoch dropped (its setup is not run again: it resets the
        per-PRN noise the run has adapted)."""
        from harness.nav.coupling.tight import raw_epochs

        cp = self.p.coupling
        if not hasattr(cp, "raw") or not isinstance(cp.raw, dict):
            return
        if raw is not None and len(raw):
            cp.raw.update(raw_epochs(raw))
        t_done = self.p.tv_all[self.next_row - 1] if self.next_row else -np.inf
        for t in [t for t in cp.raw if t < t_done]:
            del cp.raw[t]

    def _add_fixes(self, fixes: pd.DataFrame | None) -> None:
        """The fix table grows; the per-fix inputs of the pass are rebuilt from it."""
        p = self.p
        if fixes is not None and len(fixes):
            self.table = pd.concat([self.table, fixes])
        table = self.table
        p.sensors = dataclasses.replace(self.sensors, gnss=table)
        p.fx = table[list(c.POSITION_COLS + c.VELOCITY_COLS)].to_numpy(dtype=float)
        p.fix_ok = (table["fix_type"].to_numpy() >= 3) & np.all(np.isfinite(p.fx), axis=1)
        p.tv_all = table.index.to_numpy(dtype=float)
        # the scheme's epoch table (deep: measured at the time of validity, no latency)
        self.td_all = p.coupling.epochs(p.sensors)["t_deliver_s"].to_numpy(dtype=float)
        cols = ["sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s"]
        p.cons.vel_var = (table[cols].to_numpy(dtype=float) ** 2
                          if all(k in table for k in cols) else None)
        if p.coupling.name == "loose":  # the scheme's per-fix inputs (R, velocity window)
            p.coupling.setup(p, self.P0.copy())

    def _add_imu(self, imu: pd.DataFrame) -> None:
        """Drop the samples no epoch or output row needs any more, append the new ones."""
        p, ins = self.p, self.p.ins
        keep = min(p.k_prev, ins.k, self.k_emit - self.off) - self.margin
        shift = max(0, keep)
        t_new = imu.index.to_numpy(dtype=float)
        m = len(t_new)
        dt_new = np.diff(np.r_[ins.t[-1], t_new])
        ins.t = _rebased(ins.t, shift, t_new, m, np.empty)
        ins.dth_raw = _rebased(ins.dth_raw, shift, c.vec(imu, c.DTHETA_COLS), m, np.empty)
        ins.dv_raw = _rebased(ins.dv_raw, shift, c.vec(imu, c.DV_COLS), m, np.empty)
        ins.dt = _rebased(ins.dt, shift, dt_new, m, np.empty)
        for name, fill in (("C_out", np.empty), ("v_out", np.empty), ("r_out", np.empty),
                           ("dth_c", np.zeros), ("dv_c", np.zeros)):
            setattr(ins, name, _rebased(getattr(ins, name), shift, None, m, fill))
        ins.k -= shift
        p.k_prev -= shift
        p.fp.k_epoch[0] -= shift  # the start sample (the alignment ZARU, velocity match)
        p.cons.k_zaru -= shift  # (its -1 sentinel too: max(k_epoch[0], k_zaru) still holds)
        self.off += shift
        p.t = p.cons.t = ins.t

    # ------------------------------------------------------------------ stepping
    def _ready_epochs(self):
        """(kv, kd, row, dt_valid) of the next fixes whose delivery the IMU has reached,
        with the window's indices (harness.nav.filter._Epochs, one fix at a time)."""
        from harness.nav.filter import _Epochs

        t, n, snap = self.p.t, len(self.p.t), _Epochs.SNAP_S
        while self.next_row < len(self.table):
            row = self.next_row
            tv, td = self.p.tv_all[row], self.td_all[row]
            kv = int(np.searchsorted(t, tv + snap, side="right")) - 1
            kd = max(int(np.searchsorted(t, td - snap, side="left")), kv)
            if kd >= n:
                return  # wait for the IMU to reach the delivery time
            self.next_row += 1
            if self.off == 0 and kv <= self.k0:
                continue  # before the start (batch: k_valid > k_start)
            if self.off > 0 and kv < self.p.cons.n_win + 1:
                raise RuntimeError(f"live filter: the fix at t = {tv} s falls before the "
                                   f"kept IMU window (latency above {MARGIN_S} s?)")
            dt = tv - t[min(max(kv, 0), n - 1)]
            dt = 0.0 if abs(dt) <= snap else dt
            yield kv, kd, row, max(dt, 0.0)

    def _step(self, kv, kd, row, dtv) -> None:
        """One filter epoch: the batch loop's body, into slot 1."""
        p = self.p
        Phi_b = p.predict(1, kv, kd, row)
        mzs = p.measurements(kv, kd, row, float(dtv))
        if mzs:
            p.update(mzs, Phi_b, p.tv_all[row], p.t[kd])
        p.close_epoch(1, kd)
        fp, ins = p.fp, p.ins
        self._epochs.append((fp.t_epoch[1], fp.P_post[1].copy(), fp.x_post[1].copy(),
                             fp.bias[1].copy(), ins.C_out[kd].copy(), ins.r_out[kd].copy()))

    def push(self, imu: pd.DataFrame, fixes: pd.DataFrame, raw: pd.DataFrame | None = None):
        """Feed the new IMU rows, fixes and raw observables; returns (nav, sigma,
        innovations, states)."""
        if len(fixes):
            self._add_fixes(fixes)
        self._add_raw(raw)
        if len(imu):
            self._add_imu(imu)
        for ep in list(self._ready_epochs()):
            self._step(*ep)
        self._add_raw(None)  # (drop the stepped epochs' observables)
        self.p.ins.run_to(len(self.p.t) - 1)  # no feedback before the next epoch's k_d
        nav = self._nav(self._final_end())
        return (nav,) + self._tables()

    def _final_end(self) -> int:
        """The record index up to which the trajectory is final. The newest sample may
        still be corrected (the next epoch's feedback). While the heading is not known
        (init "ground", a class that cannot gyrocompass) the next epoch may reset it,
        which rewrites the sample at its fix's time of validity (filter._heading_reset):
        the rows from the first fix not yet stepped are held back. A fix not yet received
        is valid after the newest truth row, so after every sample held here."""
        k_end = self.off + self.p.ins.k
        if self.p.heading_known or self.next_row >= len(self.table):
            return k_end
        from harness.nav.filter import _Epochs

        tv = self.p.tv_all[self.next_row]
        kv = int(np.searchsorted(self.p.t, tv + _Epochs.SNAP_S, side="right")) - 1
        return min(k_end, self.off + max(kv, 0))

    def finish(self):
        """The end of the record: the last rows (fixes still waiting are not used, as in
        the batch pass, whose record ends before their delivery)."""
        p = self.p
        p.ins.run_to(len(p.t) - 1)
        nav = self._nav(self.off + len(p.t))
        nav = pd.concat([nav, self.rows.finish()]) if len(nav) else self.rows.finish()
        return (nav,) + self._tables()

    # ------------------------------------------------------------------ outputs
    def _nav(self, k_end: int) -> pd.DataFrame:
        """Trajectory rows [k_emit, k_end) of the record to SolutionRows."""
        from harness.live import _empty_nav

        if k_end <= self.k_emit:
            return _empty_nav()
        ins = self.p.ins
        sl = slice(self.k_emit - self.off, k_end - self.off)
        dt = ins.dt[sl].copy()
        if self.k_emit == 0:
            dt[0] = np.inf  # (replaced below)
        w, f = ins.dth_c[sl] / dt[:, None], ins.dv_c[sl] / dt[:, None]
        if self.k_emit == 0:  # batch _rates: row 0 is the IMU's own rate and force
            w[0], f[0] = self.w0, self.f0
        self.k_emit = k_end
        return self.rows.add(ins.t[sl].copy(), w, f, ins.C_out[sl].copy(),
                             ins.v_out[sl].copy(), ins.r_out[sl].copy())

    def _tables(self):
        """(sigma, innovations, states) of the epochs closed since the last call."""
        from harness.nav.integrity import InnovationLog
        from harness.nav.navigate import _sigma_frame, _states_frame

        p = self.p
        innov = p.fp.innovations.frame()
        p.fp.innovations = InnovationLog()
        if not self._epochs:
            return None, innov, None
        t, P, x, bias, C, r = (np.array(a) for a in zip(*self._epochs))
        self._epochs = []
        fp = SimpleNamespace(ins=SimpleNamespace(C_out=C, r_out=r), k_epoch=np.arange(len(t)),
                             t_epoch=t, layout=p.lay, coupling=p.coupling, bias=bias)
        sigma, _ = _sigma_frame(fp, P)
        return sigma, innov, _states_frame(fp, x)
