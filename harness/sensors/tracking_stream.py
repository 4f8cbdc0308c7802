"""The tracking receiver advanced chunk by chunk with the flight (causal; docs/deep.md).

:class:`TrackingStream` is fed consecutive truth chunks (uniform steps, output epochs every
n-th truth row from the first) and returns, like :class:`harness.sensors.gnss.GnssStream`,
the fixes and raw observables the chunk completed; the batch receiver
(:func:`harness.sensors.tracking.emulate_gnss_tracking`) is one push of the whole truth.
Every quantity is a function of what the receiver has seen so far, drawn in epoch order
from its own child generator, so any chunking gives the same numbers bit for bit.

What the receiver knows when (output epochs t_o = t_0 + o / rate_hz, correlator epochs of
T, M = 1 / (rate_hz T) per output interval):

- at t_o: the sky at t_o (geometry at the antenna, the measurement model's C/N0 draw, the
  noise-free observables of gnss._raw, the oscillator's bias and drift from
  clock.ClockProcess) and the channel assignment for the next interval: at t_0 the
  ``n_channels`` highest satellites above the elevation mask (what an almanac and the
  position tell a receiver), later a channel whose satellite has set below the mask (or
  that is empty) is handed to the highest satellite above the mask not on a channel; a
  hand-over restarts the channel's search at the first epoch of the interval
  (SignalTruth.handover). Shading by the airframe, outages and jammers are not known to
  the assignment: they are what the loops see (no signal, lower C/N0).
- the signal of the interval [t_(o-1), t_o] (code / carrier on the half-epoch grid, C/N0
  per epoch, data bits) is built once t_o is there: cubic Hermite of the satellite and of
  the oscillator between the two output epochs, slow terms linear between them (the module
  docstring of harness.sensors.tracking has the model); the short-term white-FM phase
  noise and the g-sensitivity integral are carried from grid point to grid point;
- the loops (tracking_loops.ChannelBank) run up to the boundary at t_o, and the
  observables at t_o are the NCO state at that boundary (code, filtered rate, phase, the
  C/N0 estimate, the lock flags). The loops' state at the first epoch (``start_locked``)
  is fitted to the first 0.2 s of the signal, so the first output (t_0) waits for the
  first interval: it comes with t_1. Every later output comes with its own truth row.

Random streams (children of the "gnss" generator, gnss.GNSS_STREAMS + "tracking"): the
measurement model's clock, C/N0, raw, multipath, world and fix streams, as GnssStream draws
them; "tracking" spawns the data bits, the loop noise (ChannelBank's four children) and the
short-term clock noise.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from harness import frames
from harness.conventions import (
    ECEF_POS_COLS,
    G0_M_S2,
    POSITION_COLS,
    QUAT_COLS,
    SPECIFIC_FORCE_COLS,
)
from harness.sensors import clock, constellation, gnss
from harness.sensors.columns import GNSS_RAW_COLS
from harness.sensors.tracking import (
    RAW_EXTRA_COLS,
    TRACKING_COLS,
    TRACKING_STREAM,
    _dll_sigma_m,
    _frame,
)
from harness.sensors.tracking_config import (
    L_CODE_M,
    L_CN0_EST,
    L_PHASE_M,
    L_PLOCK,
    L_RATE_FILT_M_S,
    L_TRACKING,
    S_TRACKING,
    TrackingConfig,
)
from harness.sensors.tracking_jamming import apply_js
from harness.sensors.tracking_loops import ChannelBank
from harness.sensors.tracking_signal import BIT_PERIOD_S

#: grid intervals (output intervals) built per block: bounds the batch run's temporaries
BLOCK_INTERVALS = 32
#: the sky quantities kept per output epoch (N, S) besides gnss._raw's
SKY_KEYS = ("code_slow_m", "phase_slow_m", "cn0_model_db_hz", "visible", "cn0_true_db_hz")


class _Rows:
    """Rows appended to an array with amortised growth; ``view`` is the rows so far."""

    def __init__(self, tail: tuple, dtype=float):
        self._a = np.zeros((16,) + tuple(tail), dtype=dtype)
        self.n = 0

    def append(self, rows) -> None:
        rows = np.asarray(rows, dtype=self._a.dtype)
        m = len(rows)
        if self.n + m > len(self._a):
            grown = np.zeros((max(2 * len(self._a), self.n + m),) + self._a.shape[1:],
                             dtype=self._a.dtype)
            grown[:self.n] = self._a[:self.n]
            self._a = grown
        self._a[self.n:self.n + m] = rows
        self.n += m

    @property
    def view(self) -> np.ndarray:
        return self._a[:self.n]

    def drop_front(self, m: int) -> None:
        """Forget the first m rows (the rest moves to the front)."""
        self._a[:self.n - m] = self._a[m:self.n].copy()
        self.n -= m


#: a windowed signal drops its old epochs in steps of at least this many (amortised copy)
TRIM_EPOCHS = 4096


class SignalBuffer:
    """A SignalTruth that grows (the attributes ChannelBank reads, as views of the rows
    kept); ``complete`` once the record has ended. ``base``: the first epoch kept (the
    arrays start there: epoch k is row k - base, grid point j is row j - 2 base);
    ``n_epochs`` counts from the start. :meth:`trim` drops the epochs every registered
    bank is past (the live pipeline's window; a batch run keeps everything: a bank cloned
    later starts at epoch 0)."""

    def __init__(self, t0_s: float, t_int_s: float, n_channels: int):
        self.t0_s, self.t_int_s = float(t0_s), float(t_int_s)
        self._code, self._phase = _Rows((n_channels,)), _Rows((n_channels,))
        self._cn0, self._bits = _Rows((n_channels,)), _Rows((n_channels,))
        self._hand = _Rows((n_channels,), dtype=np.bool_)
        self.complete = False
        self.base = 0
        self._banks: list = []

    def register(self, bank) -> None:
        import weakref

        self._banks.append(weakref.ref(bank))

    def banks(self) -> list:
        return [b for b in (r() for r in self._banks) if b is not None]

    def trim(self, k: int) -> None:
        """Drop the epochs before k (and their grid points; the boundary at k stays), in
        steps of TRIM_EPOCHS."""
        drop = min(k, self.n_epochs) - self.base
        if drop < TRIM_EPOCHS:
            return
        for rows in (self._cn0, self._bits, self._hand):
            rows.drop_front(drop)
        for rows in (self._code, self._phase):
            rows.drop_front(2 * drop)
        self.base += drop

    code_m = property(lambda self: self._code.view)
    phase_m = property(lambda self: self._phase.view)
    cn0_db_hz = property(lambda self: self._cn0.view)
    bits = property(lambda self: self._bits.view)
    handover = property(lambda self: self._hand.view)
    n_epochs = property(lambda self: self.base + self._cn0.n)
    n_channels = property(lambda self: self._cn0.view.shape[1])

    def add_points(self, code, phase) -> None:
        self._code.append(code)
        self._phase.append(phase)

    def add_epochs(self, cn0, bits, handover) -> None:
        self._cn0.append(cn0)
        self._bits.append(bits)
        self._hand.append(handover)


class SkyStore:
    """Per output epoch: time, gnss._raw's noise-free columns (N, S), the receive-frame
    satellite position / velocity (N, S, 3), the receiver clock, the channel assignment
    (N, C; -1 = empty) and SKY_KEYS. Read by the observables and the deep scheme."""

    def __init__(self, alm, n_channels: int):
        self.alm, self.n_sat = alm, len(alm.prn)
        self._t = _Rows(())
        self._full: dict[str, _Rows] = {}
        self._pos, self._vel = _Rows((self.n_sat, 3)), _Rows((self.n_sat, 3))
        self._clk = _Rows((4,))  # oscillator bias, drift (knots); grid clock bias, drift
        self._sat = _Rows((n_channels,), dtype=np.int64)
        self._bpos, self._bvel = _Rows((self.n_sat, 3)), _Rows((self.n_sat, 3))

    n_out = property(lambda self: self._t.n)
    t_s = property(lambda self: self._t.view)
    sat_pos = property(lambda self: self._pos.view)
    sat_vel = property(lambda self: self._vel.view)
    clk = property(lambda self: self._clk.view)
    sat = property(lambda self: self._sat.view)
    #: broadcast satellite position / velocity (gnss._raw's sat_x_m ... sat_vz_m_s, stacked)
    broadcast_pos = property(lambda self: self._bpos.view)
    broadcast_vel = property(lambda self: self._bvel.view)

    def col(self, key: str) -> np.ndarray:
        return self._full[key].view

    def add(self, t, cols: dict, pos, vel, clk) -> None:
        self._t.append(t)
        for k, v in cols.items():
            if k not in self._full:
                self._full[k] = _Rows(v.shape[1:], dtype=v.dtype)
            self._full[k].append(v)
        self._pos.append(pos)
        self._vel.append(vel)
        self._bpos.append(np.stack([cols[k] for k in ("sat_x_m", "sat_y_m", "sat_z_m")], -1))
        self._bvel.append(np.stack([cols[k] for k in ("sat_vx_m_s", "sat_vy_m_s",
                                                      "sat_vz_m_s")], -1))
        self._clk.append(clk)

    def add_assignment(self, sat) -> None:
        self._sat.append(np.asarray(sat, dtype=np.int64)[None])

    def prn(self, sat: np.ndarray) -> np.ndarray:
        """PRN of satellite columns (0 for an empty channel, -1)."""
        return np.where(sat >= 0, self.alm.prn[np.maximum(sat, 0)], 0)


def assign_channels(elevation_rad, mask_rad: float, previous) -> np.ndarray:
    """Channel assignment at one output epoch (C,) from the elevations (S,): ``previous``
    (C,) kept where its satellite is still above the mask, the freed channels (ascending)
    handed to the highest satellites above the mask not on a channel; ``previous`` of -1
    everywhere (the start): the highest satellites, in satellite order."""
    el = np.asarray(elevation_rad, dtype=float)
    prev = np.asarray(previous, dtype=np.int64)
    up = el >= mask_rad
    keep = (prev >= 0) & up[np.maximum(prev, 0)]
    out = np.where(keep, prev, -1)
    taken = np.zeros(len(el), bool)
    taken[out[out >= 0]] = True
    order = np.argsort(-np.where(up & ~taken, el, -np.inf), kind="stable")
    free_sats = order[(up & ~taken)[order]]
    free = np.flatnonzero(out < 0)
    n = min(len(free), len(free_sats))
    if not keep.any():  # the start: the highest, in satellite order
        out[free[:n]] = np.sort(free_sats[:n])
    else:
        out[free[:n]] = free_sats[:n]
    return out


class TrackingStream:
    """The tracking receiver on consecutive truth chunks (module docstring). ``push`` /
    ``finish`` return (fixes, raw); :meth:`pop_frame` the tracking.parquet rows so far.
    ``bank`` is the scalar receiver's ChannelBank on the growing ``signal``; the deep
    scheme runs its own clone (``bank.clone``) on the same signal and reads ``sky``."""

    def __init__(self, cfg: gnss.GnssConfig, lever_arm_b_m, rng: np.random.Generator,
                 truth_dt_s: float, tcfg: TrackingConfig | None = None,
                 window_banks: int | None = None):
        """``window_banks``: keep only the signal the channel banks still need, once that
        many banks run on it (the scalar one and, live deep, the filter's clone: none may be
        cloned after the start is dropped); None keeps the whole signal (batch)."""
        self.cfg, self.tcfg = cfg, tcfg or TrackingConfig()
        self.window_banks = window_banks
        self.lever = np.asarray(lever_arm_b_m, dtype=float).reshape(3)
        t_int = self.tcfg.t_int_s
        ratio = 0.5 * t_int / truth_dt_s
        self.step = int(round(ratio))
        if self.step < 1 or abs(ratio - self.step) > 1e-6 * self.step:
            raise ValueError(f"TrackingConfig.t_int_s = {t_int!r}: half of it must be a whole "
                             f"number of truth steps ({truth_dt_s:.6g} s); e.g. 0.02 or 0.01 "
                             "at 200 Hz")
        self.dt_out = 1.0 / cfg.rate_hz
        obs = self.dt_out / t_int
        self.M = int(round(obs))
        if self.M < 1 or abs(obs - self.M) > 1e-6 * self.M:
            raise ValueError(f"GnssConfig.rate_hz = {cfg.rate_hz!r}: the output period must be "
                             f"a whole number of {t_int} s correlator epochs")
        self.n = 2 * self.M * self.step  # truth rows per output epoch
        self.n_per_bit = int(round(BIT_PERIOD_S / t_int))
        if abs(BIT_PERIOD_S / t_int - self.n_per_bit) > 1e-9 or self.n_per_bit < 1:
            raise ValueError(f"coherent integration {t_int!r} s must divide the 20 ms data bit "
                             "(1, 2, 4, 5, 10 or 20 ms)")
        names = gnss.GNSS_STREAMS + (TRACKING_STREAM,)
        self.streams = dict(zip(names, rng.spawn(len(names))))
        self._bits_rng, bank_rng, self._short_rng = self.streams[TRACKING_STREAM].spawn(3)
        self._bank_rng = bank_rng
        self.alm = constellation.load_almanac(cfg.almanac_path or None)
        self.clock = clock.ClockProcess(clock.oscillator(cfg.oscillator), self.dt_out,
                                        self.streams["clock"])
        C = self.tcfg.n_channels
        self.sky = SkyStore(self.alm, C)
        self.carry: dict = {}
        self.log_every = max(1, int(round(1.0 / (self.tcfg.log_rate_hz * t_int))))
        self.signal: SignalBuffer | None = None
        self.bank: ChannelBank | None = None
        self.k_truth = 0
        self._tail = None  # truth rows from the last output epoch on
        self._carry_clk = {"short": 0.0, "dg0": None, "dg_last": None, "g_int": 0.0}
        self._bits = (0, None)  # bit rows drawn, the last one
        self._pending: list = []  # (o_first, AntennaState, Geometry) not yet emitted
        self._obs: list = []  # per observed output: (C, 6) code, rate, phase, cn0, plock, used
        self._run_epochs = None  # (C,) epochs tracked without a break (int)
        self._frames: list = []

    # ------------------------------------------------------------------ input
    def push(self, truth: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
        """(fixes, raw) of the output epochs this chunk completed (maybe none)."""
        if len(truth) == 0:
            return self._emit()
        if self.signal is None:
            self.signal = SignalBuffer(float(truth.index[0]), self.tcfg.t_int_s,
                                       self.tcfg.n_channels)
            self.bank = ChannelBank(self.signal, self.tcfg, self._bank_rng)
        first = (-self.k_truth) % self.n
        rows = np.arange(first, len(truth), self.n)
        self.k_truth += len(truth)
        buf = truth if self._tail is None else pd.concat([self._tail, truth])
        off = len(buf) - len(truth)
        if len(rows):
            self._outputs(buf, off + rows, self.k_truth - len(buf))
            self._tail = buf.iloc[off + rows[-1]:]
        else:
            self._tail = buf
        self._run_bank()
        self._trim()
        return self._emit()

    def _trim(self) -> None:
        """The live window: drop the epochs every bank on the signal is past (one output
        interval kept behind the slowest), once all ``window_banks`` banks run and have
        fitted their start."""
        if self.window_banks is None or self.signal is None:
            return
        banks = self.signal.banks()
        if len(banks) < self.window_banks or any(b._state is None for b in banks):
            return
        self.signal.trim(min(b.k for b in banks) - self.M)

    def finish(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The record has ended: the loops start if they were waiting for the first 0.2 s;
        the rest of the outputs, and the final boundary's row in the tracking frame."""
        if self.signal is None:
            return self._emit()
        self.signal.complete = True
        self._run_bank()
        n = self.signal.n_epochs
        if self._run_epochs is not None and n % self.log_every == 0 and n > 0:
            row = self.bank.boundary_row()[None]
            self._frames.append(self._frame_rows(np.array([n]), row))
        return self._emit()

    def pop_frame(self) -> pd.DataFrame:
        """tracking.parquet rows completed since the last call."""
        out = (pd.concat(self._frames, ignore_index=True) if self._frames else
               pd.DataFrame({k: [] for k in TRACKING_COLS}))
        self._frames = []
        return out

    # ------------------------------------------------------------------ the sky
    def _outputs(self, buf: pd.DataFrame, brow: np.ndarray, row0: int) -> None:
        """The output epochs at buffer rows ``brow`` (``row0``: truth row of buf[0])."""
        cfg, o0 = self.cfg, self.sky.n_out
        ant = gnss.antenna_state(buf, self.lever, brow)
        geo = constellation.geometry(self.alm, cfg.start_gps_week, cfg.start_tow_s + ant.t_s,
                                     ant.r_e, ant.v_e, ant.lat, ant.lon)
        b_k, d_k = self.clock.step(len(brow))
        cn0 = gnss._cn0(cfg, geo, ant.t_s, self.streams["cn0"])
        visible = gnss.tracked_mask(cfg, geo, ant, np.full(cn0.shape, np.inf))
        s_pos = ant.r_e[:, None, :] + geo.los_e * geo.range_m[..., None]
        s_vel = constellation.rotate_earth(geo.sat_vel_e,
                                           constellation.GPS_OMEGA_E_RAD_S * geo.transit_s)
        arrays = _TruthArrays(buf, self.lever)
        knots = (np.r_[self.sky.clk[-1:, 0], b_k], np.r_[self.sky.clk[-1:, 1], d_k])
        clk_b, clk_d = np.empty(len(brow)), np.empty(len(brow))
        grid_clock = {}
        for i, o in enumerate(range(o0, o0 + len(brow))):  # grid clock up to t_o (causal)
            J = np.array([0]) if o == 0 else np.arange(2 * self.M * (o - 1) + 1,
                                                       2 * self.M * o + 1)
            kb = (knots[0][i:i + 2], knots[1][i:i + 2]) if o0 > 0 else (
                knots[0][max(i - 1, 0):i + 1], knots[1][max(i - 1, 0):i + 1])
            bias, drift = self._grid_clock(J, kb, arrays, row0)
            grid_clock[o] = (J, bias)
            clk_b[i], clk_d[i] = bias[-1], drift[-1]
        _, full = gnss._raw(cfg, self.alm, ant, geo, visible, np.full(cn0.shape, np.inf),
                            (clk_b, clk_d), self.streams, self.dt_out, self.carry)
        cols = {k: np.array(np.broadcast_to(v, geo.range_m.shape)) for k, v in full.items()}
        code_slow = cols["pseudorange_m"] - cols["range_m"] - cols["clock_bias_m"]
        cn0_true = apply_js(cn0, ant.t_s, cfg.jamming_js, cfg.jamming_q)
        cols.update(code_slow_m=code_slow,
                    phase_slow_m=code_slow - cols["multipath_m"] - 2.0 * cols["iono_m"],
                    cn0_model_db_hz=cn0, visible=visible,
                    cn0_true_db_hz=np.where(visible, cn0_true, -np.inf))
        self.sky.add(ant.t_s, cols, s_pos, s_vel,
                     np.column_stack([b_k, d_k, clk_b, clk_d]))
        mask = cfg.elevation_mask_rad
        for i, o in enumerate(range(o0, o0 + len(brow))):
            prev = self.sky.sat[-1] if o > 0 else np.full(self.tcfg.n_channels, -1)
            self.sky.add_assignment(assign_channels(geo.elevation_rad[i], mask, prev))
        self._pending.append((o0, ant, geo))
        self._signal(o0, len(brow), grid_clock, arrays, row0)

    def _grid_clock(self, J, knots, arrays, row0):
        """Receiver clock bias / drift (m, m/s) at grid points J of one output interval:
        the oscillator's Hermite between the interval's knots, the short-term white-FM
        phase noise (random walk, S = h0 c^2 / 2) and the g-sensitivity integral, both
        carried from the previous point (tracking.py module docstring)."""
        two_m, h, half = 2 * self.M, self.dt_out, 0.5 * self.tcfg.t_int_s
        b, d = knots
        if J[0] == 0:
            x = np.zeros(1)
            b0 = b1 = b[-1]
            d0 = d1 = d[-1]
        else:
            x = (J - J[0] + 1) / two_m
            b0, b1, d0, d1 = b[0], b[1], d[0], d[1]
        h00, h10 = 2 * x**3 - 3 * x**2 + 1, (x**3 - 2 * x**2 + x) * h
        h01, h11 = -2 * x**3 + 3 * x**2, (x**3 - x**2) * h
        bias = h00 * b0 + h10 * d0 + h01 * b1 + h11 * d1
        drift = d0 + (d1 - d0) * x
        cc = self._carry_clk
        w = self._short_rng.standard_normal(len(J)) * (
            np.sqrt(0.5 * self.tcfg.osc_h0_short * half) * constellation.C_M_S)
        if J[0] == 0:
            w[0] = 0.0
        short = np.cumsum(np.r_[cc["short"], w])[1:]
        cc["short"] = short[-1]
        bias = bias + short
        gamma_b = np.asarray(self.tcfg.g_sensitivity_b_per_g, float)
        if arrays.f_b is not None and np.any(gamma_b):
            f_b = arrays.f_b[J * self.step - row0]
            d_g = constellation.C_M_S * (f_b @ gamma_b) / G0_M_S2
            if cc["dg0"] is None:  # the 1 g offset at the start belongs to the clock's drift
                cc["dg0"] = d_g[0]
            d_g = d_g - cc["dg0"]
            prev = np.r_[cc["dg_last"] if cc["dg_last"] is not None else d_g[0], d_g[:-1]]
            inc = 0.5 * (d_g + prev) * half
            if cc["dg_last"] is None:
                inc[0] = 0.0
            g_int = np.cumsum(np.r_[cc["g_int"], inc])[1:]
            cc["g_int"], cc["dg_last"] = g_int[-1], d_g[-1]
            bias, drift = bias + g_int, drift + d_g
        return bias, drift

    # ------------------------------------------------------------------ the signal
    def _signal(self, o0: int, n_new: int, grid_clock: dict, arrays, row0: int) -> None:
        """The signal of the intervals the new output epochs closed, in blocks."""
        if o0 == 0:  # the first grid point, on the first assignment
            J, bias = grid_clock[0]
            code, phase = self._points(J, bias, np.zeros(1, np.int64), np.zeros(1), arrays,
                                       row0)
            self.signal.add_points(code, phase)
        first = max(o0, 1)
        for a in range(first, o0 + n_new, BLOCK_INTERVALS):
            os_ = range(a, min(a + BLOCK_INTERVALS, o0 + n_new))
            J = np.concatenate([grid_clock[o][0] for o in os_])
            bias = np.concatenate([grid_clock[o][1] for o in os_])
            i = (J - 1) // (2 * self.M)
            x = (J - 2 * self.M * i) / (2 * self.M)
            code, phase = self._points(J, bias, i, x, arrays, row0)
            self.signal.add_points(code, phase)
            self._epochs(os_[0] - 1, len(os_))

    def _points(self, J, bias, i, x, arrays, row0):
        """Code and carrier phase range (G, C) at grid points J in intervals i, fractions x."""
        sky = self.sky
        sat = sky.sat[i]  # the interval's assignment (G, C)
        sc = np.maximum(sat, 0)
        ii = i[:, None]
        h = self.dt_out
        p0, p1 = sky.sat_pos[ii, sc], sky.sat_pos[np.minimum(ii + 1, sky.n_out - 1), sc]
        v0, v1 = sky.sat_vel[ii, sc], sky.sat_vel[np.minimum(ii + 1, sky.n_out - 1), sc]
        xx = x[:, None, None]
        pos = ((2 * xx**3 - 3 * xx**2 + 1) * p0 + (xx**3 - 2 * xx**2 + xx) * h * v0
               + (-2 * xx**3 + 3 * xx**2) * p1 + (xx**3 - xx**2) * h * v1)
        r_ant = arrays.antenna(J * self.step - row0)
        dif = pos - r_ant[:, None, :]
        rho = np.sqrt(np.einsum("gck,gck->gc", dif, dif))
        out = []
        for key in ("code_slow_m", "phase_slow_m"):
            a = sky.col(key)
            a0, a1 = a[ii, sc], a[np.minimum(ii + 1, sky.n_out - 1), sc]
            out.append(np.where(sat >= 0, rho + bias[:, None] + (a0 + (a1 - a0) * x[:, None]),
                                0.0))
        return out[0], out[1]

    def _epochs(self, i0: int, n_int: int) -> None:
        """C/N0, bits and hand-over flags of the epochs of intervals i0 .. i0 + n_int - 1."""
        M, sky, cfg = self.M, self.sky, self.cfg
        e = np.arange(M * i0, M * (i0 + n_int))
        i = e // M
        frac = ((e - M * i) + 0.5) / M
        sat = sky.sat[i]
        sc = np.maximum(sat, 0)
        c = sky.col("cn0_model_db_hz")
        c0, c1 = c[i[:, None], sc], c[i[:, None] + 1, sc]
        cn0 = c0 + (c1 - c0) * frac[:, None]
        t_mid = self.signal.t0_s + (2 * e + 1) * (0.5 * self.tcfg.t_int_s)
        cn0 = apply_js(cn0, t_mid, cfg.jamming_js, cfg.jamming_q)
        ok = (sat >= 0) & sky.col("visible")[i[:, None], sc]
        cn0 = np.where(ok, cn0, -np.inf)
        hand = np.zeros(sat.shape, bool)
        start = (e == M * i) & (i >= 1)
        hand[start] = sky.sat[i[start]] != sky.sat[i[start] - 1]
        self.signal.add_epochs(cn0, self._draw_bits(e), hand)

    def _draw_bits(self, e: np.ndarray) -> np.ndarray:
        """+-1 navigation bits of epochs e (held 20 ms), drawn bit by bit as needed."""
        drawn, last = self._bits
        b = e // self.n_per_bit
        need = int(b[-1]) + 1 - drawn
        C = self.tcfg.n_channels
        new = np.where(self._bits_rng.random((max(need, 0), C)) < 0.5, -1.0, 1.0)
        rows = new if last is None else np.vstack([last[None], new])
        base = drawn if last is None else drawn - 1
        self._bits = (drawn + len(new), rows[-1].copy())
        return rows[b - base]

    # ------------------------------------------------------------------ the loops
    def _run_bank(self) -> None:
        """Advance the scalar loops to each observed output's boundary and read it."""
        bank, sig = self.bank, self.signal
        if bank is None:
            return
        if self._run_epochs is None:
            if sig.phase_m.shape[0] < bank._fit_points() and not sig.complete:
                return  # the start's state is fitted to the first 0.2 s
            # channels tracking from the start: settled (a run longer than any record)
            self._run_epochs = np.where(bank.state[:, S_TRACKING] == 1.0,
                                        np.iinfo(np.int64).max // 4, 0)
        C = sig.n_channels
        while len(self._obs) < self.sky.n_out:
            kb = len(self._obs) * self.M
            if kb > sig.n_epochs:
                break
            if bank.k < kb:
                k0, nan = bank.k, np.full((kb - bank.k, C), np.nan)
                self._log(k0, bank.advance(nan, nan))
            self._observe(bank.boundary_row())

    def _log(self, k0: int, rows: np.ndarray) -> None:
        """Per-epoch log rows: the run of tracked epochs (integers: chunk-invariant) and the
        tracking frame's rows (every log_every epochs)."""
        tracking = rows[:, :, L_TRACKING] == 1.0
        n = len(rows)
        gap = ~tracking
        last_gap = n - 1 - np.argmax(gap[::-1], axis=0)
        self._run_epochs = np.where(gap.any(axis=0), n - 1 - last_gap, self._run_epochs + n)
        e = k0 + np.arange(n)
        sel = np.flatnonzero(e % self.log_every == 0)
        if len(sel):
            self._frames.append(self._frame_rows(e[sel], rows[sel]))

    def _frame_rows(self, epochs: np.ndarray, rows: np.ndarray) -> pd.DataFrame:
        from harness.sensors.tracking_loops import TrackingLog

        o = np.minimum(epochs // self.M, self.sky.n_out - 1)
        log = TrackingLog(epochs, self.signal.t0_s + epochs * self.tcfg.t_int_s, rows)
        return _frame(log, self.sky.prn(self.sky.sat[o]), 1)

    def _observe(self, row: np.ndarray) -> None:
        """The observables at a boundary: used while tracking, phase locked and settled
        (``settle_s`` of tracking without a break; channels tracking from the start count
        as settled: the receiver ran before the record)."""
        settled = self._run_epochs * self.tcfg.t_int_s >= self.tcfg.settle_s - 1e-9
        used = (row[:, L_TRACKING] == 1.0) & (row[:, L_PLOCK] == 1.0) & settled
        self._obs.append(np.column_stack([row[:, L_CODE_M], row[:, L_RATE_FILT_M_S],
                                          row[:, L_PHASE_M], row[:, L_CN0_EST],
                                          row[:, L_PLOCK], used]))

    # ------------------------------------------------------------------ outputs
    def _emit(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        fixes, raws = [], []
        while self._pending:
            o0, ant, geo = self._pending[0]
            n = len(ant.t_s)
            if len(self._obs) < o0 + n:
                break
            self._pending.pop(0)
            f, r = self._observables(o0, n, ant, geo)
            fixes.append(f)
            raws.append(r)
        if not fixes:
            return self._empty()
        return pd.concat(fixes), pd.concat(raws, ignore_index=True)

    def _empty(self):
        """(fixes, raw) without rows, with the columns and dtypes of real ones (a zero-row
        run of the output code: no generator moves for an empty draw)."""
        if self._pending:
            _, ant, geo = self._pending[0]
        elif getattr(self, "_empty_geo", None) is not None:
            ant, geo = self._empty_geo
        else:  # nothing seen yet: the dtypes of the first real rows are not known
            cols = list(GNSS_RAW_COLS) + list(RAW_EXTRA_COLS)
            return (pd.DataFrame(), pd.DataFrame(columns=cols))
        self._empty_geo = (_take(ant, slice(0, 0)), _take(geo, slice(0, 0)))
        return self._observables(self.sky.n_out, 0, *self._empty_geo)

    def _observables(self, o0: int, n: int, ant, geo):
        """Fixes and raw rows of output epochs o0 .. o0 + n - 1 from their NCO readings."""
        cfg, tcfg, sky = self.cfg, self.tcfg, self.sky
        sl = slice(o0, o0 + n)
        raw = {k: np.array(sky.col(k)[sl], dtype=float if k != "prn" else None)
               for k in sky._full if k not in SKY_KEYS}
        for k in RAW_EXTRA_COLS:
            raw[k] = np.full(raw["pseudorange_m"].shape, np.nan)
        obs = (np.stack(self._obs[o0:o0 + n]) if n else
               np.zeros((0, self.tcfg.n_channels, 6)))  # (n, C, 6)
        sat = sky.sat[sl]
        r, ch = np.nonzero(sat >= 0)
        s = sat[r, ch]
        cn0_est = obs[r, ch, 3]
        rr = obs[r, ch, 1]
        upd = {"pseudorange_m": obs[r, ch, 0], "range_rate_m_s": rr,
               "doppler_hz": -rr / constellation.L1_WAVELENGTH_M, "cn0_db_hz": cn0_est,
               "sigma_pr_m": _dll_sigma_m(tcfg, cn0_est),
               "sigma_rr_m_s": cfg.sigma_rr_m_s * 10.0 ** ((cfg.cn0_ref_db_hz - cn0_est) / 20.0),
               "carrier_phase_cyc": obs[r, ch, 2] / constellation.L1_WAVELENGTH_M,
               "phase_lock": obs[r, ch, 4],
               "cn0_true_db_hz": sky.col("cn0_true_db_hz")[o0 + r, s]}
        for k, v in upd.items():
            raw[k][r, s] = v
        used = np.zeros(raw["pseudorange_m"].shape, dtype=bool)
        used[r, s] = obs[r, ch, 5] == 1.0
        clk = (sky.clk[sl, 2], sky.clk[sl, 3])
        cols = list(GNSS_RAW_COLS) + list(RAW_EXTRA_COLS)
        frame = pd.DataFrame({k: raw[k][used] for k in cols})[cols]
        fixes = gnss._fixes(cfg, ant, geo, used, clk, self.streams["fix"], self.dt_out, raw,
                            self.carry)
        return fixes, frame


class _TruthArrays:
    """The truth columns the grid reads, as arrays once per push (rows = buffer rows)."""

    def __init__(self, buf: pd.DataFrame, lever):
        def cols(names):
            return np.column_stack([buf[c].to_numpy(dtype=float) for c in names])

        self.lever = lever
        self.ecef = cols(ECEF_POS_COLS) if all(c in buf for c in ECEF_POS_COLS) else None
        self.lla = cols(POSITION_COLS)
        self.quat = cols(QUAT_COLS) if np.any(lever) else None
        self.f_b = (cols(SPECIFIC_FORCE_COLS) if all(c in buf for c in SPECIFIC_FORCE_COLS)
                    else None)

    def antenna(self, rows: np.ndarray) -> np.ndarray:
        """Antenna ECEF positions r_cg + C_eb l at buffer rows."""
        r_cg = self.ecef[rows] if self.ecef is not None else frames.lla_to_ecef(
            *self.lla[rows].T)
        if self.quat is None:
            return r_cg
        lat, lon = self.lla[rows, 0], self.lla[rows, 1]
        c_eb = frames.C_en(lat, lon) @ frames.quat_to_dcm(self.quat[rows])
        return r_cg + c_eb @ self.lever


def _take(dc, sl):
    """A dataclass of arrays (AntennaState, Geometry) at rows ``sl``."""
    return dataclasses.replace(dc, **{f.name: getattr(dc, f.name)[sl]
                                      for f in dataclasses.fields(dc)})
