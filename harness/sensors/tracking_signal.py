"""GPS L1 C/A correlator outputs computed analytically (never by sampling the signal).

Per channel and coherent integration of length T (Kaplan & Hegarty 2nd ed. §5.1; Groves 2nd
ed. §9.2), with the replica's code error tau (chips, true delay minus replica delay), mean
carrier-phase error phi (rad), frequency error df (Hz) and the navigation data bit D = +-1:

    I_x = A D R(tau + o_x) sinc(pi df T) cos(phi) + n_Ix
    Q_x = A D R(tau + o_x) sinc(pi df T) sin(phi) + n_Qx,      A = sqrt(2 (C/N0) T)
    x in (E, P, L) with offsets o = (+d/2, 0, -d/2) for an early-late spacing d (chips)

R(u) = max(0, 1 - |u|) is the C/A autocorrelation for an infinite front-end bandwidth. The
noise is scaled to unit variance per arm, so the post-correlation SNR A^2 / 2 = (C/N0) T.
Noise on E, P, L is correlated as the autocorrelation at their separations says:
corr(E, P) = corr(P, L) = R(d/2) = 1 - d/2, corr(E, L) = R(d) = 1 - d (Betz & Kolodziejski
2000); I and Q are independent. The navigation message has a bit edge every 20 ms; the
integrations are aligned with the bit edges (bit sync done), so a bit never changes inside one.

C/N0 estimator support (Van Dierendonck's narrow/wide-band power ratio, K&H §5.11.1): the
wide-band power over M sub-intervals of T / M is WBP = sum |s_m + n_m|^2. With the signal
equal in each sub-interval it splits exactly into |P|^2 / M + Y, Y = (1/M) chi^2_{2(M-1)}
independent of P (the sum of squares of Gaussians minus the square of their mean), so WBP is
drawn as one Gamma(M - 1, 2 / M) variate per epoch; the signal power the coherent sum loses
to a frequency error, A0^2 (1 - sinc^2) / M, is added back to it.
"""
from __future__ import annotations

import numba
import numpy as np

from harness.sensors.constellation import C_M_S, L1_WAVELENGTH_M
from harness.sensors.tracking_jamming import CHIP_RATE_HZ

CHIP_M = C_M_S / CHIP_RATE_HZ
BIT_PERIOD_S = 0.020

__all__ = ["CHIP_M", "CHIP_RATE_HZ", "L1_WAVELENGTH_M", "BIT_PERIOD_S", "autocorr",
           "epl_cholesky", "correlators", "nwpr_wideband", "nwpr_cn0_db_hz", "data_bits",
           "NWPR_FLOOR_DB_HZ", "NWPR_CEILING_DB_HZ"]


@numba.njit(cache=True)
def autocorr(u):
    """Triangular C/A autocorrelation R(u) = max(0, 1 - |u|), u in chips."""
    a = abs(u)
    return 1.0 - a if a < 1.0 else 0.0


@numba.njit(cache=True)
def _sinc(x):
    """sin(pi x) / (pi x)."""
    if abs(x) < 1e-8:
        return 1.0
    return np.sin(np.pi * x) / (np.pi * x)


def epl_cholesky(spacing_chips: float) -> np.ndarray:
    """Lower Cholesky factor of the E/P/L noise correlation matrix for spacing d (chips)."""
    d = float(spacing_chips)
    if not 0.0 < d <= 1.0:
        raise ValueError(f"early-late spacing {d!r} chips: expected 0 < d <= 1")
    r1, r2 = 1.0 - d / 2.0, 1.0 - d
    return np.linalg.cholesky(np.array([[1.0, r1, r2], [r1, 1.0, r1], [r2, r1, 1.0]]))


@numba.njit(cache=True)
def correlate_one(tau, phi, df, cn0_lin, t_int, d, bit, z, chol, out):
    """One channel's (I_E, I_P, I_L, Q_E, Q_P, Q_L) into ``out`` (6,) from six unit
    normals ``z`` (I arm z[0:3], Q arm z[3:6]); see the module docstring."""
    amp = np.sqrt(2.0 * cn0_lin * t_int) * _sinc(df * t_int) * bit
    c, s = np.cos(phi), np.sin(phi)
    for i in range(3):
        r = autocorr(tau + (0.5 - 0.5 * i) * d)
        n_i = 0.0
        n_q = 0.0
        for j in range(i + 1):
            n_i += chol[i, j] * z[j]
            n_q += chol[i, j] * z[3 + j]
        out[i] = amp * r * c + n_i
        out[3 + i] = amp * r * s + n_q


@numba.njit(cache=True)
def _correlate_many(tau, phi, df, cn0_lin, t_int, d, bits, z, chol, out):
    for k in range(tau.shape[0]):
        correlate_one(tau[k], phi[k], df[k], cn0_lin[k], t_int, d, bits[k], z[k], chol, out[k])


def correlators(tau_chips, phase_rad, dfreq_hz, cn0_db_hz, t_int_s: float,
                spacing_chips: float, bits, rng: np.random.Generator) -> np.ndarray:
    """Vectorised correlator outputs, shape (..., 6) = (I_E, I_P, I_L, Q_E, Q_P, Q_L).

    All inputs broadcast together; ``cn0_db_hz`` = -inf means no signal (noise only)."""
    b = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                              (tau_chips, phase_rad, dfreq_hz, cn0_db_hz, bits)))
    shape = b[0].shape
    flat = [np.ascontiguousarray(x.ravel()) for x in b]
    cn0_lin = 10.0 ** (flat[3] / 10.0)
    z = rng.standard_normal((flat[0].size, 6))
    out = np.empty((flat[0].size, 6))
    _correlate_many(flat[0], flat[1], flat[2], cn0_lin, float(t_int_s), float(spacing_chips),
                    flat[4], z, epl_cholesky(spacing_chips), out)
    return out.reshape(shape + (6,))


@numba.njit(cache=True)
def nwpr_wideband(p_power, cn0_lin, df, t_int, m_sub, gamma_unit):
    """Wide-band power of one epoch: |P|^2 / M + Y + A0^2 (1 - sinc^2(df T)) / M, where
    ``gamma_unit`` is a Gamma(M - 1, 1) draw (Y = 2 gamma_unit / M)."""
    a0_2 = 2.0 * cn0_lin * t_int
    lost = a0_2 * (1.0 - _sinc(df * t_int) ** 2)
    return (p_power + lost) / m_sub + 2.0 * gamma_unit / m_sub


#: the range of a block's C/N0 estimate (dB-Hz): a power ratio at or below 1 (noise alone
#: can give it) means no signal detected in the block, reported as the floor, not as the
#: -73 dB-Hz a clamp at 1 + 1e-9 gave; a ratio at or above M (high C/N0 and noise) as the
#: ceiling, above any received GNSS signal
NWPR_FLOOR_DB_HZ = 0.0
NWPR_CEILING_DB_HZ = 60.0


@numba.njit(cache=True)
def nwpr_cn0_db_hz(mu, m_sub, t_int):
    """C/N0 (dB-Hz) of a block from its narrow/wide-band power ratio mu = sum NBP / sum WBP:
    (1 / T_sub) (mu - 1) / (M - mu) (K&H §5.11.1, T_sub = T / M). With E[NBP] =
    2 (C/N0) T + 2 and E[WBP] = 2 (C/N0) T / M + 2 (unit-variance arms) the ratio of the
    expectations is exactly (C/N0 T + 1) / (C/N0 T / M + 1), which the formula inverts;
    clipped to [NWPR_FLOOR_DB_HZ, NWPR_CEILING_DB_HZ]."""
    if not mu > 1.0:
        return NWPR_FLOOR_DB_HZ
    if mu >= m_sub:
        return NWPR_CEILING_DB_HZ
    est = 10.0 * np.log10((mu - 1.0) / (m_sub - mu) * m_sub / t_int)
    return min(max(est, NWPR_FLOOR_DB_HZ), NWPR_CEILING_DB_HZ)


def data_bits(n_epochs: int, n_channels: int, t_int_s: float,
              rng: np.random.Generator) -> np.ndarray:
    """Random +-1 navigation bits held for 20 ms, per epoch (N, C); T must divide 20 ms."""
    per = BIT_PERIOD_S / t_int_s
    n_per = int(round(per))
    if n_per < 1 or abs(per - n_per) > 1e-9:
        raise ValueError(f"coherent integration {t_int_s!r} s must divide the 20 ms data bit "
                         "(1, 2, 4, 5, 10 or 20 ms)")
    n_bits = n_epochs // n_per + 1
    bits = np.where(rng.random((n_bits, n_channels)) < 0.5, -1.0, 1.0)
    return np.repeat(bits, n_per, axis=0)[:n_epochs]
