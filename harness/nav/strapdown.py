"""Strapdown inertial navigation in the Earth-fixed frame (the source paper's steps 1-6).

Per IMU interval (t_{k-1}, t_k] with increments dtheta_k, dv_k (Savage 2000; Groves 2nd ed.
sections 5.2 and 5.5):

1-2. Attitude. Two-sample coning: phi = dtheta_k + 1/12 dtheta_{k-1} x dtheta_k is the body
     rotation over the interval; Earth rotation is removed exactly:
         C_eb(k) = R_z(-w_ie dt) C_eb(k-1) Rot(phi)
3.   Specific force into e, with the rotation (1/2 dtheta x dv) and sculling
     (1/12 (dtheta_{k-1} x dv + dv_{k-1} x dtheta)) corrections, resolved at mid-interval
     for the Earth rotation:  dv_e = (I - 1/2 Omega_ie dt) C_eb(k-1) (dv + rot + scul)
4-5. Gravity and Coriolis at mid-interval (predictor-corrector on r and v):
         v_e(k) = v_e(k-1) + dv_e + (g_e(r_mid) - 2 Omega_ie v_mid) dt
6.   Position by the trapezoidal rule: r_e(k) = r_e(k-1) + (v_e(k-1) + v_e(k)) dt / 2.

g_e = gamma(r) - Omega x (Omega x r), with gamma the J2 gravitation using either WGS-84
constants ("j2") or JSBSim's own ("jsbsim", default: the model the truth was flown in).
The hot loop is numba-compiled on plain arrays; ``Strapdown.step`` runs the same kernel one
interval at a time for live streaming.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from harness import earth

GRAVITY_MODELS = {
    "jsbsim": (earth.JSBSIM_GM_FT3_S2 * 0.3048**3, earth.JSBSIM_J2, earth.JSBSIM_A_FT * 0.3048),
    "j2": (earth.GM_M3_S2, earth.J2, earth.A_M),
}
W_IE = earth.OMEGA_IE_RAD_S


def gravity_constants(model: str) -> tuple[float, float, float]:
    if model not in GRAVITY_MODELS:
        raise ValueError(f"gravity model {model!r} unknown; choose one of {list(GRAVITY_MODELS)}")
    return GRAVITY_MODELS[model]


@numba.njit(cache=True, fastmath=False)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(cache=True)
def _gravity_e(r, gm, j2, a, out):
    """J2 gravitation minus centrifugal, ECEF (Groves eq 2.142 form)."""
    x, y, z = r[0], r[1], r[2]
    rr2 = x * x + y * y + z * z
    rr = np.sqrt(rr2)
    s2 = z * z / rr2
    k = 1.5 * j2 * (a / rr) ** 2
    c = -gm / (rr2 * rr)
    out[0] = c * (1.0 + k * (1.0 - 5.0 * s2)) * x + W_IE * W_IE * x
    out[1] = c * (1.0 + k * (1.0 - 5.0 * s2)) * y + W_IE * W_IE * y
    out[2] = c * (1.0 + k * (3.0 - 5.0 * s2)) * z


@numba.njit(cache=True)
def _rotvec_dcm(phi, out):
    """Rodrigues: C = I + sin(a)/a [phi x] + (1 - cos a)/a^2 [phi x]^2, series for small a."""
    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if a2 < 1e-12:
        s = 1.0 - a2 / 6.0 + a2 * a2 / 120.0
        c = 0.5 - a2 / 24.0 + a2 * a2 / 720.0
    else:
        ang = np.sqrt(a2)
        s = np.sin(ang) / ang
        c = (1.0 - np.cos(ang)) / a2
    x, y, z = phi[0], phi[1], phi[2]
    out[0, 0] = 1.0 - c * (y * y + z * z)
    out[0, 1] = -s * z + c * x * y
    out[0, 2] = s * y + c * x * z
    out[1, 0] = s * z + c * x * y
    out[1, 1] = 1.0 - c * (x * x + z * z)
    out[1, 2] = -s * x + c * y * z
    out[2, 0] = -s * y + c * x * z
    out[2, 1] = s * x + c * y * z
    out[2, 2] = 1.0 - c * (x * x + y * y)


@numba.njit(cache=True)
def _step(C, v, r, dth, dv, dth_p, dv_p, dt, gm, j2, a):
    """Advance (C_eb, v_e, r_e) in place over one interval. Returns nothing. Written in
    scalars (no temporaries): this is the innermost loop of every scheme."""
    x0, x1, x2 = dth[0], dth[1], dth[2]
    u0, u1, u2 = dv[0], dv[1], dv[2]
    p0, p1, p2 = dth_p[0], dth_p[1], dth_p[2]
    q0, q1, q2 = dv_p[0], dv_p[1], dv_p[2]
    # --- specific force (resolved with C_eb(k-1)): dv + 1/2 dth x dv + sculling
    #     1/12 (dth_p x dv + dv_p x dth)
    f0 = u0 + 0.5 * (x1 * u2 - x2 * u1) + ((p1 * u2 - p2 * u1) + (q1 * x2 - q2 * x1)) / 12.0
    f1 = u1 + 0.5 * (x2 * u0 - x0 * u2) + ((p2 * u0 - p0 * u2) + (q2 * x0 - q0 * x2)) / 12.0
    f2 = u2 + 0.5 * (x0 * u1 - x1 * u0) + ((p0 * u1 - p1 * u0) + (q0 * x1 - q1 * x0)) / 12.0
    e0 = C[0, 0] * f0 + C[0, 1] * f1 + C[0, 2] * f2
    e1 = C[1, 0] * f0 + C[1, 1] * f1 + C[1, 2] * f2
    e2 = C[2, 0] * f0 + C[2, 1] * f1 + C[2, 2] * f2
    # Earth rotation during the interval: (I - 1/2 Omega dt) dve
    wdt = W_IE * dt
    d0 = e0 + 0.5 * wdt * e1
    d1 = e1 - 0.5 * wdt * e0
    d2 = e2
    # --- attitude: phi = dth + 1/12 dth_p x dth (coning), C <- R_z(-w dt) C Rot(phi)
    phi = np.empty(3)
    phi[0] = x0 + (p1 * x2 - p2 * x1) / 12.0
    phi[1] = x1 + (p2 * x0 - p0 * x2) / 12.0
    phi[2] = x2 + (p0 * x1 - p1 * x0) / 12.0
    R = np.empty((3, 3))
    _rotvec_dcm(phi, R)
    ce, se = np.cos(wdt), np.sin(wdt)
    for j in range(3):
        c0 = C[0, 0] * R[0, j] + C[0, 1] * R[1, j] + C[0, 2] * R[2, j]
        c1 = C[1, 0] * R[0, j] + C[1, 1] * R[1, j] + C[1, 2] * R[2, j]
        c2 = C[2, 0] * R[0, j] + C[2, 1] * R[1, j] + C[2, 2] * R[2, j]
        R[0, j], R[1, j], R[2, j] = c0, c1, c2
    for j in range(3):
        c0, c1 = R[0, j], R[1, j]
        C[0, j] = ce * c0 + se * c1
        C[1, j] = -se * c0 + ce * c1
        C[2, j] = R[2, j]
    # --- velocity and position, gravity/Coriolis at mid-interval (two passes)
    vx, vy, vz = v[0], v[1], v[2]
    nx, ny, nz = vx + d0, vy + d1, vz + d2
    g = phi  # reuse the buffer
    rm = np.empty(3)
    for _ in range(2):
        rm[0] = r[0] + 0.25 * (vx + nx) * dt
        rm[1] = r[1] + 0.25 * (vy + ny) * dt
        rm[2] = r[2] + 0.25 * (vz + nz) * dt
        mx, my = 0.5 * (vx + nx), 0.5 * (vy + ny)
        _gravity_e(rm, gm, j2, a, g)
        # -2 Omega x v: x-comp = 2 w v_y, y-comp = -2 w v_x
        nx = vx + d0 + (g[0] + 2.0 * W_IE * my) * dt
        ny = vy + d1 + (g[1] - 2.0 * W_IE * mx) * dt
        nz = vz + d2 + g[2] * dt
    r[0] += 0.5 * (vx + nx) * dt
    r[1] += 0.5 * (vy + ny) * dt
    r[2] += 0.5 * (vz + nz) * dt
    v[0], v[1], v[2] = nx, ny, nz


@numba.njit(cache=True)
def _run(C0, v0, r0, dth, dv, dt, gm, j2, a, C_out, v_out, r_out):
    """Integrate all intervals; row k of dth/dv is the interval ending at sample k."""
    C = C0.copy()
    v = v0.copy()
    r = r0.copy()
    C_out[0] = C
    v_out[0] = v
    r_out[0] = r
    zero = np.zeros(3)
    for k in range(1, dth.shape[0]):
        if k == 1:
            _step(C, v, r, dth[k], dv[k], zero, zero, dt[k], gm, j2, a)
        else:
            _step(C, v, r, dth[k], dv[k], dth[k - 1], dv[k - 1], dt[k], gm, j2, a)
        C_out[k] = C
        v_out[k] = v
        r_out[k] = r


@dataclass(frozen=True)
class InsTrajectory:
    """Strapdown output at the IMU point: ECEF attitude, velocity, position per sample."""

    t_s: np.ndarray
    C_eb: np.ndarray
    v_e: np.ndarray
    r_e: np.ndarray


def integrate(t_s, dtheta, dv, C_eb0, v_e0, r_e0, gravity: str = "jsbsim") -> InsTrajectory:
    """Batch strapdown over increments (rows over (t_{k-1}, t_k], row 0 ignored)."""
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    dth = np.ascontiguousarray(dtheta, dtype=np.float64)
    dvv = np.ascontiguousarray(dv, dtype=np.float64)
    if dth.shape != dvv.shape or dth.shape != (t.size, 3):
        raise ValueError(f"increments must be (N, 3) with N = len(t_s) = {t.size}; got "
                         f"{dth.shape} and {dvv.shape}")
    gm, j2, a = gravity_constants(gravity)
    dt = np.zeros_like(t)
    dt[1:] = np.diff(t)
    n = t.size
    C_out, v_out, r_out = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3))
    _run(np.asarray(C_eb0, float), np.asarray(v_e0, float), np.asarray(r_e0, float),
         dth, dvv, dt, gm, j2, a, C_out, v_out, r_out)
    return InsTrajectory(t, C_out, v_out, r_out)


class Strapdown:
    """Step-by-step mechanization over the same kernel (for live streaming)."""

    def __init__(self, C_eb0, v_e0, r_e0, gravity: str = "jsbsim"):
        self.C = np.array(C_eb0, dtype=float)
        self.v = np.array(v_e0, dtype=float)
        self.r = np.array(r_e0, dtype=float)
        self._g = gravity_constants(gravity)
        self._dth_p = np.zeros(3)
        self._dv_p = np.zeros(3)

    def step(self, dtheta, dv, dt: float) -> None:
        dth = np.asarray(dtheta, dtype=float)
        dvv = np.asarray(dv, dtype=float)
        _step(self.C, self.v, self.r, dth, dvv, self._dth_p, self._dv_p, float(dt), *self._g)
        self._dth_p, self._dv_p = dth.copy(), dvv.copy()


@numba.njit(cache=True)
def _run_corrected(C, v, r, dth_raw, dv_raw, dt, i0, i1, bg, ba, sg, sa, gm, j2, a,
                   C_out, v_out, r_out, dth_c, dv_c):
    """Integrate samples (i0, i1] in place from (C, v, r) at sample i0, correcting the raw
    increments with the current sensor-error estimates first:
        dtheta_c = (dtheta - b_g dt)(1 - s_g),   dv_c = (dv - b_a dt)(1 - s_a)."""
    for k in range(i0 + 1, i1 + 1):
        for j in range(3):
            dth_c[k, j] = (dth_raw[k, j] - bg[j] * dt[k]) * (1.0 - sg[j])
            dv_c[k, j] = (dv_raw[k, j] - ba[j] * dt[k]) * (1.0 - sa[j])
        _step(C, v, r, dth_c[k], dv_c[k], dth_c[k - 1], dv_c[k - 1], dt[k], gm, j2, a)
        C_out[k] = C
        v_out[k] = v
        r_out[k] = r


class SegmentIntegrator:
    """Strapdown over a whole record in segments between filter epochs, with the sensor
    corrections of the moment (the closed-loop filters' mechanization). Keeps the full
    IMU-rate trajectory and the corrected increments."""

    def __init__(self, t_s, dtheta, dv, C_eb0, v_e0, r_e0, gravity: str = "jsbsim"):
        self.t = np.ascontiguousarray(t_s, dtype=np.float64)
        n = self.t.size
        self.dth_raw = np.ascontiguousarray(dtheta, dtype=np.float64)
        self.dv_raw = np.ascontiguousarray(dv, dtype=np.float64)
        if self.dth_raw.shape != (n, 3) or self.dv_raw.shape != (n, 3):
            raise ValueError("increments must be (N, 3) with N = len(t_s)")
        self.dt = np.zeros(n)
        self.dt[1:] = np.diff(self.t)
        self.g = gravity_constants(gravity)
        self.C_out, self.v_out, self.r_out = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3))
        self.dth_c, self.dv_c = np.zeros((n, 3)), np.zeros((n, 3))
        self.C = np.array(C_eb0, dtype=float)
        self.v = np.array(v_e0, dtype=float)
        self.r = np.array(r_e0, dtype=float)
        self.C_out[0], self.v_out[0], self.r_out[0] = self.C, self.v, self.r
        self.bg, self.ba, self.sg, self.sa = (np.zeros(3) for _ in range(4))
        self.k = 0  # last integrated sample

    def run_to(self, k1: int) -> None:
        if k1 > self.k:
            gm, j2, a = self.g
            _run_corrected(self.C, self.v, self.r, self.dth_raw, self.dv_raw, self.dt, self.k, k1,
                           self.bg, self.ba, self.sg, self.sa, gm, j2, a, self.C_out,
                           self.v_out, self.r_out, self.dth_c, self.dv_c)
            self.k = k1

    def set_state(self, C, v, r) -> None:
        """Replace the state at the current sample (after a filter correction)."""
        self.C[:], self.v[:], self.r[:] = C, v, r
        self.C_out[self.k], self.v_out[self.k], self.r_out[self.k] = C, v, r
