"""Scalar tracking loops (harness/sensors/tracking_loops.py) against loop theory.

References: Kaplan & Hegarty, Understanding GPS, 2nd ed., ch. 5 ("K&H"); Betz &
Kolodziejski, Navigation 56(4), 2009 (DLL jitter). Thresholds are the issue's (15 % on
jitter and dynamic stress, 2 dB on the lock threshold); the Monte Carlo standard errors
quoted next to each test are far below them.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from harness.sensors import tracking_loops as tl
from harness.sensors import tracking_signal as ts
from harness.sensors.constellation import L1_WAVELENGTH_M


def synthetic(n, c, t_int, cn0, jerk=0.0, seed=0, vel=0.0):
    """Range 20 000 km + vel t + jerk t^3 / 6 on c channels, code = carrier (no iono)."""
    t = np.arange(2 * n + 1) * t_int / 2
    r = np.repeat((2.0e7 + vel * t + jerk * t**3 / 6.0)[:, None], c, axis=1)
    cn = np.broadcast_to(np.asarray(cn0, float), (n, c)).copy()
    bits = ts.data_bits(n, c, t_int, np.random.default_rng(seed))
    return tl.SignalTruth(0.0, t_int, r, r.copy(), cn, bits)


def pll_sigma_deg(bn, cn0_db, t_int):
    """K&H eq. 5.10: Costas PLL thermal jitter (deg)."""
    c = 10 ** (cn0_db / 10)
    return np.degrees(np.sqrt(bn / c * (1 + 1 / (2 * t_int * c))))


def dll_sigma_chips(bn, d, cn0_db, t_int, disc):
    """Betz & Kolodziejski 2009, infinite bandwidth: dot product and EML power."""
    c = 10 ** (cn0_db / 10)
    extra = 1 / (t_int * c) if disc == "dot" else 2 / ((2 - d) * t_int * c)
    return np.sqrt(bn * d / (2 * c) * (1 + extra))


CN0S = np.array([30.0, 35.0, 40.0, 45.0])
PER = 4  # channels per C/N0


def _jitter_run(t_int, pll_bn, disc="dot", seconds=120.0):
    cfg = tl.TrackingConfig(t_int_s=t_int, pll_bn_hz=pll_bn, dll_discriminator=disc,
                            cn0_lost_db_hz=0.0)
    n = int(seconds / t_int)
    sig = synthetic(n, len(CN0S) * PER, t_int, np.repeat(CN0S, PER))
    log = tl.ChannelBank(sig, cfg, np.random.default_rng(7)).run()
    keep = slice(int(5.0 / t_int), None)  # drop the first 5 s
    phi = log.column(tl.L_PHI_RAD)[keep].reshape(-1, len(CN0S), PER)
    tau = log.column(tl.L_TAU_CHIPS)[keep].reshape(-1, len(CN0S), PER)
    phi_deg = np.degrees(np.sqrt((phi**2).mean(axis=(0, 2))))
    return cfg, phi_deg, np.sqrt((tau**2).mean(axis=(0, 2))), log


def test_cn0_blocks_unbiased_and_without_outliers_on_a_steady_signal():
    """Monte Carlo through the channel bank (scalar loops, 20 ms, static signal), 6
    channels per level, 60 s: every 1 s block's NWPR estimate. Mean within the issue's
    1 dB of the true C/N0 (measured: 0.1 dB low at 30 dB-Hz, the prompt power the code
    jitter really loses, R(tau)^2 ~ 0.98; 0.0 at 45), and no block more than 3 dB low or
    high: a factor 2 in power, > 10 block standard deviations (0.25 dB at 30 dB-Hz, the
    estimator's own spread for 50 epochs)."""
    per, t_int = 6, 0.02
    cfg = tl.TrackingConfig(t_int_s=t_int, cn0_lost_db_hz=0.0)
    sig = synthetic(int(60.0 / t_int), len(CN0S) * per, t_int, np.repeat(CN0S, per), seed=5)
    log = tl.ChannelBank(sig, cfg, np.random.default_rng(11)).run()
    assert np.all(log.column(tl.L_TRACKING) == 1.0)
    # a block's estimate is logged from the epoch after it completes: one per 50 epochs
    blocks = log.column(tl.L_CN0_EST)[50::50].reshape(-1, len(CN0S), per)
    err = blocks - CN0S[None, :, None]
    np.testing.assert_allclose(err.mean(axis=(0, 2)), 0.0, atol=1.0)
    assert np.abs(err).max() < 3.0, np.abs(err).max(axis=(0, 2))


def test_cn0_blocks_at_low_cn0_under_external_nco_commands():
    """The deep receiver's regime: channels kept on the signal by external NCO commands
    (here the true rates: a perfect prediction) down to 15 dB-Hz, every 1 s block's
    estimate through the kernel. Unbiased within 0.3 dB (standard error of the mean
    <= 0.1 dB over 8 x 59 blocks, the block sd being 1.7 dB at 15 dB-Hz); a block at the
    floor (ratio <= 1) only at 15 dB-Hz, where the block ratio's expectation 1.58 is ~3
    of its sds above 1 (~0.2 % of blocks), never at 20 or 25. The mean of per-epoch
    ratios was 0.5 dB low at 15 dB-Hz and its such blocks fell to a -73 dB-Hz clamp
    (each dragging the mean 0.2 dB down here)."""
    levels, per, t_int = np.array([15.0, 20.0, 25.0]), 8, 0.02
    cfg = tl.TrackingConfig(t_int_s=t_int, cn0_lost_db_hz=0.0, acq_cn0_db_hz=10.0)
    n = int(60.0 / t_int)
    sig = synthetic(n, len(levels) * per, t_int, np.repeat(levels, per), seed=6)
    bank = tl.ChannelBank(sig, cfg, np.random.default_rng(12))
    zero = np.zeros((n, len(levels) * per))  # static range: true code and carrier rates 0
    log = bank.advance(zero, zero)
    assert np.all(log[:, :, tl.L_TRACKING] == 1.0)
    blocks = log[50::50, :, tl.L_CN0_EST].reshape(-1, len(levels), per)
    np.testing.assert_allclose(blocks.mean(axis=(0, 2)), levels, atol=0.3)
    assert np.mean(blocks[:, 0] == 0.0) < 0.01 and blocks[:, 1:].min() > 10.0


def test_pll_jitter_matches_kaplan_hegarty_for_small_bn_t():
    # Bn T = 0.05: the continuous-time formula applies. Standard error of the RMS over
    # 115 s x 4 channels with ~0.05 s correlation time: < 1 %.
    cfg, phi_deg, _, log = _jitter_run(0.005, 10.0)
    ratio = phi_deg / pll_sigma_deg(10.0, CN0S, 0.005)
    assert np.all(np.abs(ratio - 1) < 0.15), ratio
    assert np.all(log.column(tl.L_PLOCK)[200:] == 1.0)


@pytest.mark.parametrize("disc", ["dot", "emlp"])
def test_pll_and_dll_jitter_at_20_ms(disc):
    cfg, phi_deg, tau_rms, log = _jitter_run(0.02, 12.0, disc)
    # at Bn T = 0.24 the loop's real noise bandwidth is the discrete one (24.8 Hz for a
    # 12 Hz design): the formula with that bandwidth holds, the design value is optimistic
    bn_real = tl.realized_pll_bn_hz(cfg)
    ratio = phi_deg / pll_sigma_deg(bn_real, CN0S, 0.02)
    assert np.all(np.abs(ratio - 1) < 0.15), ratio
    assert np.all(phi_deg / pll_sigma_deg(12.0, CN0S, 0.02) > 1.3)
    # DLL, Bn 0.5 Hz, d = 0.5: ~1000 independent samples per C/N0 -> ~2 % standard error
    ratio = tau_rms / dll_sigma_chips(0.5, 0.5, CN0S, 0.02, disc)
    assert np.all(np.abs(ratio - 1) < 0.15), ratio
    # NWPR C/N0 estimate unbiased within 1 dB at every level
    est = log.column(tl.L_CN0_EST)[100:].reshape(-1, len(CN0S), PER).mean(axis=(0, 2))
    np.testing.assert_allclose(est, CN0S, atol=1.0)


@pytest.mark.parametrize("t_int,bn", [(0.02, 12.0), (0.005, 10.0)])
def test_third_order_pll_steady_state_error_under_constant_jerk(t_int, bn):
    jerk = 40.0  # m/s^3 along the line of sight (~4 g/s)
    cfg = tl.TrackingConfig(t_int_s=t_int, pll_bn_hz=bn)
    n = int(20.0 / t_int)
    log = tl.ChannelBank(synthetic(n, 4, t_int, 50.0, jerk), cfg,
                         np.random.default_rng(3)).run()
    w0 = bn / 0.7845
    theta = jerk / w0**3 * 2 * np.pi / L1_WAVELENGTH_M  # K&H eq. 5.13 (rad)
    measured = log.column(tl.L_PHI_RAD)[n // 2:].mean()
    assert measured == pytest.approx(theta, rel=0.15)


@pytest.mark.parametrize("t_int,bn", [(0.02, 10.0), (0.005, 10.0)])
def test_three_sigma_45_degree_rule_predicts_loss_of_lock(t_int, bn):
    # C/N0 falls 0.1 dB/s from 34 dB-Hz; loss of lock = the first time the true phase error
    # leaves the Costas discriminator's +-90 deg range (a half-cycle slip). 16 channels.
    cfg = tl.TrackingConfig(t_int_s=t_int, pll_bn_hz=bn, cn0_lost_db_hz=0.0)
    n = int(200.0 / t_int)
    ramp = np.linspace(34.0, 14.0, n)
    log = tl.ChannelBank(synthetic(n, 16, t_int, ramp[:, None]), cfg,
                         np.random.default_rng(5)).run()
    first = np.argmax(np.abs(log.column(tl.L_PHI_RAD)) > np.pi / 2, axis=0)
    measured = ramp[first].mean()
    bn_real = tl.realized_pll_bn_hz(cfg)
    predicted = brentq(lambda x: 3 * pll_sigma_deg(bn_real, x, t_int) - 45.0, 5.0, 50.0)
    assert measured == pytest.approx(predicted, abs=2.0)


def test_step_reproduces_run_and_external_commands_replace_the_loops():
    cfg = tl.TrackingConfig()
    n = 300
    sig = synthetic(n, 3, 0.02, 40.0, jerk=5.0)
    full = tl.ChannelBank(sig, cfg, np.random.default_rng(9)).run()
    bank = tl.ChannelBank(sig, cfg, np.random.default_rng(9))
    rows = np.array([bank.step() for _ in range(n)])
    np.testing.assert_array_equal(rows, full.log)
    # a constant range rate of 120 m/s; commanding that exact rate to channel 0's code and
    # carrier NCOs keeps its errors at zero; channels 1, 2 keep their loops
    sig = synthetic(n, 3, 0.02, 40.0, vel=120.0)
    full = tl.ChannelBank(sig, cfg, np.random.default_rng(9)).run()
    bank = tl.ChannelBank(sig, cfg, np.random.default_rng(9))
    rows = np.array([bank.step([120.0, np.nan, np.nan], [120.0, np.nan, np.nan])
                     for _ in range(n)])
    # limits: float64 rounding of a 2e7 m range, ~4e-9 m per epoch over 300 epochs
    assert np.abs(rows[:, 0, tl.L_TAU_CHIPS]).max() < 1e-8
    assert np.abs(rows[:, 0, tl.L_PHI_RAD]).max() < 1e-4
    assert np.abs(full.log[:, 0, tl.L_PHI_RAD]).max() > 1e-3  # the PLL's own jitter
    np.testing.assert_array_equal(rows[:, 1:], full.log[:, 1:])


def test_loss_of_lock_and_reacquisition_delay():
    cfg = tl.TrackingConfig()  # 1 s C/N0 blocks, lost below 22, reacquired 1 s after >= 30
    t_int, n = 0.02, 1500
    cn0 = np.full(n, 42.0)
    cn0[500:1000] = -np.inf  # signal blocked from 10 s to 20 s
    log = tl.ChannelBank(synthetic(n, 2, t_int, cn0[:, None]), cfg,
                         np.random.default_rng(11)).run()
    trk = log.column(tl.L_TRACKING)[:, 0]
    t = log.t_s
    lost_at = t[np.argmax((trk == 0) & (t > 10.0))]
    back_at = t[np.argmax((trk == 1) & (t > 20.0))]
    assert 10.0 < lost_at <= 12.0 + 1e-9  # declared by the first C/N0 block inside the gap
    assert back_at == pytest.approx(20.0 + cfg.reacq_delay_s, abs=t_int + 1e-9)
    late = t > back_at + 2.0
    assert np.all(log.column(tl.L_PLOCK)[late] == 1.0)
    assert np.abs(log.column(tl.L_TAU_CHIPS)[late]).max() < 0.1


def test_bad_tracking_config_is_rejected():
    with pytest.raises(ValueError, match="pll_order"):
        tl.TrackingConfig(pll_order=4)
    with pytest.raises(ValueError, match="loop bandwidth"):
        tl.TrackingConfig(pll_bn_hz=25.0)
    with pytest.raises(ValueError, match="dll_discriminator"):
        tl.TrackingConfig(dll_discriminator="coherent")


def test_second_order_pll_jitter_and_acceleration_error():
    # jitter: K&H eq. 5.10 with the loop's realized bandwidth (2nd order, Bn 10 Hz, 5 ms)
    cfg = tl.TrackingConfig(t_int_s=0.005, pll_order=2, pll_bn_hz=10.0, cn0_lost_db_hz=0.0)
    n = int(60.0 / 0.005)
    log = tl.ChannelBank(synthetic(n, 8, 0.005, 35.0), cfg, np.random.default_rng(8)).run()
    phi = log.column(tl.L_PHI_RAD)[1000:]
    sim = np.degrees(np.sqrt((phi**2).mean()))
    assert sim == pytest.approx(pll_sigma_deg(tl.realized_pll_bn_hz(cfg), 35.0, 0.005), rel=0.15)
    # steady-state error under a constant line-of-sight acceleration a: a / w0^2 with
    # w0 = Bn / 0.53 (K&H eq. 5.12); the range gets a t^2 / 2 added
    acc = 5.0  # m/s^2 along the line of sight
    sig = synthetic(int(20.0 / 0.005), 2, 0.005, 55.0)
    t = np.arange(sig.code_m.shape[0]) * 0.0025
    extra = 0.5 * acc * t**2
    sig = tl.SignalTruth(0.0, 0.005, sig.code_m + extra[:, None], sig.phase_m + extra[:, None],
                         sig.cn0_db_hz, sig.bits)
    log = tl.ChannelBank(sig, cfg, np.random.default_rng(8)).run()
    w0 = 10.0 / 0.53
    theta = acc / w0**2 * 2 * np.pi / L1_WAVELENGTH_M
    assert log.column(tl.L_PHI_RAD)[2000:].mean() == pytest.approx(theta, rel=0.15)


def test_external_reacquisition_from_a_prediction_skips_the_search():
    # blocked 10-20 s; at 20 s the channel is re-acquired from a prediction 0.1 chip and
    # 0.2 m/s off (what an aiding filter gives) instead of waiting for the 1 s search
    cfg = tl.TrackingConfig()
    t_int, n = 0.02, 1500
    cn0 = np.full(n, 42.0)
    cn0[500:1000] = -np.inf
    sig = synthetic(n, 1, t_int, cn0[:, None], vel=50.0)
    bank = tl.ChannelBank(sig, cfg, np.random.default_rng(12))
    rows = [bank.step() for _ in range(1000)]
    assert rows[-1][0, tl.L_TRACKING] == 0.0  # lost during the blockage
    bank.reacquire([0], sig.code_m[2000, 0] + 0.1 * ts.CHIP_M, 50.2)
    rows = np.array([bank.step() for _ in range(500)])[:, 0]
    assert np.all(rows[:, tl.L_TRACKING] == 1.0)
    assert np.all(rows[50:, tl.L_PLOCK] == 1.0)  # phase lock within a second (FLL assist)
    assert np.abs(rows[250:, tl.L_TAU_CHIPS]).max() < 0.05  # DLL pulled the 0.1 chip in
