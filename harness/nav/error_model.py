"""The INS error-state model of the closed-loop filters (Earth frame; Groves 2nd ed. 14.2.3).

Error definitions (estimate minus truth, Groves' sign convention):
    dr = r_hat - r,  dv = v_hat - v           (ECEF, IMU point, m and m/s)
    C_eb_hat = (I + [psi x]) C_eb             (psi: small attitude error, ECEF axes, rad)
    x_ba = f_hat - f,  x_bg = w_hat - w       (residual sensor errors after the corrections
                                               already applied, body axes)
Continuous dynamics (C = C_eb_hat, f and w the corrected IMU outputs, Omega = [w_ie x]):
    d(dr)/dt  = dv
    d(dv)/dt  = G dr - 2 Omega dv - [(C f) x] psi + C x_ba + C diag(f) s_a
    d(psi)/dt = -Omega psi + C x_bg + C diag(w) s_g
    d(x_ba)/dt = w_ba,  d(x_bg)/dt = w_bg     (random walks, see below)
    s_a, s_g  constant scale-factor residuals (optional, the 21-state filter)
    G = -(mu / r^3) (I - 3 u u^T) + diag(w_ie^2, w_ie^2, 0)   (gravity-minus-centrifugal
                                                               gradient)
Extra (non-feedback) states: the loosely coupled filter's GNSS fix error as a first-order
Gauss-Markov process per NED axis (the receiver's correlated error), and the tightly coupled
filter's receiver clock bias and drift (m, m/s).

Noise (from the IMU *class* spec, never from the drawn sensor): velocity random walk and
angle random walk as white specific force / rate; each bias as a random walk whose PSD is
``presets.bias_model(spec).rw_psd`` (sum 2 sigma_k^2 / tau_k of the in-run GM sum, + K^2); the
turn-on bias sits in the initial covariance. This keeps the constant turn-on bias a
constant in the filter (a Gauss-Markov state would pull it back towards zero).

Discretisation: the transition over a filter interval is the product of sub-step
transitions Phi_j = I + F_j h + (F_j h)^2 / 2 (second order; F_j from the mean specific
force and rate of sub-step j and the attitude at its middle); the process noise is
integrated with the trapezoidal rule over the interval, Q_d = (Phi Q_c Phi^T + Q_c) T / 2,
which is the second-order (van Loan series) discrete noise. The sub-step rate is
``cov_rate_hz``; benchmarks/bench_filter.py measures its effect (README).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from harness import earth
from harness.nav.strapdown import gravity_constants

W_IE = earth.OMEGA_IE_RAD_S


#: first index of each 3-state block of the INS core (every scheme's filter starts with
#: these; numba kernels use the integers, Python code the StateLayout slices)
I_POS, I_VEL, I_ATT, I_BA, I_BG = 0, 3, 6, 9, 12
N_CORE = 15          # the 15-state INS core
I_SA, I_SG = 15, 18  # scale factors (the 21-state option)
N_CORE_SF = 21


def _blk(i: int) -> slice:
    return slice(i, i + 3)


@dataclass(frozen=True)
class StateLayout:
    """Indices of the error-state blocks: the INS core (named slices POS, VEL, ATT, BA, BG
    and, with scale factors, SA, SG) followed by the scheme's extra states (-1: absent).
    The layout answers "where is the gyro bias" (``lay.BG``); no code indexes the state
    with literal numbers. A coupling scheme (harness.nav.coupling) builds its layout."""

    n: int
    scale_factors: bool
    gnss_gm: int   # first index of the 3 NED fix-error states, or -1
    clock: int     # index of the clock bias (drift follows), or -1
    mp: int = -1   # first of the per-PRN pseudorange multipath states (PRN p at mp + p - 1)
    N_MP = 32
    POS = _blk(I_POS)
    VEL = _blk(I_VEL)
    ATT = _blk(I_ATT)
    BA = _blk(I_BA)
    BG = _blk(I_BG)
    #: position, velocity and attitude together (the navigation errors)
    NAV = slice(I_POS, I_ATT + 3)
    #: the two bias blocks together (accelerometer then gyro)
    BIAS = slice(I_BA, I_BG + 3)

    @property
    def n_core(self) -> int:
        """States propagated through F (all but the independent multipath states)."""
        return self.mp if self.mp >= 0 else self.n

    @property
    def n_ins(self) -> int:
        """The INS states (core plus scale factors): the ones fed back to the strapdown."""
        return N_CORE_SF if self.scale_factors else N_CORE

    @property
    def sa(self) -> int:
        return I_SA if self.scale_factors else -1

    @property
    def sg(self) -> int:
        return I_SG if self.scale_factors else -1

    @property
    def SA(self) -> slice:
        return _blk(I_SA) if self.scale_factors else slice(0, 0)

    @property
    def SG(self) -> slice:
        return _blk(I_SG) if self.scale_factors else slice(0, 0)

    @property
    def SCALE(self) -> slice:
        """Both scale-factor blocks (empty without them)."""
        return slice(I_SA, I_SG + 3) if self.scale_factors else slice(0, 0)

    @property
    def GM(self) -> slice:
        """The loose filter's NED fix-error states (empty if absent)."""
        return _blk(self.gnss_gm) if self.gnss_gm >= 0 else slice(0, 0)

    @property
    def CLOCK(self) -> slice:
        """Receiver clock bias and drift (empty if absent)."""
        return slice(self.clock, self.clock + 2) if self.clock >= 0 else slice(0, 0)

    @property
    def MP(self) -> slice:
        """Per-PRN multipath states (empty if absent)."""
        return slice(self.mp, self.mp + self.N_MP) if self.mp >= 0 else slice(0, 0)

    @property
    def feedback_mask(self) -> np.ndarray:
        """Position, velocity, attitude, IMU biases and scale factors are fed back to the
        strapdown and reset; GNSS error, clock and multipath states are not."""
        m = np.zeros(self.n, dtype=bool)
        m[:self.n_ins] = True
        return m


def layout(scheme: str, scale_factors: bool, gnss_gm: bool = True) -> StateLayout:
    """The state layout of a registered scheme (``gnss_gm``: the scheme's optional extra
    error states, see its ``state_layout``)."""
    from harness.nav.coupling import coupling_class

    return coupling_class(scheme).state_layout(scale_factors, gnss_gm)


@dataclass(frozen=True)
class NoiseModel:
    """Continuous-time PSDs and time constants the filter believes (SI)."""

    vrw: float      # m/s^2/sqrt(Hz)
    arw: float      # rad/s/sqrt(Hz)
    q_ba: float     # (m/s^2)^2 / s
    q_bg: float     # (rad/s)^2 / s
    gm_sigma_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gm_tau_s: float = 1.0
    clock_sf: float = 0.0  # m^2/s
    clock_sg: float = 0.0  # m^2/s^3


def imu_noise(spec, vrw_extra: float = 0.0, arw_extra: float = 0.0) -> tuple[float, ...]:
    """(vrw, arw, q_ba, q_bg) of an ImuSpec (the class the filter believes).

    The bias random walks carry the spec's in-run bias (``bias_model``) plus the margin for
    its temperature drift (``presets.unmodelled_noise`` with :data:`FILTER_DYNAMICS`: the
    warm-up and an air-temperature excursion; 0 for a spec without temperature
    coefficients). The errors proportional to the motion are added per interval by
    :class:`UnmodelledTracker` (with ``FilterOptions(unmodelled="spec")``)."""
    from harness.sensors.presets import bias_model, unmodelled_noise
    un = unmodelled_noise(spec, FILTER_DYNAMICS)
    return (math.hypot(spec.vrw_m_s2_rt_hz, vrw_extra), math.hypot(spec.arw_rad_s_rt_hz, arw_extra),
            bias_model(spec, "accel").rw_psd + un.accel_temp_rw_psd,
            bias_model(spec, "gyro").rw_psd + un.gyro_temp_rw_psd)


def _filter_dynamics():
    from harness.sensors.presets import Dynamics

    # ISA lapse rate 6.5 degC/km: a 3 km altitude span (19.5 degC) flown at up to 5 m/s of
    # climb or descent (0.0325 degC/s); the sensor sees it through its thermal lag, which
    # only slows it. A flight-envelope figure, not tuned on any emulated run.
    return Dynamics(temp_rate_degc_s=6.5e-3 * 5.0, temp_span_degc=6.5e-3 * 3000.0)


#: the air-temperature excursion the filter's temperature margin covers (see imu_noise)
FILTER_DYNAMICS = _filter_dynamics()


# ------------------------------------------- errors proportional to the motion (per epoch)
#: the bounds check the windows (u, k] of up to this many epochs (10 min at 1 Hz): the
#: cost is O(window) per epoch; over longer windows the bias states' own in-run walk and
#: the filter's re-estimation dominate
UNMODELLED_WINDOW = 600


def unmodelled_sigmas(spec, scale_factors_estimated: bool) -> np.ndarray:
    """(s_g, m_g, G_g, s_a, m_a, k_vre): the 1-sigma per element of the spec's gyro scale
    factor, misalignment, g-sensitivity, accel scale factor, misalignment and vibration
    rectification (the scale factors 0 when the 21-state filter estimates them)."""
    sf = 0.0 if scale_factors_estimated else 1.0
    return np.array([sf * spec.gyro_scale_factor, spec.gyro_misalignment_rad,
                     spec.gyro_g_sensitivity_rad_s_per_m_s2, sf * spec.accel_scale_factor,
                     spec.accel_misalignment_rad, spec.accel_vibration_rectification_s2_m])


@numba.njit(cache=True)
def interval_motion(t, dth_c, dv_c, k0, k1):
    """Over the IMU samples (k0, k1]: the body rotation (sum of the corrected increments),
    the mean specific force and its per-axis variance about that mean (sample rows)."""
    dth, f_mean, f_var = np.zeros(3), np.zeros(3), np.zeros(3)
    n = k1 - k0
    for k in range(k0 + 1, k1 + 1):
        h = t[k] - t[k - 1]
        for j in range(3):
            dth[j] += dth_c[k, j]
            f = dv_c[k, j] / h
            f_mean[j] += f
            f_var[j] += f * f
    for j in range(3):
        f_mean[j] /= n
        f_var[j] = max(f_var[j] / n - f_mean[j] ** 2, 0.0)
    return dth, f_mean, f_var


@numba.njit(cache=True)
def _row_var(x, s, m, out):
    """Per-axis variance of (M - I) x for M - I with N(0, s) diagonal and N(0, m)
    off-diagonal elements: s^2 x_i^2 + m^2 (|x|^2 - x_i^2)."""
    tot = x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
    for i in range(3):
        out[i] = s * s * x[i] * x[i] + m * m * (tot - x[i] * x[i])


@numba.njit(cache=True)
def _attitude_q(Q, C_nb, C_en, dth, f_k, T, a_hist, b_hist, d_hist, m_hist, s_hist, k, s_g,
                m_g, g_g):
    """The attitude terms (see UnmodelledTracker): a_hist[k] = a_hist[k-1] + the interval's
    A_ij increments (NED), b_hist / d_hist the same for B_il = sum C[:, i] f_l T and
    D_i = sum C[:, i] T (the g-sensitivity's); then per NED axis r the smallest q_r with
    sum over (u, k] >= V_rr over every window; added to Q as C_en diag(q) C_ne; sets
    s_hist[k] and m_hist[k], the mean specific force over the epochs 1..k."""
    for j in range(3):
        m_hist[k, j] = m_hist[k - 1, j] + (f_k[j] - m_hist[k - 1, j]) / k
    for i in range(3):
        for r in range(3):
            d_hist[k, 3 * i + r] = d_hist[k - 1, 3 * i + r] + C_nb[r, i] * T
        for j in range(3):
            for r in range(3):
                a_hist[k, 9 * i + 3 * j + r] = a_hist[k - 1, 9 * i + 3 * j + r] + C_nb[r, i] * dth[j]
                b_hist[k, 9 * i + 3 * j + r] = (b_hist[k - 1, 9 * i + 3 * j + r]
                                                + C_nb[r, i] * f_k[j] * T)
    q = np.zeros(3)
    for u in range(max(0, k - UNMODELLED_WINDOW), k):
        need = np.zeros(3)
        ur = max(u, 1)  # the reference: the mean specific force up to u (u = 0: f_1)
        for i in range(3):
            for j in range(3):
                sig2 = s_g * s_g if i == j else m_g * m_g
                for r in range(3):
                    d = a_hist[k, 9 * i + 3 * j + r] - a_hist[u, 9 * i + 3 * j + r]
                    e = (b_hist[k, 9 * i + 3 * j + r] - b_hist[u, 9 * i + 3 * j + r]
                         - m_hist[ur, j] * (d_hist[k, 3 * i + r] - d_hist[u, 3 * i + r]))
                    need[r] += sig2 * d * d + g_g * g_g * e * e
        for r in range(3):
            q[r] = max(q[r], need[r] - (s_hist[k - 1, r] - s_hist[u, r]))
    for r in range(3):
        s_hist[k, r] = s_hist[k - 1, r] + q[r]
        for a in range(3):
            for b in range(3):
                Q[I_ATT + a, I_ATT + b] += C_en[a, r] * q[r] * C_en[b, r]


@numba.njit(cache=True)
def _bias_q(Q, f_hist, v_hist, p_hist, k, sig):
    """The bias terms (see UnmodelledTracker): rows 0..k of the histories (row 0 the
    reference before the start: f = v = 0, nothing accumulated); sets p_hist[k]."""
    d = np.empty(3)
    v = np.empty(3)
    q = np.zeros(6)
    for u in range(max(0, k - UNMODELLED_WINDOW), k):
        for j in range(3):
            d[j] = f_hist[k, j] - f_hist[u, j]
        _row_var(d, sig[3], sig[4], v)
        for i in range(3):
            need_a = v[i] + (sig[5] * (v_hist[k, i] - v_hist[u, i])) ** 2
            q[i] = max(q[i], need_a - (p_hist[k - 1, i] - p_hist[u, i]))
    # the gyro's g-sensitivity: only its constant part G_g f is a bias, the window from
    # the reference (f = 0) to every k (its changes are attitude terms, _attitude_q)
    ff = f_hist[k, 0] ** 2 + f_hist[k, 1] ** 2 + f_hist[k, 2] ** 2
    for i in range(3):
        q[3 + i] = max(0.0, sig[2] * sig[2] * ff - p_hist[k - 1, 3 + i])
    for i in range(3):
        Q[I_BA + i, I_BA + i] += q[i]
        Q[I_BG + i, I_BG + i] += q[3 + i]
    for i in range(6):
        p_hist[k, i] = p_hist[k - 1, i] + q[i]


class UnmodelledTracker:
    """Process noise for the IMU errors the filter does not estimate and that follow the
    motion, from the spec's 1-sigma figures (:func:`unmodelled_sigmas`); one per filter
    pass, :meth:`add_q` once per filter interval.

    Attitude (gyro scale factor and misalignment, a fixed matrix M_g - I per sensor): the
    error it leaves is psi = sum_k C_k (M_g - I) dth_k = sum_ij (M_g - I)_ij A_ij with
    A_ij = sum_k C_k[:, i] dth_k,j (C = C_eb), so over the class its covariance is
    V = sum_ij sigma_ij^2 A_ij A_ij^T (sigma_ii the scale factor, sigma_ij the misalignment):
    coherent along the flight (a 90 deg turn leaves sigma pi/2, not sigma pi/2 / sqrt(N)
    as N independent steps would; a full turn brings the misalignment part back). Between
    epochs u < k the error changes by sum_ij (M_g - I)_ij (A_ij(k) - A_ij(u)); per NED axis
    (A resolved in NED: tilts and heading) the random walk gets, as for the biases below,
    the smallest q with a sum over every window (u, k] of at least that change's variance.
    Gyro g-sensitivity (a fixed matrix G_g per sensor, every element N(0, sigma_G)): the
    gyro output's error is G_g f(t), so d(psi)/dt gets C G_g f. The filter's bias state is
    a constant (a random walk), so at epoch u it can hold G_g fbar_u, fbar_u the mean
    specific force of the epochs it has seen (1..u: what a constant fitted to its past
    data explains), and the rest, G_g (f(t) - fbar_u), is bounded by |G_g| |f(t) - fbar_u|
    and returns with f: it is not a bias walk (a random walk for it adds sigma_G^2 |f_k - f_k-1|^2 at every epoch, 220
    deg/h by the end of the acceptance flight for automotive, where the error is ~20
    deg/h; docs/sensors.md). Over (u, k] it leaves the attitude error
        sum_il (G_g)_il [B_il(k) - B_il(u) - fbar_u,l (D_i(k) - D_i(u))],
        B_il = sum_j C_j[:, i] f_j,l T_j,  D_i = sum_j C_j[:, i] T_j,
    of variance sigma_G^2 sum_il [.]^2 per axis: a term of V like the misalignment's, and
    independent of it (the variances add in the same window rule). At rest f = f_u and it
    vanishes; a sustained change of f is carried coherently (a turn's load factor turns
    the heading at G_g df for as long as it lasts). u = 0 takes f_1 as its reference.
    (A single epoch's f_u as the reference would multiply its turbulence jitter by the
    window's length: 1.4 deg of heading margin over 600 s for automotive.)
    Biases: (M_a - I) f and the rectification k_vre v (f the interval's mean specific
    force, v its variance) are biases while f and v hold; between epochs u < k they change
    by a variance W_uk (per axis s^2 d_i^2 + m^2 (|d|^2 - d_i^2) + sigma_k^2 (v_k - v_u)_i^2,
    d = f_k - f_u). A random-walk bias
    state whose increments sum to at least W_uk over every window (u, k] covers the change
    whatever the filter knew at u; the smallest such q_k, chosen epoch by epoch, is
        q_k = max(0, max_u (W_uk - sum_{u<j<k} q_j)),
    with u = 0 the reference before the start (f = v = 0: the bias gravity makes).
    The gyro bias takes only the g-sensitivity's constant part: its walk sums to at least
    sigma_G^2 |f_k|^2 at every k (the window from the reference f = 0; G_g g at rest).
    No correlation time and no gain (the earlier version multiplied independent
    per-interval terms by a gain of 7 fitted on the emulator's Monte Carlo). Windows of up
    to UNMODELLED_WINDOW epochs are checked: O(600) per epoch, about 0.1 s for an hour of
    1 Hz epochs.
    """

    def __init__(self, sig: np.ndarray):
        self.sig = np.asarray(sig, dtype=float)
        self.k = 0
        self._h = [np.zeros((64, n)) for n in (3, 3, 6, 27, 3, 27, 9, 3)]  # f v p A s B D m

    def add_q(self, Q, C, dth, f_mean, f_var, r_e, T) -> None:
        """Add the interval's margins to Q (ECEF attitude block, body bias blocks); C is
        C_eb at the end of the interval, r_e the position (for the NED axes), T the
        interval's length (s)."""
        from harness import frames

        self.k += 1
        if self.k >= len(self._h[0]):
            self._h = [np.vstack([a, np.zeros_like(a)]) for a in self._h]
        f, v, p, A, S, B, D, m = self._h
        lat, lon, _ = frames.ecef_to_lla(np.asarray(r_e, dtype=float))
        # the trigonometry of frames.C_ne (numpy's, so the numbers are frames'), the rest
        # in one compiled call (speed: frames.C_ne's array stacking cost ~0.1 ms an epoch)
        sc = np.array([np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)])
        _unmodelled_q(Q, np.ascontiguousarray(C, dtype=float), sc, np.asarray(dth, float),
                      np.asarray(f_mean, float), np.asarray(f_var, float), float(T),
                      f, v, p, A, S, B, D, m, self.k, self.sig)


@numba.njit(cache=True)
def _unmodelled_q(Q, C, sc, dth, f_mean, f_var, T, f, v, p, A, S, B, D, m, k, sig):
    """UnmodelledTracker.add_q's work: C_ne from (sin, cos) of latitude and longitude
    (frames.C_ne's entries), C_nb = C_ne C (np.dot: numpy's matmul, the same BLAS call),
    the interval's f and v stored at row k, then the attitude and the bias terms."""
    sl, cl, so, co = sc[0], sc[1], sc[2], sc[3]
    C_ne = np.empty((3, 3))
    C_ne[0, 0], C_ne[0, 1], C_ne[0, 2] = -sl * co, -sl * so, cl
    C_ne[1, 0], C_ne[1, 1], C_ne[1, 2] = -so, co, 0.0
    C_ne[2, 0], C_ne[2, 1], C_ne[2, 2] = -cl * co, -cl * so, -sl
    f[k], v[k] = f_mean, f_var
    _attitude_q(Q, np.dot(C_ne, C), np.ascontiguousarray(C_ne.T), dth, f_mean, T, A, B, D, m,
                S, k, sig[0], sig[1], sig[2])
    _bias_q(Q, f, v, p, k, sig)


def continuous_q(lay: StateLayout, nm: NoiseModel) -> np.ndarray:
    """Q_c of the core states (n_core x n_core). Velocity/attitude white noise is isotropic,
    so frame-free; the GNSS Gauss-Markov PSD 2 sigma^2 / tau is diagonal in NED (its states
    are NED)."""
    q = np.zeros((lay.n_core, lay.n_core))
    for i in range(3):
        q[I_VEL + i, I_VEL + i] = nm.vrw**2
        q[I_ATT + i, I_ATT + i] = nm.arw**2
        q[I_BA + i, I_BA + i] = nm.q_ba
        q[I_BG + i, I_BG + i] = nm.q_bg
    if lay.gnss_gm >= 0:
        for i in range(3):
            q[lay.gnss_gm + i, lay.gnss_gm + i] = 2.0 * nm.gm_sigma_ned[i] ** 2 / nm.gm_tau_s
    if lay.clock >= 0:
        q[lay.clock, lay.clock] = nm.clock_sf
        q[lay.clock + 1, lay.clock + 1] = nm.clock_sg
    return q


@numba.njit(cache=True)
def _fill_F(F, C, f_b, w_b, r, gm_mu, sa, sg, gmi, gm_tau, clk):
    """F of the module docstring's dynamics (block starts I_POS, I_VEL, I_ATT, I_BA, I_BG;
    the extra states at sa, sg, gmi, clk, -1 if absent)."""
    F[:, :] = 0.0
    p, v, a = I_POS, I_VEL, I_ATT
    for i in range(3):
        F[p + i, v + i] = 1.0
    # gravity gradient G = -(mu/r^3)(I - 3 u u^T) + centrifugal gradient
    rr = np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    k = gm_mu / (rr * rr * rr)
    for i in range(3):
        for j in range(3):
            F[v + i, p + j] = 3.0 * k * r[i] * r[j] / (rr * rr)
        F[v + i, p + i] -= k
    F[v, p] += W_IE * W_IE
    F[v + 1, p + 1] += W_IE * W_IE
    # -2 Omega_ie
    F[v, v + 1] = 2.0 * W_IE
    F[v + 1, v] = -2.0 * W_IE
    # -[(C f) x]
    fe = C @ f_b
    F[v, a + 1] = fe[2]
    F[v, a + 2] = -fe[1]
    F[v + 1, a] = -fe[2]
    F[v + 1, a + 2] = fe[0]
    F[v + 2, a] = fe[1]
    F[v + 2, a + 1] = -fe[0]
    # -Omega_ie psi
    F[a, a + 1] = W_IE
    F[a + 1, a] = -W_IE
    for i in range(3):
        for j in range(3):
            F[v + i, I_BA + j] = C[i, j]
            F[a + i, I_BG + j] = C[i, j]
            if sa >= 0:
                F[v + i, sa + j] = C[i, j] * f_b[j]
                F[a + i, sg + j] = C[i, j] * w_b[j]
    if gmi >= 0:
        for i in range(3):
            F[gmi + i, gmi + i] = -1.0 / gm_tau
    if clk >= 0:
        F[clk, clk + 1] = 1.0


@numba.njit(cache=True)
def _transition(C_out, r_out, dth_c, dv_c, dt, i0, i1, sub, n, gm_mu, sa, sg, gmi, gm_tau,
                clk, Phi):
    """Phi over IMU samples (i0, i1] in sub-steps of ``sub`` samples (second order each)."""
    F = np.zeros((n, n))
    Phi[:, :] = 0.0
    for i in range(n):
        Phi[i, i] = 1.0
    eye = np.eye(n)
    s0 = i0
    while s0 < i1:
        s1 = min(s0 + sub, i1)
        h = 0.0
        fb = np.zeros(3)
        wb = np.zeros(3)
        for k in range(s0 + 1, s1 + 1):
            h += dt[k]
            fb += dv_c[k]
            wb += dth_c[k]
        fb /= h
        wb /= h
        mid = (s0 + s1 + 1) // 2
        _fill_F(F, C_out[mid], fb, wb, r_out[mid], gm_mu, sa, sg, gmi, gm_tau, clk)
        Fh = F * h
        Pk = eye + Fh + 0.5 * (Fh @ Fh)
        Phi[:, :] = Pk @ Phi
        s0 = s1


class ErrorModel:
    """Transition and process noise over filter intervals for one run."""

    def __init__(self, lay: StateLayout, noise: NoiseModel, gravity: str, sub_samples: int):
        if sub_samples < 1:
            raise ValueError("covariance sub-step must be at least one IMU sample")
        self.lay = lay
        self.noise = noise
        self.mu = gravity_constants(gravity)[0]
        self.sub = int(sub_samples)
        self._Phi = np.empty((lay.n_core, lay.n_core))
        self._qc = continuous_q(lay, noise)
        #: per-PRN multipath: stationary sigma (m) and time constant (s), set by the filter
        self.mp_sigma = np.zeros(lay.n - lay.n_core)  # the PRN states (and a common one)
        self.mp_tau_s = 20.0
        #: per-PRN factor sigma_new / sigma_old applied at the start of the next interval
        #: (a GM process scaled with its elevation-dependent sigma: e = sigma(E) g), or None
        self.mp_scale: np.ndarray | None = None

    def start_scaling(self, Phi: np.ndarray) -> np.ndarray:
        """Phi S with S = diag(1 (core), mp_scale): the per-PRN states rescaled to their
        new sigma at the start of the interval, then propagated (no-op without a scale)."""
        if self.mp_scale is None or self.lay.mp < 0:
            return Phi
        Phi = Phi.copy()
        Phi[:, self.lay.mp:] *= self.mp_scale[None, :]
        self.mp_scale = None
        return Phi

    def transition(self, C_out, r_out, dth_c, dv_c, dt, i0: int, i1: int) -> np.ndarray:
        lay = self.lay
        nc = lay.n_core
        _transition(C_out, r_out, dth_c, dv_c, dt, i0, i1, self.sub, nc, self.mu, lay.sa,
                    lay.sg, lay.gnss_gm, self.noise.gm_tau_s, lay.clock, self._Phi)
        if lay.mp < 0:
            return self._Phi.copy()
        Phi = np.eye(lay.n)
        Phi[:nc, :nc] = self._Phi
        T = float(dt[i0 + 1:i1 + 1].sum())
        Phi[np.arange(nc, lay.n), np.arange(nc, lay.n)] = np.exp(-T / self.mp_tau_s)
        return Phi

    def process_noise(self, Phi: np.ndarray, T: float) -> np.ndarray:
        qc = self._qc
        nc = self.lay.n_core
        P = Phi[:nc, :nc]
        qd = 0.5 * (P @ qc @ P.T + qc) * T
        if self.lay.mp < 0:
            return 0.5 * (qd + qd.T)
        Q = np.zeros_like(Phi)
        Q[:nc, :nc] = 0.5 * (qd + qd.T)
        i = np.arange(nc, self.lay.n)
        Q[i, i] = self.mp_sigma**2 * (1.0 - np.exp(-2.0 * T / self.mp_tau_s))  # exact GM
        return Q
