"""The filter's linear error model against the nonlinear code it linearises.

Phi: perturb the initial strapdown state and the IMU corrections by a small error x0,
integrate both trajectories over a maneuvering stretch of the JSBSim acceptance flight, and
compare the difference with Phi x0. H: finite differences of the antenna position /
velocity and of the pseudorange / range-rate predictions.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from harness import conventions as c
from harness import frames
from harness.config import load_aircraft
from harness.nav import measurements as meas
from harness.nav.error_model import ErrorModel, NoiseModel, layout
from harness.nav.free import truth_initial_state
from harness.nav.lever import truth_at_imu
from harness.nav.strapdown import SegmentIntegrator
from harness.sensors.imu import emulate_imu
from harness.sensors.presets import load_imu_spec

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402

RATE = 100.0


@pytest.fixture(scope="module")
def stretch():
    """40 s of the acceptance flight from the start of the first turn, ideal increments."""
    truth = flown("acceptance", "c172x").truth
    ac = load_aircraft("c172x")
    sub = truth.loc[35.0:75.0]
    imu, _ = emulate_imu(sub, load_imu_spec("ideal"), np.random.default_rng(0), rate_hz=RATE)
    t = imu.index.to_numpy()
    return sub, t, c.vec(imu, c.DTHETA_COLS), c.vec(imu, c.DV_COLS), ac


def _psi(C_pert, C_nom):
    d = C_pert @ C_nom.T
    return 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])


@pytest.mark.parametrize("scale_factors", [False, True])
def test_transition_matches_perturbed_strapdown(stretch, scale_factors):
    sub, t, dth, dv, ac = stretch
    C0, v0, r0 = truth_initial_state(sub, t[0], ac.imu_lever_arm_b_m)
    lay = layout("loose", scale_factors, gnss_gm=False)
    x0 = np.zeros(lay.n)
    x0[0:3] = [3.0, -2.0, 1.5]            # m
    x0[3:6] = [0.05, 0.03, -0.02]         # m/s
    x0[6:9] = [2e-4, -1.5e-4, 3e-4]       # rad
    x0[9:12] = [2e-3, -1e-3, 1.5e-3]      # residual accel bias, m/s^2
    x0[12:15] = [1e-5, -2e-5, 1.5e-5]     # residual gyro bias, rad/s
    if scale_factors:
        x0[15:18] = [3e-4, -2e-4, 4e-4]
        x0[18:21] = [5e-4, 3e-4, -4e-4]
    nom = SegmentIntegrator(t, dth, dv, C0, v0, r0)
    nom.run_to(len(t) - 1)
    # the perturbed run: state off by x0, and the corrections off so that the corrected
    # outputs carry x_ba, x_bg (and the scale-factor residuals)
    pert = SegmentIntegrator(t, dth, dv, frames.rotvec_to_dcm(x0[6:9]) @ C0, v0 + x0[3:6],
                             r0 + x0[0:3])
    pert.ba[:] = -x0[9:12]
    pert.bg[:] = -x0[12:15]
    if scale_factors:
        pert.sa[:] = -x0[15:18]
        pert.sg[:] = -x0[18:21]
    pert.run_to(len(t) - 1)
    em = ErrorModel(lay, NoiseModel(0, 0, 0, 0), "jsbsim", sub_samples=10)
    Phi = em.transition(nom.C_out, nom.r_out, nom.dth_c, nom.dv_c, nom.dt, 0, len(t) - 1)
    pred = Phi @ x0
    dr = pert.r - nom.r
    dvv = pert.v - nom.v
    psi = _psi(pert.C, nom.C)
    # 40 s with turns: position grows to tens of metres, velocity to ~1 m/s
    assert np.linalg.norm(dr - pred[0:3]) < 0.01 * np.linalg.norm(dr) + 0.02
    assert np.linalg.norm(dvv - pred[3:6]) < 0.01 * np.linalg.norm(dvv) + 1e-3
    assert np.linalg.norm(psi - pred[6:9]) < 0.01 * np.linalg.norm(psi) + 2e-6
    assert np.linalg.norm(dr - x0[0:3]) > 2.0  # the error grew: the test has teeth


def test_sub_step_rate_changes_phi_little(stretch):
    """10 Hz covariance sub-steps against 100 Hz (every IMU sample) over 40 s."""
    sub, t, dth, dv, ac = stretch
    C0, v0, r0 = truth_initial_state(sub, t[0], ac.imu_lever_arm_b_m)
    nom = SegmentIntegrator(t, dth, dv, C0, v0, r0)
    nom.run_to(len(t) - 1)
    lay = layout("loose", False, gnss_gm=False)
    phis = [ErrorModel(lay, NoiseModel(0, 0, 0, 0), "jsbsim", n).transition(
        nom.C_out, nom.r_out, nom.dth_c, nom.dv_c, nom.dt, 0, len(t) - 1) for n in (1, 10)]
    x0 = np.r_[np.ones(3), 0.1 * np.ones(3), 1e-4 * np.ones(3), 1e-3 * np.ones(3),
               1e-5 * np.ones(3)]
    a, b = phis[0] @ x0, phis[1] @ x0
    assert np.linalg.norm(a[:3] - b[:3]) < 0.005 * np.linalg.norm(a[:3])


def _state(stretch, k):
    sub, t, dth, dv, ac = stretch
    C, v, r = truth_at_imu(sub.iloc[[2 * k]], ac.imu_lever_arm_b_m)
    return C[0], v[0], r[0], c.vec(sub.iloc[[2 * k]], c.RATE_COLS)[0]


def _perturbed(C, v, r, x):
    return frames.rotvec_to_dcm(x[6:9]) @ C, v + x[3:6], r + x[0:3]


def _random_error(rng, n):
    """Position (1 m), velocity (0.1 m/s), attitude and gyro residual (1e-3) errors."""
    x = np.zeros(n)
    x[0:3] = rng.normal(0, 1.0, 3)
    x[3:6] = rng.normal(0, 0.1, 3)
    x[6:9] = rng.normal(0, 1e-3, 3)
    x[12:15] = rng.normal(0, 1e-3, 3)
    return x


def test_loose_measurement_jacobian(stretch):
    C, v, r, w = _state(stretch, 500)
    lever = np.array([1.2, -0.3, -1.8])
    lay = layout("loose", False, gnss_gm=False)
    lat, lon, alt = frames.ecef_to_lla(r)
    fix = (lat, lon, alt, 0.0, 0.0, 0.0)
    m0 = meas.loose(lay, C, v, r, w, lever, fix, np.ones(6))
    rng = np.random.default_rng(4)
    for _ in range(5):
        x = _random_error(rng, lay.n)
        Cp, vp, rp = _perturbed(C, v, r, x)
        m1 = meas.loose(lay, Cp, vp, rp, w + x[12:15], lever, fix, np.ones(6))
        assert np.allclose(m1.dz - m0.dz, m0.H @ x, atol=2e-5)


def test_tight_measurement_jacobian(stretch):
    C, v, r, w = _state(stretch, 500)
    lever = np.array([1.2, -0.3, -1.8])
    lay = layout("tight", False)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(6, 3))
    u[:, 2] = np.abs(u[:, 2])
    u /= np.linalg.norm(u, axis=1)[:, None]
    up = frames.C_en(*frames.ecef_to_lla(r)[:2])
    sats = {"pos": r + (up @ (u * [1, 1, -1]).T).T * 2.2e7, "vel": rng.normal(0, 2e3, (6, 3)),
            "pr": np.full(6, 2.2e7), "rr": np.zeros(6), "sat_clock": np.zeros(6),
            "sat_clock_drift": np.zeros(6), "iono": np.zeros(6), "tropo": np.zeros(6),
            "sigma_pr": np.ones(6), "sigma_rr": np.ones(6), "elevation": np.full(6, 0.5),
            "prn": np.arange(1, 7)}
    m0 = meas.tight(lay, C, v, r, w, lever, sats)
    for _ in range(5):
        x = _random_error(rng, lay.n)
        Cp, vp, rp = _perturbed(C, v, r, x)
        m1 = meas.tight(lay, Cp, vp, rp, w + x[12:15], lever, sats)
        d, lin = m1.dz - m0.dz, m0.H @ x
        assert np.allclose(d[:6], lin[:6], atol=1e-5)  # pseudoranges: mm-exact to first order
        # range rates: H leaves out the turn of the line of sight with position,
        # |v_sat - v_ant| / rho per metre ~ 1e-4 (m/s)/m, as tightly coupled filters do
        assert np.allclose(d[6:], lin[6:], atol=1e-3)
    assert np.all(m0.H[:6, lay.clock] == -1.0) and np.all(m0.H[6:, lay.clock + 1] == -1.0)
