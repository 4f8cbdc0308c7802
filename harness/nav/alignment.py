"""Initial alignment: stationary levelling + gyrocompassing, and airborne GNSS start.

Stationary coarse alignment (Groves 2nd ed. 5.6.2; Titterton & Weston 10.2):
    roll  = atan2(-f_y, -f_z),  pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))   (mean f_ib_b)
    heading from the Earth rate seen in the levelled frame l:
        w_l = (W cos L cos psi, -W cos L sin psi, -W sin L)  ->  psi = atan2(-w_l_y, w_l_x)
The heading error is the east gyro error over the horizontal Earth rate:
    sigma_psi = sqrt(b_g^2 + s_run^2 + ARW^2 / T) / (W cos L)
with s_run the in-run part of the east gyro error averaged over the window T, from the
spec's own figures (``in_run_gyro_sigma``: the bias-instability processes, the rate random
walk and the g-sensitivity to gravity).
A class whose sigma_psi exceeds ``max_gyrocompass_sigma`` (default 2 deg) cannot
gyrocompass: the result says so and takes the heading from another source.

An airframe parked on its gear is not rigid: in turbulence it rocks by millidegrees, and
its mean tilt rate over the window reads as an east gyro error. ``rocking_rate`` measures
that rate from the drift of the gravity direction (the accelerometers) and
``coarse_align(rocking=True)`` widens the stated heading sigma by it; ``sway_velocity_sigma``
measures the velocity the IMU point really has, for the fine alignment's zero-velocity
update noise (docs/constraints.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from harness import conventions as c
from harness import earth, frames

MAX_GYROCOMPASS_SIGMA_RAD = math.radians(2.0)


@dataclass(frozen=True)
class Alignment:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_sigma_rad: float
    tilt_sigma_rad: float
    gyrocompassed: bool
    heading_source: str
    note: str


def expected_heading_sigma(gyro_bias_rad_s: float, arw_rad_s_rt_hz: float, lat_rad: float,
                           duration_s: float, in_run_rad_s: float = 0.0) -> float:
    """sigma_psi = sqrt(b^2 + s_run^2 + ARW^2 / T) / (W_ie cos L), rad (``in_run_rad_s``
    = s_run, the window mean's in-run gyro error, :func:`in_run_gyro_sigma`)."""
    w_h = earth.OMEGA_IE_RAD_S * math.cos(lat_rad)
    return math.sqrt(gyro_bias_rad_s**2 + in_run_rad_s**2
                     + arw_rad_s_rt_hz**2 / duration_s) / w_h


def gm_mean_variance_factor(duration_s: float, tau_s: float) -> float:
    """Var of the mean over T of a stationary Gauss-Markov process of unit variance and
    time constant tau: 2 (tau/T)^2 (T/tau - 1 + exp(-T/tau)) (the double integral of
    exp(-|t - t'| / tau) over [0, T]^2, divided by T^2). 1 for
    T << tau (a constant over the window), 2 tau / T for T >> tau (averaged down)."""
    u = duration_s / tau_s
    if u < 1e-6:  # series 1 - u/3 + u^2/12: avoids the cancellation
        return 1.0 - u / 3.0
    return 2.0 * (u - 1.0 + math.exp(-u)) / (u * u)


def in_run_gyro_sigma(spec, duration_s: float, lat_rad: float = math.radians(45.0)) -> float:
    """1-sigma per axis of the in-run gyro error averaged over a stationary window of
    ``duration_s`` (rad/s), from the spec's figures as the emulator parameterises them
    (``presets.bias_model``, ``imu.draw``):
      - the bias-instability processes, each GM(sigma_k, tau_k) stationary from the start:
        sigma_k^2 gm_mean_variance_factor(T, tau_k) (for the slow tau_k of the navigation
        grades ~sigma_k^2: the in-run bias is a second constant over a coarse window);
      - the rate random walk K starting at 0 at power-on: its mean over [0, T] has the
        variance K^2 T / 3;
      - the g-sensitivity G_g (elements N(0, sigma_G)) times the specific force at rest,
        |f| = g: each axis's error G_g[i, :] . f has the variance (sigma_G g)^2.
    Not included (below 1e-3 of the variance for every shipped class): the scale factor and
    misalignment on the Earth rate (sigma 50 ppm x 5e-5 rad/s ~ 3e-9 rad/s for the
    intermediate class) and the levelling error's leak of the vertical Earth rate
    (heading error (b_a / g) tan L, 3e-4 rad against the gyro term's 1e-2 rad)."""
    from harness.sensors.presets import bias_model

    bm = bias_model(spec, "gyro")
    var = sum(s * s * gm_mean_variance_factor(duration_s, tau) for s, tau in bm.components)
    var += bm.rrw**2 * duration_s / 3.0
    var += (spec.gyro_g_sensitivity_rad_s_per_m_s2 * earth.normal_gravity(lat_rad)) ** 2
    return math.sqrt(var)


def coarse_align(imu: pd.DataFrame, lat_rad: float, spec, external_heading_rad: float | None = None,
                 external_heading_sigma_rad: float = math.radians(5.0),
                 max_sigma_rad: float = MAX_GYROCOMPASS_SIGMA_RAD,
                 rocking: bool = False) -> Alignment:
    """Align from a stationary IMU record. ``spec`` is the class the filter believes
    (an ImuSpec: its gyro bias, ARW and accelerometer bias set the stated accuracy).
    ``rocking``: the record may come from an airframe that rocks on its gear; the stated
    heading sigma then also covers its mean tilt rate (``rocking_rate``)."""
    dt_total = float(imu.index[-1] - imu.index[0])
    if dt_total <= 0:
        raise ValueError("coarse_align needs a stationary record longer than one sample")
    f = c.vec(imu, c.DV_COLS)[1:].sum(axis=0) / dt_total
    w = c.vec(imu, c.DTHETA_COLS)[1:].sum(axis=0) / dt_total
    roll = math.atan2(-f[1], -f[2])
    pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
    C_nb_level = frames.euler_to_dcm(roll, pitch, 0.0)  # body -> levelled frame
    w_l = C_nb_level @ w
    psi_gc = math.atan2(-w_l[1], w_l[0])
    sigma = expected_heading_sigma(spec.gyro_bias_rad_s, spec.arw_rad_s_rt_hz, lat_rad, dt_total,
                                   in_run_gyro_sigma(spec, dt_total, lat_rad))
    if rocking:  # the east part of the body's own mean rotation reads as an east gyro error
        # psi = atan2(-w_y, w_x) with w_l = W cos L (cos psi, -sin psi, .) gives
        # d psi = -(sin psi dw_x + cos psi dw_y) / (W cos L) = -(east . dw_l) / (W cos L)
        w_r, s_r = rocking_rate(imu)
        e_east = C_nb_level.T @ np.array([math.sin(psi_gc), math.cos(psi_gc), 0.0])  # body axes
        w_h = earth.OMEGA_IE_RAD_S * math.cos(lat_rad)
        # heading error -w_E / (W cos L) (as for a gyro bias): its measured value and the
        # fit's uncertainty both go into the stated sigma (the heading is not corrected:
        # for a navigation-grade class the fit's noise exceeds the error it would remove)
        var_e = float(e_east @ w_r) ** 2 + float(e_east**2 @ s_r**2)
        sigma = math.sqrt(sigma**2 + var_e / w_h**2)
    tilt_sigma = spec.accel_bias_m_s2 / earth.normal_gravity(lat_rad)
    if sigma <= max_sigma_rad:
        return Alignment(roll, pitch, psi_gc, sigma, tilt_sigma, True, "gyrocompass",
                         f"gyrocompassed over {dt_total:.0f} s")
    if external_heading_rad is None:
        raise ValueError(
            f"IMU class {spec.name!r} cannot gyrocompass (expected heading error "
            f"{math.degrees(sigma):.1f} deg > {math.degrees(max_sigma_rad):.1f} deg); give a "
            "heading from another source (external_heading_rad)")
    return Alignment(roll, pitch, float(external_heading_rad), external_heading_sigma_rad,
                     tilt_sigma, False, "external",
                     f"cannot gyrocompass: expected heading error {math.degrees(sigma):.1f} deg")


@dataclass(frozen=True)
class AirborneInit:
    C_eb: np.ndarray
    v_e: np.ndarray
    r_e: np.ndarray
    pos_sigma_m: float
    vel_sigma_m_s: float
    yaw_sigma_rad: float
    tilt_sigma_rad: float


def airborne_init(fixes: pd.DataFrame, lever_b_m=(0.0, 0.0, 0.0),
                  crab_allowance_rad: float = math.radians(5.0)) -> AirborneInit:
    """Initialise in flight from the first valid GNSS fix: position and velocity from the
    fix, heading from the ground track, wings level. The stated uncertainty covers the
    crab angle (wind) and the bank/pitch of the moment (sigma 3 deg tilt)."""
    ok = fixes[fixes.fix_type >= 3]
    if ok.empty:
        raise ValueError("airborne_init: no valid GNSS fix in the record")
    fx = ok.iloc[0]
    vn, ve, vd = fx.vn_m_s, fx.ve_m_s, fx.vd_m_s
    if math.hypot(vn, ve) < 5.0:
        raise ValueError("airborne_init: ground speed below 5 m/s, the track gives no heading")
    yaw = math.atan2(ve, vn)
    gamma = math.atan2(-vd, math.hypot(vn, ve))
    C_en = frames.C_en(fx.lat_rad, fx.lon_rad)
    C_eb = C_en @ frames.euler_to_dcm(0.0, gamma, yaw)
    r_ant = frames.lla_to_ecef(fx.lat_rad, fx.lon_rad, fx.alt_m)
    r = r_ant - C_eb @ np.asarray(lever_b_m, dtype=float)
    v = C_en @ np.array([vn, ve, vd])
    pos_sigma = float(max(fx.sigma_n_m, fx.sigma_e_m, fx.sigma_d_m))
    vel_sigma = float(max(fx.sigma_vn_m_s, fx.sigma_ve_m_s, fx.sigma_vd_m_s))
    yaw_sigma = math.hypot(crab_allowance_rad, vel_sigma / math.hypot(vn, ve))
    return AirborneInit(C_eb, v, r, pos_sigma, vel_sigma, yaw_sigma, math.radians(3.0))


def rocking_rate(imu: pd.DataFrame, block_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The mean rotation rate of a "stationary" body relative to the level (an airframe
    rocking on its gear in turbulence), from the drift of the gravity direction the
    accelerometers see, and its 1-sigma per body axis.

    u_k = -f_k / |f_bar|, the down direction in body axes, from 1 s block means (they
    average an engine's vibration out); a straight-line fit u(t) = u0 + du t gives the
    drift. A body turning at w relative to the level frame sees du/dt = -w x u, so the
    part of w across the vertical is w = -u0 x du. Its sigma comes from the fit's residual
    scatter s_u: sigma(du) = s_u / sqrt(sum (t_k - t_bar)^2) (least squares), whatever
    the residual is made of (sensor noise, vibration, rocking). Blocks are shortened to
    give at least 10 on a short record."""
    t = imu.index.to_numpy(dtype=float)
    dv, dts = c.vec(imu, c.DV_COLS)[1:], np.diff(t)
    block_s = min(block_s, (t[-1] - t[0]) / 10.0)  # a short record: at least 10 blocks
    n = max(1, int(round(block_s / float(np.median(dts)))))
    k = len(dv) // n
    if k < 3:  # a few samples: no drift can be told from the noise
        return np.zeros(3), np.full(3, np.inf)
    fb = dv[:k * n].reshape(k, n, 3).sum(axis=1) / dts[:k * n].reshape(k, n).sum(axis=1)[:, None]
    tb = t[1:k * n + 1].reshape(k, n).mean(axis=1)
    u = -fb / np.linalg.norm(fb.mean(axis=0))
    A = np.stack([np.ones(k), tb - tb.mean()], axis=1)
    coef = np.linalg.lstsq(A, u, rcond=None)[0]
    resid = u - A @ coef
    s_du = resid.std(axis=0, ddof=2) / math.sqrt(float(np.sum((tb - tb.mean()) ** 2)))
    u0 = coef[0] / np.linalg.norm(coef[0])
    # sigma of -u0 x du per axis: |u0| = 1, cross mixes the two other axes
    s_w = np.sqrt(np.array([u0[1]**2 * s_du[2]**2 + u0[2]**2 * s_du[1]**2,
                            u0[0]**2 * s_du[2]**2 + u0[2]**2 * s_du[0]**2,
                            u0[0]**2 * s_du[1]**2 + u0[1]**2 * s_du[0]**2]))
    return -np.cross(u0, coef[1]), s_w


#: the residual motion a stationary update always allows (m/s): a parked vehicle's engine
#: and the float64 rounding of long integrations; far below any sway a sensor can measure
REST_VELOCITY_FLOOR_M_S = 1e-4


def sway_velocity_sigma(imu: pd.DataFrame, spec, window_s: float = 10.0) -> float:
    """1-sigma of the velocity the IMU point has while "stationary" (an airframe rocking
    and swaying on its gear, an engine's vibration), measured from the record itself, for
    the zero-velocity update's noise.

    Per window of T = ``window_s`` (non-overlapping), the velocity excursion is the
    integral of the specific force about its mean, levelled to first order with the
    integrated rate about its mean (theta(t) = int (w - w_bar) dt, f_l = f + theta x f_bar,
    so a tilt oscillation does not alias into velocity through gravity):
        dv(t) = int_0^t (f_l - f_l_bar) dt,  its variance about its mean s^2 (per axis).
    For the sensor's white noise alone dv is a Brownian bridge, whose variance about its
    mean averages VRW^2 T / 12 (E[B(t)^2] = VRW^2 t (T - t) / T averages VRW^2 T / 6, less
    the variance of the mean, VRW^2 T / 12). The sway is the excess:
        sigma_sway^2 = max_axis mean_windows(s^2) - VRW^2 T / 12.
    A record shorter than one window is one window (T its length).
    Returns sqrt(max(sigma_sway^2, 0) + REST_VELOCITY_FLOOR_M_S^2)."""
    t = imu.index.to_numpy(dtype=float)
    dv, dth = c.vec(imu, c.DV_COLS)[1:], c.vec(imu, c.DTHETA_COLS)[1:]
    dt = float(np.median(np.diff(t)))
    n = min(max(8, int(round(window_s / dt))), len(dv))  # a short record: one window
    k = len(dv) // n
    if n < 8:  # too short to see any motion: the floor alone
        return REST_VELOCITY_FLOOR_M_S
    s2 = np.zeros(3)
    for i in range(k):
        a, b = dv[i * n:(i + 1) * n], dth[i * n:(i + 1) * n]
        theta = np.cumsum(b - b.mean(axis=0), axis=0)
        a_l = a + np.cross(theta, a.mean(axis=0))  # dv increments levelled (first order)
        v = np.cumsum(a_l - a_l.mean(axis=0), axis=0)
        s2 += v.var(axis=0) / k
    excess = float(np.max(s2)) - spec.vrw_m_s2_rt_hz**2 * n * dt / 12.0
    return math.sqrt(max(excess, 0.0) + REST_VELOCITY_FLOOR_M_S**2)


@dataclass(frozen=True)
class VelocityMatchHeading:
    """In-motion heading from matching velocity changes (``velocity_match_heading``)."""

    correction_rad: float   # rotate the INS attitude about the local down axis by this
    sigma_rad: float        # 1-sigma of the correction
    fixes: int              # fixes in the window
    excitation_m_s: float   # RMS horizontal velocity change the fit saw
    C_nb_end: np.ndarray    # the re-integrated attitude at k_end, corrected by eps


def _heading_fit(A: np.ndarray, V: np.ndarray, tau: np.ndarray, sigma_v: float):
    """(eps, sigma) of the least squares in velocity_match_heading's docstring, or None if
    the rows do not determine the rotation (no horizontal specific force)."""
    n = len(A)
    X = np.zeros((2 * n, 6))
    X[0::2, 0], X[0::2, 1], X[0::2, 2], X[0::2, 4] = A[:, 0], -A[:, 1], tau, 1.0
    X[1::2, 0], X[1::2, 1], X[1::2, 3], X[1::2, 5] = A[:, 1], A[:, 0], tau, 1.0
    y = V.reshape(-1)
    XtX = X.T @ X
    if np.sum(A**2) <= 0.0 or np.linalg.cond(XtX) > 1e12:
        return None
    cov = np.linalg.inv(XtX)
    th = cov @ (X.T @ y)
    rss = float(np.sum((y - X @ th) ** 2))
    s2 = max(rss / max(2 * n - 6, 1), sigma_v**2)
    a, b = th[0], th[1]
    r2 = a * a + b * b
    if r2 <= 0.0:
        return None
    g = np.array([-b, a]) / r2  # d eps / d (a, b)
    return math.atan2(b, a), math.sqrt(s2 * float(g @ cov[:2, :2] @ g))


def velocity_match_heading(C_nb0, dth_b, dv_b, k_fix, v_fix_ned, sigma_v_m_s: float,
                           k_end: int | None = None) -> VelocityMatchHeading | None:
    """Heading from the velocity *changes*, for a body whose heading is not its course (a
    handheld logger: walk_0827 starts walking with the logger ~95 deg off the first course).

    The attitude C_nb is carried over the window from C_nb0 with the corrected gyro
    increments (C <- C R(dtheta); the Earth and transport rates, < 1e-4 rad/s, are
    negligible over seconds), and the specific force is integrated in that frame:
        A_k = sum_{samples in (k_0, k_k]} C_nb dv_b          (horizontal part)
    The fixes' velocities v_k equal v_0 + R_z(eps) A_k if the INS heading is off by -eps,
    plus the gravity the INS tilt error delta leaks into the horizontal: g x delta, constant
    over the window in the carried frame, so a velocity ramp d tau_k (tau_k the time since
    the first fix). The tilt term is first order, not second: 1 deg of tilt leaks 0.17 m/s^2,
    0.7 m/s over 4 s, as large as a walker's velocity changes (and the filter that has run
    without a heading has corrupted its tilt exactly so). Linear least squares in
    theta = (cos eps, sin eps, d, v_0) over the rows
        v_k = [[A_x, -A_y], [A_y, A_x]] (cos eps, sin eps) + d tau_k + v_0,
    eps = atan2(sin, cos). 1-sigma: each fix's error independent with the larger of the
    rows' residual scatter s (2n - 6 degrees of freedom) and the fixes' sigma:
    Cov theta = s^2 (X^T X)^-1, projected on the direction of eps. A straight-line
    acceleration (A_k along tau_k) leaves the heading unresolved and the sigma says so.
    ``k_fix``: the sample index of each fix (first = window start), ascending, samples
    uniform in time (tau in samples, scaled: d absorbs the scale); the attitude
    is carried on to ``k_end`` (default the last fix) and returned there, corrected by eps
    (``C_nb_end``). Returns None with fewer than 4 fixes."""
    k_fix = np.asarray(k_fix, dtype=np.int64)
    if len(k_fix) < 4:
        return None
    C = np.array(C_nb0, dtype=float)
    acc, A = np.zeros(3), np.zeros((len(k_fix), 2))
    R = np.empty((3, 3))
    from harness.nav.strapdown import _rotvec_dcm

    j, C_end = 1, C.copy()
    k_end = int(k_fix[-1]) if k_end is None else int(k_end)
    for k in range(int(k_fix[0]) + 1, max(int(k_fix[-1]), k_end) + 1):
        acc += C @ dv_b[k]
        _rotvec_dcm(np.ascontiguousarray(dth_b[k], dtype=float), R)
        C = C @ R
        if k == k_end:
            C_end = C.copy()
        while j < len(k_fix) and k_fix[j] == k:
            A[j] = acc[:2]
            j += 1
    tau = (k_fix - k_fix[0]).astype(float)
    fit = _heading_fit(A, np.asarray(v_fix_ned, float)[:, :2], tau / max(tau[-1], 1.0),
                       float(sigma_v_m_s))
    if fit is None:
        return None
    eps, sigma = fit
    ce, se = math.cos(eps), math.sin(eps)
    B = np.asarray(v_fix_ned, float)[:, :2] - np.asarray(v_fix_ned, float)[0, :2]
    Rz = np.array([[ce, -se, 0.0], [se, ce, 0.0], [0.0, 0.0, 1.0]])
    return VelocityMatchHeading(eps, sigma, len(k_fix),
                                float(np.sqrt(np.mean(np.sum(B[1:] ** 2, axis=1)))), Rz @ C_end)
