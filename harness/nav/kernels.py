"""numba kernels for the filters' per-epoch work and the NavSolution frames.

Scalar (per sample) versions of harness.frames' array functions, compiled: the filters call
them thousands of times on 3-vectors, where numpy's per-call overhead would dominate. Each
is tested against its harness.frames counterpart (tests/nav/test_kernels.py).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from harness import earth
from harness.frames import A_M, B_M, E2, F
from harness.nav.error_model import I_ATT, I_BA, I_BG, I_POS, I_SA, I_SG, I_VEL, _transition
from harness.nav.strapdown import _rotvec_dcm

W_IE = earth.OMEGA_IE_RAD_S


@numba.njit(cache=True)
def skew(v, out):
    out[0, 0], out[0, 1], out[0, 2] = 0.0, -v[2], v[1]
    out[1, 0], out[1, 1], out[1, 2] = v[2], 0.0, -v[0]
    out[2, 0], out[2, 1], out[2, 2] = -v[1], v[0], 0.0


@numba.njit(cache=True)
def c_ne(lat, lon, out):
    """frames.C_ne for one point."""
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    out[0, 0], out[0, 1], out[0, 2] = -sl * co, -sl * so, cl
    out[1, 0], out[1, 1], out[1, 2] = -so, co, 0.0
    out[2, 0], out[2, 1], out[2, 2] = -cl * co, -cl * so, -sl


@numba.njit(cache=True)
def ecef_to_lla_sc(x, y, z, n_iter=2):
    """frames.ecef_to_lla for one point (Bowring on the parametric latitude), also returning
    sin/cos of latitude and longitude. The iteration runs on sines and cosines (normalised
    pairs) instead of angles, so it needs no trigonometric calls; two iterations agree with
    frames' four to < 1e-13 rad and < 1 um below 50 km (tests/nav/test_kernels.py)."""
    p = np.hypot(x, y)
    if p > 0.0:
        so, co = y / p, x / p
    else:
        so, co = 0.0, 1.0
    ep2 = E2 / (1.0 - E2)
    # beta_0 from tan(beta) = z / ((1 - f) p)
    bs, bc = z, (1.0 - F) * p
    nb = np.hypot(bs, bc)
    sb, cb = bs / nb, bc / nb
    sl, cl = 0.0, 1.0
    for _ in range(n_iter):
        ls, lc = z + ep2 * B_M * sb**3, p - E2 * A_M * cb**3
        nl = np.hypot(ls, lc)
        sl, cl = ls / nl, lc / nl
        bs, bc = (1.0 - F) * sl, cl
        nb = np.hypot(bs, bc)
        sb, cb = bs / nb, bc / nb
    lat = np.arctan2(sl, cl)
    lon = np.arctan2(y, x)
    alt = p * cl + z * sl - A_M * np.sqrt(1.0 - E2 * sl * sl)
    return lat, lon, alt, sl, cl, so, co


@numba.njit(cache=True)
def ecef_to_lla(x, y, z, n_iter=2):
    """frames.ecef_to_lla for one point."""
    lat, lon, alt, _, _, _, _ = ecef_to_lla_sc(x, y, z, n_iter)
    return lat, lon, alt


@numba.njit(cache=True)
def lla_to_ecef(lat, lon, h, out):
    s, c = np.sin(lat), np.cos(lat)
    r_e = A_M / np.sqrt(1.0 - E2 * s * s)
    out[0] = (r_e + h) * c * np.cos(lon)
    out[1] = (r_e + h) * c * np.sin(lon)
    out[2] = ((1.0 - E2) * r_e + h) * s


@numba.njit(cache=True)
def _antenna(C, w_ib, lever, cl, cwl):
    """C l and C (w_eb x l), w_eb = w_ib - C^T w_ie."""
    w_eb = np.empty(3)
    for i in range(3):
        w_eb[i] = w_ib[i] - W_IE * C[2, i]
    wl = np.empty(3)
    wl[0] = w_eb[1] * lever[2] - w_eb[2] * lever[1]
    wl[1] = w_eb[2] * lever[0] - w_eb[0] * lever[2]
    wl[2] = w_eb[0] * lever[1] - w_eb[1] * lever[0]
    cl[:] = C @ lever
    cwl[:] = C @ wl


@numba.njit(cache=True)
def loose_rows(C, v, r, w_ib, lever, fix, gm, H, dz):
    """Loosely coupled dz (6,) and H (6, n) in NED (see harness.nav.measurements)."""
    cl, cwl = np.empty(3), np.empty(3)
    _antenna(C, w_ib, lever, cl, cwl)
    Cn = np.empty((3, 3))
    c_ne(fix[0], fix[1], Cn)
    zr = np.empty(3)
    lla_to_ecef(fix[0], fix[1], fix[2], zr)
    zv = Cn.T @ fix[3:6]
    S = np.empty((3, 3))
    H[:, :] = 0.0
    skew(cl, S)
    Hpa = -(Cn @ S)
    skew(cwl, S)
    Hva = -(Cn @ S)
    skew(lever, S)
    Hvg = -(Cn @ C @ S)
    # rows 0..2: position (n, e, d), rows 3..5: velocity
    for i in range(3):
        for j in range(3):
            H[i, I_POS + j] = Cn[i, j]
            H[3 + i, I_VEL + j] = Cn[i, j]
            H[i, I_ATT + j] = Hpa[i, j]
            H[3 + i, I_ATT + j] = Hva[i, j]
            H[3 + i, I_BG + j] = Hvg[i, j]
        if gm >= 0:
            H[i, gm + i] = -1.0
    dr = Cn @ (r + cl - zr)
    dv = Cn @ (v + cwl - zv)
    for i in range(3):
        dz[i] = dr[i]
        dz[3 + i] = dv[i]


@numba.njit(cache=True)
def tight_rows(C, v, r, w_ib, lever, pos, vel, corr_pr, corr_rr, pr, rr, clk, doppler,
               omega_gps, c_light, H, dz):
    """Tightly coupled rows: S pseudoranges then (if doppler) S range rates."""
    cl, cwl = np.empty(3), np.empty(3)
    _antenna(C, w_ib, lever, cl, cwl)
    r_a = r + cl
    v_a = v + cwl
    S1, S2, S3 = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    skew(cl, S1)
    skew(cwl, S2)
    skew(lever, S3)
    CS3 = C @ S3
    ns = pos.shape[0]
    H[:, :] = 0.0
    for s in range(ns):
        dx, dy, dzz = pos[s, 0] - r_a[0], pos[s, 1] - r_a[1], pos[s, 2] - r_a[2]
        rot = omega_gps * np.sqrt(dx * dx + dy * dy + dzz * dzz) / c_light
        cr, sr = np.cos(rot), np.sin(rot)
        px = cr * pos[s, 0] + sr * pos[s, 1]
        py = -sr * pos[s, 0] + cr * pos[s, 1]
        vx = cr * vel[s, 0] + sr * vel[s, 1]
        vy = -sr * vel[s, 0] + cr * vel[s, 1]
        d = np.array([px - r_a[0], py - r_a[1], pos[s, 2] - r_a[2]])
        rho = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        u = d / rho
        uS1 = u @ S1
        for j in range(3):
            H[s, I_POS + j] = -u[j]
            H[s, I_ATT + j] = uS1[j]
        H[s, clk] = -1.0
        dz[s] = rho + corr_pr[s] - pr[s]
        if doppler:
            uS2 = u @ S2
            uCS3 = u @ CS3
            for j in range(3):
                H[ns + s, I_VEL + j] = -u[j]
                H[ns + s, I_ATT + j] = uS2[j]
                H[ns + s, I_BG + j] = uCS3[j]
            H[ns + s, clk + 1] = -1.0
            rr_hat = (u[0] * (vx - v_a[0]) + u[1] * (vy - v_a[1])
                      + u[2] * (vel[s, 2] - v_a[2]))
            dz[ns + s] = rr_hat + corr_rr[s] - rr[s]


@numba.njit(cache=True)
def nav_rows(C_eb, r_e, v_e, w, wdot, f, lever_back, g0, out, C_nb_out):
    """Per sample: the CG point (lever_back = IMU -> CG), its geodetic position, NED
    velocity, C_nb, Euler angles and quaternion, and the load factors at the CG. out
    columns 0..12: lat, lon, alt, vn, ve, vd, roll, pitch, yaw, qw, qx, qy, qz; 22..24:
    nx, ny, nz (g) from f_cg = f + wdot x l + w x (w x l), l = lever_back.
    Written without temporaries (one pass, ~0.3 us per sample). C_nb_out (N, 3, 3) gets
    every sample's C_nb, or, with one row, is a scratch row (solution_frame: no 72 bytes a
    sample written for nothing)."""
    lx, ly, lz = lever_back[0], lever_back[1], lever_back[2]
    q = np.empty(4)
    for k in range(C_eb.shape[0]):
        # load factors at the CG
        w0, w1, w2 = w[k, 0], w[k, 1], w[k, 2]
        a0, a1, a2 = w1 * lz - w2 * ly, w2 * lx - w0 * lz, w0 * ly - w1 * lx  # w x l
        b0 = wdot[k, 1] * lz - wdot[k, 2] * ly + (w1 * a2 - w2 * a1)
        b1 = wdot[k, 2] * lx - wdot[k, 0] * lz + (w2 * a0 - w0 * a2)
        b2 = wdot[k, 0] * ly - wdot[k, 1] * lx + (w0 * a1 - w1 * a0)
        out[k, 22] = (f[k, 0] + b0) / g0
        out[k, 23] = (f[k, 1] + b1) / g0
        out[k, 24] = -(f[k, 2] + b2) / g0
        C = C_eb[k]
        # w_eb x l, then C l and C (w_eb x l)
        wx = w[k, 0] - W_IE * C[2, 0]
        wy = w[k, 1] - W_IE * C[2, 1]
        wz = w[k, 2] - W_IE * C[2, 2]
        ax, ay, az = wy * lz - wz * ly, wz * lx - wx * lz, wx * ly - wy * lx
        rx = r_e[k, 0] + C[0, 0] * lx + C[0, 1] * ly + C[0, 2] * lz
        ry = r_e[k, 1] + C[1, 0] * lx + C[1, 1] * ly + C[1, 2] * lz
        rz = r_e[k, 2] + C[2, 0] * lx + C[2, 1] * ly + C[2, 2] * lz
        vx = v_e[k, 0] + C[0, 0] * ax + C[0, 1] * ay + C[0, 2] * az
        vy = v_e[k, 1] + C[1, 0] * ax + C[1, 1] * ay + C[1, 2] * az
        vz = v_e[k, 2] + C[2, 0] * ax + C[2, 1] * ay + C[2, 2] * az
        lat, lon, alt, sl, cl, so, co = ecef_to_lla_sc(rx, ry, rz)
        n0, n1, n2 = -sl * co, -sl * so, cl      # rows of C_ne
        e0, e1 = -so, co
        d0, d1, d2 = -cl * co, -cl * so, -sl
        out[k, 0], out[k, 1], out[k, 2] = lat, lon, alt
        out[k, 3] = n0 * vx + n1 * vy + n2 * vz
        out[k, 4] = e0 * vx + e1 * vy
        out[k, 5] = d0 * vx + d1 * vy + d2 * vz
        Cb = C_nb_out[k if C_nb_out.shape[0] > 1 else 0]  # one row: scratch only
        for j in range(3):
            Cb[0, j] = n0 * C[0, j] + n1 * C[1, j] + n2 * C[2, j]
            Cb[1, j] = e0 * C[0, j] + e1 * C[1, j]
            Cb[2, j] = d0 * C[0, j] + d1 * C[1, j] + d2 * C[2, j]
        roll = np.arctan2(Cb[2, 1], Cb[2, 2])
        pitch = np.arctan2(-Cb[2, 0], np.hypot(Cb[2, 1], Cb[2, 2]))
        yaw = np.arctan2(Cb[1, 0], Cb[0, 0])
        if roll == -np.pi:  # (-pi, pi] like frames.wrap_pi
            roll = np.pi
        if yaw == -np.pi:
            yaw = np.pi
        out[k, 6], out[k, 7], out[k, 8] = roll, pitch, yaw
        # Shepperd: the largest of (1 + tr, 1 + 2 C00 - tr, ...)
        tr = Cb[0, 0] + Cb[1, 1] + Cb[2, 2]
        m = max(tr, Cb[0, 0], Cb[1, 1], Cb[2, 2])
        if m == tr:
            q[0], q[1], q[2], q[3] = 1 + tr, Cb[2, 1] - Cb[1, 2], Cb[0, 2] - Cb[2, 0], Cb[1, 0] - Cb[0, 1]
        elif m == Cb[0, 0]:
            q[0], q[1], q[2], q[3] = (Cb[2, 1] - Cb[1, 2], 1 + 2 * Cb[0, 0] - tr,
                                      Cb[0, 1] + Cb[1, 0], Cb[0, 2] + Cb[2, 0])
        elif m == Cb[1, 1]:
            q[0], q[1], q[2], q[3] = (Cb[0, 2] - Cb[2, 0], Cb[0, 1] + Cb[1, 0],
                                      1 + 2 * Cb[1, 1] - tr, Cb[1, 2] + Cb[2, 1])
        else:
            q[0], q[1], q[2], q[3] = (Cb[1, 0] - Cb[0, 1], Cb[0, 2] + Cb[2, 0],
                                      Cb[1, 2] + Cb[2, 1], 1 + 2 * Cb[2, 2] - tr)
        nq = np.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
        sgn = -1.0 if q[0] < 0.0 else 1.0
        for j in range(4):
            out[k, 9 + j] = sgn * q[j] / nq


@numba.njit(cache=True)
def at_epoch(mean, out):
    """free._at_epoch in one pass: out_k = xbar_k + 0.5 (xbar_k - xbar_{k-1}) for k >= 2,
    out_k = xbar_k for k < 2 (the same operations, so the same numbers)."""
    n = mean.shape[0]
    for k in range(min(n, 2)):
        for j in range(mean.shape[1]):
            out[k, j] = mean[k, j]
    for k in range(2, n):
        for j in range(mean.shape[1]):
            out[k, j] = mean[k, j] + 0.5 * (mean[k, j] - mean[k - 1, j])


@numba.njit(cache=True)
def gradient_rows(x, t, uniform, out):
    """numpy.gradient(x, t, axis=0) (edge_order 1) without its temporaries, operation for
    operation as numpy writes it: interior a x_{k-1} + b x_k + c x_{k+1} with
    a = -h2 / (h1 (h1 + h2)), b = (h2 - h1) / (h1 h2), c = h1 / (h2 (h1 + h2)), or
    (x_{k+1} - x_{k-1}) / (2 h) when ``uniform`` (numpy's test: every diff equals the
    first); one-sided first differences at both ends. Needs at least 2 rows."""
    n, m = x.shape
    h0 = t[1] - t[0]
    for k in range(1, n - 1):
        h1, h2 = t[k] - t[k - 1], t[k + 1] - t[k]
        if uniform:
            for j in range(m):
                out[k, j] = (x[k + 1, j] - x[k - 1, j]) / (2.0 * h0)
        else:
            a = -h2 / (h1 * (h1 + h2))
            b = (h2 - h1) / (h1 * h2)
            c = h1 / (h2 * (h1 + h2))
            for j in range(m):
                out[k, j] = a * x[k - 1, j] + b * x[k, j] + c * x[k + 1, j]
    hn = h0 if uniform else t[n - 1] - t[n - 2]
    for j in range(m):
        out[0, j] = (x[1, j] - x[0, j]) / h0
        out[n - 1, j] = (x[n - 1, j] - x[n - 2, j]) / hn


def gradient(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """numpy.gradient(x, t, axis=0) for (n, m) rows, n >= 2 (compiled, same numbers)."""
    x, t = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(t, dtype=float)
    d = np.diff(t)
    out = np.empty_like(x)
    gradient_rows(x, t, bool((d == d[0]).all()), out)
    return out


@numba.njit(cache=True)
def inv(A):
    return np.linalg.inv(A)


@numba.njit(cache=True)
def remove_errors(C_eb, v_e, r_e, err, C_out, v_out, r_out):
    """C = Rot(-psi) C_hat, v = v_hat - dv, r = r_hat - dr per sample (err: error states,
    the INS core's layout)."""
    R = np.empty((3, 3))
    phi = np.empty(3)
    for k in range(C_eb.shape[0]):
        for j in range(3):
            phi[j] = -err[k, I_ATT + j]
            v_out[k, j] = v_e[k, j] - err[k, I_VEL + j]
            r_out[k, j] = r_e[k, j] - err[k, I_POS + j]
        _rotvec_dcm(phi, R)
        for i in range(3):
            for j in range(3):
                C_out[k, i, j] = (R[i, 0] * C_eb[k, 0, j] + R[i, 1] * C_eb[k, 1, j]
                                  + R[i, 2] * C_eb[k, 2, j])


@numba.njit(cache=True)
def interpolate_corrections(t, k_epoch, post, pre_next, out):
    """out[i] = (1 - a) post[j] + a pre_next[j] for k_j <= i < k_{j+1}, a the time fraction;
    before the first epoch post[0], after the last post[-1]."""
    J = k_epoch.shape[0]
    for i in range(0, k_epoch[0]):
        out[i] = post[0]
    for j in range(J - 1):
        a0, b0 = k_epoch[j], k_epoch[j + 1]
        T = t[b0] - t[a0]
        for i in range(a0, b0):
            al = (t[i] - t[a0]) / T
            for c in range(post.shape[1]):
                out[i, c] = (1.0 - al) * post[j, c] + al * pre_next[j, c]
    for i in range(k_epoch[J - 1], t.shape[0]):
        out[i] = post[J - 1]


# ------------------------------------------------------------------ Kalman filter steps
# filterpy's KalmanFilter.predict / update (Joseph form) without its per-call bookkeeping
# (argument checks, deepcopy of z, the x_prior / P_post copies the filters never read):
# the same products in the same order (numba's np.dot calls the same BLAS dgemm / dgemv as
# numpy, and the inverse of S stays numpy's), so the numbers are bit-identical with
# filterpy's (tests/nav/test_kernels.py, tests/nav/test_reference_outputs.py).
#     predict:  x = Phi x,  P = Phi P Phi^T + Q
#     update:   y = z - H x,  S = H (P H^T) + R,  K = P H^T S^-1,  x = x + K y,
#               P = (I - K H) P (I - K H)^T + K R K^T      (Joseph form; Bucy & Joseph 1968)
@numba.njit(cache=True)
def _kf_predict(x, P, F, Q):
    return np.dot(F, x), np.dot(np.dot(F, P), F.T) + Q


@numba.njit(cache=True)
def _kf_innovation_cov(P, H, R):
    PHT = np.dot(P, H.T)
    return PHT, np.dot(H, PHT) + R


@numba.njit(cache=True)
def _kf_correct(x, P, z, H, R, PHT, SI):
    y = z - np.dot(H, x)
    K = np.dot(PHT, SI)
    x_new = x + np.dot(K, y)
    I_KH = np.eye(P.shape[0]) - np.dot(K, H)
    return x_new, np.dot(np.dot(I_KH, P), I_KH.T) + np.dot(np.dot(K, R), K.T)


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def kf_predict(kf, F, Q) -> None:
    """filterpy ``kf.predict(F=F, Q=Q)`` (alpha = 1, no control input), in place on kf.x,
    kf.P."""
    kf.x, kf.P = _kf_predict(_c(kf.x), _c(kf.P), _c(F), _c(Q))


def kf_update(kf, z, R, H) -> None:
    """filterpy ``kf.update(z, R=R, H=H)`` with z (m, 1), R (m, m), H (m, n): x and P."""
    x, P, z, R, H = _c(kf.x), _c(kf.P), _c(z), _c(R), _c(H)
    PHT, S = _kf_innovation_cov(P, H, R)
    kf.x, kf.P = _kf_correct(x, P, z, H, R, PHT, _inv_numpy(S))


def _inv_numpy(S: np.ndarray) -> np.ndarray:
    """numpy's inverse (what filterpy calls: LAPACK gesv on the identity), through its
    gufunc without np.linalg.inv's per-call error-state context; a result that is not
    finite (S singular) goes through np.linalg.inv so that it raises LinAlgError as before."""
    if _UMATH_INV is not None:
        SI = _UMATH_INV(S, signature="d->d")
        if math.isfinite(SI.sum()):
            return SI
    return np.linalg.inv(S)


try:  # numpy's private gufunc behind np.linalg.inv (the same routine); public call if absent
    from numpy.linalg import _umath_linalg
    _UMATH_INV = _umath_linalg.inv
except (ImportError, AttributeError):  # pragma: no cover
    _UMATH_INV = None


# ------------------------------------------------------------------ transition + process noise
@numba.njit(cache=True)
def _phi_q(C_out, r_out, dth_c, dv_c, dt, k_prev, kv, kd, sub, n, mu, sa, sg, gmi, gm_tau,
           clk, qc, T):
    Phi_a, Phi_b = np.empty((n, n)), np.empty((n, n))
    _transition(C_out, r_out, dth_c, dv_c, dt, k_prev, kv, sub, n, mu, sa, sg, gmi, gm_tau,
                clk, Phi_a)
    _transition(C_out, r_out, dth_c, dv_c, dt, kv, kd, sub, n, mu, sa, sg, gmi, gm_tau, clk,
                Phi_b)
    Phi = np.dot(Phi_b, Phi_a)
    qd = 0.5 * (np.dot(np.dot(Phi, qc), Phi.T) + qc) * T
    return Phi, 0.5 * (qd + qd.T), Phi_b


def predict_phi_q(em, ins, k_prev: int, kv: int, kd: int, T: float):
    """ErrorModel.transition over (k_prev, kv] and (kv, kd], their product Phi and
    ErrorModel.process_noise(Phi, T) in one compiled call, for a layout without per-PRN
    states (em.lay.mp < 0: Phi is the core block, no start scaling): the same operations
    (np.dot is numpy's matmul, the same BLAS dgemm), so the same numbers. The strapdown must
    have run to kd. Returns (Phi, Q, Phi_b)."""
    lay = em.lay
    return _phi_q(ins.C_out, ins.r_out, ins.dth_c, ins.dv_c, ins.dt, k_prev, kv, kd, em.sub,
                  lay.n_core, em.mu, lay.sa, lay.sg, lay.gnss_gm, em.noise.gm_tau_s, lay.clock,
                  em._qc, T)


# ------------------------------------------------------------------ measurement integrity
@numba.njit(cache=True)
def innovation(Hm, Phi_b_inv, dz, x, P, R):
    """One measurement set referred to the delivery time (harness.nav.integrity.apply):
    H = H_v Phi_b^-1, y = dz - H x (predicted minus measured, after the prior),
    S = (H P) H^T + diag(R) and the innovation sigmas sqrt(S_ii)."""
    H = np.dot(Hm, Phi_b_inv)
    y = dz - np.dot(H, x)
    S = np.dot(np.dot(H, P), H.T)
    sd = np.empty(y.shape[0])
    for i in range(y.shape[0]):
        S[i, i] += R[i]
        sd[i] = np.sqrt(S[i, i])
    return H, y, S, sd


@numba.njit(cache=True)
def gate_weights(y, S, block3, soft1, soft3, hard1, hard3, robust, keep, w):
    """harness.nav.integrity's gate and Huber weights in one pass (see its docstring): keep
    (accepted) and w (0 rejected, 1 full weight, sqrt(g_soft / d^2) down-weighted) per row;
    d^2 the NIS of each NED 3-block (``block3``) or y_i^2 / S_ii. Returns (accepted rows,
    rows at full weight)."""
    n = y.shape[0]
    g_keep1, g_keep3 = (hard1, hard3) if robust else (soft1, soft3)
    for a in range(0, n, 3 if block3 else 1):
        if block3:
            d2 = y[a:a + 3] @ np.linalg.solve(S[a:a + 3, a:a + 3], y[a:a + 3])
            ok, soft = d2 <= g_keep3, d2 <= soft3
            gs, rows = soft3, 3
        else:
            yy = y[a] * y[a]
            ok, soft = yy <= g_keep1 * S[a, a], yy <= soft1 * S[a, a]
            d2, gs, rows = yy / S[a, a], soft1, 1
        wa = 1.0 if ok else 0.0
        if robust and ok and not soft:
            wa = np.sqrt(gs / d2)
        for i in range(a, a + rows):
            keep[i] = ok
            w[i] = wa
    nacc, nunit = 0, 0
    for i in range(n):
        nacc += keep[i]
        nunit += w[i] == 1.0
    return nacc, nunit


# ------------------------------------------------------------------ closed-loop feedback
@numba.njit(cache=True)
def feedback(x, n_ins, scale, C, v, r, ba, bg, sa, sg, C_out, v_out, r_out, k):
    """Closed-loop feedback of the error state x (harness.nav.filter._feedback), in place:
        C = Rot(-psi) C,  v = v - dv,  r = r - dr  (also stored as sample k's output),
        b_a += x_ba, b_g += x_bg (and the scale factors), then x[:n_ins] = 0."""
    R = np.empty((3, 3))
    phi = np.empty(3)
    for j in range(3):
        phi[j] = -x[I_ATT + j]
    _rotvec_dcm(phi, R)
    C[:, :] = np.dot(R, C)
    for j in range(3):
        v[j] = v[j] - x[I_VEL + j]
        r[j] = r[j] - x[I_POS + j]
        ba[j] += x[I_BA + j]
        bg[j] += x[I_BG + j]
        if scale:
            sa[j] += x[I_SA + j]
            sg[j] += x[I_SG + j]
    C_out[k] = C
    v_out[k] = v
    r_out[k] = r
    for i in range(n_ins):
        x[i] = 0.0

