"""The lean Kalman steps and the fused gate (harness.nav.kernels) give filterpy's and the
plain-numpy gate's numbers bit for bit (they replace them in the filter loop for speed;
tests/nav/test_reference_outputs.py checks the same on whole runs)."""
from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from harness.nav import kernels

RNG = np.random.default_rng(20261215)


def _problem(n, m):
    A = RNG.standard_normal((n, n))
    P = A @ A.T + np.eye(n)
    H = RNG.standard_normal((m, n))
    R = np.diag(RNG.uniform(0.1, 2.0, m))
    F = np.eye(n) + 0.05 * RNG.standard_normal((n, n))
    Q = np.diag(RNG.uniform(0.0, 0.1, n))
    return P, H, R, F, Q, RNG.standard_normal((n, 1)), RNG.standard_normal((m, 1))


@pytest.mark.parametrize("n,m", [(18, 6), (18, 3), (21, 6), (15, 1), (40, 24)])
def test_predict_and_update_are_filterpys_bit_for_bit(n, m):
    for _ in range(10):
        P, H, R, F, Q, x0, z = _problem(n, m)
        ref, ours = KalmanFilter(dim_x=n, dim_z=m), KalmanFilter(dim_x=n, dim_z=m)
        for kf in (ref, ours):
            kf.x, kf.P = x0.copy(), P.copy()
        ref.predict(F=F, Q=Q)
        kernels.kf_predict(ours, F, Q)
        assert np.array_equal(ref.x, ours.x) and np.array_equal(ref.P, ours.P)
        ref.update(z, R=R, H=H)
        kernels.kf_update(ours, z, R, H)
        assert ours.x.shape == (n, 1)
        assert np.array_equal(ref.x, ours.x) and np.array_equal(ref.P, ours.P)


@pytest.mark.filterwarnings("ignore:invalid value encountered in inv:RuntimeWarning")
def test_update_with_a_singular_innovation_covariance_raises():
    # (numpy's gufunc warns before the fall-back through np.linalg.inv raises)
    kf = KalmanFilter(dim_x=3, dim_z=2)
    kf.x, kf.P = np.zeros((3, 1)), np.zeros((3, 3))
    with pytest.raises(np.linalg.LinAlgError):
        kernels.kf_update(kf, np.ones((2, 1)), np.zeros((2, 2)), np.ones((2, 3)))


def _gate_numpy(y, S, block3, g1, g3, h1, h3, robust):
    """The gate as the module docstring of harness.nav.integrity writes it, in numpy."""
    n = len(y)
    if block3:
        d2 = np.repeat([y[a:a + 3] @ np.linalg.solve(S[a:a + 3, a:a + 3], y[a:a + 3])
                        for a in range(0, n, 3)], 3)
        keep_soft, keep_hard = d2 <= g3, d2 <= h3
    else:
        d2 = y * y / np.diag(S)
        keep_soft, keep_hard = y * y <= g1 * np.diag(S), y * y <= h1 * np.diag(S)
    if not robust:
        return keep_soft, keep_soft.astype(float)
    w = np.where(keep_hard, 1.0, 0.0)
    down = keep_hard & ~keep_soft
    w[down] = np.sqrt((g3 if block3 else g1) / d2[down])
    return keep_hard, w


@pytest.mark.parametrize("block3", [True, False])
@pytest.mark.parametrize("robust", [True, False])
def test_gate_weights_match_the_numpy_gate(block3, robust):
    g1, g3 = chi2.ppf(0.999, 1), chi2.ppf(0.999, 3)
    h1, h3 = chi2.ppf(1 - 1e-7, 1), chi2.ppf(1 - 1e-7, 3)
    seen = set()
    for _ in range(200):
        m = 6 if block3 else 8
        A = RNG.standard_normal((m, m))
        S = A @ A.T + np.eye(m)
        # innovations from inside the gate to well beyond the gross-error gate
        y = RNG.standard_normal(m) * RNG.choice([0.5, 3.0, 6.0, 12.0])
        keep, w = np.empty(m, bool), np.empty(m)
        nacc, nunit = kernels.gate_weights(y, S, block3, g1, g3, h1, h3, robust, keep, w)
        k_ref, w_ref = _gate_numpy(y, S, block3, g1, g3, h1, h3, robust)
        assert np.array_equal(keep, k_ref) and np.array_equal(w, w_ref)
        assert nacc == keep.sum() and nunit == (w == 1.0).sum()
        seen |= {"in" if x == 1.0 else "out" if x == 0.0 else "down" for x in w}
    assert seen == ({"in", "down", "out"} if robust else {"in", "out"})


@pytest.mark.parametrize("n", [2, 3, 4, 57])
@pytest.mark.parametrize("uniform", [True, False])
def test_frame_kernels_are_numpys_bit_for_bit(n, uniform):
    """kernels.gradient = numpy.gradient(x, t, axis=0) and free._at_epoch_rows = free._at_epoch
    exactly (nav_frame uses them for speed; jittery and uniform clocks)."""
    from harness.nav import free

    t = 0.25 * np.arange(n) if uniform else np.cumsum(RNG.uniform(0.004, 0.006, n))
    x = RNG.standard_normal((n, 3))
    assert np.array_equal(kernels.gradient(x, t), np.gradient(x, t, axis=0))
    assert np.array_equal(free._at_epoch_rows(x), free._at_epoch(x))


def test_unmodelled_margins_are_the_array_functions_bit_for_bit():
    """UnmodelledTracker.add_q's compiled body gives the Q of frames.C_ne and numpy's
    matmul (the order of operations of the version it replaced), epoch after epoch."""
    from harness import frames
    from harness.nav import error_model as em

    sig = np.array([3e-4, 2e-4, 1e-5, 3e-4, 2e-4, 1e-4])
    tracker, k = em.UnmodelledTracker(sig), 0
    f, v, p, A, S, B, D, m = (np.zeros((80, n)) for n in (3, 3, 6, 27, 3, 27, 9, 3))
    for _ in range(70):
        C = frames.rotvec_to_dcm(RNG.normal(0, 1, 3))
        dth, fm, fv = RNG.normal(0, 0.05, 3), RNG.normal(0, 5, 3), RNG.uniform(0, 1, 3)
        r = frames.lla_to_ecef(RNG.uniform(-1, 1), RNG.uniform(-3, 3), 500.0)
        Q = np.zeros((15, 15))
        T = RNG.uniform(0.1, 1.0)
        tracker.add_q(Q, C, dth, fm, fv, r, T)
        k += 1
        lat, lon, _ = frames.ecef_to_lla(r)
        C_ne = np.ascontiguousarray(frames.C_ne(lat, lon))
        Q_ref = np.zeros((15, 15))
        f[k], v[k] = fm, fv
        em._attitude_q(Q_ref, C_ne @ C, np.ascontiguousarray(C_ne.T), dth, fm, T, A, B, D, m,
                       S, k, sig[0], sig[1], sig[2])
        em._bias_q(Q_ref, f, v, p, k, sig)
        assert np.array_equal(Q, Q_ref)


@pytest.mark.parametrize("scale_factors,gnss_gm", [(False, False), (True, True)])
def test_fused_transition_and_q_are_the_error_models_bit_for_bit(scale_factors, gnss_gm):
    """kernels.predict_phi_q = ErrorModel.transition twice, their product and
    ErrorModel.process_noise (the filter's predict for layouts without per-PRN states)."""
    from harness import frames
    from harness.nav.error_model import ErrorModel, NoiseModel, layout
    from harness.nav.strapdown import SegmentIntegrator

    n = 400
    t = np.cumsum(RNG.uniform(0.0045, 0.0055, n))
    dth, dv = RNG.normal(0, 2e-3, (n, 3)), RNG.normal([0, 0, -0.049], 0.01, (n, 3))
    ins = SegmentIntegrator(t, dth, dv, frames.C_en(0.8, 0.1),
                            np.array([50.0, 10.0, 0.0]), frames.lla_to_ecef(0.8, 0.1, 900.0))
    ins.run_to(n - 1)
    lay = layout("loose", scale_factors, gnss_gm=gnss_gm)
    em = ErrorModel(lay, NoiseModel(2e-3, 3e-5, 1e-8, 1e-12, (0.5, 0.5, 1.0), 60.0),
                    "jsbsim", sub_samples=3)
    for k_prev, kv, kd in [(0, 37, 40), (40, 40, 79), (79, 150, 151), (151, 330, 399)]:
        Phi_a = em.transition(ins.C_out, ins.r_out, ins.dth_c, ins.dv_c, ins.dt, k_prev, kv)
        Phi_b = em.transition(ins.C_out, ins.r_out, ins.dth_c, ins.dv_c, ins.dt, kv, kd)
        Phi = em.start_scaling(Phi_b @ Phi_a)
        Q = em.process_noise(Phi, t[kd] - t[k_prev])
        got = kernels.predict_phi_q(em, ins, k_prev, kv, kd, t[kd] - t[k_prev])
        for a, b in zip(got, (Phi, Q, Phi_b)):
            assert np.array_equal(a, b)
