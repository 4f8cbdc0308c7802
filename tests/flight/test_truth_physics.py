"""Truth is physics, not smoke: steady flight, kinematic consistency, increments."""
from __future__ import annotations

import numpy as np
import pytest

from harness import conventions as c
from harness import earth, frames
from harness.config import load_aircraft
from harness.flight.truth import c_ie

from flight_cache import flown


def _C_nb(tr):
    return frames.quat_to_dcm(c.vec(tr, c.QUAT_COLS))


def _f_cg(tr, lever):
    f = c.vec(tr, c.SPECIFIC_FORCE_COLS)
    w = c.vec(tr, c.RATE_COLS)
    wd = c.vec(tr, c.ANG_ACCEL_COLS)
    lev = np.broadcast_to(np.asarray(lever), f.shape)
    return f - np.cross(wd, lev) - np.cross(w, np.cross(w, lev))


def test_truth_has_required_columns_and_validates(acceptance_c172x):
    tr = acceptance_c172x.truth
    c.validate(tr, c.TRUTH_COLS, "truth")
    dt = np.diff(tr.index.to_numpy())
    assert np.allclose(dt, 1 / 200.0, rtol=0, atol=1e-9)
    assert tr.index[-1] > 600.0, "acceptance flies about ten minutes"
    assert np.all(tr[list(c.DTHETA_COLS + c.DV_COLS)].iloc[0] == 0.0)


@pytest.mark.parametrize("aircraft", ["c172x", "global5000", "737"])
def test_steady_level_flight_specific_force_and_rates(aircraft):
    tr = flown("level_short", aircraft).truth
    seg = tr.loc[20.0:60.0]
    C_nb = _C_nb(seg)
    f_n = np.einsum("nij,nj->ni", C_nb, c.vec(seg, c.SPECIFIC_FORCE_COLS))
    g = earth.normal_gravity(seg.lat_rad.to_numpy(), seg.alt_m.to_numpy())
    # Unaccelerated flight: the accelerometers read minus gravity, (0, 0, -g) in NED.
    assert np.all(np.abs(f_n.mean(axis=0) - [0.0, 0.0, -g.mean()]) < 0.05)
    # In body axes: -C_bn g_n, i.e. (g sin theta, ~0, -g cos theta) for small roll.
    f_b_expected = -np.einsum("nji,j->ni", C_nb, [0.0, 0.0, g.mean()])
    assert np.all(np.abs((c.vec(seg, c.SPECIFIC_FORCE_COLS) - f_b_expected).mean(0)) < 0.05)
    # Body rate of a level, constant-heading flight = Earth rate + transport rate, plus the
    # (small) attitude rate the autopilot leaves: p = phi' - psi' sin(theta), q = theta' cos(phi)
    # + psi' sin(phi) cos(theta), r = -theta' sin(phi) + psi' cos(phi) cos(theta).
    w_n = earth.earth_rate_n(seg.lat_rad.to_numpy()) + earth.transport_rate_n(
        seg.lat_rad.to_numpy(), seg.alt_m.to_numpy(), seg.vn_m_s.to_numpy(), seg.ve_m_s.to_numpy())
    w_b_expected = np.einsum("nji,nj->ni", C_nb, w_n)
    t = seg.index.to_numpy()
    phi, th = seg.roll_rad.to_numpy(), seg.pitch_rad.to_numpy()
    psi = np.unwrap(seg.yaw_rad.to_numpy())
    d = lambda x: np.gradient(x, t)  # noqa: E731
    att_rate_b = np.column_stack([
        d(phi) - d(psi) * np.sin(th),
        d(th) * np.cos(phi) + d(psi) * np.sin(phi) * np.cos(th),
        -d(th) * np.sin(phi) + d(psi) * np.cos(phi) * np.cos(th)])
    # steady: the attitude rate is small compared with a maneuver (< 0.03 deg/s)
    assert np.all(np.abs(att_rate_b.mean(axis=0)) < 5e-4)
    err = (c.vec(seg, c.RATE_COLS) - w_b_expected - att_rate_b).mean(axis=0)
    assert np.all(np.abs(err) < 1e-6), err


def test_ned_velocity_integrates_to_position(acceptance_c172x):
    tr = acceptance_c172x.truth.loc[:600.0]
    t = tr.index.to_numpy()
    lat, alt = tr.lat_rad.to_numpy(), tr.alt_m.to_numpy()
    R_N, R_E = earth.radii(lat)
    dt = np.diff(t)
    mid = lambda x: 0.5 * (x[1:] + x[:-1])  # noqa: E731
    dlat = np.sum(mid(tr.vn_m_s.to_numpy() / (R_N + alt)) * dt)
    dlon = np.sum(mid(tr.ve_m_s.to_numpy() / ((R_E + alt) * np.cos(lat))) * dt)
    dalt = -np.sum(mid(tr.vd_m_s.to_numpy()) * dt)
    north_err = (lat[0] + dlat - lat[-1]) * (R_N[-1] + alt[-1])
    east_err = (tr.lon_rad.iloc[0] + dlon - tr.lon_rad.iloc[-1]) * (R_E[-1] + alt[-1]) * np.cos(lat[-1])
    up_err = alt[0] + dalt - alt[-1]
    assert abs(north_err) < 0.5 and abs(east_err) < 0.5 and abs(up_err) < 0.5, (
        north_err, east_err, up_err)


def test_velocity_derivative_matches_specific_force(acceptance_c172x):
    """dv_e/dt = C_eb f_b + g_e - 2 Omega x v_e (Groves eq 5.36), RMS within 0.05 m/s^2."""
    tr = acceptance_c172x.truth
    lever = load_aircraft("c172x").imu_lever_arm_b_m
    t = tr.index.to_numpy()
    r = c.vec(tr, c.ECEF_POS_COLS)
    v = c.vec(tr, c.ECEF_VEL_COLS)
    a = (v[2:] - v[:-2]) / (t[2:] - t[:-2])[:, None]
    w_ie = earth.earth_rate_e()
    g = earth.jsbsim_gravitation_e(r) - np.cross(w_ie, np.cross(w_ie, r))
    f_e_expected = a - g[1:-1] + 2 * np.cross(w_ie, v[1:-1])
    C_en = frames.C_en(tr.lat_rad.to_numpy(), tr.lon_rad.to_numpy())
    C_eb = C_en @ _C_nb(tr)
    f_e = np.einsum("nij,nj->ni", C_eb, _f_cg(tr, lever))[1:-1]
    rms = np.sqrt(np.mean(np.sum((f_e - f_e_expected) ** 2, axis=1)))
    assert rms < 0.05, rms


def _inertial_strapdown(tr):
    """Rebuild attitude and inertial velocity of the IMU point from the truth increments
    (two-sample coning/sculling, Savage), to check the increments sum to the motion."""
    t = tr.index.to_numpy()
    dth, dv = c.vec(tr, c.DTHETA_COLS), c.vec(tr, c.DV_COLS)
    C_ib = c_ie(t[:1])[0] @ frames.C_en(tr.lat_rad.iloc[0], tr.lon_rad.iloc[0]) @ _C_nb(tr.iloc[:1])[0]
    return C_ib, dth, dv


def _rebuild_inertial(tr, lever):
    """Attitude and inertial velocity of the IMU point rebuilt from the truth increments with
    the two-sample coning/sculling relations (Savage), next to the recorded ones."""
    t = tr.index.to_numpy()
    C_eb = frames.C_en(tr.lat_rad.to_numpy(), tr.lon_rad.to_numpy()) @ _C_nb(tr)
    C_ib_true = c_ie(t) @ C_eb
    w_ie = earth.earth_rate_e()
    r_e = c.vec(tr, c.ECEF_POS_COLS) + np.einsum("nij,j->ni", C_eb, lever)
    w_eb = c.vec(tr, c.RATE_COLS) - np.einsum("nji,j->ni", C_eb, w_ie)
    v_e = c.vec(tr, c.ECEF_VEL_COLS) + np.einsum("nij,nj->ni", C_eb, np.cross(w_eb, lever))
    v_i_true = np.einsum("nij,nj->ni", c_ie(t), v_e + np.cross(w_ie, r_e))
    g_i = np.einsum("nij,nj->ni", c_ie(t), earth.jsbsim_gravitation_e(r_e))
    dth, dv = c.vec(tr, c.DTHETA_COLS), c.vec(tr, c.DV_COLS)
    C = C_ib_true[0].copy()
    v = v_i_true[0].copy()
    for k in range(1, len(t)):
        scul = 0.5 * np.cross(dth[k], dv[k]) + (np.cross(dth[k - 1], dv[k])
                                                 + np.cross(dv[k - 1], dth[k])) / 12.0
        v = v + C @ (dv[k] + scul) + 0.5 * (g_i[k] + g_i[k - 1]) * (t[k] - t[k - 1])
        phi = dth[k] + np.cross(dth[k - 1], dth[k]) / 12.0
        C = C @ frames.rotvec_to_dcm(phi)
    att_err = frames.dcm_to_rotvec(C_ib_true[-1].T @ C)
    return att_err, v - v_i_true[-1]


def test_inverted_increments_reproduce_attitude_and_velocity():
    """The "inverted" mode solves the increments from the samples, so the relations rebuild
    the motion to the fixed-point solver's residual (1e-8 rad, 1e-5 m/s in 600 s)."""
    tr = flown("acceptance", "c172x", truth_increments="inverted").truth.loc[:600.0]
    att_err, v_err = _rebuild_inertial(tr, np.asarray(load_aircraft("c172x").imu_lever_arm_b_m))
    assert np.linalg.norm(att_err) < 1e-8, att_err
    assert np.linalg.norm(v_err) < 1e-5, v_err


def truncation_budget(tr, sim_step_s: float):
    """Bounds on the attitude error eps(t) (rad) and the horizontal position error (m) of
    ideal increments integrated by the strapdown against JSBSim's own state.

    JSBSim's attitude is a second-order integration of its body rate with step h (Buss's
    augmented method); the exact rotation vector over a step is h w + h^2/2 wdot
    + h^3/6 wddot + h^3/12 w x wdot + O(h^4) (Bortz's equation expanded), of which a
    second-order method keeps the first two. The wddot term is linear in w, so its sum
    along the flight telescopes to (h^2/6)(wdot(t) - wdot(0)), at most (h^2/3) max|wdot|;
    the non-commutative term accumulates:
        eps(t) <= (h^2/12) integral_0^t |w x wdot| dt + (h^2/3) max|wdot|.
    The increments' trapezoid error telescopes the same way (to h^2/12 |delta f'|) and the
    strapdown's own residuals (coning/sculling, exact for linearly varying rates) are
    O(h_imu^4): both orders of magnitude below. A tilt eps gives a horizontal acceleration
    error g eps, so the position error is at most g integral integral eps."""
    t = tr.index.to_numpy()
    w, wd = c.vec(tr, c.RATE_COLS), c.vec(tr, c.ANG_ACCEL_COLS)
    dt = np.r_[0.0, np.diff(t)]
    h2 = sim_step_s**2
    eps = (h2 / 12.0 * np.cumsum(np.linalg.norm(np.cross(w, wd), axis=1) * dt)
           + h2 / 3.0 * np.linalg.norm(wd, axis=1).max())
    pos = c.G0_M_S2 * np.cumsum(np.cumsum(eps * dt) * dt)
    return eps, pos


def test_ideal_imu_chain_within_truncation_budget():
    """Integrated increments (JSBSim at 1 kHz) through the strapdown at 200 Hz on a minute
    of turn, elevator doublet and aileron 3-2-1-1: the attitude error never exceeds the
    truncation budget eps(t) and the horizontal error stays within its position bound.
    (Measured: attitude peak 1.1e-6 rad against a 1.4e-6 rad budget during the 3-2-1-1,
    position 0.3 mm against 28 mm.)"""
    from harness.flight.fly import MIN_INTEGRATED_SIM_RATE_HZ
    from harness.nav.lever import truth_at_imu
    from harness.nav.strapdown import integrate

    tr = flown("maneuvers_short", "c172x").truth
    C, v, r = truth_at_imu(tr, load_aircraft("c172x").imu_lever_arm_b_m)
    ins = integrate(tr.index.to_numpy(), c.vec(tr, c.DTHETA_COLS), c.vec(tr, c.DV_COLS),
                    C[0], v[0], r[0])
    att = np.linalg.norm(frames.dcm_to_rotvec(np.einsum("nji,njk->nik", C, ins.C_eb)), axis=1)
    lat, lon, _ = frames.ecef_to_lla(r)
    d_n = np.einsum("nij,nj->ni", frames.C_ne(lat, lon), ins.r_e - r)
    eps, pos = truncation_budget(tr, 1.0 / MIN_INTEGRATED_SIM_RATE_HZ)
    assert np.all(att <= eps), (att / eps).max()
    horiz = np.hypot(d_n[:, 0], d_n[:, 1])
    assert np.all(horiz <= pos + 1e-6), (horiz - pos).max()


def test_integrated_increments_rebuild_attitude_and_velocity(acceptance_c172x):
    """Physical increments rebuild JSBSim's attitude and inertial velocity to its truncation
    budget: attitude within eps(600 s), velocity within g integral(eps) (the tilt error
    turns gravity into a velocity error)."""
    tr = acceptance_c172x.truth.loc[:600.0]
    from harness.flight.fly import MIN_INTEGRATED_SIM_RATE_HZ

    att_err, v_err = _rebuild_inertial(tr, np.asarray(load_aircraft("c172x").imu_lever_arm_b_m))
    eps, _ = truncation_budget(tr, 1.0 / MIN_INTEGRATED_SIM_RATE_HZ)
    v_bound = c.G0_M_S2 * np.sum(eps * np.r_[0.0, np.diff(tr.index.to_numpy())])
    assert np.linalg.norm(att_err) < eps[-1], (att_err, eps[-1])
    assert np.linalg.norm(v_err) < v_bound, (v_err, v_bound)
