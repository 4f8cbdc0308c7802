"""IMU-mount vibration: the model's increments, the isolator, and coning at a vibration
frequency giving the strapdown's known residual coning drift."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from harness import conventions as c
from harness import frames
from harness.config import load_aircraft, load_profile
from harness.flight.fly import fly
from harness.flight.vibration import MountVibration, parse_vibration, transmissibility
from harness.nav.lever import truth_at_imu
from harness.nav.strapdown import integrate

from flight_cache import PROFILES
from test_truth_physics import truncation_budget


def _coning_spec(beta, shaft_hz, **extra):
    """Pure coning of the case: delta(t) = beta (cos theta, sin theta, 0), theta = 2 pi f t."""
    return parse_vibration({"harmonic_orders": [1.0], "shaft_hz": shaft_hz,
                            "angle_amplitude_rad": [[beta, beta, 0.0]],
                            "angle_phase_deg": [[90.0, 0.0, 0.0]], **extra}, "test")


def test_bad_tables_are_rejected_with_the_key():
    with pytest.raises(ValueError, match="unknown key 'amplitude'"):
        parse_vibration({"amplitude": 1.0}, "c172x.toml [vibration]")
    with pytest.raises(ValueError, match="angle_amplitude_rad.*2 rows"):
        parse_vibration({"harmonic_orders": [1, 2], "angle_amplitude_rad": [[0, 0, 0]]}, "x")
    with pytest.raises(ValueError, match="isolator_damping"):
        parse_vibration({"isolator_damping": -1.0}, "x")
    assert parse_vibration({}, "x") is None
    assert load_aircraft("c172x").vibration.enabled is False  # opt-in: --vibration


def test_isolator_transmissibility():
    """Base-excitation transmissibility |T| = sqrt((1 + (2 z r)^2) / ((1 - r^2)^2 + (2 z r)^2)),
    r = w / w_n (Harris ch. 30): 1 at r = 0 and at r = sqrt(2) for any damping, 1/(2 z)
    near resonance for light damping, and falling as 2 z / r well above it."""
    for z in (0.05, 0.15, 0.5):
        spec = parse_vibration({"isolator_natural_hz": 25.0, "isolator_damping": z}, "x")
        wn = 2 * math.pi * 25.0
        r = np.array([1e-6, 0.5, 1.0, math.sqrt(2.0), 3.0, 10.0])
        expected = np.sqrt((1 + (2 * z * r) ** 2) / ((1 - r**2) ** 2 + (2 * z * r) ** 2))
        np.testing.assert_allclose(np.abs(transmissibility(spec, r * wn)), expected, rtol=1e-12)
        assert abs(abs(transmissibility(spec, math.sqrt(2.0) * wn)) - 1.0) < 1e-12


def test_coning_increments_are_the_closed_form():
    """Rigid mount, airframe at rest: dtheta over a step is delta(t_k) - delta(t_{k-1}) plus
    -1/2 delta x d(delta)/dt = -1/2 beta^2 W (exactly, it is constant), i.e. the classic
    coning increments sin(b)(cos, sin differences), -(1 - cos b) W h to O(beta^3)."""
    beta, f_hz, h = 1e-3, 30.0, 1e-3
    mv = MountVibration(_coning_spec(beta, f_hz), np.random.default_rng(0), h)
    n = 1000
    dth, dv = mv.block(np.full(n + 1, f_hz), np.zeros((n + 1, 3)), np.zeros((n + 1, 3)))
    th = 2 * math.pi * f_hz * h * np.arange(n + 1)
    np.testing.assert_allclose(dth[:, 0], beta * np.diff(np.cos(th)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(dth[:, 1], beta * np.diff(np.sin(th)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(dth[:, 2], -0.5 * beta**2 * 2 * math.pi * f_hz * h, rtol=1e-12)
    assert np.all(dv == 0.0)


def _chain_response(mv, h, n=40000):
    """Impulse response of white sample -> high-pass -> isolator -> per-step trapezoid
    (h/2)(y_j + y_{j+1}), index 0 = the step that ends on the impulse."""
    from scipy.signal import lfilter

    y = lfilter(*mv.hp, np.r_[1.0, np.zeros(n)])
    if mv.ba is not None:
        y = lfilter(*mv.ba, y)
    return np.r_[0.5 * h * y[0], 0.5 * h * (y[1:] + y[:-1])]


@pytest.mark.parametrize("isolator_hz", [0.0, 25.0])
def test_broadband_rate_has_the_stated_psd_and_a_bounded_angle(isolator_hz):
    """White rate samples of variance N^2 / h (the IMU's ARW convention), high-passed at
    10 Hz and (optionally) isolated: each step's dtheta has variance sigma^2 sum(g_j^2) and
    the case angle (running sum of dtheta) variance sigma^2 sum(G_j^2), G = cumsum(g),
    finite because the high-pass has no DC gain: the angle stays bounded instead of random
    walking (a white rate would give N^2 t, 100 times more at t = 400 s). With 4e5 steps
    (correlated over ~ 1/(2 pi 10 Hz) = 16 ms, so >= 1e4 independent samples) the sample
    variance has relative sigma <= sqrt(2/1e4) = 1.4 %, the angle's (correlated over ~0.1 s)
    <= sqrt(2/4e3) = 2.2 %: 12 % is over 5 sigma."""
    N, h = 1e-3, 1e-3
    n = 400_000
    spec = parse_vibration({"broadband_rate_rad_s_rt_hz": N, "isolator_natural_hz": isolator_hz,
                            "isolator_damping": 0.7}, "x")
    mv = MountVibration(spec, np.random.default_rng(1), h)
    dth, _ = mv.block(np.zeros(n + 1), np.zeros((n + 1, 3)), np.zeros((n + 1, 3)))
    g = _chain_response(MountVibration(spec, np.random.default_rng(1), h), h)
    sigma2 = N**2 / h
    assert np.var(dth) == pytest.approx(sigma2 * np.sum(g**2), rel=0.12)
    angle = np.cumsum(dth, axis=0)[n // 10:]  # past the filters' start-up
    assert np.var(angle) == pytest.approx(sigma2 * np.sum(np.cumsum(g) ** 2), rel=0.12)
    assert np.var(angle) < 0.01 * N**2 * n * h


def _coning_drift_formula(beta, w_cone, h):
    """tests/nav/test_strapdown.py::_coning_drift_formula (derivation there)."""
    a2, lam = beta**2, w_cone * h
    return (a2 * np.sin(lam / 2) ** 2 * np.sin(lam) / 3 - a2 * (lam - np.sin(lam)) / 2) / h


@pytest.mark.parametrize("shaft_hz", [10.0, 40.0, 150.0])
def test_coning_at_a_vibration_frequency_gives_the_known_drift(shaft_hz):
    """Twenty seconds of level flight (c172x, JSBSim at 1 kHz, 200 Hz increments) with the
    case coning at the shaft frequency (beta = 2 mrad). The strapdown, started at the case
    attitude, drifts about the case z axis at the two-sample algorithm's residual coning
    rate for lambda = W h (150 Hz is above the IMU's Nyquist frequency: the aliased coning
    is still what the formula gives). Tolerance: the flight's own ideal-chain attitude error
    (its truncation budget eps(T), test_truth_physics) over the drift accumulated in T,
    twice, plus 1 % for the O(beta^2) terms and the periodic part left in the slope."""
    beta = 2e-3
    base = load_aircraft("c172x")
    ac = dataclasses.replace(base, vibration=_coning_spec(beta, shaft_hz))
    tr = fly(load_profile(str(PROFILES / "level_20s.toml")), ac, vibration=True).truth
    C, v, r = truth_at_imu(tr, base.imu_lever_arm_b_m)
    t = tr.index.to_numpy()
    th = 2 * np.pi * shaft_hz * t
    delta = np.column_stack([beta * np.cos(th), beta * np.sin(th), np.zeros_like(th)])
    C_case = C @ frames.rotvec_to_dcm(delta)
    ins = integrate(t, c.vec(tr, c.DTHETA_COLS), c.vec(tr, c.DV_COLS), C_case[0], v[0], r[0])
    err = frames.dcm_to_rotvec(np.einsum("nji,njk->nik", C_case, ins.C_eb))
    slope = np.polyfit(t, err[:, 2], 1)[0]
    expected = _coning_drift_formula(beta, 2 * np.pi * shaft_hz, 1.0 / 200.0)
    eps, _ = truncation_budget(tr, 1e-3)
    rel = 2.0 * eps[-1] / (abs(expected) * t[-1]) + 0.01
    assert slope == pytest.approx(expected, rel=rel), (slope, expected, rel)
