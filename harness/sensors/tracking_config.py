"""Tracking-loop configuration, the signal a channel bank tracks, and named indices.

:class:`TrackingConfig` (loop orders, bandwidths, thresholds; validated), :class:`SignalTruth`
(what the antenna receives, per channel), the named columns of the channel state (S_*),
of the per-epoch log (L_*) and of the numba kernel's parameter vector (P_*), and the
discrete-time PLL noise bandwidth :func:`realized_pll_bn_hz`. The loops themselves are in
:mod:`harness.sensors.tracking_loops` (equations there and in docs/deep.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harness.field_ranges import FINITE, check_fields
from harness.sensors.tracking_signal import epl_cholesky
from harness.units import POSITIVE, Range

# ---------------------------------------------------------------- named indices
#: channel state columns
#: (S_NP_SUM / S_WBP_SUM: the block's sums of narrow- and wide-band power, S_NP_COUNT its
#: epochs)
(S_CODE, S_CODE_RATE, S_PHASE, S_FREQ, S_X1, S_X2, S_PREV_I, S_PREV_Q, S_HAS_PREV, S_ILPF,
 S_QLPF, S_NP_SUM, S_NP_COUNT, S_CN0_EST, S_TRACKING, S_PLOCK, S_ACQ_TIMER,
 S_WBP_SUM) = range(18)
N_STATE = 18
#: per-epoch log columns (the true errors are of the epoch's mean; NCO values at its start)
(L_TAU_CHIPS, L_PHI_RAD, L_DF_HZ, L_CN0_TRUE, L_CN0_EST, L_TRACKING, L_PLOCK, L_DISC_DLL,
 L_DISC_PLL, L_DISC_FLL, L_IP, L_QP, L_CODE_M, L_CODE_RATE, L_PHASE_M, L_FREQ_M_S,
 L_RATE_FILT_M_S) = range(17)
N_LOG = 17
#: parameter vector of the numba kernel
(P_T, P_D, P_W0P, P_ORDER, P_W0F, P_W0D, P_DISC, P_M, P_K, P_LOST, P_ACQ, P_DELAY,
 P_ACQ_CODE, P_ACQ_FREQ, P_ALPHA, P_K2) = range(16)
N_PAR = 16
DISCRIMINATORS = {"dot": 0.0, "emlp": 1.0}
CHUNK_EPOCHS = 4096  # noise is drawn per chunk of epochs: fixed, so results are reproducible


#: allowed values of TrackingConfig's numeric fields (any other float: finite)
_RANGES = {"t_int_s": Range(0.001 - 1e-12, 0.020 + 1e-12), "pll_bn_hz": POSITIVE,
           "dll_bn_hz": POSITIVE, "cn0_block_s": POSITIVE, "lock_lpf_s": POSITIVE,
           "log_rate_hz": POSITIVE, "n_channels": Range(1, None)}


@dataclass(frozen=True)
class TrackingConfig:
    """Receiver tracking parameters (SI; defaults: a typical aviation L1 receiver)."""

    t_int_s: float = 0.02
    spacing_chips: float = 0.5
    pll_order: int = 3
    pll_bn_hz: float = 12.0
    fll_bn_hz: float = 4.0
    dll_bn_hz: float = 0.5
    dll_discriminator: str = "dot"
    nwpr_sub_s: float = 0.001
    cn0_block_s: float = 1.0
    cn0_lost_db_hz: float = 22.0
    acq_cn0_db_hz: float = 30.0
    reacq_delay_s: float = 1.0
    acq_code_err_chips: float = 0.25
    acq_freq_err_hz: float = 5.0
    lock_lpf_s: float = 0.2
    lock_k2: float = 1.5
    n_channels: int = 12
    #: oscillator g-sensitivity (fractional frequency per g along body x, y, z)
    g_sensitivity_b_per_g: tuple[float, float, float] = (0.0, 0.0, 1e-9)
    #: short-term (sub-second) white-FM level of the oscillator, h_0 (s): sigma_y(tau) =
    #: sqrt(h_0 / (2 tau)) = 1e-10 at 0.1 s, a GNSS-grade TCXO
    osc_h0_short: float = 2e-21
    log_rate_hz: float = 10.0
    start_locked: bool = True
    #: observables are used once a channel has tracked this long (DLL pull-in from the
    #: acquisition's code error, 5 DLL time constants 1 / (4 Bn) at 0.5 Hz)
    settle_s: float = 3.0

    def __post_init__(self):
        t = self.t_int_s
        check_fields(self, _RANGES, default=FINITE)
        if self.pll_order not in (2, 3):
            raise ValueError(f"TrackingConfig.pll_order = {self.pll_order!r}: expected 2 or 3")
        if self.dll_discriminator not in DISCRIMINATORS:
            raise ValueError(f"TrackingConfig.dll_discriminator = {self.dll_discriminator!r}: "
                             f"expected one of {sorted(DISCRIMINATORS)}")
        if self.pll_bn_hz * t > 0.4 or 4.0 * self.dll_bn_hz * t > 0.5:
            raise ValueError(f"TrackingConfig: loop bandwidth x T too large (PLL Bn T = "
                             f"{self.pll_bn_hz * t:.3g} <= 0.4, DLL 4 Bn T <= 0.5) for stability")
        epl_cholesky(self.spacing_chips)

    @property
    def m_sub(self) -> int:
        """Sub-intervals of the wide-band power (at least 2)."""
        return max(2, int(round(self.t_int_s / self.nwpr_sub_s)))

    def params(self) -> np.ndarray:
        """The numba kernel's parameter vector (named P_* indices)."""
        p = np.zeros(N_PAR)
        p[P_T], p[P_D] = self.t_int_s, self.spacing_chips
        p[P_W0P] = self.pll_bn_hz / (0.7845 if self.pll_order == 3 else 0.53)
        p[P_ORDER] = self.pll_order
        p[P_W0F] = self.fll_bn_hz / 0.53
        p[P_W0D] = 4.0 * self.dll_bn_hz
        p[P_DISC] = DISCRIMINATORS[self.dll_discriminator]
        p[P_M] = self.m_sub
        p[P_K] = max(1, int(round(self.cn0_block_s / self.t_int_s)))
        p[P_LOST], p[P_ACQ] = self.cn0_lost_db_hz, self.acq_cn0_db_hz
        p[P_DELAY] = self.reacq_delay_s
        p[P_ACQ_CODE], p[P_ACQ_FREQ] = self.acq_code_err_chips, self.acq_freq_err_hz
        p[P_ALPHA] = min(1.0, self.t_int_s / self.lock_lpf_s)
        p[P_K2] = self.lock_k2
        return p


@dataclass(frozen=True)
class SignalTruth:
    """What the antenna receives, per channel, on a grid of half epochs t0 + j T / 2.

    ``code_m`` / ``phase_m`` (2N + 1, C): the code pseudorange a perfect DLL reads and the
    carrier 'phase range' (m) a perfect PLL follows (range + receiver clock + atmosphere +
    multipath, iono with opposite signs); ``cn0_db_hz`` (N, C) per epoch, -inf without
    signal; ``bits`` (N, C) +-1 navigation data."""

    t0_s: float
    t_int_s: float
    code_m: np.ndarray = field(repr=False)
    phase_m: np.ndarray = field(repr=False)
    cn0_db_hz: np.ndarray = field(repr=False)
    bits: np.ndarray = field(repr=False)
    #: (N, C) bool, True at the first epoch of a channel on a newly assigned satellite
    #: (the loops restart their search there); None: no hand-over
    handover: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        n, c = self.cn0_db_hz.shape
        for name in ("code_m", "phase_m"):
            if getattr(self, name).shape != (2 * n + 1, c):
                raise ValueError(f"SignalTruth.{name}: expected shape {(2 * n + 1, c)}, got "
                                 f"{getattr(self, name).shape}")
        if self.bits.shape != (n, c):
            raise ValueError(f"SignalTruth.bits: expected shape {(n, c)}")

    @property
    def n_epochs(self) -> int:
        return self.cn0_db_hz.shape[0]

    @property
    def n_channels(self) -> int:
        return self.cn0_db_hz.shape[1]


def realized_pll_bn_hz(cfg: TrackingConfig, n_freq: int = 8192) -> float:
    """Noise bandwidth (Hz) the discrete PLL above really has (locked, FLL off).

    The loop in z: e_k -> F(z) -> NCO rate for epoch k + 1 (one epoch of computational
    delay), mean NCO phase m_k - m_(k-1) = T (f_(k-1) + f_k) / 2, so the open loop is
    G = (T / 2) (1 + z^-1) / (1 - z^-1) z^-1 F(z) and H = G / (1 + G). The phase jitter is
    sigma_n^2 (1 / 2 pi) int |H|^2 dw = 2 Bn T sigma_n^2, i.e. Bn = mean(|H|^2) / (2 T).
    It equals the design Bn for Bn T << 1 and exceeds it at 20 ms (K&H §5.6: the
    continuous-time formulas assume Bn T << 1)."""
    t = cfg.t_int_s
    p = cfg.params()
    w0 = p[P_W0P]
    w = (np.arange(n_freq) + 0.5) * (np.pi / n_freq)  # (0, pi), |H|^2 is even
    zi = np.exp(-1j * w)
    acc = t / (1.0 - zi)
    if cfg.pll_order == 3:
        f = acc * (t * w0**3 / (1.0 - zi) + 1.1 * w0**2) + 2.4 * w0
    else:
        f = acc * w0**2 + 1.414 * w0
    g = 0.5 * t * (1.0 + zi) / (1.0 - zi) * zi * f
    return float(np.mean(np.abs(g / (1.0 + g)) ** 2) / (2.0 * t))
