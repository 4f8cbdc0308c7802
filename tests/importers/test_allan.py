"""harness allan: the spec estimated from a static recording made by the IMU emulator (an
independent generator with a known spec) recovers its white noise and bias-instability floor."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.cli import main
from harness.flight.analytic import stationary_truth
from harness.io import write_parquet
from harness.sensors.imu import emulate_imu
from harness.sensors.presets import load_imu_spec


def test_allan_recovers_the_emulated_noise(tmp_path):
    spec = load_imu_spec("tactical")
    truth = stationary_truth(math.radians(47.0), math.radians(8.0), 400.0, 1200.0, 100.0)
    imu, _ = emulate_imu(truth, spec, np.random.default_rng(7), rate_hz=100.0)
    write_parquet(imu, tmp_path / "imu.parquet")
    out = tmp_path / "est.toml"
    assert main(["allan", str(tmp_path / "imu.parquet"), "--base", "tactical",
                 "--out", str(out)]) == 0
    est = load_imu_spec(str(out))
    # white noise read at tau0 = 10 ms: the overlapping ADEV of 1.2e5 samples has a relative
    # uncertainty ~ 1/sqrt(1.2e5) = 0.3 %; the bias instability and quantisation add in
    # quadrature at tau0 far below 10 % for this class: 10 % is the bound
    assert est.arw_rad_s_rt_hz == pytest.approx(spec.arw_rad_s_rt_hz, rel=0.10)
    assert est.vrw_m_s2_rt_hz == pytest.approx(spec.vrw_m_s2_rt_hz, rel=0.10)
    # the floor: a 1200 s record does not reach a tactical IMU's bias-instability floor
    # (white noise N/sqrt(tau) still exceeds it), so the estimate is the minimum of the
    # expected ADEV curve sqrt(N^2/tau + s_gm^2 shape(tau/T) + K^2 tau/3) over the octave
    # taus the estimator sees; its relative 2-sigma there is 2/sqrt(2(M-1)), M = record/tau
    from harness.sensors.imu import gm_adev_peak_ratio, gm_avar_shape

    taus = 2.0 ** np.arange(0, 20) / 100.0
    taus = taus[taus <= 1200.0 / 2]
    for n, bi, t_c, k, got in (
            (spec.arw_rad_s_rt_hz, spec.gyro_bias_instability_rad_s, spec.gyro_bias_corr_time_s,
             spec.gyro_rrw_rad_s_rt_s, est.gyro_bias_instability_rad_s),
            (spec.vrw_m_s2_rt_hz, spec.accel_bias_instability_m_s2, spec.accel_bias_corr_time_s,
             spec.accel_rrw_m_s2_rt_s, est.accel_bias_instability_m_s2)):
        s_gm = bi / gm_adev_peak_ratio()
        curve = np.sqrt(n**2 / taus + s_gm**2 * gm_avar_shape(taus / t_c) + k**2 * taus / 3)
        j = int(np.argmin(curve))
        tol = 2.0 / np.sqrt(2.0 * (1200.0 / taus[j] - 1.0))
        assert got == pytest.approx(curve[j], rel=tol)
    assert est.gyro_scale_factor == spec.gyro_scale_factor  # copied from --base


def test_allan_refuses_a_short_recording(tmp_path, capsys):
    spec = load_imu_spec("tactical")
    truth = stationary_truth(0.8, 0.1, 0.0, 5.0, 100.0)
    imu, _ = emulate_imu(truth, spec, np.random.default_rng(1), rate_hz=100.0)
    write_parquet(imu, tmp_path / "imu.parquet")
    assert main(["allan", str(tmp_path / "imu.parquet"), "--out", str(tmp_path / "x.toml")]) == 2
    assert "at least 10 s" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()
