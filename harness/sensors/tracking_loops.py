"""Scalar tracking loops of a GPS L1 C/A receiver channel bank, on analytic correlators.

Per channel and coherent integration T (Kaplan & Hegarty 2nd ed. ch. 5, "K&H"):
  * carrier: Costas PLL, discriminator atan(Q_P / I_P) (rad), 2nd or 3rd order, assisted by
    a cross/dot FLL, atan(cross / dot) / T (rad/s), while the phase-lock detector is off
    (pull-in, after a slip). Loop filters K&H Table 5.6 / Fig. 5.23, rectangular integrators,
    in range units (m, m/s, m/s^2) with e = phase error * lambda / (2 pi):
        2nd: x2 += T (w0^2 e + w0f ef);  f = x2 + a2 w0 e;   w0 = Bn / 0.53,  a2 = 1.414
        3rd: x1 += T (w0^3 e + w0f^2 ef);  x2 += T (x1 + a3 w0^2 e + a2 w0f ef);
             f = x2 + b3 w0 e;   w0 = Bn / 0.7845, a3 = 1.1, b3 = 2.4;   FLL w0f = Bnf / 0.53
  * code: 1st-order carrier-aided DLL, rate = f + 4 Bn_dll * eps * chip length, with the
    dot-product (L - E).P / (2 A^2) or the early-minus-late power
    (|L|^2 - |E|^2) / (2 (2 - d) A^2) discriminator (chips; A^2 = 2 (C/N0)_est T).
  * C/N0: narrow/wide-band power ratio over a block of K epochs (K&H §5.11.1), the ratio
    of the block's power sums (the mean of per-epoch ratios is biased low at low C/N0 and
    fell to the clamp, -73 dB-Hz, in some blocks near 15 dB-Hz).
  * locks: phase lock when LPF(|I_P|) > K2 LPF(|Q_P|) (K&H §5.11.2, K2 = 1.5); code lock
    (the channel is tracking) until a block's C/N0 estimate falls below ``cn0_lost_db_hz``.
  * reacquisition: a lost channel searches; it is acquired once the signal's C/N0 has stayed
    above ``acq_cn0_db_hz`` for ``reacq_delay_s`` (the search time), with code, Doppler and
    phase errors uniform in the search cell (+-``acq_code_err_chips``, +-``acq_freq_err_hz``,
    any phase); the FLL-assisted PLL then pulls in.

The NCOs are updated once per epoch: the rates computed from epoch k drive epoch k + 1.
External NCO commands (the deep scheme's vector loop): ``ChannelBank.step(code_rate_m_s,
carrier_rate_m_s)`` with (C,) arrays replaces, per channel with a finite entry, the DLL or the
PLL/FLL filter output; NaN keeps the channel's scalar loop.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numba
import numpy as np

from harness.sensors.tracking_config import (  # noqa: F401  (re-exported)
    CHUNK_EPOCHS,
    DISCRIMINATORS,
    L_CN0_EST,
    L_CN0_TRUE,
    L_CODE_M,
    L_CODE_RATE,
    L_DF_HZ,
    L_DISC_DLL,
    L_DISC_FLL,
    L_DISC_PLL,
    L_FREQ_M_S,
    L_IP,
    L_PHASE_M,
    L_PHI_RAD,
    L_PLOCK,
    L_QP,
    L_RATE_FILT_M_S,
    L_TAU_CHIPS,
    L_TRACKING,
    N_LOG,
    N_PAR,
    N_STATE,
    P_ACQ,
    P_ACQ_CODE,
    P_ACQ_FREQ,
    P_ALPHA,
    P_D,
    P_DELAY,
    P_DISC,
    P_K,
    P_K2,
    P_LOST,
    P_M,
    P_ORDER,
    P_T,
    P_W0D,
    P_W0F,
    P_W0P,
    S_ACQ_TIMER,
    S_CN0_EST,
    S_CODE,
    S_CODE_RATE,
    S_FREQ,
    S_HAS_PREV,
    S_ILPF,
    S_NP_COUNT,
    S_NP_SUM,
    S_WBP_SUM,
    S_PHASE,
    S_PLOCK,
    S_PREV_I,
    S_PREV_Q,
    S_QLPF,
    S_TRACKING,
    S_X1,
    S_X2,
    SignalTruth,
    TrackingConfig,
    realized_pll_bn_hz,
)
from harness.sensors.tracking_signal import (
    CHIP_M,
    L1_WAVELENGTH_M,
    correlate_one,
    epl_cholesky,
    nwpr_cn0_db_hz,
    nwpr_wideband,
)

# ---------------------------------------------------------------- numba kernel
@numba.njit(cache=True)
def _acquire(st, c, j2, code_m, phase_m, cn0_lin, par, u, fresh):
    """Start tracking channel c at grid boundary j2 with search-cell errors from u (3,).
    ``fresh``: the epoch ending at j2 is the channel's first on a new satellite (its
    start boundary still holds the old satellite's value): the rate from its second half."""
    t = par[P_T]
    j0 = j2 - 2 if j2 >= 2 else 0
    if fresh:
        rate = (phase_m[j0 + 2, c] - phase_m[j0 + 1, c]) / (0.5 * t)
    else:
        rate = (phase_m[j0 + 2, c] - phase_m[j0, c]) / t
    f = rate + (2.0 * u[1] - 1.0) * par[P_ACQ_FREQ] * L1_WAVELENGTH_M
    st[c, S_CODE] = code_m[j2, c] + (2.0 * u[0] - 1.0) * par[P_ACQ_CODE] * CHIP_M
    st[c, S_PHASE] = phase_m[j2, c] + u[2] * L1_WAVELENGTH_M
    st[c, S_FREQ] = f
    st[c, S_X2] = f
    st[c, S_X1] = 0.0
    st[c, S_CODE_RATE] = f
    st[c, S_CN0_EST] = 10.0 * np.log10(max(cn0_lin, 1e-3))
    for i in (S_NP_SUM, S_WBP_SUM, S_NP_COUNT, S_HAS_PREV, S_ILPF, S_QLPF, S_PLOCK,
              S_ACQ_TIMER):
        st[c, i] = 0.0
    st[c, S_TRACKING] = 1.0


@numba.njit(cache=True)
def _search(st, c, k, kk, cn0_db, cn0_lin, code_m, phase_m, par, u, log, fresh):
    """One epoch of a channel that is not tracking: wait for the search to find the signal."""
    t = par[P_T]
    st[c, S_ACQ_TIMER] = st[c, S_ACQ_TIMER] + t if cn0_db >= par[P_ACQ] else 0.0
    for i in (L_TAU_CHIPS, L_PHI_RAD, L_DF_HZ, L_DISC_DLL, L_DISC_PLL, L_DISC_FLL, L_IP, L_QP,
              L_CN0_EST):
        log[kk, c, i] = np.nan
    log[kk, c, L_TRACKING] = 0.0
    log[kk, c, L_PLOCK] = 0.0
    st[c, S_CODE] += st[c, S_CODE_RATE] * t
    st[c, S_PHASE] += st[c, S_FREQ] * t
    if st[c, S_ACQ_TIMER] >= par[P_DELAY] - 1e-9:
        _acquire(st, c, 2 * k + 2, code_m, phase_m, cn0_lin, par, u[kk, c], fresh)


@numba.njit(cache=True)
def _discriminators(out, st, c, par):
    """(DLL chips, PLL rad, FLL rad/s) from the E/P/L outputs and the previous prompt."""
    i_e, i_p, i_l, q_e, q_p, q_l = out[0], out[1], out[2], out[3], out[4], out[5]
    d, t = par[P_D], par[P_T]
    a2 = 2.0 * np.exp(st[c, S_CN0_EST] * (np.log(10.0) / 10.0)) * t
    if par[P_DISC] == 0.0:
        dll = ((i_l - i_e) * i_p + (q_l - q_e) * q_p) / (2.0 * a2)
    else:
        dll = ((i_l * i_l + q_l * q_l) - (i_e * i_e + q_e * q_e)) / (2.0 * (2.0 - d) * a2)
    dll = min(max(dll, -1.0), 1.0)
    pll = np.arctan(q_p / i_p) if i_p != 0.0 else np.sign(q_p) * np.pi / 2.0
    fll = 0.0
    if st[c, S_HAS_PREV] > 0.0:
        cross = st[c, S_PREV_I] * q_p - i_p * st[c, S_PREV_Q]
        dot = st[c, S_PREV_I] * i_p + st[c, S_PREV_Q] * q_p
        fll = (np.arctan(cross / dot) if dot != 0.0 else np.sign(cross) * np.pi / 2.0) / t
    return dll, pll, fll


@numba.njit(cache=True)
def _carrier_filter(st, c, pll, fll, par):
    """PLL (+ FLL assist when not phase locked) loop filter: the next NCO rate (m/s)."""
    t, w0, wf = par[P_T], par[P_W0P], par[P_W0F]
    k = L1_WAVELENGTH_M / (2.0 * np.pi)
    e = pll * k
    ef = fll * k if st[c, S_PLOCK] == 0.0 else 0.0
    if par[P_ORDER] == 3.0:
        st[c, S_X1] += t * (w0**3 * e + wf**2 * ef)
        st[c, S_X2] += t * (st[c, S_X1] + 1.1 * w0**2 * e + 1.414 * wf * ef)
        return st[c, S_X2] + 2.4 * w0 * e
    st[c, S_X2] += t * (w0**2 * e + wf * ef)
    return st[c, S_X2] + 1.414 * w0 * e


@numba.njit(cache=True)
def _cn0_and_locks(st, c, i_p, q_p, cn0_lin, df, par, gam):
    """NWPR block estimate and the phase-lock detector; True when the block says 'lost'.
    The block's power ratio is its summed narrow-band power over its summed wide-band power
    (nwpr_cn0_db_hz: unbiased, unlike the mean of the per-epoch ratios)."""
    t = par[P_T]
    nbp = i_p * i_p + q_p * q_p
    st[c, S_NP_SUM] += nbp
    st[c, S_WBP_SUM] += nwpr_wideband(nbp, cn0_lin, df, t, par[P_M], gam)
    st[c, S_NP_COUNT] += 1.0
    a = par[P_ALPHA]
    st[c, S_ILPF] += a * (abs(i_p) - st[c, S_ILPF])
    st[c, S_QLPF] += a * (abs(q_p) - st[c, S_QLPF])
    st[c, S_PLOCK] = 1.0 if st[c, S_ILPF] > par[P_K2] * st[c, S_QLPF] else 0.0
    if st[c, S_NP_COUNT] >= par[P_K]:
        est = nwpr_cn0_db_hz(st[c, S_NP_SUM] / st[c, S_WBP_SUM], par[P_M], t)
        st[c, S_CN0_EST] = est
        st[c, S_NP_SUM] = 0.0
        st[c, S_WBP_SUM] = 0.0
        st[c, S_NP_COUNT] = 0.0
        return est < par[P_LOST]
    return False


@numba.njit(cache=True)
def _track(st, c, k, kk, cn0_lin, bit, code_m, phase_m, par, chol, z, gam, cmd_code, cmd_carr,
           out, zc, log):
    """One coherent integration of a tracking channel: correlate, discriminate, filter."""
    t, lam = par[P_T], L1_WAVELENGTH_M
    code0, rate, ph, f = st[c, S_CODE], st[c, S_CODE_RATE], st[c, S_PHASE], st[c, S_FREQ]
    tau = (code_m[2 * k + 1, c] - (code0 + 0.5 * rate * t)) / CHIP_M
    e0 = phase_m[2 * k, c] - ph
    em = phase_m[2 * k + 1, c] - (ph + 0.5 * f * t)
    e1 = phase_m[2 * k + 2, c] - (ph + f * t)
    phi = 2.0 * np.pi / lam * (e0 + 4.0 * em + e1) / 6.0  # Simpson mean over the epoch
    df = (e1 - e0) / (lam * t)
    for j in range(6):
        zc[j] = z[kk, c, j]
    correlate_one(tau, phi, df, cn0_lin, t, par[P_D], bit, zc, chol, out)
    dll, pll, fll = _discriminators(out, st, c, par)
    lost = _cn0_and_locks(st, c, out[1], out[4], cn0_lin, df, par, gam[kk, c])
    if np.isfinite(cmd_carr):
        f_next = cmd_carr
        st[c, S_X2], st[c, S_X1] = cmd_carr, 0.0
    else:
        f_next = _carrier_filter(st, c, pll, fll, par)
    rate_next = cmd_code if np.isfinite(cmd_code) else f_next + par[P_W0D] * dll * CHIP_M
    st[c, S_CODE] = code0 + rate * t
    st[c, S_PHASE] = ph + f * t
    st[c, S_CODE_RATE], st[c, S_FREQ] = rate_next, f_next
    st[c, S_PREV_I], st[c, S_PREV_Q], st[c, S_HAS_PREV] = out[1], out[4], 1.0
    vals = (tau, phi, df, dll, pll, fll, out[1], out[4], st[c, S_CN0_EST], 1.0, st[c, S_PLOCK])
    cols = (L_TAU_CHIPS, L_PHI_RAD, L_DF_HZ, L_DISC_DLL, L_DISC_PLL, L_DISC_FLL, L_IP, L_QP,
            L_CN0_EST, L_TRACKING, L_PLOCK)
    for i in range(11):
        log[kk, c, cols[i]] = vals[i]
    if lost:
        st[c, S_TRACKING] = 0.0
        st[c, S_ACQ_TIMER] = 0.0


@numba.njit(cache=True)
def _run(k0, k1, code_m, phase_m, cn0_db, bits, handover, st, par, chol, z, gam, u, cmd_code,
         cmd_carr, log):
    """Epochs k0..k1-1 of every channel; noise / commands / log rows indexed from k0.
    ``handover[k, c]``: channel c is handed to a new satellite at epoch k (it restarts its
    search there: state cleared)."""
    out = np.empty(6)
    zc = np.empty(6)
    ln10 = np.log(10.0) / 10.0
    for k in range(k0, k1):
        kk = k - k0
        for c in range(st.shape[0]):
            if handover[k, c]:
                st[c, :] = 0.0
            log[kk, c, L_CODE_M], log[kk, c, L_CODE_RATE] = st[c, S_CODE], st[c, S_CODE_RATE]
            log[kk, c, L_PHASE_M], log[kk, c, L_FREQ_M_S] = st[c, S_PHASE], st[c, S_FREQ]
            # the loop filter's rate state is the epoch's mean rate: back to its start with
            # the acceleration state (0 for a 2nd-order loop)
            log[kk, c, L_RATE_FILT_M_S] = st[c, S_X2] - 0.5 * par[P_T] * st[c, S_X1]
            cn0 = cn0_db[k, c]
            log[kk, c, L_CN0_TRUE] = cn0
            cn0_lin = np.exp(cn0 * ln10) if cn0 > -300.0 else 0.0
            if st[c, S_TRACKING] == 0.0:
                _search(st, c, k, kk, cn0, cn0_lin, code_m, phase_m, par, u, log,
                        handover[k, c])
            else:
                _track(st, c, k, kk, cn0_lin, bits[k, c], code_m, phase_m, par, chol, z, gam,
                       cmd_code[kk, c], cmd_carr[kk, c], out, zc, log)


# ---------------------------------------------------------------- Python driver
@dataclass(frozen=True)
class TrackingLog:
    """Kept epochs of a run: ``epoch`` (n,), ``t_s`` (n,) epoch start times and
    ``log`` (n, C, N_LOG) with the L_* columns. The last row is the final boundary (NCO and
    lock state only) when asked for and its index is a kept one."""

    epoch: np.ndarray
    t_s: np.ndarray
    log: np.ndarray = field(repr=False)

    def column(self, index: int) -> np.ndarray:
        return self.log[:, :, index]


class ChannelBank:
    """The receiver's channels on one :class:`SignalTruth` (or a growing signal with the
    same attributes, harness.sensors.tracking_stream.SignalBuffer).

    ``run()`` tracks the signal with the scalar loops (numba, chunked); ``step()``
    advances one epoch and accepts external NCO rate commands (the deep scheme's hook).
    The loop noise comes from independent child generators of ``rng`` (correlator
    normals, wide-band power gammas, acquisition uniforms, re-acquisition phases), each
    drawn in fixed blocks of CHUNK_EPOCHS epochs in epoch order, so the values do not
    depend on how the epochs are advanced (``run()``, ``step()`` loops, a signal that grows
    chunk by chunk) nor on the signal's length; a ``step()`` loop with NaN commands
    reproduces ``run()`` exactly.

    The loops' state at the first epoch (``start_locked``: they ran before the record)
    is fitted to the signal's first FIT_S seconds, so it is computed when first needed
    (a growing signal must hold them by then).
    """

    FIT_S = 0.2

    def __init__(self, signal, cfg: TrackingConfig, rng: np.random.Generator):
        if abs(signal.t_int_s - cfg.t_int_s) > 1e-12:
            raise ValueError(f"SignalTruth.t_int_s {signal.t_int_s} != TrackingConfig.t_int_s "
                             f"{cfg.t_int_s}")
        self.signal, self.cfg = signal, cfg
        self._rng_start = copy.deepcopy(rng)  # for clone(): the same noise from the start
        self._z_rng, self._gam_rng, self._u_rng, self._reacq_rng = rng.spawn(4)
        self.par, self.chol = cfg.params(), epl_cholesky(cfg.spacing_chips)
        self._state = None
        self.k = 0
        self._chunk_id, self._noise = -1, None
        if hasattr(signal, "register"):  # a growing signal drops what no bank needs
            signal.register(self)

    @property
    def state(self) -> np.ndarray:
        """(C, N_STATE) loop state at boundary k (the first access fits the start)."""
        if self._state is None:
            self._state = self._initial_state()
        return self._state

    def _fit_points(self) -> int:
        t = self.cfg.t_int_s
        return max(5, int(round(2.0 * self.FIT_S / t)) + 1)

    def _initial_state(self) -> np.ndarray:
        s, t = self.signal, self.cfg.t_int_s
        st = np.zeros((s.n_channels, N_STATE))
        st[:, S_CN0_EST] = 0.0
        if not self.cfg.start_locked:
            return st
        m = self._fit_points()
        if getattr(s, "base", 0) > 0:
            raise RuntimeError("ChannelBank: the signal's start was dropped before this "
                               "bank fitted its initial state")
        if s.phase_m.shape[0] < m and not getattr(s, "complete", True):
            raise RuntimeError("ChannelBank: the start needs the signal's first "
                               f"{self.FIT_S} s ({m} half epochs), {s.phase_m.shape[0]} so far")
        if s.n_epochs < 2:
            return st
        on = s.cn0_db_hz[0] >= self.cfg.acq_cn0_db_hz
        # the loops ran before the record: rate and acceleration of a quadratic fit over the
        # first 0.2 s (robust to the oscillator's short-term phase noise)
        m = min(s.phase_m.shape[0], m)
        tg = np.arange(m) * 0.5 * t
        coef = np.polyfit(tg, s.phase_m[:m] - s.phase_m[0], 2)
        rate, acc = coef[1], 2.0 * coef[0]
        st[on, S_CODE], st[on, S_PHASE] = s.code_m[0, on], s.phase_m[0, on]
        st[on, S_CODE_RATE] = st[on, S_FREQ] = st[on, S_X2] = rate[on]
        st[on, S_X1] = acc[on]
        st[on, S_CN0_EST] = s.cn0_db_hz[0, on]
        st[on, S_ILPF] = np.sqrt(2.0 * 10.0 ** (s.cn0_db_hz[0, on] / 10.0) * t)
        st[on, S_QLPF] = np.sqrt(2.0 / np.pi)  # mean |noise| of a unit-variance arm
        st[on, S_TRACKING] = st[on, S_PLOCK] = 1.0
        return st

    def _chunk(self, q: int):
        if q != self._chunk_id:
            if q != self._chunk_id + 1:
                raise RuntimeError("ChannelBank: chunks must be visited in order")
            n, c = CHUNK_EPOCHS, self.signal.n_channels  # whole blocks: length-independent
            self._noise = (self._z_rng.standard_normal((n, c, 6), dtype=np.float32),
                           self._gam_rng.gamma(self.cfg.m_sub - 1, 1.0, (n, c)),
                           self._u_rng.random((n, c, 3)))
            self._chunk_id = q
        return self._noise

    def _handover(self):
        h = getattr(self.signal, "handover", None)
        if h is None:
            s = self.signal
            if getattr(self, "_no_handover", None) is None or \
                    self._no_handover.shape[0] < s.n_epochs:
                self._no_handover = np.zeros((s.n_epochs, s.n_channels), dtype=np.bool_)
            return self._no_handover
        return h

    def _advance(self, k0: int, k1: int, cmd_code, cmd_carr) -> np.ndarray:
        s = self.signal
        st = self.state
        z, gam, u = self._chunk(k0 // CHUNK_EPOCHS)
        off = k0 - self._chunk_id * CHUNK_EPOCHS
        sl = slice(off, off + (k1 - k0))
        log = np.empty((k1 - k0, s.n_channels, N_LOG))
        b = getattr(s, "base", 0)  # a growing signal's first kept epoch (arrays from it)
        _run(k0 - b, k1 - b, s.code_m, s.phase_m, s.cn0_db_hz, s.bits, self._handover(), st,
             self.par, self.chol, z[sl], gam[sl], u[sl], cmd_code, cmd_carr, log)
        self.k = k1
        return log

    def step(self, code_rate_m_s=None, carrier_rate_m_s=None) -> np.ndarray:
        """One epoch; (C,) NCO rate commands (m/s of code pseudorange / of carrier phase
        range, Doppler = -rate / lambda), NaN = own loop. Returns the (C, N_LOG) log row."""
        if self.k >= self.signal.n_epochs:
            raise IndexError("ChannelBank.step: past the end of the signal")
        c = self.signal.n_channels
        cmds = [np.full((1, c), np.nan) if x is None else
                np.asarray(x, dtype=float).reshape(1, c) for x in (code_rate_m_s, carrier_rate_m_s)]
        return self._advance(self.k, self.k + 1, cmds[0], cmds[1])[0]

    def advance(self, code_rate_m_s: np.ndarray, carrier_rate_m_s: np.ndarray) -> np.ndarray:
        """Several epochs at once: (n, C) NCO rate commands (as :meth:`step`, row i for
        the epoch after the i-th one advanced), returns the (n, C, N_LOG) log rows; the same
        result as n calls of :meth:`step`."""
        code = np.asarray(code_rate_m_s, dtype=float)
        carr = np.asarray(carrier_rate_m_s, dtype=float)
        n = code.shape[0]
        if carr.shape != code.shape or code.ndim != 2 or code.shape[1] != self.signal.n_channels:
            raise ValueError(f"ChannelBank.advance: commands of shape (n, "
                             f"{self.signal.n_channels}) expected, got {code.shape} / {carr.shape}")
        if self.k + n > self.signal.n_epochs:
            raise IndexError("ChannelBank.advance: past the end of the signal")
        out, i = [], 0
        while i < n:
            k = self.k
            k1 = min((k // CHUNK_EPOCHS + 1) * CHUNK_EPOCHS, k + n - i)
            out.append(self._advance(k, k1, code[i:i + k1 - k], carr[i:i + k1 - k]))
            i += k1 - k
        return np.concatenate(out) if out else np.zeros((0, self.signal.n_channels, N_LOG))

    def clone(self, cfg: TrackingConfig | None = None) -> "ChannelBank":
        """A fresh bank on the same signal with the same noise from the first epoch (e.g.
        a second receiver run with other loop parameters on the same sky)."""
        return ChannelBank(self.signal, cfg or self.cfg, copy.deepcopy(self._rng_start))

    def reacquire(self, channels, code_m, rate_m_s, phase_m=None, cn0_db_hz=None) -> None:
        """Start tracking ``channels`` at the current boundary from external predictions
        (the deep scheme re-acquiring from its filter): code NCO at ``code_m`` (m), carrier
        and code rates ``rate_m_s``; carrier phase ``phase_m`` if known, else from the true
        phase plus a uniform cycle (the loop pulls in from any phase). The C/N0 estimate
        starts at the signal's true value, or at ``cn0_db_hz`` when given (what the caller
        assumes: it normalises the discriminators until the first C/N0 block); the loops then
        decide whether lock holds."""
        st, s = self.state, self.signal
        ch = np.atleast_1d(np.asarray(channels, dtype=int))
        code = np.broadcast_to(np.asarray(code_m, dtype=float), ch.shape)
        rate = np.broadcast_to(np.asarray(rate_m_s, dtype=float), ch.shape)
        b = getattr(s, "base", 0)
        j2 = 2 * (min(self.k, s.n_epochs) - b)  # the boundary (a growing signal ends at it)
        if phase_m is None:
            phase = s.phase_m[j2, ch] + self._reacq_rng.random(ch.shape) * L1_WAVELENGTH_M
        else:
            phase = np.broadcast_to(np.asarray(phase_m, dtype=float), ch.shape)
        st[ch] = 0.0
        st[ch, S_CODE], st[ch, S_PHASE] = code, phase
        st[ch, S_CODE_RATE] = st[ch, S_FREQ] = st[ch, S_X2] = rate
        if cn0_db_hz is None:
            # the next epoch's (a growing signal at its end: the last epoch's; the deep
            # scheme passes its assumed cn0_db_hz, so its runs never read this)
            st[ch, S_CN0_EST] = s.cn0_db_hz[min(self.k, s.n_epochs - 1) - b, ch]
        else:
            st[ch, S_CN0_EST] = np.broadcast_to(np.asarray(cn0_db_hz, dtype=float), ch.shape)
        st[ch, S_TRACKING] = 1.0

    def boundary_row(self) -> np.ndarray:
        """(C, N_LOG) row of the current NCO / lock state (no correlation columns): the
        observables at the boundary after the last processed epoch."""
        st, t = self.state, self.cfg.t_int_s
        row = np.full((self.signal.n_channels, N_LOG), np.nan)
        row[:, L_CODE_M], row[:, L_CODE_RATE] = st[:, S_CODE], st[:, S_CODE_RATE]
        row[:, L_PHASE_M], row[:, L_FREQ_M_S] = st[:, S_PHASE], st[:, S_FREQ]
        row[:, L_RATE_FILT_M_S] = st[:, S_X2] - 0.5 * t * st[:, S_X1]
        row[:, L_TRACKING], row[:, L_PLOCK] = st[:, S_TRACKING], st[:, S_PLOCK]
        row[:, L_CN0_EST] = np.where(st[:, S_TRACKING] == 1.0, st[:, S_CN0_EST], np.nan)
        # the true C/N0 of the last epoch before the boundary (causal: the next epoch's
        # signal need not exist yet)
        n, b = self.signal.n_epochs, getattr(self.signal, "base", 0)
        if n:
            row[:, L_CN0_TRUE] = self.signal.cn0_db_hz[max(min(self.k, n) - 1, 0) - b]
        return row

    def run(self, keep_every: int = 1, with_final: bool = False) -> TrackingLog:
        """Track every remaining epoch with the scalar loops; keep every n-th epoch's log
        (and, ``with_final``, the final boundary's :meth:`boundary_row` if it is kept)."""
        s, keep = self.signal, max(1, int(keep_every))
        logs, idx = [], []
        k = self.k
        while k < s.n_epochs:
            k1 = min((k // CHUNK_EPOCHS + 1) * CHUNK_EPOCHS, s.n_epochs)
            nan = np.full((k1 - k, s.n_channels), np.nan)
            log = self._advance(k, k1, nan, nan)
            sel = np.flatnonzero(np.arange(k, k1) % keep == 0)
            logs.append(log[sel])
            idx.append(k + sel)
            k = k1
        if with_final and s.n_epochs % keep == 0:
            logs.append(self.boundary_row()[None])
            idx.append(np.array([s.n_epochs]))
        epoch = np.concatenate(idx) if idx else np.zeros(0, dtype=int)
        log = np.concatenate(logs) if logs else np.zeros((0, s.n_channels, N_LOG))
        return TrackingLog(epoch, s.t0_s + epoch * s.t_int_s, log)
