"""Coarse alignment: levelling and gyrocompassing match their error formulas per class."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.flight.analytic import stationary_truth
from harness.nav.alignment import coarse_align, expected_heading_sigma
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


@pytest.mark.parametrize("cls", ["aircraft", pytest.param("intermediate", marks=pytest.mark.xfail(
    strict=True, reason="intermediate: heading RMS 1.38x the formula over 40 sensors, above "
    "the chi2(40) 99.9% bound 1.355; the formula has the turn-on bias and ARW only, not the "
    "in-run bias drift over the window (open, issue 12)"))])
def test_gyrocompass_heading_error_matches_formula(static, cls):
    """Over 40 drawn sensors the heading errors scatter with sigma = b_g / (W cos L)
    (the spread of a 40-sample RMS is ~11%: bounds [0.7, 1.35])."""
    spec = load_imu_spec(cls)
    sigma = expected_heading_sigma(spec.gyro_bias_rad_s, spec.arw_rad_s_rt_hz, LAT, 120.0)
    errs = []
    for seed in range(40):
        imu, _ = emulate_imu(static, spec, sensor_rngs(seed)["imu"], rate_hz=100.0)
        a = coarse_align(imu, LAT, spec)
        errs.append(math.remainder(a.yaw_rad - math.radians(30), 2 * math.pi))
    ratio = np.sqrt(np.mean(np.square(errs))) / sigma
    assert 0.7 < ratio < 1.35, ratio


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
