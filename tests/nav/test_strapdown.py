"""Strapdown mechanization: an ideal IMU reproduces truth; error sources follow textbooks."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from harness import earth, frames
from harness.config import load_aircraft
from harness.flight.truth import increments
from harness.nav.strapdown import GRAVITY_MODELS
from harness.nav.lever import truth_at_imu
from harness.nav.strapdown import Strapdown, integrate

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402


def _h_err(lat0, r_a, r_b):
    """Horizontal (NED) norm of r_a - r_b, metres."""
    lat, lon, _ = frames.ecef_to_lla(r_b)
    d_n = np.einsum("nij,nj->ni", frames.C_ne(lat, lon), r_a - r_b)
    return np.hypot(d_n[:, 0], d_n[:, 1]), d_n[:, 2]


@pytest.fixture(scope="module")
def acceptance():
    res = flown("acceptance", "c172x")
    lever = load_aircraft("c172x").imu_lever_arm_b_m
    return res.truth, truth_at_imu(res.truth, lever)


def test_ideal_imu_reproduces_jsbsim_truth(acceptance):
    """Physical increments (integrated from JSBSim at 1 kHz, harness.flight.truth) through
    the strapdown at 200 Hz over the ten-minute acceptance flight. The attitude error stays
    within JSBSim's truncation budget eps(t) (tests/flight/test_truth_physics.py:
    truncation_budget, derived there) and the horizontal error within its position bound and
    the issue's goal of 0.1 m at 600 s (measured: 0.04 m)."""
    from test_truth_physics import truncation_budget

    from harness.flight.fly import MIN_INTEGRATED_SIM_RATE_HZ

    tr, (C, v, r) = acceptance
    tr = tr.loc[:600.0]
    n = len(tr)
    ins = integrate(tr.index.to_numpy(), tr.filter(like="dtheta_b").to_numpy(),
                    tr.filter(like="dv_b_").to_numpy(), C[0], v[0], r[0], gravity="jsbsim")
    h, d = _h_err(tr.lat_rad.iloc[0], ins.r_e, r[:n])
    eps, pos = truncation_budget(tr, 1.0 / MIN_INTEGRATED_SIM_RATE_HZ)
    assert h[-1] <= 0.1 and np.all(h <= pos + 1e-6), (h[-1], (h - pos).max())
    att = np.linalg.norm(frames.dcm_to_rotvec(np.einsum("nji,njk->nik", C[:n], ins.C_eb)),
                         axis=1)
    assert np.all(att <= eps), (att / eps).max()
    assert np.linalg.norm(ins.v_e[-1] - v[n - 1]) < 0.01


def _static(duration_s, rate_hz, lat=np.radians(45.0), alt=300.0):
    t = np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    r0 = frames.lla_to_ecef(lat, np.radians(7.0), alt)
    C_eb0 = frames.C_en(lat, np.radians(7.0)) @ frames.euler_to_dcm(0.01, -0.02, 0.7)
    r = np.broadcast_to(r0, (t.size, 3)).copy()
    C = np.broadcast_to(C_eb0, (t.size, 3, 3)).copy()
    dth, dv = increments(t, r, np.zeros_like(r), C)
    return t, r, C, dth, dv


def test_stationary_one_hour_ideal():
    t, r, C, dth, dv = _static(3600.0, 100.0)
    ins = integrate(t, dth, dv, C[0], np.zeros(3), r[0])
    h, d = _h_err(0.0, ins.r_e, r)
    assert h[60000] <= 0.01 and h[-1] <= 1.0, (h[60000], h[-1])


def test_accelerometer_bias_growth_and_schuler():
    """East accelerometer bias b: 0.5 b t^2 early, then the Schuler oscillation
    b / w_s^2 (1 - cos w_s t) (84.4 min period, Groves 14.2.1): its peak 2 b / w_s^2 comes
    at half a period. The free vertical channel diverges (time constant ~ sqrt(R / 2g)
    ~ 570 s) and after ~3000 s corrupts the horizontal too, so only the first half-period
    is compared; that divergence is physical, not a mechanization error."""
    t, r, C, dth, dv = _static(5064.0, 20.0)
    b = 1e-3
    east_b = C[0].T @ frames.C_en(np.radians(45.0), np.radians(7.0)) @ np.array([0, 1.0, 0])
    dv_b = dv + b * east_b * np.r_[0.0, np.diff(t)][:, None]
    ins = integrate(t, dth, dv_b, C[0], np.zeros(3), r[0])
    h, _ = _h_err(0.0, ins.r_e, r)
    k = int(60 * 20)
    assert h[k] == pytest.approx(0.5 * b * 60.0**2, rel=0.02)
    w_s = np.sqrt(9.806 / 6.371e6)
    first = h[: 3000 * 20]
    assert first.max() == pytest.approx(2 * b / w_s**2, rel=0.05)
    assert t[np.argmax(first)] == pytest.approx(np.pi / w_s, rel=0.05)


def test_gyro_bias_cubic_growth():
    """North gyro bias eps tilts the platform: position error ~ g eps t^3 / 6 early."""
    t, r, C, dth, dv = _static(120.0, 100.0)
    eps = np.radians(1.0 / 3600.0)  # 1 deg/h
    north_b = C[0].T @ frames.C_en(np.radians(45.0), np.radians(7.0)) @ np.array([1.0, 0, 0])
    dth_b = dth + eps * north_b * np.r_[0.0, np.diff(t)][:, None]
    ins = integrate(t, dth_b, dv, C[0], np.zeros(3), r[0])
    h, _ = _h_err(0.0, ins.r_e, r)
    assert h[-1] == pytest.approx(9.806 * eps * 120.0**3 / 6, rel=0.05)


def test_initial_tilt_gives_g_tilt_t2():
    """A tilt delta about north gives an east acceleration error g delta: 0.5 g delta t^2."""
    t, r, C, dth, dv = _static(60.0, 100.0)
    delta = 1e-4
    C_en = frames.C_en(np.radians(45.0), np.radians(7.0))
    tilt = C_en @ frames.rotvec_to_dcm(np.array([delta, 0, 0])) @ C_en.T
    ins = integrate(t, dth, dv, tilt @ C[0], np.zeros(3), r[0])
    h, _ = _h_err(0.0, ins.r_e, r)
    assert h[-1] == pytest.approx(0.5 * 9.806 * delta * 60.0**2, rel=0.03)


def test_step_api_matches_batch(acceptance):
    tr, (C, v, r) = acceptance
    tr = tr.iloc[:2001]
    dth, dv = tr.filter(like="dtheta_b").to_numpy(), tr.filter(like="dv_b_").to_numpy()
    t = tr.index.to_numpy()
    ins = integrate(t, dth, dv, C[0], v[0], r[0])
    sd = Strapdown(C[0], v[0], r[0])
    for k in range(1, len(t)):
        sd.step(dth[k], dv[k], t[k] - t[k - 1])
    np.testing.assert_allclose(sd.r, ins.r_e[-1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(sd.C, ins.C_eb[-1], rtol=0, atol=1e-12)


def test_gravity_model_selectable():
    with pytest.raises(ValueError, match="jsbsim"):
        integrate(np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 3)), np.eye(3), np.zeros(3),
                  np.array([earth.A_M, 0, 0]), gravity="flat")


# ------------------------------------------------------------------ exact increments
# The closed-form motions below get the increments a perfect integrating IMU would output:
# dtheta_k = integral of w_ib_b, dv_k = integral of f_ib_b over (t_{k-1}, t_k], by an
# 8-point Gauss-Legendre rule per interval. For an integrand analytic on the interval the
# rule's error is f^(16) h^17 (8!)^4 / (17 (16!)^3) (Abramowitz & Stegun 25.4.30): with
# |f^(16)| <= |f| (w_max)^16 and w_max h <= 0.7 rad here, that is < 1e-14 |f| h, and
# test_gauss_legendre_matches_adaptive_quadrature checks it against scipy's adaptive quad
# at 1e-13. Nothing here uses the strapdown's coning/sculling relations.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def _exact_increments(t, w_fun, f_fun):
    """(dtheta, dv) rows over (t_{k-1}, t_k] (row 0 zero) of w_fun(t) and f_fun(t), each
    mapping an array of times (M,) to (M, 3)."""
    mid, half = 0.5 * (t[1:] + t[:-1]), 0.5 * np.diff(t)
    nodes = (mid[:, None] + half[:, None] * _GL_X[None, :]).ravel()
    out = []
    for fun in (w_fun, f_fun):
        vals = fun(nodes).reshape(mid.size, _GL_X.size, 3)
        inc = np.zeros((t.size, 3))
        inc[1:] = half[:, None] * np.einsum("j,njk->nk", _GL_W, vals)
        out.append(inc)
    return out[0], out[1]


def _g_e(r, model="jsbsim"):
    """Gravity (gravitation minus centrifugal) with the strapdown's constants, ECEF."""
    gm, j2, a = GRAVITY_MODELS[model]
    w = earth.earth_rate_e()
    return earth.gravitation_j2_e(r, gm=gm, j2=j2, a=a) - np.cross(w, np.cross(w, r))


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(np.shape(a) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1.0
    return out


_LAT, _LON = np.radians(45.0), np.radians(7.0)


def _coning(duration_s, rate_hz, beta=0.02, w_cone=2 * np.pi * 0.5):
    """Classic coning on the ground: C_nb(t) = Rz(W t) Rx(beta) Rz(-W t). Its body rate
    relative to n is skew^-1(C_nb^T dC_nb/dt) = W (C_nb^T e_z - e_z)
    = W (-sin b sin Wt, sin b cos Wt, cos b - 1); add the Earth rate C_bn C_ne w_ie. The
    specific force of a point at rest is -C_bn C_ne g_e(r) (Groves eq 2.85)."""
    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    r0 = frames.lla_to_ecef(_LAT, _LON, 300.0)
    C_ne = frames.C_ne(_LAT, _LON)
    w_ie_n, f_n = C_ne @ earth.earth_rate_e(), -C_ne @ _g_e(r0)
    rx = frames.rotvec_to_dcm(np.array([beta, 0.0, 0.0]))

    def C_nb(tt):
        return _rz(w_cone * tt) @ rx @ _rz(-w_cone * tt)

    def w_fun(tt):
        C = C_nb(tt)
        return w_cone * (C[:, 2, :] - [0.0, 0.0, 1.0]) + np.einsum("nji,j->ni", C, w_ie_n)

    def f_fun(tt):
        return np.einsum("nji,j->ni", C_nb(tt), f_n)
    C = frames.C_en(_LAT, _LON) @ C_nb(t)
    r = np.broadcast_to(r0, (t.size, 3)).copy()
    dth, dv = _exact_increments(t, w_fun, f_fun)
    return t, r, C, dth, dv


def _circle(duration_s, rate_hz, speed=60.0, bank_deg=30.0):
    """Coordinated level turn in closed form: heading psi = w t, w = g tan(phi) / V,
    lat/lon from the exact NED-rate relations (R_N + h) lat' = vn, (R_E + h) cos(lat) lon'
    = ve (dense ODE solution to 1e-12). Body rate w_ib_b = w_nb_b + C_bn (w_ie_n + w_en_n),
    w_nb_b = (0, w sin phi, w cos phi) for constant bank, zero pitch (Euler-rate relation,
    Groves eq 2.58); specific force from Groves eq 5.54 with h constant:
    f_n = dv_n/dt - g_n + (w_en_n + 2 w_ie_n) x v_n, dv_n/dt = V w (-sin psi, cos psi, 0)."""
    from scipy.integrate import solve_ivp

    h = 1500.0
    phi = np.radians(bank_deg)
    w = 9.80665 * np.tan(phi) / speed

    def rhs(tt, y):
        R_N, R_E = earth.radii(y[0])
        return [speed * np.cos(w * tt) / (R_N + h),
                speed * np.sin(w * tt) / ((R_E + h) * np.cos(y[0]))]
    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    sol = solve_ivp(rhs, (0, t[-1]), [_LAT, _LON], dense_output=True,
                    rtol=1e-12, atol=1e-15, method="DOP853")

    def state(tt):
        lat, lon = sol.sol(tt)
        v_n = np.column_stack([speed * np.cos(w * tt), speed * np.sin(w * tt),
                               np.zeros_like(tt)])
        C_nb = frames.euler_to_dcm(np.full_like(tt, phi), np.zeros_like(tt), w * tt)
        return lat, lon, v_n, C_nb

    def w_fun(tt):
        lat, lon, v_n, C_nb = state(tt)
        w_n = earth.earth_rate_n(lat) + earth.transport_rate_n(lat, h, v_n[:, 0], v_n[:, 1])
        w_nb_b = np.column_stack([np.zeros_like(tt), np.full_like(tt, w * np.sin(phi)),
                                  np.full_like(tt, w * np.cos(phi))])
        return w_nb_b + np.einsum("nji,nj->ni", C_nb, w_n)

    def f_fun(tt):
        lat, lon, v_n, C_nb = state(tt)
        C_ne = frames.C_ne(lat, lon)
        r = frames.lla_to_ecef(lat, lon, np.full_like(lat, h))
        g_n = np.einsum("nij,nj->ni", C_ne, _g_e(r))
        a_n = speed * w * np.column_stack([-np.sin(w * tt), np.cos(w * tt), np.zeros_like(tt)])
        w_en = earth.transport_rate_n(lat, h, v_n[:, 0], v_n[:, 1])
        f_n = a_n - g_n + np.cross(w_en + 2.0 * earth.earth_rate_n(lat), v_n)
        return np.einsum("nji,nj->ni", C_nb, f_n)
    lat, lon, v_n, C_nb = state(t)
    r = frames.lla_to_ecef(lat, lon, np.full_like(lat, h))
    C_en = frames.C_en(lat, lon)
    v = np.einsum("nij,nj->ni", C_en, v_n)
    C = C_en @ C_nb
    dth, dv = _exact_increments(t, w_fun, f_fun)
    return t, r, v, C, dth, dv, (w_fun, f_fun)


# quad reports reaching machine precision on these 10 ms intervals; the agreement is the test
@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
def test_gauss_legendre_matches_adaptive_quadrature():
    """The fixed rule against scipy's adaptive quad (relative 1e-12) on sampled intervals of
    both motions, component by component: agreement at 1e-12 relative (1e-15 absolute)."""
    from scipy.integrate import quad

    t, r, v, C, dth, dv, (w_fun, f_fun) = _circle(2.0, 100.0)
    for k in (1, 57, 200):
        for j in range(3):
            for inc, fun in ((dth, w_fun), (dv, f_fun)):
                ref = quad(lambda s: fun(np.array([s]))[0, j], t[k - 1], t[k],
                           epsabs=0.0, epsrel=1e-12)[0]
                assert abs(inc[k, j] - ref) <= 1e-12 * abs(ref) + 1e-15, (k, j, inc[k, j] - ref)


def test_ideal_coning_motion():
    """Classic coning at 0.5 Hz, beta = 0.02 rad, 100 Hz: the algorithm's residual coning
    drift (test_two_sample_coning_drift_matches_formula) is
    sin^2(b) W lambda^4 / 60 = 2.6e-11 rad/s here (lambda = W h = 0.0314), i.e. 1.6e-8 rad
    in 600 s, and its tilt share (b times smaller) gives g * 3e-10 rad * t^2 / 2 < 1 mm;
    the position limit 0.01 m and attitude limit 1e-7 rad leave that ten-fold margin."""
    t, r, C, dth, dv = _coning(600.0, 100.0)
    ins = integrate(t, dth, dv, C[0], np.zeros(3), r[0])
    h, _ = _h_err(0.0, ins.r_e, r)
    assert h[-1] <= 0.01, h[-1]
    att = frames.dcm_to_rotvec(np.einsum("nji,njk->nik", C, ins.C_eb))
    assert np.abs(att).max() < 1e-7, np.abs(att).max()


def _coning_drift_formula(beta, w_cone, h):
    """Residual coning drift rate (rad/s, about the cone axis) of the strapdown's attitude
    algorithm phi = dth_k + 1/12 dth_{k-1} x dth_k under classic coning, to O(beta^4).

    With a = sin(beta) and lambda = W h, the exact increments have transverse parts of length
    2 a sin(lambda/2) turning by lambda per interval, so the algorithm's coning term along the
    cone axis is (1/12) 4 a^2 sin^2(lambda/2) sin(lambda) per interval, while the true
    rotation vector over the interval carries (1/2) integral(alpha x w) dt
    = (a^2/2)(lambda - sin lambda) (Bortz's equation to second order; the method of
    Ignagni, "Optimal strapdown attitude integration algorithms", JGCD 13(2), 1990, and
    Savage, Strapdown Analytics 2nd ed., §7.1.1.1). The drift rate is the difference per h:
        eps = [a^2 sin^2(lambda/2) sin(lambda) / 3 - a^2 (lambda - sin lambda) / 2] / h
            = -(W a^2 / 2) lambda^4 / 30 + O(lambda^6).
    (Ignagni's classic two-subsample algorithm, 2/3 dth_1 x dth_2 over a double interval,
    has -(W a^2 / 2) lambda^4 / 960 with lambda over the double interval: a different
    algorithm from the current-plus-previous-sample one used here.)"""
    a2 = np.sin(beta) ** 2
    lam = w_cone * h
    return (a2 * np.sin(lam / 2) ** 2 * np.sin(lam) / 3 - a2 * (lam - np.sin(lam)) / 2) / h


@pytest.mark.parametrize("f_cone_hz, rate_hz", [(2.0, 100.0), (5.0, 100.0), (10.0, 200.0),
                                                 (20.0, 200.0), (40.0, 400.0)])
def test_two_sample_coning_drift_matches_formula(f_cone_hz, rate_hz):
    """Exact increments of classic coning (beta = 0.05 rad) over 20 s; the attitude error
    about the cone axis (n-frame z) grows at the formula's rate. The formula neglects
    O(beta^2) = 0.25 % relative terms; the error's periodic part (amplitude ~ the per-
    interval error) biases a least-squares slope over >= 40 cycles by far less, so 0.5 %
    covers both. (Measured: within 5e-5 relative at beta = 0.05, 4e-6 at 0.002.)"""
    beta, w_cone = 0.05, 2 * np.pi * f_cone_hz
    t, r, C, dth, dv = _coning(20.0, rate_hz, beta=beta, w_cone=w_cone)
    ins = integrate(t, dth, dv, C[0], np.zeros(3), r[0])
    C_ne = frames.C_ne(_LAT, _LON)
    # attitude error in n: C_nb(ins) C_bn(true) = Rot(err_n)
    err = frames.dcm_to_rotvec(C_ne @ ins.C_eb @ np.swapaxes(C, 1, 2) @ C_ne.T)
    slope = np.polyfit(t, err[:, 2], 1)[0]
    expected = _coning_drift_formula(beta, w_cone, 1.0 / rate_hz)
    assert slope == pytest.approx(expected, rel=0.005), (slope, expected)


@pytest.mark.parametrize("duration_s, limit_m", [(600.0, 0.01), (3600.0, 1.0)])
def test_ideal_coordinated_turn(duration_s, limit_m):
    """Exact increments of a steady 30 deg turn: w and f are constant in the body but for
    the slow Earth/transport rates, so coning and sculling are nil and the mechanization's
    own truncation (second order in the 0.16 rad/s turn rate over 10 ms) is what remains.
    Vertical channel included: over an hour of ideal data it stays well within 1 m."""
    t, r, v, C, dth, dv, _ = _circle(duration_s, 100.0)
    ins = integrate(t, dth, dv, C[0], v[0], r[0])
    h, d = _h_err(0.0, ins.r_e, r)
    assert h[-1] <= limit_m and h.max() <= limit_m, h.max()
