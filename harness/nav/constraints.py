"""Stationary and vehicle constraints of the closed-loop filters.

Three pseudo-measurements, each formed at a filter epoch with the INS state at the fix's
time of validity (error-state signs as in harness.nav.error_model: estimate minus truth,
C_eb_hat = (I + [psi x]) C_eb, x_bg = w_hat - w):

ZUPT (zero velocity), kind "zupt_rest": z = v_e_hat = dv + noise, H_vel = C_ne (NED rows).

ZARU (zero angular rate w.r.t. the Earth), kind "zaru": at rest the gyros read the Earth
rate alone, w_ib_b = C_be w_ie. With w_bar the corrected mean rate over the window,
    dz = w_bar - C_be_hat w_ie,  C_be_hat = C_be (I - [psi x])
       = x_bg + C_be_hat [w_ie x] psi + n,        n ~ ARW / sqrt(T_w) per axis
so H_bg = I, H_att = C_be_hat [w_ie x] (the Earth-rate term: gyrocompassing's signal).

NHC (non-holonomic constraint), kind "nhc": a wheeled ground vehicle does not slide
sideways nor leave the road: at the wheel contact point c (lever l_c from the IMU, body
axes) the lateral and vertical body velocity are zero (Sukkarieh 2000; Groves 2nd ed.
15.4.3, "motion constraints"):
    v_c_b = C_be v_e + w_eb_b x l_c,   z = rows y, z of v_c_b_hat (= 0 in truth)
    dz = C_be_hat dv + C_be_hat [v_e x] psi - [l_c x] x_bg      (first order)
with a noise sigma from the vehicle TOML ([constraints] nhc_sigma_m_s: it covers the
tyre slip, the suspension travel and the road's roughness).

Stationary detector (a variance test, the "MV" detector of Skog et al., IEEE TBME 2010):
over the N samples of a window of ``window_s`` ending at the epoch, with f_k, w_k the
interval-mean specific force and rate (increments / dt),
    T = sum_k sum_axes (f_k - f_bar)^2 / s_f^2 + (w_k - w_bar)^2 / s_w^2
    s_f^2 = VRW^2 / dt + q_v^2 / (6 dt^2),   s_w^2 = ARW^2 / dt + q_theta^2 / (6 dt^2)
(white noise of an interval mean plus the quantization of an increment with its residual
carried, e_k - e_{k-1}, variance 2 q^2 / 12). Under the no-motion hypothesis the
biases are constant over one window and T ~ chi-square with 6 (N - 1) degrees of freedom
(the quantization part is uniform, not Gaussian: the approximation holds while it is small
or N is large), so the vehicle is declared at rest when
    T <= chi2.ppf(1 - p_fa, 6 (N - 1))
p_fa is then the probability that a window at rest is declared moving. Steady,
unaccelerated motion (cruise on a smooth road, smooth level flight) looks exactly like rest
to an IMU, so a second test is required: the velocity must be consistent with zero, i.e.
v^T S^-1 v <= chi2.ppf(gate_prob, 3) with v the epoch's GNSS velocity fix (S its reported
variances) or, without a fix, the INS velocity (S its covariance). An aircraft in flight
fails it at every epoch: the stationary updates never fire in flight. The detector's
ZUPT / ZARU rows are applied at most once per window length (consecutive windows then
share no samples: the ZARU noise is independent epoch to epoch).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness import earth, frames
from harness.nav.chi2 import chi2_isf, chi2_ppf
from harness.nav.error_model import StateLayout
from harness.nav.measurements import Measurement
from harness.vehicle import WHEELED_KINDS

#: vehicle kinds (harness.vehicle.KINDS) that roll on wheels: the NHC applies to them
GROUND_KINDS = frozenset(WHEELED_KINDS)
#: innovation kinds of the constraints (innovations.parquet ``kind``)
KINDS = ("zupt_rest", "zaru", "nhc")


@dataclass(frozen=True)
class ConstraintOptions:
    """What the filter applies besides the GNSS (off: the filter as before)."""

    stationary: bool = False         # detector-driven ZUPT (+ ZARU) whenever at rest
    zaru: bool = True                # ... with the zero-angular-rate update
    window_s: float = 1.0            # detector window
    false_alarm_prob: float = 1e-3   # P(window at rest declared moving)
    rest_gate_prob: float = 0.999    # velocity-consistent-with-zero test
    zupt_sigma_m_s: float = 0.01     # detector ZUPT noise (residual motion at rest)
    nhc: bool = True                 # NHC for GROUND_KINDS vehicles that give its noise

    def check(self) -> None:
        for name, v, lo, hi in (("window_s", self.window_s, 0.0, 60.0),
                                ("false_alarm_prob", self.false_alarm_prob, 0.0, 1.0),
                                ("rest_gate_prob", self.rest_gate_prob, 0.0, 1.0),
                                ("zupt_sigma_m_s", self.zupt_sigma_m_s, 0.0, 10.0)):
            if not lo < v < hi:
                raise ValueError(f"ConstraintOptions.{name} = {v!r}; allowed range "
                                 f"({lo}, {hi})")


def window_noise(spec, dt_s: float) -> tuple[float, float]:
    """(s_f, s_w): 1-sigma of one interval-mean specific force / rate sample at rest."""
    s_f2 = spec.vrw_m_s2_rt_hz**2 / dt_s + spec.accel_quant_m_s**2 / (6.0 * dt_s**2)
    s_w2 = spec.arw_rad_s_rt_hz**2 / dt_s + spec.gyro_quant_rad**2 / (6.0 * dt_s**2)
    # a zero-noise (ideal) sensor: floors far below any real class (float64 rounding of
    # the increments of a few m/s^2 and rad/s)
    return math.sqrt(max(s_f2, 1e-16)), math.sqrt(max(s_w2, 1e-20))


def rest_statistic(f: np.ndarray, w: np.ndarray, s_f: float, s_w: float) -> float:
    """T of the module docstring for one window ((N, 3) specific force and rate)."""
    df = f - f.mean(axis=0)
    dw = w - w.mean(axis=0)
    return float(np.sum(df * df) / s_f**2 + np.sum(dw * dw) / s_w**2)


def rest_threshold(n_samples: int, false_alarm_prob: float) -> float:
    """chi2.ppf(1 - p_fa, 6 (N - 1)): T's bound at rest."""
    return float(chi2_isf(false_alarm_prob, 6 * (n_samples - 1)))


def zaru(lay: StateLayout, C, w_bar_b, sigma_rad_s: float) -> Measurement:
    """Zero rate w.r.t. the Earth (module docstring): dz = w_bar - C^T w_ie."""
    w_ie_e = np.array([0.0, 0.0, earth.OMEGA_IE_RAD_S])
    H = np.zeros((3, lay.n))
    H[:, lay.BG] = np.eye(3)
    H[:, lay.ATT] = C.T @ frames.skew(w_ie_e)
    dz = np.asarray(w_bar_b, float) - C.T @ w_ie_e
    return Measurement(dz, H, np.full(3, sigma_rad_s**2), ["zaru"] * 3, ["x", "y", "z"], 3)


def zupt_rest(lay: StateLayout, C_ne, v_e, sigma_m_s: float) -> Measurement:
    H = np.zeros((3, lay.n))
    H[:, lay.VEL] = C_ne
    return Measurement(C_ne @ v_e, H, np.full(3, sigma_m_s**2), ["zupt_rest"] * 3,
                       ["n", "e", "d"], 3)


def nhc(lay: StateLayout, C, v_e, w_ib_b, contact_b_m, sigma_m_s: float) -> Measurement:
    """Lateral and vertical body velocity at the wheel contact point (module docstring)."""
    l_c = np.asarray(contact_b_m, float)
    w_eb_b = np.asarray(w_ib_b, float) - C.T @ np.array([0.0, 0.0, earth.OMEGA_IE_RAD_S])
    v_c = C.T @ v_e + np.cross(w_eb_b, l_c)
    H = np.zeros((3, lay.n))
    H[:, lay.VEL] = C.T
    H[:, lay.ATT] = C.T @ frames.skew(v_e)
    H[:, lay.BG] = -frames.skew(l_c)
    rows = slice(1, 3)
    return Measurement(v_c[rows], H[rows], np.full(2, sigma_m_s**2), ["nhc"] * 2,
                       ["y", "z"], 1)


class Constraints:
    """The constraints of one forward pass: set up once, asked for rows at every epoch."""

    def __init__(self, opts: ConstraintOptions, spec, t: np.ndarray, vehicle, fixes):
        opts.check()
        self.opts, self.t = opts, t
        dt = float(np.median(np.diff(t)))
        self.n_win = max(2, int(round(opts.window_s / dt)))
        self.s_f, self.s_w = window_noise(spec, dt)
        self.threshold = rest_threshold(self.n_win, opts.false_alarm_prob)
        self.rest_gate = float(chi2_ppf(opts.rest_gate_prob, 3))
        # ZARU noise: the mean of N rate samples, s_w / sqrt(N) (ARW / sqrt(T_w) + quantization)
        self.sigma_zaru = self.s_w / math.sqrt(self.n_win)
        self.kind = getattr(vehicle, "kind", "aircraft")
        self.nhc_sigma = getattr(vehicle, "nhc_sigma_m_s", None)
        lever = np.asarray(getattr(vehicle, "imu_lever_arm_b_m", (0.0, 0.0, 0.0)), float)
        contact = getattr(vehicle, "wheel_contact_b_m", None)
        self.contact = (np.zeros(3) if contact is None else np.asarray(contact, float) - lever)
        self.use_nhc = (opts.nhc and self.kind in GROUND_KINDS and self.nhc_sigma is not None)
        cols = ["sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s"]
        self.vel_var = (fixes[cols].to_numpy(dtype=float) ** 2 if all(
            k in fixes for k in cols) else None)
        self.t_last, self.k_zaru = -np.inf, -1
        self.counts = {"rest_windows": 0, "moving_windows": 0, "zupt_rest": 0, "zaru": 0,
                       "nhc": 0, "detector_threshold": self.threshold,
                       "detector_window_samples": self.n_win}

    def at_rest(self, ins, kv: int, v_check: np.ndarray, var: np.ndarray) -> bool:
        """The IMU variance test and the velocity-consistent-with-zero test."""
        if kv < self.n_win:
            return False
        if float(np.sum(v_check**2 / np.maximum(var, 1e-12))) > self.rest_gate:
            return False
        sl = slice(kv - self.n_win + 1, kv + 1)
        dt = ins.dt[sl][:, None]
        T = rest_statistic(ins.dv_raw[sl] / dt, ins.dth_raw[sl] / dt, self.s_f, self.s_w)
        rest = T <= self.threshold
        self.counts["rest_windows" if rest else "moving_windows"] += 1
        return rest

    def _alignment_zaru(self, p, kv: int, C) -> list:
        """During the ground alignment (at rest by its definition; its own ZUPT runs), a
        class that cannot gyrocompass (heading unknown) gets the ZARU over the samples since
        the last one (independent windows): the ZUPT leaves its vertical gyro bias
        unobserved (walk_0827: -0.18 deg/s at rest, left at its 1 deg/s prior it became a
        heading drift; docs/real_data.md). Classes that gyrocompass are left as they were."""
        if p.heading_known or not self.opts.zaru:
            return []
        k_from = max(int(p.fp.k_epoch[0]), self.k_zaru) + 1
        n = kv - k_from + 1
        if n < 2:
            return []
        self.k_zaru = kv
        sl = slice(k_from, kv + 1)
        w_bar = p.ins.dth_c[sl].sum(axis=0) / float(np.sum(p.ins.dt[sl]))
        self.counts["zaru"] += 3
        return [zaru(p.lay, C, w_bar, self.s_w / math.sqrt(n))]

    def measurements(self, p, kv: int, row: int, C, v, r, w, in_alignment: bool) -> list:
        """The constraint rows of this epoch (``p``: the filter pass)."""
        out = []
        lay, tv = p.lay, p.tv_all[row]
        if self.use_nhc:
            out.append(nhc(lay, C, v, w, self.contact, self.nhc_sigma))
            self.counts["nhc"] += 2
        if self.opts.stationary and in_alignment:
            return out + self._alignment_zaru(p, kv, C)
        if not self.opts.stationary or tv - self.t_last < self.opts.window_s:
            return out
        lat, lon, _ = frames.ecef_to_lla(r)
        C_ne = frames.C_ne(lat, lon)
        if p.fix_ok[row] and self.vel_var is not None:
            v_chk, var = p.fx[row, 3:6], self.vel_var[row]
        else:
            v_chk, var = C_ne @ v, np.diag(C_ne @ p.kf.P[lay.VEL, lay.VEL] @ C_ne.T)
        if not self.at_rest(p.ins, kv, v_chk, var):
            return out
        self.t_last = tv
        out.append(zupt_rest(lay, C_ne, v, self.opts.zupt_sigma_m_s))
        self.counts["zupt_rest"] += 3
        if self.opts.zaru:
            sl = slice(kv - self.n_win + 1, kv + 1)
            w_bar = p.ins.dth_c[sl].sum(axis=0) / float(np.sum(p.ins.dt[sl]))
            out.append(zaru(lay, C, w_bar, self.sigma_zaru))
            self.counts["zaru"] += 3
        return out
