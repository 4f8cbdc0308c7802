"""Errors the datasheet omits (temperature drift, vibration rectification) and the margins
``presets.unmodelled_noise`` derives for them, checked against what the emulator generates.

Each check pools many sensors drawn from one spec: the margins are expectations over the
class (the filter knows the class, not the sensor). With D draws x 3 axes the relative
standard deviation of a pooled variance of products of normals is at most
sqrt(8 / (3 D)) (kurtosis 9 of a product of two normals, 3 for one): 5 % for D = 1000,
so the 15 % bounds below are 3-sigma.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harness.flight.analytic import stationary_truth
from harness.sensors.imu import apply_errors, draw, emulate_imu, gauss_markov
from harness.sensors.presets import (
    WARMUP_WALK_FACTOR,
    Dynamics,
    load_imu_spec,
    spec_from_table,
    unmodelled_noise,
)

QUIET = dict(gyro_bias_rad_s=0.0, arw_rad_s_rt_hz=0.0, gyro_bias_instability_rad_s=0.0,
             gyro_rrw_rad_s_rt_s=0.0, gyro_quant_rad=0.0, accel_bias_m_s2=0.0,
             vrw_m_s2_rt_hz=0.0, accel_bias_instability_m_s2=0.0, accel_rrw_m_s2_rt_s=0.0,
             accel_quant_m_s=0.0, gyro_range_rad_s=np.inf, accel_range_m_s2=np.inf)
DRAWS = 1000


def quiet(name: str, **kw):
    """A class with its signal-proportional errors only (no noise, bias or quantum)."""
    return dataclasses.replace(load_imu_spec(name), **{**QUIET, **kw})


def _errors(spec, dth, dv, dt, temp=None, draws=DRAWS):
    """Rate and specific-force errors (draws, m, 3) of sensors drawn from ``spec``."""
    rng = np.random.default_rng(7)
    eg, ea = [], []
    for _ in range(draws):
        inst = draw(spec, rng)
        g, a, _, _ = apply_errors(inst, dth, dv, dt, rng, temp)
        eg.append((g - dth) / dt)
        ea.append((a - dv) / dt)
    return np.array(eg), np.array(ea)


@pytest.fixture(scope="module")
def motion():
    """Gauss-Markov body rate and specific force (rms 0.05 rad/s, 1 m/s^2, T_d = 10 s)
    at 10 Hz for 400 s; the Dynamics passed on uses the record's own rms values."""
    dt, m = 0.1, 4000
    rng = np.random.default_rng(3)
    w = gauss_markov(rng.standard_normal((m, 3)), 0.05, 10.0, dt)
    f = gauss_markov(rng.standard_normal((m, 3)), 1.0, 10.0, dt)
    dyn = Dynamics(accel_rms_m_s2=float(np.sqrt(np.mean(f**2))),
                   rate_rms_rad_s=float(np.sqrt(np.mean(w**2))), corr_time_s=10.0)
    return dt, w * dt, f * dt, dyn


@pytest.mark.parametrize("name", ["tactical", "automotive"])
def test_scale_factor_misalignment_g_sensitivity_variance(motion, name):
    dt, dth, dv, dyn = motion
    spec = quiet(name)
    eg, ea = _errors(spec, dth, dv, dt, draws=300)
    un = unmodelled_noise(spec, dyn)
    # 300 draws: pooled sd sqrt(8 / 900) = 9.4 %; 30 % is a 3-sigma bound
    assert np.mean(ea**2) / un.accel_sf_var == pytest.approx(1.0, abs=0.30)
    assert np.mean(eg**2) / (un.gyro_sf_var + un.gyro_g_var) == pytest.approx(1.0, abs=0.30)


def test_white_margin_matches_the_integrated_error():
    """The white-noise margin: an error of variance s^2 and correlation time T_d has the
    low-frequency PSD 2 s^2 T_d, so its integral over T >> T_d has variance 2 s^2 T_d T
    (T = 200 s = 20 T_d: exactly 2 s^2 T_d (T - T_d (1 - exp(-T/T_d))) = 0.95 of that).
    80 windows x 3 axes of one motion (variance sd 9 %) and 100 sensors (about 8 %):
    30 % is a 2.5-sigma bound."""
    dt, m = 1.0, 16000
    rng = np.random.default_rng(4)
    f = gauss_markov(rng.standard_normal((m, 3)), 1.0, 10.0, dt)
    dyn = Dynamics(accel_rms_m_s2=float(np.sqrt(np.mean(f**2))), corr_time_s=10.0)
    spec = quiet("tactical")
    _, ea = _errors(spec, np.zeros((m, 3)), f * dt, dt, draws=100)
    windows = ea.reshape(100, 80, 200, 3).sum(axis=2) * dt
    psd = np.mean(windows**2) / 200.0
    un = unmodelled_noise(spec, dyn)
    assert psd / (un.accel_white_psd * 0.95) == pytest.approx(1.0, abs=0.30)


def test_vibration_rectification_bias():
    """Sinusoidal 40 Hz vibration of amplitude 2 g on each axis (mean square 2 g^2): the
    rectified accel bias has variance over sensors (k v)^2, v the mean-square vibration."""
    spec = quiet("automotive", accel_scale_factor=0.0, accel_misalignment_rad=0.0,
                 accel_vibration_rectification_s2_m=100e-6 / 9.80665)  # 100 ug/g^2
    dt, m = 0.005, 1000
    t = np.arange(m) * dt
    f = 2.0 * 9.80665 * np.sin(2 * np.pi * 40.0 * t + 0.3)[:, None] * np.ones(3)
    _, ea = _errors(spec, np.zeros((m, 3)), f * dt, dt)
    bias = ea[:, 400:, :].mean(axis=1)  # after the 1 s window fills; the mean of sin is 0
    v = 0.5 * (2.0 * 9.80665) ** 2
    un = unmodelled_noise(spec, Dynamics(vibration_ms_m2_s4=v))
    assert np.mean(bias**2) / un.accel_vre_var == pytest.approx(1.0, abs=0.15)


def test_warm_up_drift_is_bounded_by_the_random_walk_margin():
    """Warm-up 20 degC, tau 600 s, 10 deg/h/degC: the drift variance over sensors stays
    below q t at every t (within sampling) and touches it at t = 1.256 tau."""
    spec = quiet("tactical", gyro_scale_factor=0.0, gyro_misalignment_rad=0.0,
                 gyro_g_sensitivity_rad_s_per_m_s2=0.0, temp_warmup_rise_degc=20.0,
                 temp_warmup_time_s=600.0,
                 gyro_bias_temp_coeff_rad_s_per_degc=10.0 * np.radians(1.0) / 3600.0)
    dt, m = 10.0, 400
    eg, _ = _errors(spec, np.zeros((m, 3)), np.zeros((m, 3)), dt)
    t = np.arange(m) * dt
    var = np.mean(eg**2, axis=(0, 2))
    q = unmodelled_noise(spec).gyro_bias_rw_psd
    assert np.all(var[1:] <= 1.15 * q * t[1:])
    k = int(round(1.2564 * 600.0 / dt))
    assert var[k] / (q * t[k]) == pytest.approx(1.0, abs=0.15)
    assert q == pytest.approx(WARMUP_WALK_FACTOR * (spec.gyro_bias_temp_coeff_rad_s_per_degc
                                                    * 20.0) ** 2 / 600.0)


def test_air_temperature_excursion_is_bounded_by_the_random_walk_margin():
    """Air cooling at r = 0.03 degC/s for D = 9 degC, then constant (lag 60 s, no warm-up):
    the bias drift variance over sensors, sigma^2 dT(t)^2 with dT the lagged change, stays
    below q t, q = sigma^2 D r (Dynamics temp_rate / temp_span), at every t; the bound is
    reached at t = D / r for an unlagged step and the lag keeps it a little under."""
    from harness.sensors.imu import sensor_temperature_change

    spec = quiet("tactical", gyro_scale_factor=0.0, gyro_misalignment_rad=0.0,
                 gyro_g_sensitivity_rad_s_per_m_s2=0.0, temp_warmup_time_s=60.0,
                 gyro_bias_temp_coeff_rad_s_per_degc=0.2 * np.radians(1.0) / 3600.0)
    dt, m = 1.0, 1200
    t = np.arange(m) * dt
    air = 15.0 - np.minimum(0.03 * t, 9.0)
    temp = sensor_temperature_change(draw(spec, np.random.default_rng(0)), t, air)
    eg, _ = _errors(spec, np.zeros((m, 3)), np.zeros((m, 3)), dt, temp)
    var = np.mean(eg**2, axis=(0, 2))
    q = unmodelled_noise(spec, Dynamics(temp_rate_degc_s=0.03, temp_span_degc=9.0))
    assert q.gyro_bias_rw_psd == pytest.approx(spec.gyro_bias_temp_coeff_rad_s_per_degc**2
                                               * 9.0 * 0.03)
    assert np.all(var[1:] <= 1.15 * q.gyro_bias_rw_psd * t[1:])  # 15 %: 3 sd of 1000 draws
    assert np.max(var[1:] / (q.gyro_bias_rw_psd * t[1:])) > 0.6  # and not a loose bound


def test_truth_air_temperature_drives_the_bias():
    """A truth with ``air_temperature_degc`` falling 6.5 degC over 1000 s: the gyro bias
    follows k x the lagged change (first-order lag, tau = temp_warmup_time_s)."""
    spec = quiet("tactical", gyro_scale_factor=0.0, gyro_misalignment_rad=0.0,
                 gyro_g_sensitivity_rad_s_per_m_s2=0.0, accel_scale_factor=0.0,
                 accel_misalignment_rad=0.0, temp_warmup_time_s=100.0,
                 gyro_bias_temp_coeff_rad_s_per_degc=1e-6)
    truth = stationary_truth(0.7, 0.1, 0.0, 2000.0, 10.0)
    truth["air_temperature_degc"] = 15.0 - 6.5 * np.minimum(truth.index / 1000.0, 1.0)
    imu, inst = emulate_imu(truth, spec, np.random.default_rng(1), rate_hz=10.0)
    w_true = truth[["w_ib_b_x_rad_s", "w_ib_b_y_rad_s", "w_ib_b_z_rad_s"]].to_numpy()
    err = imu[["w_ib_b_x_rad_s", "w_ib_b_y_rad_s", "w_ib_b_z_rad_s"]].to_numpy() - w_true
    # at the end (10 lag times after the ramp) the drift is k x (-6.5 degC) to 1e-4
    np.testing.assert_allclose(err[-1], inst.gyro_temp_coeff * -6.5, rtol=1e-4)
    # during the ramp r t the lagged change is r (t - tau (1 - exp(-t / tau))); the
    # discrete lag's steady delay is tau - dt/2 (0.05 s of 400 s: 1.3e-4)
    i, tau = 5000, 100.0
    lagged = -6.5e-3 * (500.0 - tau * (1.0 - np.exp(-500.0 / tau)))
    np.testing.assert_allclose(err[i], inst.gyro_temp_coeff * lagged, rtol=5e-4)


def test_optional_keys_parse_with_units_and_default_off():
    spec = load_imu_spec("tactical")
    assert spec.gyro_bias_temp_coeff_rad_s_per_degc == 0.0
    assert spec.accel_vibration_rectification_s2_m == 0.0
    table = {k: v for k, v in _table("tactical").items() if k != "temp_warmup_time_s"}
    table.update(accel_vibration_rectification_ug_g2=50.0, gyro_bias_temp_coeff_deg_h_per_degc=0.1,
                 temp_warmup_rise_degc=8.0, temp_warmup_time_min=5.0)
    s2 = spec_from_table(table, "x.toml")
    assert s2.accel_vibration_rectification_s2_m == pytest.approx(50e-6 / 9.80665)
    assert s2.gyro_bias_temp_coeff_rad_s_per_degc == pytest.approx(np.radians(0.1) / 3600)
    assert s2.temp_warmup_time_s == 300.0
    with pytest.raises(ValueError, match="temp_warmup_time_min"):
        spec_from_table({**table, "temp_warmup_time_min": 0.0}, "x.toml")


def _table(name):
    import tomllib

    from harness.sensors.presets import PRESET_DIR

    with (PRESET_DIR / f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)
