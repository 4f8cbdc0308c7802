"""The filter's margins for the IMU errors it does not estimate (error_model.imu_noise and
UnmodelledTracker, FilterOptions(unmodelled="spec")) keep it consistent on a sensor that has them, and worse than its spec.

Profile: a coordinated 30 deg turn at 60 m/s for 240 s (closed form, harness.flight.
analytic): 3.6 turns, so the gyro scale factor and misalignment act coherently all along
(what a per-interval white term misses). The emulated sensors are drawn from a tactical
spec that quotes temperature coefficients (filter and emulator agree on those) while the
emulated misalignment is four times the spec's (the filter believes the spec); the sensor warms
up and the air cools along a ramp (0.03 degC/s, inside the excursion the filter's margin
assumes, error_model.FILTER_DYNAMICS).

Check (Bar-Shalom, Li & Kirubarajan 5.4.2): position+velocity NEES (6 dof) averaged over
M runs at each epoch is chi-square(6 M) / M for a consistent filter. Its upper 99.5 %
point bounds the Monte Carlo mean at each epoch; we require it at 95 % of the epochs (the
two-sided test's usual acceptance) and the time average under the 99.5 % point as well.
The lower side is not asserted: a margin that bounds an error is allowed to exceed it.
With the margins switched off the same check fails (the test can fail).

Why four times: at twice the spec's misalignment the filter without its margins stayed
inside the bound as well (Monte Carlo mean NEES 7.07 against the 9.62 bound, 98 % of the
epochs inside; with the margins 5.12), so the scenario did not show what the margins are
for. At four times: without the margins 10.47 and 45 % of the epochs inside (fails), with
them 5.20 and every epoch inside (measured, session 7).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from analysis.consistency import epoch_errors
from analysis.scoring import nav_errors
from harness.config import load_aircraft
from harness.flight.analytic import circular_turn_truth
from harness.nav import error_model
from harness.nav import filter as nav_filter
from harness.nav.filter import FilterOptions
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import GnssConfig
from harness.sensors.presets import load_imu_spec

SEEDS = tuple(range(1, 9))
DEG_H = np.radians(1.0) / 3600.0
UG = 9.80665e-6


@pytest.fixture(scope="module")
def setup():
    truth = circular_turn_truth(np.radians(47.0), np.radians(8.0), 1500.0, 60.0,
                                np.radians(30.0), 240.0, 100.0)
    truth["air_temperature_degc"] = 15.0 - 0.03 * truth.index.to_numpy()
    spec = dataclasses.replace(load_imu_spec("tactical"),
                               gyro_bias_temp_coeff_rad_s_per_degc=0.2 * DEG_H,
                               accel_bias_temp_coeff_m_s2_per_degc=50.0 * UG,
                               temp_warmup_rise_degc=10.0, temp_warmup_time_s=300.0)
    emu = dataclasses.replace(spec, gyro_misalignment_rad=4 * spec.gyro_misalignment_rad,
                              accel_misalignment_rad=4 * spec.accel_misalignment_rad)
    return truth, spec, emu


def _nees_pv(truth, spec, emu, seed):
    ac = load_aircraft("c172x")
    s = dataclasses.replace(emulate_sensors(truth, ac, emu, GnssConfig(), seed, 100.0),
                            imu_spec=spec)
    res = navigate("loose", truth, s, ac, options=FilterOptions(unmodelled="spec"))
    err = nav_errors(res.nav, truth)
    t = np.asarray(res.covariance["t_s"])
    e = epoch_errors(err, t)[:, :6]
    P = res.covariance["filtered"][:, :6, :6]
    nees = np.einsum("ni,ni->n", e, np.linalg.solve(P, e[:, :, None])[:, :, 0])
    return t, nees, e


def _mc(setup):
    truth, spec, emu = setup
    runs = [_nees_pv(truth, spec, emu, seed) for seed in SEEDS]
    t = runs[0][0]
    keep = t > t[0] + 20.0  # after the initial transient of the truth-initialised filter
    nees = np.mean([r[1] for r in runs], axis=0)[keep]
    err_rms = float(np.sqrt(np.mean([np.sum(r[2][keep, :3] ** 2, 1) for r in runs])))
    return nees, err_rms


def _upper():
    M = len(SEEDS)
    return chi2.ppf(0.995, 6 * M) / M


def test_unmodelled_errors_are_covered(setup):
    nees, _ = _mc(setup)
    hi = _upper()
    frac = np.mean(nees <= hi)
    assert frac >= 0.95, (frac, float(nees.mean()), hi)
    assert nees.mean() <= hi, (float(nees.mean()), hi)


@pytest.mark.slow  # a second Monte Carlo of 8 runs (about 20 s of CPU)
def test_without_the_margins_the_same_check_fails(setup, monkeypatch):
    """The margins switched off (zero sigmas for the motion terms, no temperature walk):
    the filter believes only the spec's noise and biases, and the check above fails."""
    monkeypatch.setattr(nav_filter, "unmodelled_sigmas",
                        lambda spec, sf: np.zeros(6))
    monkeypatch.setattr(error_model, "FILTER_DYNAMICS",
                        dataclasses.replace(error_model.FILTER_DYNAMICS, temp_rate_degc_s=0.0))
    truth, spec, emu = setup
    no_temp = dataclasses.replace(spec, temp_warmup_rise_degc=0.0)  # its walk off as well
    nees, _ = _mc((truth, no_temp, emu))
    assert nees.mean() > _upper() or np.mean(nees <= _upper()) < 0.95, float(nees.mean())


def _rot_z(a):
    c_, s_ = np.cos(a), np.sin(a)
    return np.array([[c_, -s_, 0.0], [s_, c_, 0.0], [0.0, 0.0, 1.0]])


def test_motion_margin_bounds_the_coherent_attitude_error():
    """2000 sensors drawn from the tactical spec (M_g - I: N(0, 300 ppm) diagonal,
    N(0, 0.5 mrad) off-diagonal) fly the same motion at 47 N: a 360 deg turn in 10 deg
    epochs, a 90 deg roll, the roll back. Each one's attitude error is psi_n = sum_k
    C_nb,k (M_g - I) dth_k (first order). For every window (u, k] and NED axis the margins
    added over it cover the sample variance of the error's change (within the 2000-draw
    sampling: 10 % is 3 sd), and the heading variance after the full turn is the scale
    factor's coherent s^2 (2 pi)^2 exactly (N independent steps would give 1/36 of it)."""
    from harness import frames

    spec = load_imu_spec("tactical")
    sig = error_model.unmodelled_sigmas(spec, False)
    rng = np.random.default_rng(5)
    D = 2000
    M = rng.standard_normal((D, 3, 3)) * sig[1]
    M[:, np.arange(3), np.arange(3)] = rng.standard_normal((D, 3)) * sig[0]
    lat, lon = np.radians(47.0), np.radians(8.0)
    C_en, r_e = frames.C_en(lat, lon), frames.lla_to_ecef(lat, lon, 0.0)

    def rx(a):
        return np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)],
                         [0.0, np.sin(a), np.cos(a)]])
    steps = [(_rot_z(2 * np.pi * (k + 1) / 36), np.array([0.0, 0.0, 2 * np.pi / 36]))
             for k in range(36)]
    steps += [(rx(np.pi / 18 * (k + 1)), np.array([np.pi / 18, 0.0, 0.0])) for k in range(9)]
    steps += [(rx(np.pi / 2 - np.pi / 18 * (k + 1)), np.array([-np.pi / 18, 0.0, 0.0]))
              for k in range(9)]
    tracker = error_model.UnmodelledTracker(sig)
    zero = np.zeros(3)
    q_n, psi = [np.zeros(3)], [np.zeros((D, 3))]
    for C_nb, dth in steps:
        Q = np.zeros((15, 15))
        tracker.add_q(Q, C_en @ C_nb, dth, zero, zero, r_e, 1.0)
        q_n.append(np.diag(C_en.T @ Q[6:9, 6:9] @ C_en).copy())
        psi.append(psi[-1] + np.einsum("ij,djk,k->di", C_nb, M, dth))
    P = np.cumsum(q_n, axis=0)
    for k in range(1, len(steps) + 1):
        for u in range(k):
            var = np.mean((psi[k] - psi[u]) ** 2, axis=0)
            assert np.all(var <= 1.1 * (P[k] - P[u]) + 1e-30), (u, k, var, P[k] - P[u])
    assert P[36, 2] == pytest.approx((sig[0] * 2 * np.pi) ** 2, rel=1e-9)
    assert np.mean(psi[36][:, 2] ** 2) == pytest.approx(P[36, 2], rel=0.1)


def test_bias_margin_covers_the_change_over_every_window():
    """Accelerometer (M_a - I) f and gyro G_g f of 2000 tactical sensors along a pull-up:
    1 g for 5 epochs, a ramp to 2 g over 10, 2 g for 5, back to 1 g in 3 (1 s epochs).
    For every window (u, k] (u = 0: before the start, f = 0) the accelerometer margins
    added over it cover the sample variance of the bias change, per axis, within the
    2000-draw sampling (10 %: 3 sd), and the whole-ramp window is met with equality
    somewhere (no slack). The gyro's g-sensitivity: the bias walk holds its constant part
    only (sum to k = sigma_G^2 max |f|^2, no walk for the epoch-to-epoch changes) and the
    attitude margins cover, over every window (u, k], the attitude error the rest leaves,
    sum_j C_nb G_g (f_j - fbar_u) T (fbar_u the mean of f_1..f_u: the bias the filter
    can hold; u = 0: f_1)."""
    from harness import frames

    spec = load_imu_spec("tactical")
    sig = error_model.unmodelled_sigmas(spec, False)
    rng = np.random.default_rng(6)
    D = 2000
    Ma = rng.standard_normal((D, 3, 3)) * sig[4]
    Ma[:, np.arange(3), np.arange(3)] = rng.standard_normal((D, 3)) * sig[3]
    Gg = rng.standard_normal((D, 3, 3)) * sig[2]
    nz = np.concatenate([np.ones(5), np.linspace(1.1, 2.0, 10), np.full(5, 2.0),
                         np.linspace(1.67, 1.0, 3)])
    f = np.column_stack([0.3 * (nz - 1.0), np.zeros_like(nz), -9.80665 * nz])
    r_e = np.array([6.4e6, 0.0, 0.0])
    C_en = frames.C_en(0.0, 0.0)
    tracker = error_model.UnmodelledTracker(sig)
    qa, qg, qt = [np.zeros(3)], [np.zeros(3)], [np.zeros(3)]
    for fk in f:
        Q = np.zeros((15, 15))
        tracker.add_q(Q, np.eye(3), np.zeros(3), fk, np.zeros(3), r_e, 1.0)
        qa.append(np.diag(Q)[9:12].copy())
        qg.append(np.diag(Q)[12:15].copy())
        qt.append(np.diag(C_en.T @ Q[6:9, 6:9] @ C_en).copy())
    Pa, Pg, Pt = (np.cumsum(q, axis=0) for q in (qa, qg, qt))
    ba = np.concatenate([np.zeros((D, 1, 3)), np.einsum("dij,kj->dki", Ma, f)], axis=1)
    bg = np.concatenate([np.zeros((D, 1, 3)), np.einsum("dij,kj->dki", Gg, f)], axis=1)
    C_nb = C_en.T  # C_eb = I
    tight = 0.0
    for k in range(1, len(f) + 1):
        assert np.all(np.mean(bg[:, k] ** 2, axis=0) <= 1.1 * Pg[k]), (k, Pg[k])
        for u in range(k):
            var = np.mean((ba[:, k] - ba[:, u]) ** 2, axis=0)
            assert np.all(var <= 1.1 * (Pa[k] - Pa[u]) + 1e-30), (u, k, var, Pa[k] - Pa[u])
            df = f[u:k] - f[:max(u, 1)].mean(axis=0)
            psi = np.einsum("ri,dil,l->dr", C_nb, Gg, df.sum(axis=0))
            var = np.mean(psi ** 2, axis=0)
            assert np.all(var <= 1.1 * (Pt[k] - Pt[u]) + 1e-30), (u, k, var, Pt[k] - Pt[u])
            dP = Pa[k] - Pa[u]
            if np.all(dP > 0):
                tight = max(tight, float(np.max(np.mean((ba[:, k] - ba[:, u]) ** 2, axis=0)
                                                / dP)))
    assert tight > 0.9, tight
    # the gyro bias walk is the constant part alone: sigma_G^2 max |f|^2, not a sum of
    # sigma_G^2 |f_k - f_k-1|^2 over the ramp
    assert Pg[-1] == pytest.approx(np.full(3, (sig[2] * np.linalg.norm(f, axis=1).max()) ** 2),
                                   rel=1e-12)
    # and the ramp's attitude error is there: 2 g held for 5 s after the ramp from 1 g
    assert Pt[-1, 2] > (sig[2] * 9.80665 * 5.0) ** 2
