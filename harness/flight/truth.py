"""Build the Truth DataFrame from the states JSBSim flew, sampled at the truth rate.

Kinematics come from JSBSim's own state (ECEF position and velocity, Euler angles, inertial
body rate, total non-gravitational force over mass). Two ways of making the IMU increments
(``TRUTH_INCREMENT_MODES``):

"integrated" (the default): JSBSim steps at a higher internal rate (>= 1 kHz, a multiple of
the truth rate) and the increments are what a real IMU integrates internally over each
truth interval (t_{k-1}, t_k] of the motion at its mount:
    dtheta_k = integral w_ib_b dt,     dv_k = integral f_ib_b(IMU) dt,
    f_ib_b(IMU) = F/m + wdot x l + w x (w x l) + gamma(r_cg) - gamma(r_imu)   (rigid
                                             body, lever arm l, gravity gradient)
by the trapezoidal rule over the JSBSim steps (h = 1/internal rate), except the wdot x l
term whose integral is exactly (w(t_k) - w(t_{k-1})) x l and the gravity-gradient term
(~1e-6 m/s^2, changing slowly) taken by the trapezoid at the truth rate. The trapezoid error over the
interval is -(h^2/12) (f'(t_k) - f'(t_{k-1})) (Euler-Maclaurin), which telescopes along the
flight. Nothing in these increments knows the strapdown algorithm, so an ideal IMU's
navigation error is the algorithm's (and JSBSim's integrator's) truncation error.

"inverted" (fast; JSBSim at the truth rate): the increments are solved from the sampled
trajectory itself so that a strapdown integration reproduces it:

* attitude: the body rotation over each interval, Phi_k = rotvec(C_ib(k-1)^T C_ib(k)), is
  what the two-sample coning algorithm rebuilds from dtheta_k and dtheta_{k-1}
  (Savage 2.1: Phi = dtheta_k + 1/12 dtheta_{k-1} x dtheta_k). We solve that relation for
  dtheta_k by fixed-point iteration (it contracts by |dtheta| ~ 1e-3 per pass);
* velocity: the inertial specific-force integral over the interval, taken at the IMU
  location, is Delta v_i - integral(gamma_i dt) (gravitation by the trapezoidal rule, with
  the J2 model and constants JSBSim flies). Resolved in b at t_{k-1} it equals
  dv + 1/2 dtheta x dv + 1/12 (dtheta_{k-1} x dv + dv_{k-1} x dtheta) (rotation and
  sculling terms, Savage 2.2); we solve that for dv the same way.
The motion between samples is thereby the one whose body rate and specific force vary
linearly over each interval, which is what those algorithms assume exactly.

The instantaneous ``f_ib_b`` column is forces/mass at the CG carried to the IMU location
with the rigid-body terms wdot x l + w x (w x l); JSBSim's forces do not lag the state
(its a-pilot/Nz do, and sit at the eyepoint, so they are not used).
"""
from __future__ import annotations

import numba
import numpy as np
import pandas as pd

from harness import conventions as c
from harness import earth, frames
from harness.flight.jsbsim_model import HIGH_RATE_SCALE, REC

TRUTH_INCREMENT_MODES = ("integrated", "inverted")


@numba.njit(cache=True)
def _cross_rows(a, b, out):
    for k in range(a.shape[0]):
        out[k, 0] = a[k, 1] * b[k, 2] - a[k, 2] * b[k, 1]
        out[k, 1] = a[k, 2] * b[k, 0] - a[k, 0] * b[k, 2]
        out[k, 2] = a[k, 0] * b[k, 1] - a[k, 1] * b[k, 0]


@numba.njit(cache=True)
def _reduce_rows(buf, n_rows, scale, lever, sub, h, dth, dvf, dvl, o):
    """HighRateIntegrator._reduce without mount vibration, one pass and no temporaries:
    the intervals of the JSBSim rows ``buf[:n_rows]`` (raw units, times ``scale``) into
    rows ``o``.. of ``dth``, ``dvf`` (force impulse) and ``dvl`` (lever-arm dv). The same
    operations in the same order as the numpy form (``trapezoid_intervals``: the body
    summed step after step as numpy's sum over that axis does, then the half ends), so
    the same bytes."""
    lx, ly, lz = lever[0], lever[1], lever[2]
    m = (n_rows - 1) // sub
    sw, sf, sl = np.empty(3), np.empty(3), np.empty(3)
    wa, fa, la = np.empty(3), np.empty(3), np.empty(3)
    w, f, lr = np.empty(3), np.empty(3), np.empty(3)
    for i in range(m):
        for j in range(sub + 1):
            r = i * sub + j
            for c in range(3):
                w[c] = buf[r, c] * scale[c]
                f[c] = buf[r, 3 + c] * scale[3 + c]
            t0, t1, t2 = w[1] * lz - w[2] * ly, w[2] * lx - w[0] * lz, w[0] * ly - w[1] * lx
            lr[0], lr[1], lr[2] = w[1] * t2 - w[2] * t1, w[2] * t0 - w[0] * t2, w[0] * t1 - w[1] * t0
            if j == 0:
                for c in range(3):
                    sw[c], sf[c], sl[c] = w[c], f[c], lr[c]
                    wa[c], fa[c], la[c] = w[c], f[c], lr[c]
            elif j < sub:
                for c in range(3):
                    sw[c] += w[c]
                    sf[c] += f[c]
                    sl[c] += lr[c]
        # w, f, lr now hold the interval's end row
        d0, d1, d2 = w[0] - wa[0], w[1] - wa[1], w[2] - wa[2]
        dl = (d1 * lz - d2 * ly, d2 * lx - d0 * lz, d0 * ly - d1 * lx)
        for c in range(3):
            dth[o + i, c] = h * (sw[c] + 0.5 * (w[c] - wa[c]))
            dvf[o + i, c] = h * (sf[c] + 0.5 * (f[c] - fa[c]))
            dvl[o + i, c] = h * (sl[c] + 0.5 * (lr[c] - la[c])) + dl[c]
    return m


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N,3) arrays (np.cross is several times slower)."""
    shape = np.broadcast_shapes(np.shape(a), np.shape(b))
    a = np.ascontiguousarray(np.broadcast_to(a, shape), dtype=np.float64)
    b = np.ascontiguousarray(np.broadcast_to(b, shape), dtype=np.float64)
    out = np.empty(shape)
    _cross_rows(a, b, out)
    return out


def c_ie(t_s: np.ndarray) -> np.ndarray:
    """ECEF -> ECI rotation at time t (frames coincide at t = 0), shape (N,3,3)."""
    th = earth.OMEGA_IE_RAD_S * np.asarray(t_s)
    ct, st = np.cos(th), np.sin(th)
    out = np.zeros(th.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1] = ct, -st
    out[..., 1, 0], out[..., 1, 1] = st, ct
    out[..., 2, 2] = 1.0
    return out


def uncone(phi: np.ndarray, n_iter: int = 4) -> np.ndarray:
    """Solve phi_k = dth_k + 1/12 dth_{k-1} x dth_k for the increments dth (row 0 free)."""
    dth = phi.copy()
    for _ in range(n_iter):
        prev = np.vstack([np.zeros((1, 3)), dth[:-1]])
        dth = phi - _cross(prev, dth) / 12.0
    return dth


def unscull(u: np.ndarray, dth: np.ndarray, n_iter: int = 5) -> np.ndarray:
    """Solve u_k = dv + 1/2 dth x dv + 1/12 (dth_{k-1} x dv + dv_{k-1} x dth) for dv."""
    dv = u.copy()
    prev_th = np.vstack([np.zeros((1, 3)), dth[:-1]])
    for _ in range(n_iter):
        prev_v = np.vstack([np.zeros((1, 3)), dv[:-1]])
        dv = u - 0.5 * _cross(dth, dv) - (_cross(prev_th, dv) + _cross(prev_v, dth)) / 12.0
    return dv


def increments(t_s: np.ndarray, r_e: np.ndarray, v_e: np.ndarray, C_eb: np.ndarray,
               gravitation_e=earth.jsbsim_gravitation_e) -> tuple[np.ndarray, np.ndarray]:
    """IMU increments (dtheta, dv), rows over (t_{k-1}, t_k], for a point moving with
    ECEF position ``r_e``, velocity ``v_e`` and body attitude ``C_eb`` (first row zeros)."""
    Cie = c_ie(t_s)
    C_ib = Cie @ C_eb
    w_ie = earth.earth_rate_e()
    v_i = (Cie @ (v_e + _cross(np.broadcast_to(w_ie, r_e.shape), r_e))[:, :, None])[:, :, 0]
    g_i = (Cie @ gravitation_e(r_e)[:, :, None])[:, :, 0]
    n = len(t_s)
    dth = np.zeros((n, 3))
    dv = np.zeros((n, 3))
    if n < 2:
        return dth, dv
    dt = np.diff(t_s)[:, None]
    rel = np.swapaxes(C_ib[:-1], 1, 2) @ C_ib[1:]  # C_b(k-1)b(k)
    phi = frames.dcm_to_rotvec(rel)
    dth[1:] = uncone(phi)
    dv_sf_i = (v_i[1:] - v_i[:-1]) - 0.5 * (g_i[1:] + g_i[:-1]) * dt
    u = (np.swapaxes(C_ib[:-1], 1, 2) @ dv_sf_i[:, :, None])[:, :, 0]
    dv[1:] = unscull(u, dth[1:])
    return dth, dv


def trapezoid_intervals(x: np.ndarray, sub: int, h_s: float) -> np.ndarray:
    """Integrals over intervals of ``sub`` steps of samples ``x`` (sub*M + 1, k) spaced
    ``h_s``: row m = h (x_{m sub}/2 + x_{m sub+1} + ... + x_{(m+1) sub - 1} + x_{(m+1) sub}/2)."""
    m = (x.shape[0] - 1) // sub
    if m * sub + 1 != x.shape[0]:
        raise ValueError(f"need sub*M + 1 samples, got {x.shape[0]} for sub = {sub}")
    body = x[: m * sub].reshape(m, sub, -1).sum(axis=1)
    ends = x[sub::sub]
    return h_s * (body + 0.5 * (ends - x[: m * sub : sub]))


class HighRateIntegrator:
    """Integrates the IMU increments from JSBSim's per-step body rate and force.

    Rows of ``HIGH_RATE_PROPS`` (JSBSim units) are written with :meth:`row` after each step;
    every ``block`` truth intervals they are reduced to per-interval integrals, so memory
    stays O(block) whatever the flight length. ``vibration`` (optional) is a
    :class:`harness.flight.vibration.MountVibration` whose case motion is added at the
    internal rate; it needs ``shaft_hz(t)`` (the engine's shaft frequency at times t) and
    ``mass_kg`` (kept current by the caller) for the specific force it couples with.
    """

    def __init__(self, sub: int, h_s: float, lever_b_m, block: int = 2000, vibration=None,
                 shaft_hz=None, expected_intervals: int = 0):
        self.sub, self.h, self.block = int(sub), float(h_s), int(block)
        self.lever = np.asarray(lever_b_m, dtype=float)
        self.buf = np.empty((self.sub * self.block + 1, len(HIGH_RATE_SCALE)))
        self.j = 0  # next row to write
        self.t0 = 0.0  # time of buf[0]
        self.vibration, self.shaft_hz, self.mass_kg = vibration, shaft_hz, 1.0
        self.out_th: list[np.ndarray] = []
        self.out_f: list[np.ndarray] = []
        self.out_lev: list[np.ndarray] = []
        # a batch flight without vibration: the intervals go straight into arrays sized
        # for the expected flight (row 0 the zero of finish(); untouched rows cost no
        # memory), so finish() hands them out without concatenating (a longer flight
        # continues in the lists)
        self._whole = None
        if expected_intervals > 0 and vibration is None:
            self._whole = tuple(np.empty((int(expected_intervals) + 1, 3)) for _ in range(3))
            for a in self._whole:
                a[0] = 0.0
            self._n_whole = 1  # rows filled, row 0 included

    def row(self) -> np.ndarray:
        if self.j == self.buf.shape[0]:
            self._reduce(self.j)
            self.buf[0] = self.buf[self.j - 1]
            self.t0 += (self.j - 1) * self.h
            self.j = 1
        r = self.buf[self.j]
        self.j += 1
        return r

    def write(self, x: np.ndarray) -> None:
        """Append rows ``x`` (n, 6; a control tick's steps), reducing a full block exactly
        where :meth:`row` would (same blocks, same arithmetic)."""
        pos, cap = 0, self.buf.shape[0]
        while pos < len(x):
            if self.j == cap:
                self._reduce(self.j)
                self.buf[0] = self.buf[self.j - 1]
                self.t0 += (self.j - 1) * self.h
                self.j = 1
            n = min(cap - self.j, len(x) - pos)
            self.buf[self.j:self.j + n] = x[pos:pos + n]
            self.j += n
            pos += n

    def _reduce(self, n_rows: int) -> None:
        m = (n_rows - 1) // self.sub
        if self._whole is not None and not self.out_th and \
                self._n_whole + m <= len(self._whole[0]):
            _reduce_rows(self.buf, n_rows, HIGH_RATE_SCALE, self.lever, self.sub, self.h,
                         *self._whole, self._n_whole)
            self._n_whole += m
            return
        if self.vibration is None:
            out = tuple(np.empty((m, 3)) for _ in range(3))
            _reduce_rows(self.buf, n_rows, HIGH_RATE_SCALE, self.lever, self.sub, self.h,
                         *out, 0)
            self.out_th.append(out[0])
            self.out_f.append(out[1])
            self.out_lev.append(out[2])
            return
        x = self.buf[:n_rows] * HIGH_RATE_SCALE
        w, force = x[:, :3], x[:, 3:]
        lev_rate = _cross(w, _cross(w, np.broadcast_to(self.lever, w.shape)))
        dth = trapezoid_intervals(w, self.sub, self.h)
        dv_force = trapezoid_intervals(force, self.sub, self.h)
        # integral of wdot x l over the interval = (w_end - w_start) x l, exactly
        dw = w[self.sub::self.sub] - w[: n_rows - 1 : self.sub]
        dv_lev = trapezoid_intervals(lev_rate, self.sub, self.h) + _cross(
            dw, np.broadcast_to(self.lever, dw.shape))
        if self.vibration is not None:
            t = self.t0 + self.h * np.arange(n_rows)
            f = force / self.mass_kg + lev_rate
            th_v, v_v = self.vibration.block(self.shaft_hz(t), w, f)
            m = (n_rows - 1) // self.sub
            dth = dth + th_v.reshape(m, self.sub, 3).sum(axis=1)
            dv_lev = dv_lev + v_v.reshape(m, self.sub, 3).sum(axis=1)
        self.out_th.append(dth)
        self.out_f.append(dv_force)
        self.out_lev.append(dv_lev)

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dtheta, force impulse, lever dv) of the truth intervals completed since the last
        take (no row 0), at a truth sample; the integrator goes on from there (live
        flights). Each interval's integral is the one :meth:`finish` would give."""
        if self.j > 1:
            if (self.j - 1) % self.sub:
                raise RuntimeError("take() between two truth samples")
            self._reduce(self.j)
            self.buf[0] = self.buf[self.j - 1]
            self.t0 += (self.j - 1) * self.h
            self.j = 1
        out = tuple(np.concatenate(parts) if parts else np.zeros((0, 3))
                    for parts in (self.out_th, self.out_f, self.out_lev))
        self.out_th, self.out_f, self.out_lev = [], [], []
        return out

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dtheta, force impulse N s, lever-arm/vibration dv) per truth interval, row 0
        (no interval) zero; call once after the last step."""
        if self.j > 1:
            if (self.j - 1) % self.sub:
                raise RuntimeError("the flight ended between two truth samples")
            self._reduce(self.j)
            self.j = 0
        if self._whole is not None:
            head = [a[:self._n_whole] for a in self._whole]
            if not self.out_th:
                return tuple(head)
            return tuple(np.concatenate([h] + parts) for h, parts in zip(
                head, (self.out_th, self.out_f, self.out_lev)))
        z = [np.zeros((1, 3))]
        return tuple(np.concatenate(z + parts) for parts in (self.out_th, self.out_f,
                                                               self.out_lev))


# The Truth's float columns in their order (on_ground and the maneuver follow), and the
# recorded property each input of truth_rows.truth_rows comes from.
_FLOAT_COLS = (("lat_rad", "lon_rad", "alt_m", "vn_m_s", "ve_m_s", "vd_m_s", "roll_rad",
                "pitch_rad", "yaw_rad") + c.QUAT_COLS + c.RATE_COLS + c.SPECIFIC_FORCE_COLS
               + c.DTHETA_COLS + c.DV_COLS + c.ECEF_POS_COLS + c.ECEF_VEL_COLS
               + c.ANG_ACCEL_COLS + ("nx_g", "ny_g", "nz_g")
               + ("tas_m_s", "cas_m_s", "alpha_rad", "beta_rad", "p_static_pa",
                  "alt_pressure_m", "mach", "wind_n_m_s", "wind_e_m_s", "wind_d_m_s",
                  "elevator_cmd_norm", "aileron_cmd_norm", "rudder_cmd_norm",
                  "throttle_cmd_norm", "elevator_pos_rad", "aileron_pos_rad", "rudder_pos_rad"))
_IX = np.array([REC[n] for n in (
    "position/ecef-x-ft", "position/ecef-y-ft", "position/ecef-z-ft",
    "velocities/ecef-x-fps", "velocities/ecef-y-fps", "velocities/ecef-z-fps",
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
    "velocities/pi-rad_sec", "velocities/qi-rad_sec", "velocities/ri-rad_sec",
    "accelerations/pidot-rad_sec2", "accelerations/qidot-rad_sec2",
    "accelerations/ridot-rad_sec2",
    "forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs",
    "inertia/mass-slugs",
    "velocities/vtrue-fps", "velocities/vc-fps", "aero/alpha-rad", "aero/beta-rad",
    "atmosphere/P-psf", "atmosphere/pressure-altitude", "velocities/mach",
    "atmosphere/total-wind-north-fps", "atmosphere/total-wind-east-fps",
    "atmosphere/total-wind-down-fps", "fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm",
    "fcs/rudder-cmd-norm", "fcs/throttle-cmd-norm", "fcs/elevator-pos-rad",
    "fcs/left-aileron-pos-rad", "fcs/rudder-pos-rad")], dtype=np.int64)
_DTH0 = _FLOAT_COLS.index(c.DTHETA_COLS[0])
_DV0 = _FLOAT_COLS.index(c.DV_COLS[0])


def build_truth(t_s: np.ndarray, raw: np.ndarray, maneuver: np.ndarray,
                maneuver_names: list[str], imu_lever_arm_b_m,
                integrated=None) -> pd.DataFrame:
    """Turn recorded JSBSim rows (SI, see jsbsim_model.RECORD_PROPS) into a Truth frame.

    ``integrated``: the (dtheta, force impulse, lever dv) of :meth:`HighRateIntegrator.finish`
    for the "integrated" mode; None solves the increments from the samples ("inverted").
    The per-row arithmetic is harness.flight.truth_rows' numba pass; :func:`build_truth_numpy`
    is the same in whole-array numpy (equal to rounding; kept as the test's reference)."""
    from harness.flight import truth_rows as tr

    t_s = np.ascontiguousarray(t_s, dtype=np.float64)
    raw = np.ascontiguousarray(raw, dtype=np.float64)
    n = len(t_s)
    out = np.empty((len(_FLOAT_COLS), n))
    # the per-row attitude and IMU point only the inverted increments need: else one
    # scratch row (every fresh MB costs CPU on this VM: docs/physics.md, "Third pass")
    n_keep = n if integrated is None else 1
    C_eb, r_imu, v_imu = np.empty((n_keep, 3, 3)), np.empty((n_keep, 3)), np.empty((n_keep, 3))
    grad_b = np.empty((n, 3))
    lev = np.ascontiguousarray(imu_lever_arm_b_m, dtype=np.float64).reshape(3)
    tr.truth_rows(raw, _IX, lev, tr._WGS, tr._JSB_GRAV, earth.OMEGA_IE_RAD_S, c.G0_M_S2,
                  out, C_eb, r_imu, v_imu, grad_b)
    if integrated is None:
        dth, dv = np.zeros((n, 3)), np.zeros((n, 3))
        if n >= 2:
            tr.inverted_increments(t_s, r_imu, v_imu, C_eb, tr._JSB_GRAV,
                                   earth.OMEGA_IE_RAD_S, dth, dv)
        out[_DV0:_DV0 + 3] = dv.T
    else:
        dth, imp, dv_lev = integrated
        if dth.shape != (n, 3):
            raise RuntimeError(f"{len(dth)} integrated increments for {n} samples")
        # dv = impulse / mid-interval mass (fuel: slow) + lever dv + gradient trapezoid
        tr.integrated_dv(np.ascontiguousarray(imp), np.ascontiguousarray(dv_lev),
                         np.ascontiguousarray(raw[:, REC["inertia/mass-slugs"]]), grad_b, t_s,
                         out[_DV0:_DV0 + 3])
    out[_DTH0:_DTH0 + 3] = dth.T
    # one float block wrapped without a copy (out is (columns, rows), pandas' own layout)
    df = pd.DataFrame(out.T, index=pd.Index(t_s, name=c.INDEX), columns=list(_FLOAT_COLS),
                      copy=False)
    df["on_ground"] = raw[:, REC["gear/wow"]] > 0.5
    df[c.MANEUVER_COL] = pd.Categorical.from_codes(maneuver, categories=maneuver_names)
    return df


def build_truth_numpy(t_s: np.ndarray, raw: np.ndarray, maneuver: np.ndarray,
                      maneuver_names: list[str], imu_lever_arm_b_m,
                      integrated=None) -> pd.DataFrame:
    """:func:`build_truth` in whole-array numpy (the form it had before truth_rows)."""
    col = lambda name: raw[:, REC[name]]  # noqa: E731
    r_e = raw[:, [REC["position/ecef-x-ft"], REC["position/ecef-y-ft"], REC["position/ecef-z-ft"]]]
    v_e = raw[:, [REC["velocities/ecef-x-fps"], REC["velocities/ecef-y-fps"],
                  REC["velocities/ecef-z-fps"]]]
    lat, lon, alt = frames.ecef_to_lla(r_e)
    C_ne = frames.C_ne(lat, lon)
    v_n = (C_ne @ v_e[:, :, None])[:, :, 0]
    roll, pitch, yaw = col("attitude/phi-rad"), col("attitude/theta-rad"), col("attitude/psi-rad")
    C_nb = frames.euler_to_dcm(roll, pitch, yaw)
    q_nb = frames.euler_to_quat(roll, pitch, yaw)
    q_nb *= np.where(q_nb[:, :1] < 0.0, -1.0, 1.0)  # scalar part >= 0, as dcm_to_quat gives
    C_eb = np.swapaxes(C_ne, 1, 2) @ C_nb
    w_ib_b = raw[:, [REC["velocities/pi-rad_sec"], REC["velocities/qi-rad_sec"],
                     REC["velocities/ri-rad_sec"]]]
    wdot = raw[:, [REC["accelerations/pidot-rad_sec2"], REC["accelerations/qidot-rad_sec2"],
                   REC["accelerations/ridot-rad_sec2"]]]
    mass = col("inertia/mass-slugs")[:, None]
    f_cg = raw[:, [REC["forces/fbx-total-lbs"], REC["forces/fby-total-lbs"],
                   REC["forces/fbz-total-lbs"]]] / mass
    lev = np.broadcast_to(np.asarray(imu_lever_arm_b_m, float), f_cg.shape)
    f_imu = f_cg + _cross(wdot, lev) + _cross(w_ib_b, _cross(w_ib_b, lev))
    r_imu, v_imu = frames.lever_arm_point(C_eb, r_e, v_e, w_ib_b, imu_lever_arm_b_m)
    # Gravity gradient over the lever arm: JSBSim applies gravitation at the CG, the IMU
    # feels it at its own point, so f_imu = F/m + gamma(r_cg) - gamma(r_imu) + wdot x l
    # + w x (w x l) (|grad gamma| ~ 3e-6 s^-2: ~1e-6 m/s^2 for a 0.5 m lever arm).
    grad_b = (np.swapaxes(C_eb, 1, 2) @ (earth.jsbsim_gravitation_e(r_e)
                                          - earth.jsbsim_gravitation_e(r_imu))[:, :, None])[:, :, 0]
    f_imu = f_imu + grad_b
    if integrated is None:
        dth, dv = increments(t_s, r_imu, v_imu, C_eb)
    else:
        dth, imp, dv_lev = integrated
        if dth.shape != (len(t_s), 3):
            raise RuntimeError(f"{len(dth)} integrated increments for {len(t_s)} samples")
        m = col("inertia/mass-slugs")
        m_mid = np.r_[m[0], 0.5 * (m[1:] + m[:-1])][:, None]  # mass changes slowly (fuel)
        dv = imp / m_mid + dv_lev
        dv[1:] += 0.5 * (grad_b[1:] + grad_b[:-1]) * np.diff(t_s)[:, None]  # slowly varying
    nz = -f_cg / c.G0_M_S2
    data = {
        "lat_rad": lat, "lon_rad": lon, "alt_m": alt,
        "vn_m_s": v_n[:, 0], "ve_m_s": v_n[:, 1], "vd_m_s": v_n[:, 2],
        "roll_rad": roll, "pitch_rad": pitch, "yaw_rad": frames.wrap_pi(yaw),
    }
    data.update(zip(c.QUAT_COLS, q_nb.T))
    data.update(zip(c.RATE_COLS, w_ib_b.T))
    data.update(zip(c.SPECIFIC_FORCE_COLS, f_imu.T))
    data.update(zip(c.DTHETA_COLS, dth.T))
    data.update(zip(c.DV_COLS, dv.T))
    data.update(zip(c.ECEF_POS_COLS, r_e.T))
    data.update(zip(c.ECEF_VEL_COLS, v_e.T))
    data.update(zip(c.ANG_ACCEL_COLS, wdot.T))
    data.update({"nx_g": -nz[:, 0], "ny_g": -nz[:, 1], "nz_g": nz[:, 2]})
    data.update({
        "tas_m_s": col("velocities/vtrue-fps"), "cas_m_s": col("velocities/vc-fps"),
        "alpha_rad": col("aero/alpha-rad"), "beta_rad": col("aero/beta-rad"),
        "p_static_pa": col("atmosphere/P-psf"),
        "alt_pressure_m": col("atmosphere/pressure-altitude"), "mach": col("velocities/mach"),
        "wind_n_m_s": col("atmosphere/total-wind-north-fps"),
        "wind_e_m_s": col("atmosphere/total-wind-east-fps"),
        "wind_d_m_s": col("atmosphere/total-wind-down-fps"),
        "elevator_cmd_norm": col("fcs/elevator-cmd-norm"),
        "aileron_cmd_norm": col("fcs/aileron-cmd-norm"),
        "rudder_cmd_norm": col("fcs/rudder-cmd-norm"),
        "throttle_cmd_norm": col("fcs/throttle-cmd-norm"),
        "elevator_pos_rad": col("fcs/elevator-pos-rad"),
        "aileron_pos_rad": col("fcs/left-aileron-pos-rad"),
        "rudder_pos_rad": col("fcs/rudder-pos-rad"),
        "on_ground": col("gear/wow") > 0.5,
    })
    df = pd.DataFrame(data, index=pd.Index(t_s, name=c.INDEX))
    df[c.MANEUVER_COL] = pd.Categorical.from_codes(maneuver, categories=maneuver_names)
    return df
