"""Receiver clock: bias and drift as a two-state random walk set by the oscillator quality.

State x = [b, d]: clock bias (m, i.e. c * dt_r) and drift (m/s). Continuous model
b' = d + w_f, d' = w_g with white-noise PSDs from the oscillator's Allan-variance (power-law)
coefficients (Brown & Hwang, Introduction to Random Signals and Applied Kalman Filtering,
4th ed., §9.3):

    S_f = h_0 / 2 * c^2,   S_g = 2 pi^2 h_-2 * c^2
    x_k+1 = [[1, dt], [0, 1]] x_k + w_k,
    Q = [[S_f dt + S_g dt^3 / 3, S_g dt^2 / 2], [S_g dt^2 / 2, S_g dt]]   (exact)
"""
from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from harness.sensors.constellation import C_M_S


@dataclass(frozen=True)
class Oscillator:
    """Power-law coefficients h_0 (s), h_-2 (1/s) and the initial 1-sigma bias / drift."""

    name: str
    h0: float
    h_2: float
    initial_bias_s: float
    initial_drift_s_s: float

    def psd_m2(self) -> tuple[float, float]:
        """(S_f in m^2/s, S_g in m^2/s^3)."""
        return 0.5 * self.h0 * C_M_S**2, 2.0 * np.pi**2 * self.h_2 * C_M_S**2


#: Brown & Hwang Table 9.1 (h_0, h_-2); initial offsets typical of receivers that steer
#: their clock to within ~10 us and of each oscillator's frequency tolerance.
OSCILLATORS = MappingProxyType({
    "tcxo": Oscillator("tcxo", h0=2e-19, h_2=2e-20, initial_bias_s=1e-5, initial_drift_s_s=2e-7),
    "ocxo": Oscillator("ocxo", h0=8e-20, h_2=4e-23, initial_bias_s=1e-5, initial_drift_s_s=1e-9),
    "rubidium": Oscillator("rubidium", h0=2e-20, h_2=4e-29, initial_bias_s=1e-5,
                           initial_drift_s_s=1e-11),
})


def oscillator(name: str) -> Oscillator:
    """Look an oscillator up by name (``tcxo``, ``ocxo``, ``rubidium``)."""
    try:
        return OSCILLATORS[name]
    except KeyError:
        raise ValueError(f"oscillator {name!r} is unknown; choose one of "
                         f"{list(OSCILLATORS)}") from None


def process_noise(osc: Oscillator, dt: float) -> np.ndarray:
    """Discrete 2x2 process-noise covariance Q(dt) of [bias_m, drift_m_s]."""
    s_f, s_g = osc.psd_m2()
    return np.array([[s_f * dt + s_g * dt**3 / 3.0, s_g * dt**2 / 2.0],
                     [s_g * dt**2 / 2.0, s_g * dt]])


def simulate_clock(osc: Oscillator, dt: float, n: int,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Bias (m) and drift (m/s) at n epochs dt apart, initial state drawn from the oscillator
    (one :class:`ClockProcess` chunk)."""
    return ClockProcess(osc, dt, rng).step(n)


class ClockProcess:
    """The receiver clock continued chunk by chunk: d_k = d_0 + sum w_d,
    b_k = b_0 + dt sum_{j<k} d_j + sum w_b, the running sums carried (sequential), so that
    chunks give the one-call record bit for bit. The initial state is drawn first, then
    the process noise epoch by epoch from the same generator."""

    def __init__(self, osc: Oscillator, dt: float, rng: np.random.Generator):
        self.dt, self.rng = float(dt), rng
        self.x0 = (rng.standard_normal(2) * np.array([osc.initial_bias_s, osc.initial_drift_s_s])
                   * C_M_S)
        self.L = np.linalg.cholesky(process_noise(osc, dt))
        self.k = 0
        self._sw = np.zeros(2)  # running sums of w_b, w_d
        self._sd = 0.0  # dt-less sum of the drifts before the last epoch
        self._d_last = None

    def step(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        xi = self.rng.standard_normal((n, 2))
        L = self.L  # w = L xi, element by element (row-independent)
        w = np.stack([xi[:, 0] * L[0, 0] + xi[:, 1] * L[0, 1],
                      xi[:, 0] * L[1, 0] + xi[:, 1] * L[1, 1]], axis=1)
        if self.k == 0 and n:
            w[0] = 0.0
        sw = np.cumsum(np.concatenate([self._sw[None], w]), axis=0)[1:]
        drift = self.x0[1] + sw[:, 1]
        if self.k == 0:
            sd = np.concatenate([[0.0], np.cumsum(drift[:-1])])
        else:
            sd = np.cumsum(np.concatenate([[self._sd, self._d_last], drift[:-1]]))[1:]
        bias = self.x0[0] + sd * self.dt + sw[:, 0]
        if n:
            self._sw, self._sd, self._d_last = sw[-1], sd[-1], drift[-1]
        self.k += n
        return bias, drift
