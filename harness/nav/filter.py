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
from scipy.stats import chi2

from harness import conventions as c
from harness import frames
from harness.nav import measurements as meas
from harness.nav.error_model import ErrorModel, NoiseModel, StateLayout, imu_noise, layout
from harness.nav.kernels import inv as _inv
from harness.nav.strapdown import SegmentIntegrator, _rotvec_dcm
from harness.sensors.imu import gm_adev_peak_ratio
from harness.sensors.propagation import airborne_multipath_sigma_m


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


@dataclass(frozen=True)
class FilterOptions:
    scale_factors: bool = False      # 21 IMU states instead of 15
    cov_rate_hz: float = 10.0        # covariance sub-step rate
    gate_prob: float = 0.999         # chi-square gate (1 - false-alarm probability)
    max_rejected_run: int = 10       # epochs in a row with every measurement rejected
    init_sigma: InitialUncertainty = InitialUncertainty()
    draw_init_errors: bool = True    # init "truth": draw the errors from init_sigma
    zupt_sigma_m_s: float = 0.02
    align_s: float = 0.0             # init "ground": stationary time from the start
    coarse_align_s: float = 60.0     # ... of which coarse alignment (the rest: ZUPT + GNSS)
    settle_s: float = 10.0           # ... skipping the first seconds (the aircraft settling
    #                                  on its gear after the simulation starts)
    use_doppler: bool = True
    heading_reset_sigma_rad: float = math.radians(5.0)
    heading_reset_speed_m_s: float = 5.0
    unmodelled_accel_m_s2: float = 0.0  # extra white specific-force noise (m/s^2/sqrt(Hz))
    unmodelled_gyro_rad_s: float = 0.0
    dynamic_noise_gain: float = 7.0  # misalignment (and scale-factor) noise, see _dynamic_q
    antenna_b_m: tuple[float, float, float] | None = None  # the filter's belief (default:
    #                                  the aircraft file's antenna), CG-referenced body axes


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


def _levelling_tilt(C_nb) -> np.ndarray:
    """The NED tilt error a stationary levelling leaves for body accelerometer bias b:
    psi_N = -b_E / g, psi_E = b_N / g (dv/dt = 0 at its end), i.e. psi_n = A b."""
    A = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]) / 9.80665
    return A @ C_nb


def _p0(lay: StateLayout, C_en, unc: InitialUncertainty, spec, gm_sigma) -> np.ndarray:
    P = np.zeros((lay.n, lay.n))
    P[0:3, 0:3] = np.eye(3) * unc.pos_m**2
    P[3:6, 3:6] = np.eye(3) * unc.vel_m_s**2
    P[6:9, 6:9] = C_en @ np.diag([unc.tilt_rad**2, unc.tilt_rad**2, unc.heading_rad**2]) @ C_en.T
    peak = gm_adev_peak_ratio()  # GM sigma = bias-instability floor / peak ratio
    P[9:12, 9:12] = np.eye(3) * (spec.accel_bias_m_s2**2 + (spec.accel_bias_instability_m_s2 / peak)**2)
    P[12:15, 12:15] = np.eye(3) * (spec.gyro_bias_rad_s**2 + (spec.gyro_bias_instability_rad_s / peak)**2)
    if unc.levelled_C_nb is not None:
        A = C_en @ _levelling_tilt(np.asarray(unc.levelled_C_nb))
        Pb = P[9:12, 9:12]
        P[6:9, 6:9] = A @ Pb @ A.T + C_en @ np.diag([unc.tilt_rad**2 * 1e-2] * 2 + [
            unc.heading_rad**2]) @ C_en.T
        P[6:9, 9:12] = A @ Pb
        P[9:12, 6:9] = (A @ Pb).T
    if lay.scale_factors:
        P[15:18, 15:18] = np.eye(3) * max(spec.accel_scale_factor, 1e-9) ** 2
        P[18:21, 18:21] = np.eye(3) * max(spec.gyro_scale_factor, 1e-9) ** 2
    if lay.gnss_gm >= 0:
        P[lay.gnss_gm:lay.gnss_gm + 3, lay.gnss_gm:lay.gnss_gm + 3] = np.diag(np.square(gm_sigma))
    return P


def _fix_error_model(fixes, cfg) -> tuple[tuple[float, float, float], float]:
    """The correlated part of the fix error the filter models as a Gauss-Markov state: the
    receiver's reported correlated sigma (median over the fixes) and its time constant
    (multipath for least-squares fixes, the configured one for modelled fixes)."""
    ok = fixes["fix_type"].to_numpy() >= 3
    cols = ("sigma_corr_n_m", "sigma_corr_e_m", "sigma_corr_d_m")
    if not ok.any() or not all(col in fixes for col in cols):
        return (0.0, 0.0, 0.0), 1.0
    s = tuple(float(np.nanmedian(fixes[col].to_numpy()[ok])) for col in cols)
    tau = cfg.corr_time_s if cfg.fix_source == "model" else cfg.multipath_corr_time_s
    return s, tau


def _noise(spec, gnss_cfg, opts: FilterOptions, gm_sigma, gm_tau) -> NoiseModel:
    from harness.sensors import clock

    vrw, arw, q_ba, q_bg = imu_noise(spec, opts.unmodelled_accel_m_s2, opts.unmodelled_gyro_rad_s)
    s_f, s_g = clock.oscillator(gnss_cfg.oscillator).psd_m2()
    return NoiseModel(vrw, arw, q_ba, q_bg, tuple(gm_sigma), gm_tau, s_f, s_g)


def _tight_epochs(raw: pd.DataFrame) -> dict:
    """gnss_raw grouped by epoch: {t_v: dict of arrays}."""
    if raw is None or raw.empty:
        return {}
    t = raw["t_s"].to_numpy()
    cols = {"pos": raw[["sat_x_m", "sat_y_m", "sat_z_m"]].to_numpy(),
            "vel": raw[["sat_vx_m_s", "sat_vy_m_s", "sat_vz_m_s"]].to_numpy(),
            "pr": raw["pseudorange_m"].to_numpy(), "rr": raw["range_rate_m_s"].to_numpy(),
            "sat_clock": raw["sat_clock_m"].to_numpy(),
            "sat_clock_drift": raw["sat_clock_drift_m_s"].to_numpy(),
            "iono": raw["iono_m"].to_numpy(), "tropo": raw["tropo_m"].to_numpy(),
            "sigma_pr": raw["sigma_pr_m"].to_numpy(), "sigma_rr": raw["sigma_rr_m_s"].to_numpy(),
            "elevation": raw["elevation_rad"].to_numpy(), "prn": raw["prn"].to_numpy()}
    edges = np.flatnonzero(np.diff(t)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(t)]])
    labels = np.array([f"G{int(p):02d}" for p in range(0, 64)])[cols["prn"].astype(int) % 64]
    return {float(t[a]): {**{k: v[a:b] for k, v in cols.items()},
                          "channels": list(labels[a:b])} for a, b in zip(starts, ends)}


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
        self.scheme, self.opts = scheme, opts
        self.spec, self.cfg = sensors.imu_spec, sensors.gnss_config
        fixes = sensors.gnss
        gm_sigma, gm_tau = _fix_error_model(fixes, self.cfg)
        self.lay = lay = layout(scheme, opts.scale_factors, self.cfg.multipath
                                if scheme == "tight" else max(gm_sigma) > 0.0)
        k0, C0, v0, r0, unc, self.heading_known = start
        lat0, lon0, _ = frames.ecef_to_lla(np.asarray(r0, float))
        P0 = _p0(lay, frames.C_en(lat0, lon0), unc, self.spec, gm_sigma)
        self.t = t = imu.index.to_numpy(dtype=float)
        self.ins = SegmentIntegrator(t, c.vec(imu, c.DTHETA_COLS), c.vec(imu, c.DV_COLS), C0,
                                     v0, r0, gravity)
        self.ins.k = k0
        self.ins.C_out[k0], self.ins.v_out[k0], self.ins.r_out[k0] = C0, v0, r0
        # covariance sub-steps counted in samples (each sub-step's F uses its own dt, so a
        # non-uniform IMU clock only makes the sub-steps unequal, never wrong)
        self.em = ErrorModel(lay, _noise(self.spec, self.cfg, opts, gm_sigma, gm_tau), gravity,
                             max(1, int(round(1.0 / np.median(np.diff(t)) / opts.cov_rate_hz))))
        if lay.mp >= 0:
            self.em.mp_tau_s = self.cfg.multipath_corr_time_s
            sig_low = float(airborne_multipath_sigma_m(np.radians(10.0)))
            self.em.mp_sigma[:] = sig_low
            P0[lay.mp:, lay.mp:] = np.eye(lay.N_MP) * sig_low**2
        antenna = aircraft.gnss_antenna_b_m if opts.antenna_b_m is None else opts.antenna_b_m
        self.lever = np.asarray(antenna, float) - np.asarray(aircraft.imu_lever_arm_b_m, float)
        self.epochs = _Epochs(t, fixes, k0)
        self.fx = fixes[list(c.POSITION_COLS + c.VELOCITY_COLS)].to_numpy(dtype=float)
        self.fix_ok = (fixes["fix_type"].to_numpy() >= 3) & np.all(np.isfinite(self.fx), axis=1)
        self.tv_all = fixes.index.to_numpy(dtype=float)
        self.raw = _tight_epochs(sensors.gnss_raw) if scheme == "tight" else {}
        self.sig_fix = self._fix_sigmas(fixes)
        self.kf = KalmanFilter(dim_x=lay.n, dim_z=1)
        self.kf.x = np.zeros((lay.n, 1))
        self.kf.P = P0.copy()
        J, n = len(self.epochs.kv) + 1, lay.n
        self.fp = fp = FilterPass(lay, np.empty(J), np.empty(J, np.int64), np.zeros((J, n)),
                                  np.empty((J, n, n)), np.zeros((J, n)), np.empty((J, n, n)),
                                  np.empty((J, n, n)), np.zeros((J, 12)), self.ins)
        fp.t_epoch[0], fp.k_epoch[0] = t[k0], k0
        fp.P_prior[0] = fp.P_post[0] = P0
        fp.Phi[0] = np.eye(n)
        self.gates = chi2.ppf(opts.gate_prob, 1), chi2.ppf(opts.gate_prob, 3)
        self.counts = {"epochs": J - 1, "fixes_used": 0, "rejected": 0, "accepted": 0,
                       "rejected_by_kind": {}, "heading_resets": [], "non_pd_events": 0,
                       "rejected_runs": [], "clock_initialised_s": None}
        self.runs: dict[str, int] = {}
        self.align_end = t[0] + opts.align_s if opts.align_s > 0 else -np.inf
        self.k_prev, self.f_prev = k0, None

    def _fix_sigmas(self, fixes) -> np.ndarray:
        """R of the loose fixes: the receiver's reported accuracy, less the correlated part
        the Gauss-Markov state carries."""
        sig = fixes[["sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_vn_m_s", "sigma_ve_m_s",
                     "sigma_vd_m_s"]].to_numpy(dtype=float).copy()
        if self.lay.gnss_gm >= 0:
            corr = fixes[["sigma_corr_n_m", "sigma_corr_e_m", "sigma_corr_d_m"]].to_numpy(float)
            sig[:, :3] = np.sqrt(np.maximum(sig[:, :3] ** 2 - corr**2, (0.3 * sig[:, :3]) ** 2))
        return sig

    def predict(self, j, kv, kd, row) -> np.ndarray:
        """Strapdown to t_v and t_d, Phi and Q over the interval, filterpy's predict;
        returns Phi(t_d, t_v) for the delayed-state measurement."""
        ins, em, lay = self.ins, self.em, self.lay
        if lay.mp >= 0 and self.tv_all[row] in self.raw:  # multipath sigma at the elevations
            sats = self.raw[self.tv_all[row]]
            em.mp_sigma[sats["prn"].astype(np.int64) - 1] = airborne_multipath_sigma_m(
                np.maximum(sats["elevation"], 0.0))
        ins.run_to(kv)
        Phi_a = em.transition(ins.C_out, ins.r_out, ins.dth_c, ins.dv_c, ins.dt, self.k_prev, kv)
        ins.run_to(kd)
        Phi_b = em.transition(ins.C_out, ins.r_out, ins.dth_c, ins.dv_c, ins.dt, kv, kd)
        Phi = Phi_b @ Phi_a
        Q = em.process_noise(Phi, self.t[kd] - self.t[self.k_prev])
        self.f_prev = _dynamic_q(Q, ins, self.k_prev, kd, self.spec, self.opts, self.f_prev)
        self.kf.predict(F=Phi, Q=Q)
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
            if ins.k > kv:
                v = v + (ins.v_out[kv + 1] - v) * (dtv / ins.dt[kv + 1])
        return C, v, r

    def measurements(self, kv, kd, row, dtv: float = 0.0) -> list:
        """The measurement sets of this epoch, formed with the INS state at t_v (and the
        in-motion heading reset / clock initialisation when due)."""
        ins, lay, kf, opts = self.ins, self.lay, self.kf, self.opts
        C, v, r = self.state_at_validity(kv, dtv)
        w = ins.dth_c[kv] / ins.dt[kv] if kv > 0 else ins.dth_raw[1] / ins.dt[1]
        tv = self.tv_all[row]
        mzs = []
        if tv < self.align_end:
            mzs.append(meas.zupt(lay, C, v, r, opts.zupt_sigma_m_s))
        if (not self.heading_known) and self.fix_ok[row]:
            self.heading_known = _heading_reset(kf, ins, kv, kd, self.fx[row], self.lever, opts,
                                                tv >= self.align_end, self.counts, tv, dtv)
            C, v, r = self.state_at_validity(kv, dtv)
        if self.scheme == "loose" and self.fix_ok[row]:
            mzs.append(meas.loose(lay, C, v, r, w, self.lever, self.fx[row], self.sig_fix[row]))
        elif self.scheme == "tight" and tv in self.raw:
            sats = self.raw[tv]
            if self.counts["clock_initialised_s"] is None:
                self._init_clock(meas.clock_guess(C, v, r, w, self.lever, sats), tv)
            mzs.append(meas.tight(lay, C, v, r, w, self.lever, sats, opts.use_doppler,
                                  self.cfg.multipath))
        return mzs

    def _init_clock(self, guess, tv) -> None:
        kf, i = self.kf, self.lay.clock
        kf.x[i, 0], kf.x[i + 1, 0] = guess
        kf.P[i:i + 2, :] = 0.0
        kf.P[:, i:i + 2] = 0.0
        kf.P[i, i], kf.P[i + 1, i + 1] = 30.0**2, 2.0**2
        self.counts["clock_initialised_s"] = tv

    def update(self, mzs, Phi_b, tv, td) -> None:
        """Gate and apply each set; a run of fully rejected epochs of a kind opens its block."""
        Pinv_b = _inv(Phi_b)
        counts, runs = self.counts, self.runs
        for mz in mzs:
            for kind, ok, worst in _update(self.kf, mz, Pinv_b, *self.gates, tv, td,
                                           self.fp.innovations, counts):
                if ok and kind in ("pos", "pr"):
                    counts["fixes_used"] += 1
                runs[kind] = 0 if ok else runs.get(kind, 0) + 1
                if runs[kind] == self.opts.max_rejected_run:
                    counts["rejected_runs"].append({"t_s": float(tv), "kind": kind,
                                                    "innovation": float(worst)})
                    _inflate(self.kf, kind, worst)
                    runs[kind] = 0

    def close_epoch(self, j, kd) -> None:
        """Store the posterior, feed the corrections back, reset."""
        kf, fp, ins = self.kf, self.fp, self.ins
        _check_pd(kf, self.counts)
        fp.x_post[j], fp.P_post[j] = kf.x[:, 0], kf.P
        _feedback(kf, ins, self.lay, self.lay.feedback_mask)
        fp.bias[j] = np.concatenate([ins.ba, ins.bg, ins.sa, ins.sg])
        fp.t_epoch[j], fp.k_epoch[j] = self.t[kd], kd
        self.k_prev = kd


def forward(scheme: str, imu: pd.DataFrame, sensors, aircraft, start, opts: FilterOptions,
            gravity: str = "jsbsim") -> FilterPass:
    """The forward filter pass from ``start`` = (k0, C_eb, v_e, r_e, InitialUncertainty,
    heading_known)."""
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
    fp.bias[0] = 0.0
    counts["rejected_frac"] = counts["rejected"] / max(1, counts["rejected"] + counts["accepted"])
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


def _dynamic_q(Q, ins, k_prev, kd, spec, opts: FilterOptions, f_prev):
    """Process noise for the IMU errors the filter does not estimate: misalignment (and
    scale factor in the 15-state filter). Their effect grows with the rotation and with the
    change of specific force, not with time:
        attitude:  psi error M_g dtheta over the interval, dtheta the body rotation;
        accel:     residual bias change M_a df, df the change of the mean specific force;
    added as per-interval process noise with variance sigma^2 |.|^2 per axis (scale factor
    sigma_s on its own axis, misalignment sigma_m from the two others), times a gain that
    stands for the correlation of consecutive intervals (a turn entry is one rotation, not
    independent steps)."""
    g = opts.dynamic_noise_gain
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
            Q[6 + i, 6 + j] += g * acc
    if have_prev:
        df2 = (f_out - f_prev) ** 2
        tot = df2.sum()
        for i in range(3):
            Q[9 + i, 9 + i] += g * (s_a**2 * df2[i] + m_a**2 * (tot - df2[i]))


@dataclass
class InnovationLog:
    """Per scalar measurement, appended per epoch as arrays (one DataFrame at the end)."""

    t_s: list = field(default_factory=list)
    t_update_s: list = field(default_factory=list)
    kind: list = field(default_factory=list)
    channel: list = field(default_factory=list)
    innovation: list = field(default_factory=list)
    sigma: list = field(default_factory=list)
    accepted: list = field(default_factory=list)

    def add(self, tv, td, mz, y, sd, keep):
        n = len(y)
        self.t_s.append(np.full(n, tv))
        self.t_update_s.append(np.full(n, td))
        self.kind += mz.kind
        self.channel += mz.channel
        self.innovation.append(-y)
        self.sigma.append(sd)
        self.accepted.append(keep)

    def frame(self) -> pd.DataFrame:
        from harness.nav.schemes import INNOVATION_COLS

        if not self.kind:
            return pd.DataFrame({k: [] for k in INNOVATION_COLS})
        innov, sig = np.concatenate(self.innovation), np.concatenate(self.sigma)
        return pd.DataFrame({
            "t_s": np.concatenate(self.t_s), "t_update_s": np.concatenate(self.t_update_s),
            "kind": pd.Categorical(self.kind), "channel": pd.Categorical(self.channel),
            "innovation": innov, "sigma": sig, "ratio": innov / sig,
            "accepted": np.concatenate(self.accepted)})[list(INNOVATION_COLS)]


@numba.njit(cache=True)
def _gate(y, S, block3, gate1, gate3, keep):
    """Chi-square gate: 3-vectors (NIS = y^T S^-1 y over each 3x3 block) or scalars."""
    n = y.shape[0]
    if block3:
        for a in range(0, n, 3):
            nis = y[a:a + 3] @ np.linalg.solve(S[a:a + 3, a:a + 3], y[a:a + 3])
            for i in range(3):
                keep[a + i] = nis <= gate3
    else:
        for i in range(n):
            keep[i] = y[i] * y[i] <= gate1 * S[i, i]


def _update(kf, mz: meas.Measurement, Phi_b_inv, gate1, gate3, tv, td, log: InnovationLog,
            counts):
    """Gate and apply one measurement set; returns [(kind, any accepted, largest |innov|)]
    per measurement kind in the set."""
    H = mz.H @ Phi_b_inv
    y = mz.dz - H @ kf.x[:, 0]            # predicted minus measured, after the prior
    S = H @ kf.P @ H.T
    S[np.diag_indices_from(S)] += mz.R
    sd = np.sqrt(np.diag(S))
    keep = np.empty(len(y), dtype=np.bool_)
    _gate(y, S, mz.kind[0] in ("pos", "vel", "zupt"), gate1, gate3, keep)
    log.add(tv, td, mz, y, sd, keep)
    nacc = int(keep.sum())
    counts["rejected"] += len(y) - nacc
    counts["accepted"] += nacc
    if nacc < len(y):
        rk = counts["rejected_by_kind"]
        for i in np.flatnonzero(~keep):
            rk[mz.kind[i]] = rk.get(mz.kind[i], 0) + 1
    # the kinds come in contiguous runs (pos, vel / pr, rr / zupt)
    out, i = [], 0
    while i < len(y):
        k = mz.kind[i]
        j = i
        while j < len(y) and mz.kind[j] == k:
            j += 1
        out.append((k, bool(keep[i:j].any()), float(np.max(np.abs(y[i:j])))))
        i = j
    if nacc:
        kf.dim_z = nacc
        if nacc == len(y):
            kf.update(mz.dz[:, None], R=np.diag(mz.R), H=H)
        else:
            kf.update(mz.dz[keep][:, None], R=np.diag(mz.R[keep]), H=H[keep])
    return out


def _feedback(kf, ins: SegmentIntegrator, lay: StateLayout, fb) -> None:
    x = kf.x[:, 0]
    R = np.empty((3, 3))
    _rotvec_dcm(-x[6:9], R)
    C = R @ ins.C
    ins.set_state(C, ins.v - x[3:6], ins.r - x[0:3])
    ins.ba += x[9:12]
    ins.bg += x[12:15]
    if lay.scale_factors:
        ins.sa += x[15:18]
        ins.sg += x[18:21]
    kf.x[fb, 0] = 0.0


def _check_pd(kf, counts) -> None:
    """A covariance that stops being positive definite is counted and repaired."""
    kf.P = 0.5 * (kf.P + kf.P.T)
    try:
        np.linalg.cholesky(kf.P)
    except np.linalg.LinAlgError:
        counts["non_pd_events"] += 1
        w, V = np.linalg.eigh(kf.P)
        kf.P = (V * np.maximum(w, 1e-12)) @ V.T


def _inflate(kf, kind: str, worst: float) -> None:
    """After ``max_rejected_run`` epochs in a row with every measurement of a kind rejected,
    the INS and GNSS disagree persistently: widen the matching block (position for pos /
    pr / zupt..., velocity for vel / rr) to the size of the disagreement, so that the next
    measurements are taken again (a reset to GNSS; the event is reported in metrics)."""
    i = 3 if kind in ("vel", "rr", "zupt") else 0
    s2 = max(worst**2, float(np.max(np.diag(kf.P)[i:i + 3])))
    kf.P[i:i + 3, :] = 0.0
    kf.P[:, i:i + 3] = 0.0
    kf.P[i:i + 3, i:i + 3] = np.eye(3) * s2


def _heading_reset(kf, ins, kv, kd, fix, lever, opts, moving_allowed, counts, tv,
                   dtv: float = 0.0) -> bool:
    """Classes that cannot gyrocompass: once the GNSS ground speed exceeds the threshold,
    reset heading to the track (no crab on the runway), and position and velocity to the
    fix (the wrong heading has spoilt them), with matching covariances."""
    vn, ve = fix[3], fix[4]
    speed = math.hypot(vn, ve)
    if not moving_allowed or speed < opts.heading_reset_speed_m_s:
        return False
    lat, lon, _ = frames.ecef_to_lla(ins.r)
    C_en = frames.C_en(lat, lon)
    roll, pitch, yaw = frames.dcm_to_euler(C_en.T @ ins.C_out[kv])
    yaw_new = math.atan2(ve, vn)
    R = C_en @ frames.euler_to_dcm(0.0, 0.0, yaw_new - yaw) @ C_en.T
    ins.C_out[kv] = R @ ins.C_out[kv]
    C = R @ ins.C
    dt_lat = ins.t[kd] - ins.t[kv] - dtv  # from t_v (= t[kv] + dtv) to the update sample
    v_fix = frames.C_en(fix[0], fix[1]) @ np.asarray(fix[3:6], float)
    v = v_fix + (ins.v_out[kd] - ins.v_out[kv])
    r = frames.lla_to_ecef(fix[0], fix[1], fix[2]) - C @ lever + v_fix * dt_lat
    ins.set_state(C, v, r)
    ins.v_out[kv], ins.r_out[kv] = v_fix, r - v_fix * (dt_lat + dtv)
    M = np.eye(kf.P.shape[0])
    M[6:9, 6:9] = C_en.T @ R  # psi_e -> psi_n, turned with the attitude by the yaw change
    Pn = M @ kf.P @ M.T
    for i in (0, 1, 2, 3, 4, 5, 8):
        Pn[i, :] = Pn[:, i] = 0.0
    Pn[0:3, 0:3] = np.eye(3) * 5.0**2
    Pn[3:6, 3:6] = np.eye(3) * 0.2**2
    Pn[8, 8] = (0.1 / speed) ** 2 + math.radians(2.0) ** 2
    # the tilt learned while standing used the wrong heading (Earth rate removed in the
    # wrong direction): re-open it to the levelling accuracy, -b_h / g
    A = _levelling_tilt(C_en.T @ C)
    for i in (6, 7):
        Pn[i, :] = Pn[:, i] = 0.0
    Pb = Pn[9:12, 9:12]
    Pn[6:8, 6:8] = (A @ Pb @ A.T)[:2, :2] + np.eye(2) * 1e-8
    Pn[6:8, 9:12] = (A @ Pb)[:2]
    Pn[9:12, 6:8] = Pn[6:8, 9:12].T
    kf.P = M.T @ Pn @ M
    counts["heading_resets"].append({"t_s": float(tv), "from_deg": math.degrees(yaw),
                                     "to_deg": math.degrees(yaw_new)})
    return True
