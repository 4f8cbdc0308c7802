"""IMU emulator: ideal chain, drawn-instance statistics, noise processes, quantization,
saturation, output rate, determinism.

Statistical checks use bounds computed from the sampling distributions with a two-sided
false-alarm probability ALPHA per check (a correct emulator fails one with probability
1e-6): sample variance with k degrees of freedom -> chi-square(k) / k quantiles; sample mean
-> normal quantile; correlation -> Fisher z (atanh r ~ N(atanh rho, 1 / (k - 3))).
"""
from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
from scipy import stats

from harness.conventions import DTHETA_COLS, DV_COLS, RATE_COLS, SPECIFIC_FORCE_COLS, vec
from harness.flight.analytic import circular_turn_truth, stationary_truth
from harness.sensors.columns import IMU_COLS
from harness.sensors.imu import (
    ImuInstance,
    draw,
    emulate_imu,
    gauss_markov,
    gm_adev_peak_ratio,
    gm_avar_shape,
    quantize_with_carry,
    random_walk,
)
from harness.sensors.presets import load_imu_spec
from harness.sensors.streams import SENSOR_STREAMS, sensor_rngs

ALPHA = 1e-6
Z = stats.norm.ppf(1.0 - ALPHA / 2.0)  # 4.89


def chi2_ratio_bounds(k: int) -> tuple[float, float]:
    """Bounds on s^2 / sigma^2 for a mean-of-squares of k zero-mean normals."""
    return stats.chi2.ppf(ALPHA / 2, k) / k, stats.chi2.ppf(1 - ALPHA / 2, k) / k


def assert_sigma(samples: np.ndarray, sigma: float, what: str):
    """Zero-mean normal samples with standard deviation sigma (chi-square and mean bounds)."""
    x = np.asarray(samples, dtype=float).ravel()
    k = x.size
    lo, hi = chi2_ratio_bounds(k)
    ratio = np.mean(x**2) / sigma**2
    assert lo < ratio < hi, f"{what}: var ratio {ratio:.4f} outside [{lo:.4f}, {hi:.4f}] (k={k})"
    assert abs(x.mean()) < Z * sigma / np.sqrt(k), f"{what}: mean {x.mean():.3g} too large"


@pytest.fixture(scope="module")
def still():
    return stationary_truth(np.radians(45.0), np.radians(7.0), 300.0, 60.0, 200.0,
                            yaw_rad=np.radians(30.0))


def only(**keep):
    """The ``ideal`` spec with just the given fields set (to isolate one error source)."""
    return dataclasses.replace(load_imu_spec("ideal"), **keep)


# ---------------------------------------------------------------------- ideal chain
def test_ideal_reproduces_truth_increments_exactly(still):
    turn = circular_turn_truth(np.radians(45.0), 0.1, 2000.0, 120.0, np.radians(45.0), 30.0,
                               200.0)
    for truth in (still, turn):
        imu, inst = emulate_imu(truth, "ideal", np.random.default_rng(3))
        assert list(imu.columns) == list(IMU_COLS)
        assert imu.index.equals(truth.index)
        for cols in (DTHETA_COLS, DV_COLS):
            assert np.array_equal(vec(imu, cols), vec(truth, cols))  # bit-exact
        assert not imu["gyro_saturated"].any() and not imu["accel_saturated"].any()
        dt = 1.0 / 200.0
        np.testing.assert_array_equal(vec(imu, RATE_COLS)[1:], vec(imu, DTHETA_COLS)[1:] / dt)
        np.testing.assert_allclose(vec(imu, RATE_COLS)[0], vec(truth, RATE_COLS)[0], rtol=1e-12)


def test_output_rate_is_a_decimation_with_summed_increments(still):
    imu, _ = emulate_imu(still, "ideal", np.random.default_rng(0), rate_hz=50.0)
    assert imu.index.equals(still.index[::4])
    expected = vec(still, DV_COLS)[1:].reshape(-1, 4, 3).sum(axis=1)
    np.testing.assert_allclose(vec(imu, DV_COLS)[1:], expected, rtol=1e-14, atol=0)
    np.testing.assert_allclose(vec(imu, SPECIFIC_FORCE_COLS)[1:], expected / 0.02, rtol=1e-14)
    assert np.all(vec(imu, DV_COLS)[0] == 0.0)
    with pytest.raises(ValueError, match="divided by an integer"):
        emulate_imu(still, "ideal", np.random.default_rng(0), rate_hz=75.0)


# ---------------------------------------------------------------------- drawn instances
@pytest.mark.parametrize("name", ["tactical", "automotive", "hg9900"])
def test_drawn_errors_match_spec_over_many_seeds(name):
    spec = load_imu_spec(name)
    insts = [draw(spec, np.random.default_rng(seed)) for seed in range(3000)]
    off = ~np.eye(3, dtype=bool)
    eye = np.eye(3, dtype=bool)
    groups = {
        "gyro bias": ([i.gyro_bias_rad_s for i in insts], spec.gyro_bias_rad_s),
        "accel bias": ([i.accel_bias_m_s2 for i in insts], spec.accel_bias_m_s2),
        "gyro scale factor": ([i.gyro_matrix[eye] - 1 for i in insts], spec.gyro_scale_factor),
        "accel scale factor": ([i.accel_matrix[eye] - 1 for i in insts],
                               spec.accel_scale_factor),
        "gyro misalignment": ([i.gyro_matrix[off] for i in insts], spec.gyro_misalignment_rad),
        "accel misalignment": ([i.accel_matrix[off] for i in insts],
                               spec.accel_misalignment_rad),
        "g-sensitivity": ([i.g_sensitivity for i in insts],
                          spec.gyro_g_sensitivity_rad_s_per_m_s2),
    }
    for what, (samples, sigma) in groups.items():
        if sigma == 0.0:
            assert np.all(np.asarray(samples) == 0.0), what
        else:
            assert_sigma(np.asarray(samples), sigma, f"{name} {what}")
    # independence between axes / elements: correlation of x and y gyro bias ~ 0
    b = np.array([i.gyro_bias_rad_s for i in insts])
    r = np.corrcoef(b[:, 0], b[:, 1])[0, 1]
    assert abs(np.arctanh(r)) < Z / np.sqrt(len(b) - 3)


def test_instance_is_frozen_and_gm_sigma_matches_allan_floor():
    inst = draw(load_imu_spec("tactical"), np.random.default_rng(1))
    assert isinstance(inst, ImuInstance)
    with pytest.raises(dataclasses.FrozenInstanceError):
        inst.name = "x"
    with pytest.raises(ValueError):
        inst.gyro_bias_rad_s[0] = 1.0
    # Allan deviation of the GM process peaks at 0.6174 sigma (tau = 1.89 T)
    assert gm_adev_peak_ratio() == pytest.approx(0.617364, abs=1e-6)
    u = np.linspace(0.1, 10, 2000)
    assert np.sqrt(gm_avar_shape(u)).max() == pytest.approx(gm_adev_peak_ratio(), rel=1e-5)
    # the instance carries bias_model's components: their summed Allan peak is the floor
    spec = inst.spec
    taus = np.logspace(1, 6, 3000)
    avar = sum(s**2 * gm_avar_shape(taus / t) for s, t in inst.gyro_bias_components)
    assert np.sqrt(avar.max()) == pytest.approx(spec.gyro_bias_instability_rad_s, rel=1e-4)
    assert inst.gyro_bias_components[0][1] == spec.gyro_bias_corr_time_s


# ---------------------------------------------------------------------- noise processes
def test_white_noise_matches_arw_and_vrw(still):
    arw, vrw = 1e-4, 2e-3
    spec = only(arw_rad_s_rt_hz=arw, vrw_m_s2_rt_hz=vrw)
    dt = 1.0 / 200.0
    res_g, res_a = [], []
    for seed in range(3):
        imu, _ = emulate_imu(still, spec, np.random.default_rng(seed))
        res_g.append((vec(imu, DTHETA_COLS) - vec(still, DTHETA_COLS))[1:])
        res_a.append((vec(imu, DV_COLS) - vec(still, DV_COLS))[1:])
    res_g, res_a = np.concatenate(res_g), np.concatenate(res_a)
    assert_sigma(res_g, arw * np.sqrt(dt), "angle random walk increments")
    assert_sigma(res_a, vrw * np.sqrt(dt), "velocity random walk increments")
    r1 = np.corrcoef(res_g[1:, 0], res_g[:-1, 0])[0, 1]  # white: no lag-1 correlation
    assert abs(np.arctanh(r1)) < Z / np.sqrt(len(res_g) - 4)


def test_gauss_markov_and_random_walk_statistics():
    rng = np.random.default_rng(11)
    m, n, dt, tau, sigma, k_rw = 4000, 201, 0.5, 20.0, 3.0, 0.7
    gm = gauss_markov(rng.standard_normal((n, m)), sigma, tau, dt)
    assert_sigma(gm[0], sigma, "GM at start (stationary)")
    assert_sigma(gm[-1], sigma, "GM at end (stationary)")
    for lag in (1, 40, 200):
        rho = np.exp(-lag * dt / tau)
        r = np.corrcoef(gm[0], gm[lag])[0, 1]
        assert abs(np.arctanh(r) - np.arctanh(rho)) < Z / np.sqrt(m - 3), lag
    rw = random_walk(rng.standard_normal((n, m)), k_rw, dt)
    assert np.all(rw[0] == 0.0)
    assert_sigma(rw[-1], k_rw * np.sqrt((n - 1) * dt), "random walk after 100 s")


def test_turn_on_bias_and_scale_factor_enter_as_modelled(still):
    """Deterministic part: dtheta_m = M dtheta + G dv + b dt exactly (noise off)."""
    spec = dataclasses.replace(
        load_imu_spec("automotive"), arw_rad_s_rt_hz=0.0, vrw_m_s2_rt_hz=0.0,
        gyro_bias_instability_rad_s=0.0, accel_bias_instability_m_s2=0.0,
        gyro_rrw_rad_s_rt_s=0.0, accel_rrw_m_s2_rt_s=0.0, gyro_quant_rad=0.0,
        accel_quant_m_s=0.0)
    imu, inst = emulate_imu(still, spec, np.random.default_rng(5))
    dt = 1.0 / 200.0
    dth, dv = vec(still, DTHETA_COLS)[1:], vec(still, DV_COLS)[1:]
    exp_g = dth @ inst.gyro_matrix.T + dv @ inst.g_sensitivity.T + inst.gyro_bias_rad_s * dt
    exp_a = dv @ inst.accel_matrix.T + inst.accel_bias_m_s2 * dt
    np.testing.assert_allclose(vec(imu, DTHETA_COLS)[1:], exp_g, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(vec(imu, DV_COLS)[1:], exp_a, rtol=1e-12, atol=1e-15)
    # the g-sensitivity alone is visible: ~ 100 deg/h/g * 1 g on at least one axis
    assert np.abs(inst.g_sensitivity @ vec(still, SPECIFIC_FORCE_COLS)[0]).max() > 1e-5


# ---------------------------------------------------------------------- quantization
def test_quantization_carries_residual_long_run_sum_exact():
    rng = np.random.default_rng(2)
    x = rng.normal(3e-6, 2e-5, size=(200_000, 3))
    q = 1e-5
    out = quantize_with_carry(x, q)
    counts = out / q
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)  # multiples of the LSB
    lag = np.cumsum(x, axis=0) - np.cumsum(np.rint(counts), axis=0) * q
    assert np.abs(lag).max() <= 0.5 * q * (1 + 1e-6)  # never more than half an LSB behind
    # without the carry, rounding each sample would drift by ~ sqrt(n) q / sqrt(12)
    naive = np.abs(np.sum(x, 0) - np.rint(x / q).sum(0) * q).max()
    assert naive > 10 * q


def test_quantized_emulator_output_tracks_truth_sum(still):
    spec = only(gyro_quant_rad=1e-5, accel_quant_m_s=1e-3)
    imu, _ = emulate_imu(still, spec, np.random.default_rng(0))
    for cols, q in ((DTHETA_COLS, 1e-5), (DV_COLS, 1e-3)):
        lag = np.cumsum(vec(still, cols), 0) - np.cumsum(vec(imu, cols), 0)
        assert np.abs(lag).max() <= 0.5 * q * (1 + 1e-6)
        steps = vec(imu, cols) / q
        np.testing.assert_allclose(steps, np.rint(steps), atol=1e-6)


# ---------------------------------------------------------------------- saturation
def test_saturation_clips_and_flags():
    truth = circular_turn_truth(np.radians(45.0), 0.1, 2000.0, 60.0, np.radians(60.0), 20.0,
                                200.0)
    w_max = np.abs(vec(truth, RATE_COLS)).max()  # ~0.28 rad/s about z
    f_max = np.abs(vec(truth, SPECIFIC_FORCE_COLS)).max()  # 2 g
    limit_w, limit_f = 0.5 * w_max, 0.8 * f_max
    spec = only(gyro_range_rad_s=limit_w, accel_range_m_s2=limit_f)
    imu, _ = emulate_imu(truth, spec, np.random.default_rng(0))
    w, f = vec(imu, RATE_COLS), vec(imu, SPECIFIC_FORCE_COLS)
    assert np.abs(w).max() <= limit_w * (1 + 1e-12)
    assert np.abs(f).max() <= limit_f * (1 + 1e-12)
    over_w = (np.abs(vec(truth, DTHETA_COLS)) > limit_w / 200.0).any(axis=1)
    assert over_w[1:].all() and imu["gyro_saturated"].to_numpy()[1:].all()
    np.testing.assert_allclose(np.abs(w[1:, 2]), limit_w, rtol=1e-12)
    # unsaturated axes pass unchanged
    np.testing.assert_array_equal(vec(imu, DTHETA_COLS)[:, 0], vec(truth, DTHETA_COLS)[:, 0])
    # a range above the motion flags nothing
    imu2, _ = emulate_imu(truth, only(gyro_range_rad_s=2 * w_max,
                                      accel_range_m_s2=2 * f_max), np.random.default_rng(0))
    assert not imu2["gyro_saturated"].any() and not imu2["accel_saturated"].any()


# ---------------------------------------------------------------------- determinism
def _parquet_bytes(df) -> bytes:
    buf = io.BytesIO()
    df.to_parquet(buf)
    return buf.getvalue()


def test_same_seed_same_bytes(still):
    a, _ = emulate_imu(still, "tactical", sensor_rngs(42)["imu"])
    b, _ = emulate_imu(still, "tactical", sensor_rngs(42)["imu"])
    c, _ = emulate_imu(still, "tactical", sensor_rngs(43)["imu"])
    assert _parquet_bytes(a) == _parquet_bytes(b)
    assert _parquet_bytes(a) != _parquet_bytes(c)


def test_streams_are_fixed_by_index():
    """The 'imu' stream is SeedSequence(seed) child 0 whatever the other streams are."""
    assert SENSOR_STREAMS[0] == "imu"
    child0 = np.random.SeedSequence(9).spawn(1)[0]
    ref = np.random.Generator(np.random.PCG64(child0)).standard_normal(8)
    np.testing.assert_array_equal(sensor_rngs(9)["imu"].standard_normal(8), ref)
    with pytest.raises(ValueError, match="seed"):
        sensor_rngs(-1)
