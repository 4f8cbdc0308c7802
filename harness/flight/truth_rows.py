"""The per-sample arithmetic of the Truth in one numba pass over the rows.

`build_truth` turns the recorded JSBSim rows into the Truth's columns. Written as whole-array
numpy expressions, an hour at 200 Hz (720,000 rows) made some sixty (N,3) and (N,3,3)
temporaries and a final column-by-column copy into the DataFrame: 4-11 s of CPU, a tenth of
the integrated flight and a third of the inverted one (issue 14's speed section). Here the
same formulas run row by row, writing every float column straight into the (columns, rows)
array the DataFrame then wraps without a copy.

The formulas are those of harness.frames and harness.earth (cited there), in the same order
of operations, but sin/cos/atan2 come from the C library instead of numpy's SIMD loops and
the 3x3 products are written out instead of BLAS, so the values agree with the numpy form
to rounding (tests/flight/test_truth_rows.py: relative 1e-15 on every column).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from harness import earth

# Constants of the formulas (harness.earth), passed to the kernels as floats.
_WGS = np.array([earth.A_M, earth.E2, earth.F, earth.B_M])
_JSB_GRAV = np.array([earth.JSBSIM_GM_FT3_S2 * earth._FT_TO_M**3, earth.JSBSIM_J2,
                      earth.JSBSIM_A_FT * earth._FT_TO_M])


@numba.njit(cache=True, inline="always")
def _gravitation(x, y, z, gm, j2, a):
    """earth.gravitation_j2_e for one position (point mass + J2, Groves eq 2.142)."""
    r = math.sqrt(x * x + y * y + z * z)
    ux, uy, uz = x / r, y / r, z / r
    s2 = uz ** 2
    c = 1.5 * j2 * (a / r) ** 2
    k = -gm / r ** 2
    f_xy = 1.0 + c * (1.0 - 5.0 * s2)
    f_z = 1.0 + c * (3.0 - 5.0 * s2)
    return k * f_xy * ux, k * f_xy * uy, k * f_z * uz


@numba.njit(cache=True)
def truth_rows(raw, ix, lever, wgs, grav, omega, g0, out, C_eb, r_imu, v_imu, grad_b):
    """Fill ``out`` (n_float_columns, N) with the Truth's float columns for the SI rows
    ``raw`` (N, n_props); ``ix`` the raw column of each input (see build_truth's
    ``_IX``). Also returns, per row, C_eb, the IMU point's ECEF position/velocity and the
    gravity gradient over the lever arm in b (the increments need them)."""
    a_m, e2, f, b_m = wgs[0], wgs[1], wgs[2], wgs[3]
    ep2 = e2 / (1.0 - e2)
    lx, ly, lz = lever[0], lever[1], lever[2]
    n = raw.shape[0]
    keep = C_eb.shape[0] == n
    for k in range(n):
        kc = k if keep else 0
        x, y, z = raw[k, ix[0]], raw[k, ix[1]], raw[k, ix[2]]
        vx, vy, vz = raw[k, ix[3]], raw[k, ix[4]], raw[k, ix[5]]
        # ecef_to_lla: Bowring's iteration on the reduced latitude (frames.ecef_to_lla)
        lon = math.atan2(y, x)
        p = math.hypot(x, y)
        beta = math.atan2(z, (1.0 - f) * p)
        lat = 0.0
        for _ in range(4):
            sb, cb = math.sin(beta), math.cos(beta)
            lat = math.atan2(z + ep2 * b_m * sb ** 3, p - e2 * a_m * cb ** 3)
            beta = math.atan2((1.0 - f) * math.sin(lat), math.cos(lat))
        s, c = math.sin(lat), math.cos(lat)
        alt = p * c + z * s - a_m * math.sqrt(1.0 - e2 * s ** 2)
        # C_ne (Groves eq 2.150) and v_n = C_ne v_e
        sl, cl, so, co = s, c, math.sin(lon), math.cos(lon)
        ne = ((-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl))
        vn = ne[0][0] * vx + ne[0][1] * vy + ne[0][2] * vz
        ve = ne[1][0] * vx + ne[1][1] * vy + ne[1][2] * vz
        vd = ne[2][0] * vx + ne[2][1] * vy + ne[2][2] * vz
        # C_nb from the 3-2-1 Euler angles (frames.euler_to_dcm), q_nb (euler_to_quat)
        rl, pt, yw = raw[k, ix[6]], raw[k, ix[7]], raw[k, ix[8]]
        sr, cr, st, ct, sp, cp = (math.sin(rl), math.cos(rl), math.sin(pt), math.cos(pt),
                                  math.sin(yw), math.cos(yw))
        nb = ((ct * cp, -cr * sp + sr * st * cp, sr * sp + cr * st * cp),
              (ct * sp, cr * cp + sr * st * sp, -sr * cp + cr * st * sp),
              (-st, sr * ct, cr * ct))
        hr, ht, hp = rl / 2, pt / 2, yw / 2
        sr2, cr2, st2, ct2, sp2, cp2 = (math.sin(hr), math.cos(hr), math.sin(ht), math.cos(ht),
                                        math.sin(hp), math.cos(hp))
        q0 = cr2 * ct2 * cp2 + sr2 * st2 * sp2
        q1 = sr2 * ct2 * cp2 - cr2 * st2 * sp2
        q2 = cr2 * st2 * cp2 + sr2 * ct2 * sp2
        q3 = cr2 * ct2 * sp2 - sr2 * st2 * cp2
        if q0 < 0.0:
            q0, q1, q2, q3 = -q0, -q1, -q2, -q3
        # C_eb = C_ne^T C_nb
        for i in range(3):
            for j in range(3):
                C_eb[kc, i, j] = ne[0][i] * nb[0][j] + ne[1][i] * nb[1][j] + ne[2][i] * nb[2][j]
        wx, wy, wz = raw[k, ix[9]], raw[k, ix[10]], raw[k, ix[11]]
        ax, ay, az = raw[k, ix[12]], raw[k, ix[13]], raw[k, ix[14]]
        m = raw[k, ix[18]]
        fx, fy, fz = raw[k, ix[15]] / m, raw[k, ix[16]] / m, raw[k, ix[17]] / m
        # rigid body at the IMU: wdot x l + w x (w x l)
        wlx, wly, wlz = wy * lz - wz * ly, wz * lx - wx * lz, wx * ly - wy * lx
        fix = fx + (ay * lz - az * ly) + (wy * wlz - wz * wly)
        fiy = fy + (az * lx - ax * lz) + (wz * wlx - wx * wlz)
        fiz = fz + (ax * ly - ay * lx) + (wx * wly - wy * wlx)
        # lever_arm_point: r = r_e + C_eb l, v = v_e + C_eb (w_eb x l), w_eb = w - C_be w_ie
        ex, ey, ez = (wx - omega * C_eb[kc, 2, 0], wy - omega * C_eb[kc, 2, 1],
                      wz - omega * C_eb[kc, 2, 2])
        xl = (ey * lz - ez * ly, ez * lx - ex * lz, ex * ly - ey * lx)
        for i in range(3):
            r_imu[kc, i] = (x, y, z)[i] + (C_eb[kc, i, 0] * lx + C_eb[kc, i, 1] * ly
                                          + C_eb[kc, i, 2] * lz)
            v_imu[kc, i] = (vx, vy, vz)[i] + (C_eb[kc, i, 0] * xl[0] + C_eb[kc, i, 1] * xl[1]
                                             + C_eb[kc, i, 2] * xl[2])
        # gravity gradient over the lever arm, resolved in b: C_be (gamma(r_cg) - gamma(r_imu))
        g1 = _gravitation(x, y, z, grav[0], grav[1], grav[2])
        g2 = _gravitation(r_imu[kc, 0], r_imu[kc, 1], r_imu[kc, 2], grav[0], grav[1], grav[2])
        dg = (g1[0] - g2[0], g1[1] - g2[1], g1[2] - g2[2])
        for i in range(3):
            grad_b[k, i] = C_eb[kc, 0, i] * dg[0] + C_eb[kc, 1, i] * dg[1] + C_eb[kc, 2, i] * dg[2]
        yaw = yw
        if not (-math.pi < yw <= math.pi):  # frames.wrap_pi
            yaw = math.pi - ((math.pi - yw) % (2.0 * math.pi))
            if yaw <= -math.pi:
                yaw += 2.0 * math.pi
        vals = (lat, lon, alt, vn, ve, vd, rl, pt, yaw, q0, q1, q2, q3, wx, wy, wz,
                fix + grad_b[k, 0], fiy + grad_b[k, 1], fiz + grad_b[k, 2])
        for j in range(19):
            out[j, k] = vals[j]
        # 19..24 dtheta, dv: filled by the caller; ECEF position, velocity, wdot
        for j in range(6):
            out[25 + j, k] = raw[k, ix[j]]
        out[31, k], out[32, k], out[33, k] = ax, ay, az
        out[34, k], out[35, k], out[36, k] = fx / g0, fy / g0, -fz / g0
        for j in range(37, out.shape[0]):
            out[j, k] = raw[k, ix[j - 37 + 19]]


@numba.njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True)
def _rotvec(R):
    """frames.dcm_to_rotvec of one 3x3 (Shepperd's quaternion, then 2 atan2(|u|, w) u/|u|)."""
    c00, c01, c02 = R[0, 0], R[0, 1], R[0, 2]
    c10, c11, c12 = R[1, 0], R[1, 1], R[1, 2]
    c20, c21, c22 = R[2, 0], R[2, 1], R[2, 2]
    tr = c00 + c11 + c22
    best, kk = tr, 0
    for i, d in enumerate((c00, c11, c22)):
        if d > best:
            best, kk = d, i + 1
    if kk == 0:
        q = (1 + tr, c21 - c12, c02 - c20, c10 - c01)
    elif kk == 1:
        q = (c21 - c12, 1 + 2 * c00 - tr, c01 + c10, c02 + c20)
    elif kk == 2:
        q = (c02 - c20, c01 + c10, 1 + 2 * c11 - tr, c12 + c21)
    else:
        q = (c10 - c01, c02 + c20, c12 + c21, 1 + 2 * c22 - tr)
    for _ in range(2):  # dcm_to_quat normalises, quat_to_rotvec normalises again
        nq = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
        q = (q[0] / nq, q[1] / nq, q[2] / nq, q[3] / nq)
        if q[0] < 0.0:
            q = (-q[0], -q[1], -q[2], -q[3])
    w = q[0]
    s = math.sqrt(q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    if s < 1e-6:
        ratio = 2.0 / w * (1.0 - s ** 2 / (3.0 * w ** 2))
    else:
        ratio = 2.0 * math.atan2(s, w) / s
    return ratio * q[1], ratio * q[2], ratio * q[3]


@numba.njit(cache=True)
def integrated_dv(imp, dv_lev, mass, grad_b, t_s, out):
    """The integrated truth's dv rows into ``out`` (3, N): the force impulse over the
    interval's mid mass, plus the lever-arm (and vibration) dv, plus the gravity gradient
    by the trapezoid (build_truth_numpy's expressions, operation for operation)."""
    n = t_s.shape[0]
    for k in range(n):
        m_mid = mass[0] if k == 0 else 0.5 * (mass[k] + mass[k - 1])  # fuel: slow
        for i in range(3):
            d = imp[k, i] / m_mid + dv_lev[k, i]
            if k > 0:
                d += 0.5 * (grad_b[k, i] + grad_b[k - 1, i]) * (t_s[k] - t_s[k - 1])
            out[i, k] = d


@numba.njit(cache=True)
def inverted_increments(t_s, r_e, v_e, C_eb, grav, omega, dth, dv):
    """truth.increments() row by row (same relations, same fixed-point passes: 4 for the
    coning, 5 for the sculling, each a Jacobi sweep as the numpy form): fills rows 1.. of
    ``dth`` and ``dv`` (N, 3) for the point (r_e, v_e, C_eb); row 0 stays as given."""
    n = t_s.shape[0]
    C_ib = np.empty((n, 3, 3))
    v_i = np.empty((n, 3))
    g_i = np.empty((n, 3))
    for k in range(n):
        th = omega * t_s[k]
        ct, st = math.cos(th), math.sin(th)
        for j in range(3):
            C_ib[k, 0, j] = ct * C_eb[k, 0, j] - st * C_eb[k, 1, j]
            C_ib[k, 1, j] = st * C_eb[k, 0, j] + ct * C_eb[k, 1, j]
            C_ib[k, 2, j] = C_eb[k, 2, j]
        wx, wy = -omega * r_e[k, 1], omega * r_e[k, 0]  # w_ie x r, w_ie = [0, 0, omega]
        ax, ay, az = v_e[k, 0] + wx, v_e[k, 1] + wy, v_e[k, 2] + 0.0
        v_i[k, 0], v_i[k, 1], v_i[k, 2] = ct * ax - st * ay, st * ax + ct * ay, az
        gx, gy, gz = _gravitation(r_e[k, 0], r_e[k, 1], r_e[k, 2], grav[0], grav[1], grav[2])
        g_i[k, 0], g_i[k, 1], g_i[k, 2] = ct * gx - st * gy, st * gx + ct * gy, gz
    m = n - 1
    phi = np.empty((m, 3))
    u = np.empty((m, 3))
    rel = np.empty((3, 3))
    for k in range(m):
        for i in range(3):
            for j in range(3):
                rel[i, j] = (C_ib[k, 0, i] * C_ib[k + 1, 0, j] + C_ib[k, 1, i] * C_ib[k + 1, 1, j]
                             + C_ib[k, 2, i] * C_ib[k + 1, 2, j])
        phi[k, 0], phi[k, 1], phi[k, 2] = _rotvec(rel)
        dt = t_s[k + 1] - t_s[k]
        s = ((v_i[k + 1, 0] - v_i[k, 0]) - 0.5 * (g_i[k + 1, 0] + g_i[k, 0]) * dt,
             (v_i[k + 1, 1] - v_i[k, 1]) - 0.5 * (g_i[k + 1, 1] + g_i[k, 1]) * dt,
             (v_i[k + 1, 2] - v_i[k, 2]) - 0.5 * (g_i[k + 1, 2] + g_i[k, 2]) * dt)
        for i in range(3):
            u[k, i] = C_ib[k, 0, i] * s[0] + C_ib[k, 1, i] * s[1] + C_ib[k, 2, i] * s[2]
    th = _sweeps_cone(phi, 4)
    vv = _sweeps_scull(u, th, 5)
    dth[1:] = th
    dv[1:] = vv


@numba.njit(cache=True)
def _sweeps_cone(phi, n_iter):
    """uncone(): dth = phi - dth_prev x dth / 12, Jacobi sweeps from dth = phi."""
    cur = phi.copy()
    nxt = np.empty_like(phi)
    for _ in range(n_iter):
        for k in range(phi.shape[0]):
            p = (0.0, 0.0, 0.0) if k == 0 else (cur[k - 1, 0], cur[k - 1, 1], cur[k - 1, 2])
            c = _cross(p[0], p[1], p[2], cur[k, 0], cur[k, 1], cur[k, 2])
            for i in range(3):
                nxt[k, i] = phi[k, i] - c[i] / 12.0
        cur, nxt = nxt, cur
    return cur


@numba.njit(cache=True)
def _sweeps_scull(u, th, n_iter):
    """unscull(): dv = u - 1/2 dth x dv - (dth_prev x dv + dv_prev x dth) / 12."""
    cur = u.copy()
    nxt = np.empty_like(u)
    for _ in range(n_iter):
        for k in range(u.shape[0]):
            pt = (0.0, 0.0, 0.0) if k == 0 else (th[k - 1, 0], th[k - 1, 1], th[k - 1, 2])
            pv = (0.0, 0.0, 0.0) if k == 0 else (cur[k - 1, 0], cur[k - 1, 1], cur[k - 1, 2])
            a = _cross(th[k, 0], th[k, 1], th[k, 2], cur[k, 0], cur[k, 1], cur[k, 2])
            b = _cross(pt[0], pt[1], pt[2], cur[k, 0], cur[k, 1], cur[k, 2])
            c = _cross(pv[0], pv[1], pv[2], th[k, 0], th[k, 1], th[k, 2])
            for i in range(3):
                nxt[k, i] = u[k, i] - 0.5 * a[i] - (b[i] + c[i]) / 12.0
        cur, nxt = nxt, cur
    return cur
