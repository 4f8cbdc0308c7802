"""Coarse alignment: levelling and gyrocompassing match their error formulas per class."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.flight.analytic import stationary_truth
from harness.nav.alignment import (coarse_align, expected_heading_sigma,
                                   gm_mean_variance_factor, in_run_gyro_sigma)
from harness.sensors.imu import emulate_imu
from harness.sensors.presets import load_imu_spec
from harness.sensors.streams import sensor_rngs

LAT = math.radians(45.0)


@pytest.fixture(scope="module")
def static():
    return stationary_truth(LAT, math.radians(7.0), 300.0, 120.0, 100.0, yaw_rad=math.radians(30))


def test_ideal_alignment_is_exact(static):
    imu, _ = emulate_imu(static, "ideal", sensor_rngs(1)["imu"], rate_hz=100.0)
    a = coarse_align(imu, LAT, load_imu_spec("aircraft"))
    assert a.gyrocompassed
    # gravity's small north component at 300 m (Groves 2.140, ~2.4e-6 m/s^2) tilts the
    # plumb line by ~2.4e-7 rad from the ellipsoid normal: levelling finds the plumb line
    assert a.roll_rad == pytest.approx(0.0, abs=1e-6)
    assert a.pitch_rad == pytest.approx(0.0, abs=1e-6)
    assert a.yaw_rad == pytest.approx(math.radians(30), abs=1e-7)


@pytest.mark.parametrize("cls", ["aircraft", "intermediate"])
def test_gyrocompass_heading_error_matches_formula(static, cls):
    """Over 40 drawn sensors the heading errors scatter with
    sigma = sqrt(b_g^2 + s_run^2 + ARW^2 / T) / (W cos L), s_run the in-run gyro error over
    the window from the spec's figures (alignment.in_run_gyro_sigma: the bias-instability
    processes, the rate random walk, the g-sensitivity to gravity). Without s_run the
    intermediate class read 1.38x the formula: its in-run bias (2.13 x the 0.03 deg/h
    floor) and its 0.05 deg/h/g g-sensitivity are 0.62 and 0.48 of its 0.1 deg/h turn-on
    bias, 1.23x in sigma together. The spread of a 40-sample RMS is ~11%: bounds
    [0.7, 1.35], inside the chi2(40) 99.9 % two-sided band 0.65 .. 1.38."""
    spec = load_imu_spec(cls)
    sigma = expected_heading_sigma(spec.gyro_bias_rad_s, spec.arw_rad_s_rt_hz, LAT, 120.0,
                                   in_run_gyro_sigma(spec, 120.0, LAT))
    errs = []
    for seed in range(40):
        imu, _ = emulate_imu(static, spec, sensor_rngs(seed)["imu"], rate_hz=100.0)
        a = coarse_align(imu, LAT, spec)
        errs.append(math.remainder(a.yaw_rad - math.radians(30), 2 * math.pi))
    ratio = np.sqrt(np.mean(np.square(errs))) / sigma
    assert 0.7 < ratio < 1.35, ratio


def test_gm_window_mean_variance_limits():
    """The mean over T of a unit GM process: variance 1 for T << tau (a constant), 2 tau / T
    for T >> tau (tau / T independent pieces of length 2 tau), and the closed form against
    a direct double sum of exp(-|t - t'| / tau) at T = tau."""
    assert gm_mean_variance_factor(1e-9, 1.0) == pytest.approx(1.0, abs=1e-9)
    assert gm_mean_variance_factor(1e4, 1.0) == pytest.approx(2e-4, rel=1e-3)
    t = (np.arange(2000) + 0.5) / 2000.0
    direct = np.mean(np.exp(-np.abs(t[:, None] - t[None, :])))
    assert gm_mean_variance_factor(1.0, 1.0) == pytest.approx(direct, rel=1e-5)


@pytest.mark.parametrize("cls", ["tactical", "automotive"])
def test_low_grades_cannot_gyrocompass(static, cls):
    spec = load_imu_spec(cls)
    imu, _ = emulate_imu(static, spec, sensor_rngs(3)["imu"], rate_hz=100.0)
    with pytest.raises(ValueError, match="cannot gyrocompass"):
        coarse_align(imu, LAT, spec)
    a = coarse_align(imu, LAT, spec, external_heading_rad=math.radians(29.0))
    assert not a.gyrocompassed and a.heading_source == "external"
    assert a.yaw_rad == pytest.approx(math.radians(29.0))
    assert "cannot gyrocompass" in a.note
    # levelling still works: tilt within 4 sigma of accel bias / g
    assert abs(a.roll_rad) < 4 * a.tilt_sigma_rad + 1e-3


# -------------------------------------------------- the gyrocompass heading's bias term
def _gc_p0(heading_deg: float, yaw_deg: float = 90.0):
    import math as m

    from harness import earth, frames
    from harness.nav.error_model import StateLayout
    from harness.nav.filter import InitialUncertainty, _p0
    from harness.sensors.presets import load_imu_spec

    lat = m.radians(45.0)
    C_en = frames.C_en(lat, m.radians(6.0))
    C_nb = frames.euler_to_dcm(m.radians(0.3), m.radians(0.4), m.radians(yaw_deg))
    w_h = earth.OMEGA_IE_RAD_S * m.cos(lat)
    unc = InitialUncertainty(3.0, 0.05, 1e-4, m.radians(heading_deg),
                             levelled_C_nb=tuple(map(tuple, C_nb)), gyrocompass_w_h_rad_s=w_h)
    lay = StateLayout(15, False, -1, -1)
    return _p0(lay, C_en, unc, load_imu_spec("intermediate")), lay, C_en, C_nb, w_h


def test_gyrocompass_heading_is_correlated_with_the_east_gyro_bias():
    """psi_D = -b_E / (W_ie cos L) + noise (a gyrocompass takes the east gyro bias for
    Earth rate): cov(psi_D, x_bg) = -C_nb[E, :] P_bg / w_h exactly when the coarse sigma
    covers the bias part, the heading's variance unchanged, P positive definite; the
    heading's variance given the bias is the coarse noise part."""
    import math as m

    P, lay, C_en, C_nb, w_h = _gc_p0(1.3)
    d = C_en[:, 2]  # psi_D = d . psi_e
    P_db = d @ P[lay.ATT, lay.BG]
    Pbg = P[lay.BG, lay.BG]
    assert np.allclose(P_db, -C_nb[1, :] @ Pbg / w_h, rtol=1e-12, atol=0.0)
    assert d @ P[lay.ATT, lay.ATT] @ d == pytest.approx(m.radians(1.3) ** 2, rel=1e-12)
    np.linalg.cholesky(P)
    bias_part = float(C_nb[1, :] @ Pbg @ C_nb[1, :]) / w_h**2
    cond = d @ P[lay.ATT, lay.ATT] @ d - P_db @ np.linalg.solve(Pbg, P_db)
    assert cond == pytest.approx(m.radians(1.3) ** 2 - bias_part, rel=1e-9)


def test_gyrocompass_correlation_is_capped_by_the_coarse_sigma():
    """A coarse sigma below the bias part (a window shorter than the bias allows): the
    correlation is scaled so that 1 % of the heading variance stays independent."""
    import math as m

    P, lay, C_en, C_nb, w_h = _gc_p0(0.1)
    d = C_en[:, 2]
    P_db = d @ P[lay.ATT, lay.BG]
    cond = d @ P[lay.ATT, lay.ATT] @ d - P_db @ np.linalg.solve(P[lay.BG, lay.BG], P_db)
    assert cond == pytest.approx(0.01 * m.radians(0.1) ** 2, rel=1e-9)
    np.linalg.cholesky(P)
