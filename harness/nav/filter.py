"""Closed-loop (feedback) error-state EKF, loosely or tightly coupled, on filterpy.

One filter epoch per GNSS epoch, at the fix's *delivery* time t_d = t_v + latency:
    1. the strapdown runs on to the time of validity t_v and on to t_d with the current
       sensor corrections; Phi(t_v, t_prev), Phi(t_d, t_v) are accumulated alongside
       (harness.nav.error_model), and filterpy's KalmanFilter.predict takes
       Phi = Phi_dv Phi_vp and Q_d;
    2. the measurement is formed with the INS state stored at t_v (the fix's time of
       validity) and referred to t_d with H_d = H_v Phi_dv^-1 (delayed-state handling of
       the latency, first order);
    3. a chi-square gate rejects outliers (position / velocity blocks with 3 degrees of
       freedom, each pseudorange or range rate with 1);
    4. filterpy's KalmanFilter.update (Joseph form) with the accepted rows;
    5. feedback: position, velocity, attitude and the IMU error estimates are applied to
       the strapdown and those states reset to zero; the GNSS error / clock states stay.
Every epoch's prior and posterior are stored for the RTS smoother (harness.nav.smoother).
Initialisation: ``truth`` (plus drawn or given errors, for controlled experiments),
``gnss`` (airborne, first fix) or ``ground`` (stationary alignment: coarse levelling and
gyrocompassing, then fine alignment in the filter with zero-velocity updates; classes that
cannot gyrocompass take their heading from the GNSS track once moving).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
import pandas as pd
from filterpy.kalman import KalmanFilter
from scipy.linalg.lapack import dpotrf

from harness import conventions as c
from harness import frames
from harness.nav import measurements as meas
from harness.nav import coupling as couplings
from harness.nav import adaptive, integrity, kernels
from harness.nav import constraints as cons
from harness.nav.coupling.base import Coupling, EpochState
from harness.nav.error_model import I_ATT, I_BA, ErrorModel, NoiseModel, StateLayout, imu_noise
from harness.nav.error_model import UnmodelledTracker, interval_motion, unmodelled_sigmas
from harness.nav.integrity import InnovationLog
from harness.nav.kernels import inv as _inv
from harness.nav.strapdown import SegmentIntegrator
from harness.sensors.presets import bias_model


@dataclass(frozen=True)
class InitialUncertainty:
    """1-sigma of the initial state (NED position and velocity, tilt and heading)."""

    pos_m: float = 3.0
    vel_m_s: float = 0.1
    tilt_rad: float = math.radians(0.05)
    heading_rad: float = math.radians(0.5)
    #: after a stationary levelling the tilt error is -(horizontal accelerometer bias) / g:
    #: fully correlated with the bias states (the body-to-NED attitude of the moment)
    levelled_C_nb: tuple | None = None
    #: W_ie cos L (rad/s) when the heading came from a stationary gyrocompass (0: not):
    #: its error is then -(east gyro bias) / (W_ie cos L) plus the window's noise, so it is
    #: correlated with the gyro-bias states, as the levelled tilt is with the accelerometer's
    gyrocompass_w_h_rad_s: float = 0.0


@dataclass(frozen=True)
class FilterOptions:
    scale_factors: bool = False      # 21 IMU states instead of 15
    cov_rate_hz: float = 10.0        # covariance sub-step rate
    gate_prob: float = 0.999         # chi-square gate (1 - false-alarm probability): beyond
    #                                  it a measurement is down-weighted (robust "huber")
    #                                  or rejected (robust "none"); harness.nav.integrity
    robust: str = "huber"            # "huber" or "none"
    reject_prob: float = 1.0 - 1e-7  # robust "huber": the gross-error gate (rejected beyond)
    max_rejected_run: int = 3        # epochs in a row with every measurement of a kind
    #                                  rejected before its covariance block is widened
    init_sigma: InitialUncertainty = InitialUncertainty()
    draw_init_errors: bool = True    # init "truth": draw the errors from init_sigma
    zupt_sigma_m_s: float = 0.02     # align_model "rigid": the alignment's ZUPT noise
    #: init "ground": "sway" derives the ZUPT noise from the motion the IMU record shows
    #: (alignment.sway_velocity_sigma) and widens the coarse heading sigma by the airframe's
    #: rocking (alignment.rocking_rate); "rigid" takes zupt_sigma_m_s as given
    align_model: str = "sway"
    align_s: float = 0.0             # init "ground": stationary time from the start
    coarse_align_s: float = 60.0     # ... of which coarse alignment (the rest: ZUPT + GNSS)
    settle_s: float = 10.0           # ... skipping the first seconds (the aircraft settling
    #                                  on its gear after the simulation starts)
    use_doppler: bool = True
    heading_reset_sigma_rad: float = math.radians(5.0)
    heading_reset_speed_m_s: float = 5.0
    #: how the in-motion heading reset finds the heading: "course" (the GNSS track: the
    #: body points along its velocity, as an aircraft on its runway) or "velocity_match"
    #: (the velocity changes of the last heading_match_window_s matched with the INS's,
    #: alignment.velocity_match_heading: a handheld logger points anywhere), taken once
    #: its 1-sigma is below heading_match_max_sigma_rad
    heading_reset_mode: str = "course"
    heading_match_window_s: float = 4.0
    heading_match_max_sigma_rad: float = math.radians(5.0)
    #: the tilt covariance the heading reset leaves: "residual" (the levelling relation
    #: tilt = -b_a / g plus what the filter did not know beside it: the tilt's covariance
    #: conditioned on the accelerometer bias) or "levelling" (the relation alone, as
    #: before: claims the cross-track specific-force error known to 1e-4 rad g)
    heading_reset_tilt: str = "residual"
    unmodelled_accel_m_s2: float = 0.0  # extra white specific-force noise (m/s^2/sqrt(Hz))
    unmodelled_gyro_rad_s: float = 0.0
    unmodelled: str = "spec"         # process noise for the unmodelled IMU errors: "spec"
    #                                  (bounds from the spec, docs/sensors.md) or "gain7"
    #                                  (the legacy gain fitted on the emulator, kept to
    #                                  reproduce old numbers)
    antenna_b_m: tuple[float, float, float] | None = None  # the filter's belief (default:
    #                                  the aircraft file's antenna), CG-referenced body axes
    adaptive: adaptive.AdaptiveOptions | None = None  # --adaptive (harness.nav.adaptive)
    constraints: cons.ConstraintOptions = cons.ConstraintOptions()  # ZUPT/ZARU at rest, NHC


@dataclass
class FilterPass:
    """What the forward pass stores per epoch (for the smoother and the outputs)."""

    layout: StateLayout
    t_epoch: np.ndarray
    k_epoch: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    x_post: np.ndarray
    P_post: np.ndarray
    Phi: np.ndarray
    bias: np.ndarray           # (J, 12): b_a, b_g, s_a, s_g estimates after feedback
    ins: SegmentIntegrator
    innovations: InnovationLog = field(default_factory=lambda: InnovationLog())
    info: dict = field(default_factory=dict)
    coupling: Coupling | None = None  # the scheme (its output columns)


def _levelling_tilt(C_nb) -> np.ndarray:
    """The NED tilt error a stationary levelling leaves for body accelerometer bias b:
    psi_N = -b_E / g, psi_E = b_N / g (dv/dt = 0 at its end), i.e. psi_n = A b."""
    A = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]) / 9.80665
    return A @ C_nb


def _p0(lay: StateLayout, C_en, unc: InitialUncertainty, spec) -> np.ndarray:
    """Initial covariance of the INS core (the scheme adds its extra states)."""
    P = np.zeros((lay.n, lay.n))
    P[lay.POS, lay.POS] = np.eye(3) * unc.pos_m**2
    P[lay.VEL, lay.VEL] = np.eye(3) * unc.vel_m_s**2
    P[lay.ATT, lay.ATT] = C_en @ np.diag([unc.tilt_rad**2, unc.tilt_rad**2,
                                          unc.heading_rad**2]) @ C_en.T
    # turn-on + in-run bias, from the same spec -> process map the emulator uses
    P[lay.BA, lay.BA] = np.eye(3) * max(bias_model(spec, "accel").p0_var,
                                        ACCEL_BIAS_FLOOR_M_S2**2)
    P[lay.BG, lay.BG] = np.eye(3) * max(bias_model(spec, "gyro").p0_var,
                                        GYRO_BIAS_FLOOR_RAD_S**2)
    if unc.levelled_C_nb is not None:
        A = C_en @ _levelling_tilt(np.asarray(unc.levelled_C_nb))
        Pb = P[lay.BA, lay.BA]
        P[lay.ATT, lay.ATT] = A @ Pb @ A.T + C_en @ np.diag([unc.tilt_rad**2 * 1e-2] * 2 + [
            unc.heading_rad**2]) @ C_en.T
        P[lay.ATT, lay.BA] = A @ Pb
        P[lay.BA, lay.ATT] = (A @ Pb).T
        if unc.gyrocompass_w_h_rad_s > 0.0:
            _gyrocompass_correlation(P, lay, C_en, unc)
    if lay.scale_factors:
        P[lay.SA, lay.SA] = np.eye(3) * max(spec.accel_scale_factor, 1e-9) ** 2
        P[lay.SG, lay.SG] = np.eye(3) * max(spec.gyro_scale_factor, 1e-9) ** 2
    return P


def _gyrocompass_correlation(P, lay: StateLayout, C_en, unc: InitialUncertainty) -> None:
    """A stationary gyrocompass reads the heading from the horizontal Earth rate its gyros
    see, so it takes the east gyro bias for Earth rate: psi_D = G x_bg + n with
    G = -C_nb[E, :] / (W_ie cos L) (x_bg = b - b_hat, b_hat = 0 at the start) and n the
    window's noise (ARW, in-run drift, rocking). Without this term the fine alignment that
    follows combines the coarse heading with its own gyrocompassing as two independent
    measurements of the same bias, and claims a heading sigma below the bias limit
    (intermediate, 20 seeds: errors 1.4x the claimed sigma). The heading's variance stays
    the coarse one (G P_bg G^T + var n, var n >= 0: G is scaled down if the coarse sigma is
    the smaller); the cross-covariance psi_e x_bg^T = d_e (G P_bg), d_e the ECEF down."""
    C_nb = np.asarray(unc.levelled_C_nb)
    G = -C_nb[1, :] / unc.gyrocompass_w_h_rad_s
    Pbg = P[lay.BG, lay.BG]
    var_b = float(G @ Pbg @ G)
    cap = 0.99 * unc.heading_rad**2
    if var_b > cap:
        G = G * math.sqrt(cap / var_b)
    d_e = C_en[:, 2]
    cross = np.outer(d_e, G @ Pbg)
    P[lay.ATT, lay.BG] = cross
    P[lay.BG, lay.ATT] = cross.T


class NumericalFailure(RuntimeError):
    """The filter or smoother failed numerically (not an input error: a bug to report)."""


#: Numerical floors of the INS core's uncertainty, far below any real sensor class
#: (navigation grade: accelerometer bias ~25 ug = 2.5e-4 m/s^2, gyro ~0.003 deg/h =
#: 1.5e-8 rad/s, ARW ~0.002 deg/rt-h = 6e-7 rad/s/rt-Hz), so that a zero-noise (ideal) IMU
#: keeps P positive definite: a bias the filter is certain of (P0 = Q = 0) makes P
#: singular and the smoother's Cholesky factorisation fail. Real classes are unaffected
#: (max(x, floor) = x).
ACCEL_BIAS_FLOOR_M_S2 = 1e-6      # 0.1 ug
GYRO_BIAS_FLOOR_RAD_S = 1e-10     # 2e-5 deg/h
VRW_FLOOR_M_S2_RT_HZ = 1e-7
ARW_FLOOR_RAD_S_RT_HZ = 1e-9
FLOOR_TIME_S = 3600.0             # the bias floors are reached as random walks in 1 h


def _noise(spec, opts: FilterOptions) -> NoiseModel:
    """The INS core's noise (the scheme fills in its extra states' noise), floored."""
    vrw, arw, q_ba, q_bg = imu_noise(spec, opts.unmodelled_accel_m_s2, opts.unmodelled_gyro_rad_s)
    return NoiseModel(max(vrw, VRW_FLOOR_M_S2_RT_HZ), max(arw, ARW_FLOOR_RAD_S_RT_HZ),
                      max(q_ba, ACCEL_BIAS_FLOOR_M_S2**2 / FLOOR_TIME_S),
                      max(q_bg, GYRO_BIAS_FLOOR_RAD_S**2 / FLOOR_TIME_S))


class _Epochs:
    """The filter's epoch schedule on the IMU clock: (k_valid, k_deliver, dt_valid, fix row).

    The IMU clock may be non-uniform (recorded logs: jittery timestamps) and a fix's time
    of validity t_v need not fall on an IMU sample: k_valid is the sample at or before t_v
    (``searchsorted`` on the time array, no rate arithmetic) and dt_valid = t_v - t[k_valid]
    (0 <= dt_valid < one IMU interval) is carried into the measurement (see
    ``_Pass.state_at_validity``). k_deliver is the first sample at or after the delivery
    time t_d (the update is applied there). Times within ``SNAP_S`` of a sample count as
    on it (dt_valid = 0 exactly: simulated runs are unchanged bit for bit)."""

    SNAP_S = 1e-6

    def __init__(self, t_imu: np.ndarray, fixes: pd.DataFrame, k_start: int):
        tv = fixes.index.to_numpy(dtype=float)
        td = fixes["t_deliver_s"].to_numpy(dtype=float)
        n = len(t_imu)
        kv = np.searchsorted(t_imu, tv + self.SNAP_S, side="right").astype(np.int64) - 1
        kd = np.searchsorted(t_imu, td - self.SNAP_S, side="left").astype(np.int64)
        kd = np.maximum(kd, kv)
        ok = (kv > k_start) & (kd < n)
        dt = tv - t_imu[np.clip(kv, 0, n - 1)]
        dt[np.abs(dt) <= self.SNAP_S] = 0.0
        self.kv, self.kd, self.rows = kv[ok], kd[ok], np.flatnonzero(ok)
        self.dt_valid = np.maximum(dt[ok], 0.0)


class _Pass:
    """One forward pass's working state: the strapdown, the error model, filterpy's filter,
    the measurement inputs and the bookkeeping (set up once, then stepped per epoch)."""

    def __init__(self, scheme, imu, sensors, aircraft, start, opts: FilterOptions, gravity):
        self.coupling = cp = couplings.make(scheme)
        self.opts, self.sensors = opts, sensors
        self.spec, self.cfg = sensors.imu_spec, sensors.gnss_config
        self.lay = lay = cp.layout(opts.scale_factors, sensors)
        k0, C0, v0, r0, unc, self.heading_known = start
        lat0, lon0, _ = frames.ecef_to_lla(np.asarray(r0, float))
        P0 = _p0(lay, frames.C_en(lat0, lon0), unc, self.spec)
        self.t = t = imu.index.to_numpy(dtype=float)
        self.ins = SegmentIntegrator(t, c.vec(imu, c.DTHETA_COLS), c.vec(imu, c.DV_COLS), C0,
                                     v0, r0, gravity)
        self.ins.k = k0
        self.ins.C_out[k0], self.ins.v_out[k0], self.ins.r_out[k0] = C0, v0, r0
        # covariance sub-steps counted in samples (each sub-step's F uses its own dt, so a
        # non-uniform IMU clock only makes the sub-steps unequal, never wrong)
        self.em = ErrorModel(lay, cp.noise(sensors, _noise(self.spec, opts)), gravity,
                             max(1, int(round(1.0 / np.median(np.diff(t)) / opts.cov_rate_hz))))
        antenna = aircraft.gnss_antenna_b_m if opts.antenna_b_m is None else opts.antenna_b_m
        self.lever = np.asarray(antenna, float) - np.asarray(aircraft.imu_lever_arm_b_m, float)
        table = cp.epochs(sensors)
        self.epochs = _Epochs(t, table, k0)
        self.fx = table[list(c.POSITION_COLS + c.VELOCITY_COLS)].to_numpy(dtype=float)
        self.fix_ok = (table["fix_type"].to_numpy() >= 3) & np.all(np.isfinite(self.fx), axis=1)
        self.tv_all = table.index.to_numpy(dtype=float)
        self.counts = {"epochs": len(self.epochs.kv), "fixes_used": 0, "rejected": 0,
                       "accepted": 0, "rejected_by_kind": {}, "downweighted": 0,
                       "downweighted_by_kind": {}, "heading_resets": [],
                       "non_pd_events": 0, "rejected_runs": [], "clock_initialised_s": None}
        self.kf = KalmanFilter(dim_x=lay.n, dim_z=1)
        cp.setup(self, P0)
        self.kf.x = np.zeros((lay.n, 1))
        self.kf.P = P0.copy()
        self.fp = self._storage(P0, k0)
        self.gates = integrity.Gates.from_options(opts.gate_prob, opts.reject_prob, opts.robust)
        self.runs: dict[str, int] = {}
        self.adapt = adaptive.make(opts.adaptive, self.em, lay)
        self.align_end = t[0] + opts.align_s if opts.align_s > 0 else -np.inf
        self.cons = cons.Constraints(opts.constraints, self.spec, t, aircraft, table)
        # the first sample with an INS state: C_out / v_out / r_out before it are never
        # written (np.empty), so nothing may read them (coupling.loose's window velocity)
        self.k_start = k0
        self.k_prev, self.f_prev = k0, None

    def _storage(self, P0, k0) -> FilterPass:
        J, n = len(self.epochs.kv) + 1, self.lay.n
        fp = FilterPass(self.lay, np.empty(J), np.empty(J, np.int64), np.zeros((J, n)),
                        np.empty((J, n, n)), np.zeros((J, n)), np.empty((J, n, n)),
                        np.empty((J, n, n)), np.zeros((J, 12)), self.ins,
                        coupling=self.coupling)
        fp.t_epoch[0], fp.k_epoch[0] = self.t[k0], k0
        fp.P_prior[0] = fp.P_post[0] = P0
        fp.Phi[0] = np.eye(n)
        return fp

    def predict(self, j, kv, kd, row) -> np.ndarray:
        """Strapdown to t_v and t_d, Phi and Q over the interval, filterpy's predict;
        returns Phi(t_d, t_v) for the delayed-state measurement."""
        ins, em = self.ins, self.em
        self.coupling.before_predict(self, self.tv_all[row])
        if em.lay.mp < 0:  # no per-PRN states: Phi_a, Phi_b, Phi and Q in one compiled call
            ins.run_to(kv)
            ins.run_to(kd)
            Phi, Q, Phi_b = kernels.predict_phi_q(em, ins, self.k_prev, kv, kd,
                                                  self.t[kd] - self.t[self.k_prev])
            return self._predicted(j, kd, Phi, Q, Phi_b)
        ins.run_to(kv)
        Phi_a = em.transition(ins.C_out, ins.r_out, ins.dth_c, ins.dv_c, ins.dt, self.k_prev, kv)
        ins.run_to(kd)
        Phi_b = em.transition(ins.C_out, ins.r_out, ins.dth_c, ins.dv_c, ins.dt, kv, kd)
        Phi = em.start_scaling(Phi_b @ Phi_a)
        Q = em.process_noise(Phi, self.t[kd] - self.t[self.k_prev])
        return self._predicted(j, kd, Phi, Q, Phi_b)

    def _predicted(self, j, kd, Phi, Q, Phi_b) -> np.ndarray:
        """The unmodelled margins into Q, filterpy's predict, the prior stored."""
        self.f_prev = _dynamic_q(Q, self.ins, self.k_prev, kd, self.spec, self.opts, self.f_prev)
        kernels.kf_predict(self.kf, Phi, Q)  # filterpy's predict, bit-identical, lean
        self.fp.x_prior[j], self.fp.P_prior[j], self.fp.Phi[j] = self.kf.x[:, 0], self.kf.P, Phi
        return Phi_b

    def state_at_validity(self, kv: int, dtv: float):
        """The INS state (C_eb, v_e, r_e) at the fix's time of validity t_v = t[kv] + dtv,
        0 <= dtv < t[kv+1] - t[kv], from the samples around it:
            r(t_v) ~ r_k + v_k dtv                     (error |a| dtv^2 / 2)
            v(t_v) ~ v_k + (v_k+1 - v_k) dtv / h       (error ~ |jerk| h dtv / 2)
        with a the acceleration, h the IMU interval; C is the one of sample k (the
        antenna lever term then errs by |w| dtv |l|, w the body rate, l the lever arm).
        For a 100 Hz IMU (dtv < 10 ms) under 2 g that is < 1 mm in position. The error
        state is referred to sample k (its change over dtv is second order). dtv = 0
        returns the stored sample itself."""
        ins = self.ins
        C, v, r = ins.C_out[kv], ins.v_out[kv], ins.r_out[kv]
        if dtv > 0.0:
            r = r + v * dtv
            if ins.k > kv and ins.dt[kv + 1] > 0.0:
                v = v + (ins.v_out[kv + 1] - v) * (dtv / ins.dt[kv + 1])
        return C, v, r

    def measurements(self, kv, kd, row, dtv: float = 0.0) -> list:
        """The measurement sets of this epoch, formed with the INS state at t_v: the ground
        alignment's zero-velocity update, the in-motion heading reset when due, then the
        scheme's own sets."""
        ins, lay, kf, opts = self.ins, self.lay, self.kf, self.opts
        C, v, r = self.state_at_validity(kv, dtv)
        w = ins.dth_c[kv] / ins.dt[kv] if kv > 0 else ins.dth_raw[1] / ins.dt[1]
        tv = self.tv_all[row]
        mzs = []
        if tv < self.align_end:
            mzs.append(meas.zupt(lay, C, v, r, opts.zupt_sigma_m_s))
        if (not self.heading_known) and self.fix_ok[row]:
            matched = (self._matched_heading(kv, row) if opts.heading_reset_mode ==
                       "velocity_match" else None)
            self.heading_known = _heading_reset(kf, ins, kv, kd, self.fx[row], self.lever, opts,
                                                tv >= self.align_end, self.counts, tv, dtv,
                                                matched)
            C, v, r = self.state_at_validity(kv, dtv)
        mzs += self.cons.measurements(self, kv, row, C, v, r, w, tv < self.align_end)
        mzs += self.coupling.measurements(self, EpochState(tv, int(row), C, v, r, w,
                                                           self.lever))
        return mzs

    def _matched_heading(self, kv: int, row: int):
        """The velocity-matching heading (yaw, sigma) over the fixes of the last
        heading_match_window_s (after the alignment), or None while it is not yet sharp."""
        opts, tv = self.opts, self.tv_all[row]
        t0 = max(tv - opts.heading_match_window_s, self.align_end)
        rows = np.flatnonzero(self.fix_ok[:row + 1] & (self.tv_all[:row + 1] >= t0))
        half = getattr(self.coupling, "vel_half_window", np.zeros(0))
        tf = self.tv_all[rows] - (half[rows] if len(half) else 0.0)  # the velocity's time
        k = np.searchsorted(self.t, tf, side="right") - 1
        rows, k = rows[k >= self.fp.k_epoch[0]], k[k >= self.fp.k_epoch[0]]
        if len(rows) < 4:
            return None
        from harness.nav.alignment import velocity_match_heading

        lat, lon, _ = frames.ecef_to_lla(self.ins.r_out[kv])
        C_en = frames.C_en(lat, lon)
        var = self.cons.vel_var
        s_v = 0.1 if var is None else float(np.sqrt(np.median(var[rows, :2])))
        m = velocity_match_heading(C_en.T @ self.ins.C_out[k[0]], self.ins.dth_c,
                                   self.ins.dv_c, k, self.fx[rows, 3:6], s_v, k_end=kv)
        if m is None or m.sigma_rad > opts.heading_match_max_sigma_rad:
            return None
        return frames.dcm_to_euler(m.C_nb_end)[2], m.sigma_rad

    def update(self, mzs, Phi_b, tv, td) -> None:
        """Gate and apply each set; a run of fully rejected epochs of a kind opens its block."""
        Pinv_b = _inv(Phi_b)
        counts, runs = self.counts, self.runs
        for mz in mzs:
            mz_used = self.adapt.scale(mz) if self.adapt else mz
            for kind, ok, worst in integrity.apply(self.kf, mz_used, Pinv_b, self.gates, tv,
                                                   td, self.fp.innovations, counts):
                if ok and kind in self.coupling.fix_kinds:
                    counts["fixes_used"] += 1
                runs[kind] = 0 if ok else runs.get(kind, 0) + 1
                if runs[kind] == self.opts.max_rejected_run and kind not in cons.KINDS:
                    counts["rejected_runs"].append({"t_s": float(tv), "kind": kind,
                                                    "innovation": float(worst)})
                    integrity.inflate(self.kf, self.lay, kind, worst)
                    self.fp.innovations.mark_inflated(kind)
                    runs[kind] = 0
            if self.adapt:
                self.adapt.observe(mz, self.fp.innovations, tv)

    def close_epoch(self, j, kd) -> None:
        """Store the posterior, feed the corrections back, reset."""
        kf, fp, ins = self.kf, self.fp, self.ins
        _check_pd(kf, self.counts)
        fp.x_post[j], fp.P_post[j] = kf.x[:, 0], kf.P
        _feedback(kf, ins, self.lay)
        fp.bias[j] = np.concatenate([ins.ba, ins.bg, ins.sa, ins.sg])
        fp.t_epoch[j], fp.k_epoch[j] = self.t[kd], kd
        self.k_prev = kd
        self.coupling.after_epoch(self, j)


def forward(scheme: str | Coupling, imu: pd.DataFrame, sensors, aircraft, start,
            opts: FilterOptions, gravity: str = "jsbsim") -> FilterPass:
    """The forward filter pass of a coupling scheme (a registered name or a Coupling) from
    ``start`` = (k0, C_eb, v_e, r_e, InitialUncertainty, heading_known)."""
    p = _Pass(scheme, imu, sensors, aircraft, start, opts, gravity)
    ep = p.epochs
    for j, (kv, kd, row, dtv) in enumerate(zip(ep.kv, ep.kd, ep.rows, ep.dt_valid), start=1):
        Phi_b = p.predict(j, kv, kd, row)
        mzs = p.measurements(kv, kd, row, float(dtv))
        if mzs:
            p.update(mzs, Phi_b, p.tv_all[row], p.t[kd])
        p.close_epoch(j, kd)
    p.ins.run_to(len(p.t) - 1)
    fp, counts = p.fp, p.counts
    counts["constraints"] = p.cons.counts
    fp.bias[0] = 0.0
    counts["rejected_frac"] = counts["rejected"] / max(1, counts["rejected"] + counts["accepted"])
    if p.adapt:
        counts["adaptive"] = p.adapt.summary()
    fp.info = counts
    return fp


@numba.njit(cache=True)
def _sums(a, b, i0, i1):
    sa, sb = np.zeros(3), np.zeros(3)
    for k in range(i0, i1):
        for j in range(3):
            sa[j] += a[k, j]
            sb[j] += b[k, j]
    return sa, sb


#: the legacy process-noise gain on independent per-interval misalignment / scale-factor
#: terms (fitted on the emulator's Monte Carlo); FilterOptions.unmodelled = "gain7"
LEGACY_DYNAMIC_GAIN = 7.0


def _dynamic_q(Q, ins, k_prev, kd, spec, opts: FilterOptions, state):
    """Process noise for the unmodelled IMU errors: ``opts.unmodelled`` "spec" (the bounds
    derived from the spec, error_model.UnmodelledTracker) or "gain7" (the legacy gain)."""
    if opts.unmodelled == "spec":
        return _dynamic_q_spec(Q, ins, k_prev, kd, spec, opts, state)
    if opts.unmodelled == "gain7":
        return _dynamic_q_gain(Q, ins, k_prev, kd, spec, opts, state)
    raise ValueError(f"FilterOptions.unmodelled = {opts.unmodelled!r}; allowed: 'spec', 'gain7'")


def _dynamic_q_spec(Q, ins, k_prev, kd, spec, opts: FilterOptions, tracker):
    """Process noise for the IMU errors the filter does not estimate and that follow the
    motion (scale factor in the 15-state filter, misalignment, g-sensitivity, vibration
    rectification): the bounds of ``error_model.UnmodelledTracker``, from the spec's
    1-sigma figures. ``tracker`` carries its state between epochs (None at first)."""
    if tracker is None:
        tracker = UnmodelledTracker(unmodelled_sigmas(spec, opts.scale_factors))
    if kd <= k_prev:  # no IMU sample in the interval: nothing moved
        return tracker
    dth, f_mean, f_var = interval_motion(ins.t, ins.dth_c, ins.dv_c, k_prev, kd)
    tracker.add_q(Q, ins.C_out[kd], dth, f_mean, f_var, ins.r_out[kd],
                  float(ins.t[kd] - ins.t[k_prev]))
    return tracker


def _dynamic_q_gain(Q, ins, k_prev, kd, spec, opts: FilterOptions, f_prev):
    """Process noise for the IMU errors the filter does not estimate: misalignment (and
    scale factor in the 15-state filter). Their effect grows with the rotation and with the
    change of specific force, not with time:
        attitude:  psi error M_g dtheta over the interval, dtheta the body rotation;
        accel:     residual bias change M_a df, df the change of the mean specific force;
    added as per-interval process noise with variance sigma^2 |.|^2 per axis (scale factor
    sigma_s on its own axis, misalignment sigma_m from the two others), times a gain that
    stands for the correlation of consecutive intervals (a turn entry is one rotation, not
    independent steps)."""
    g = LEGACY_DYNAMIC_GAIN
    s_g = 0.0 if opts.scale_factors else spec.gyro_scale_factor
    s_a = 0.0 if opts.scale_factors else spec.accel_scale_factor
    f = np.empty(3)
    _dynamic_q_kernel(Q, ins.t, ins.dth_c, ins.dv_c, ins.C_out[kd], k_prev, kd, g, s_g,
                      spec.gyro_misalignment_rad, s_a, spec.accel_misalignment_rad,
                      f_prev if f_prev is not None else f, f_prev is not None, f)
    return f


@numba.njit(cache=True)
def _dynamic_q_kernel(Q, t, dth_c, dv_c, C, k_prev, kd, g, s_g, m_g, s_a, m_a, f_prev,
                      have_prev, f_out):
    dth, dvs = _sums(dth_c, dv_c, k_prev + 1, kd + 1)
    T = t[kd] - t[k_prev]
    for j in range(3):
        f_out[j] = dvs[j] / T
    if g <= 0.0:
        return
    a2 = dth * dth
    q = s_g**2 * a2 + m_g**2 * (a2.sum() - a2)
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += C[i, k] * q[k] * C[j, k]
            Q[I_ATT + i, I_ATT + j] += g * acc
    if have_prev:
        df2 = (f_out - f_prev) ** 2
        tot = df2.sum()
        for i in range(3):
            Q[I_BA + i, I_BA + i] += g * (s_a**2 * df2[i] + m_a**2 * (tot - df2[i]))


def _feedback(kf, ins: SegmentIntegrator, lay: StateLayout) -> None:
    """Position, velocity, attitude and the IMU error estimates into the strapdown, those
    states reset to zero (lay.feedback_mask: the first lay.n_ins states); one numba call
    (kernels.feedback: C = Rot(-psi) C, v -= dv, r -= dr, biases += x)."""
    kernels.feedback(kf.x[:, 0], lay.n_ins, lay.scale_factors, ins.C, ins.v, ins.r, ins.ba,
                     ins.bg, ins.sa, ins.sg, ins.C_out, ins.v_out, ins.r_out, ins.k)


def _check_pd(kf, counts) -> None:
    """A covariance that stops being positive definite is counted and repaired."""
    kf.P = 0.5 * (kf.P + kf.P.T)
    # LAPACK's Cholesky (what np.linalg.cholesky calls) without numpy's per-call wrapping:
    # info > 0 = not positive definite (one call per epoch)
    if dpotrf(kf.P, lower=True, clean=False, overwrite_a=False)[1] != 0:
        counts["non_pd_events"] += 1
        w, V = np.linalg.eigh(kf.P)
        kf.P = (V * np.maximum(w, 1e-12)) @ V.T


def _heading_reset(kf, ins, kv, kd, fix, lever, opts, moving_allowed, counts, tv,
                   dtv: float = 0.0, matched=None) -> bool:
    """Classes that cannot gyrocompass: once the GNSS ground speed exceeds the threshold,
    reset heading to the track (no crab on the runway) or, heading_reset_mode
    "velocity_match", to ``matched`` = (yaw, sigma) (none yet: wait), and position and
    velocity to the fix (the wrong heading has spoilt them), with matching covariances."""
    vn, ve = fix[3], fix[4]
    speed = math.hypot(vn, ve)
    if not moving_allowed or speed < opts.heading_reset_speed_m_s:
        return False
    if opts.heading_reset_mode not in ("course", "velocity_match"):
        raise ValueError(f"FilterOptions.heading_reset_mode = {opts.heading_reset_mode!r}; "
                         "choose 'course' or 'velocity_match'")
    if opts.heading_reset_mode == "velocity_match" and matched is None:
        return False
    lat, lon, _ = frames.ecef_to_lla(ins.r)
    C_en = frames.C_en(lat, lon)
    roll, pitch, yaw = frames.dcm_to_euler(C_en.T @ ins.C_out[kv])
    yaw_new = math.atan2(ve, vn) if matched is None else float(matched[0])
    R = C_en @ frames.euler_to_dcm(0.0, 0.0, yaw_new - yaw) @ C_en.T
    ins.C_out[kv] = R @ ins.C_out[kv]
    C = R @ ins.C
    dt_lat = ins.t[kd] - ins.t[kv] - dtv  # from t_v (= t[kv] + dtv) to the update sample
    v_fix = frames.C_en(fix[0], fix[1]) @ np.asarray(fix[3:6], float)
    v = v_fix + (ins.v_out[kd] - ins.v_out[kv])
    r = frames.lla_to_ecef(fix[0], fix[1], fix[2]) - C @ lever + v_fix * dt_lat
    ins.set_state(C, v, r)
    ins.v_out[kv], ins.r_out[kv] = v_fix, r - v_fix * (dt_lat + dtv)
    lay = StateLayout  # the INS core's named blocks (class attributes)
    tilt = np.arange(lay.ATT.start, lay.ATT.start + 2)  # psi_N, psi_E
    yaw_i = lay.ATT.start + 2                           # psi_D
    M = np.eye(kf.P.shape[0])
    M[lay.ATT, lay.ATT] = C_en.T @ R  # psi_e -> psi_n, turned with the attitude by the yaw
    Pn = M @ kf.P @ M.T
    for i in (*range(lay.POS.start, lay.VEL.stop), yaw_i):
        Pn[i, :] = Pn[:, i] = 0.0
    Pn[lay.POS, lay.POS] = np.eye(3) * 5.0**2
    Pn[lay.VEL, lay.VEL] = np.eye(3) * 0.2**2
    Pn[yaw_i, yaw_i] = ((0.1 / speed) ** 2 + math.radians(2.0) ** 2 if matched is None else
                        float(matched[1]) ** 2)
    # the tilt learned while standing used the wrong heading (Earth rate removed in the
    # wrong direction): re-open it to the levelling accuracy, -b_h / g
    A = _levelling_tilt(C_en.T @ C)
    # what the filter knew of the tilt beside the bias relation (its covariance
    # conditioned on the accelerometer bias): the levelling's residual. Without it the
    # reset claims the cross-track specific-force error g psi_h + b_h known to ~1e-3 m/s^2;
    # on a take-off roll that error is confounded with the heading through the
    # along-track acceleration a (cross-track error rate: residual - a psi_D), and after
    # lift-off a falls to ~0.3 m/s^2, so an unclaimed residual maps into the heading with
    # gain 1/a (tests/nav/test_fine_alignment.py, tactical 3.7 -> 2.8 sigma)
    P_tt, P_tb, Pb = Pn[np.ix_(tilt, tilt)], Pn[tilt, lay.BA], Pn[lay.BA, lay.BA]
    resid = P_tt - P_tb @ np.linalg.solve(Pb, P_tb.T)
    if opts.heading_reset_tilt == "levelling":
        resid = np.zeros((2, 2))
    elif opts.heading_reset_tilt != "residual":
        raise ValueError(f"FilterOptions.heading_reset_tilt = {opts.heading_reset_tilt!r}; "
                         "choose 'residual' or 'levelling'")
    for i in tilt:
        Pn[i, :] = Pn[:, i] = 0.0
    Pn[np.ix_(tilt, tilt)] = (A @ Pb @ A.T)[:2, :2] + 0.5 * (resid + resid.T) + np.eye(2) * 1e-8
    Pn[tilt, lay.BA] = (A @ Pb)[:2]
    Pn[lay.BA, tilt] = Pn[tilt, lay.BA].T
    kf.P = M.T @ Pn @ M
    counts["heading_resets"].append({"t_s": float(tv), "from_deg": math.degrees(yaw),
                                     "to_deg": math.degrees(yaw_new)})
    if matched is not None:
        counts["heading_resets"][-1].update(source="velocity_match",
                                            sigma_deg=math.degrees(float(matched[1])))
    return True
