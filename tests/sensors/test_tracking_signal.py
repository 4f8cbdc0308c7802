"""Correlator model of harness/sensors/tracking_signal.py against its closed forms."""
from __future__ import annotations

import numpy as np
import pytest

from harness.sensors import tracking_jamming as tj
from harness.sensors import tracking_signal as ts

N = 40000  # draws per Monte Carlo check; standard errors below are from this count


def test_mean_correlators_follow_autocorrelation_and_sinc():
    rng = np.random.default_rng(1)
    tau, phi, df, t, d = 0.2, 0.7, 10.0, 0.02, 0.5
    out = ts.correlators(np.full(N, tau), phi, df, 45.0, t, d, 1.0, rng)
    amp = np.sqrt(2 * 10**4.5 * t) * np.sinc(df * t)  # np.sinc(x) = sin(pi x) / (pi x)
    r = np.array([1 - abs(tau + d / 2), 1 - abs(tau), 1 - abs(tau - d / 2)])
    # unit-variance arms: the mean of N draws is within 4 / sqrt(N) of its expectation
    np.testing.assert_allclose(out[:, :3].mean(0), amp * r * np.cos(phi), atol=4 / np.sqrt(N))
    np.testing.assert_allclose(out[:, 3:].mean(0), amp * r * np.sin(phi), atol=4 / np.sqrt(N))


def test_data_bit_flips_the_sign_and_a_chip_off_gives_noise_only():
    rng = np.random.default_rng(2)
    out = ts.correlators(np.zeros(N), 0.0, 0.0, 45.0, 0.02, 0.5, -1.0, rng)
    amp = np.sqrt(2 * 10**4.5 * 0.02)
    assert out[:, 1].mean() == pytest.approx(-amp, abs=4 / np.sqrt(N))
    far = ts.correlators(np.full(N, 3.0), 0.0, 0.0, 45.0, 0.02, 0.5, 1.0, rng)
    np.testing.assert_allclose(far.mean(0), 0.0, atol=4 / np.sqrt(N))


@pytest.mark.parametrize("d", [0.1, 0.5, 1.0])
def test_noise_of_early_prompt_late_is_correlated_as_the_autocorrelation(d):
    rng = np.random.default_rng(3)
    out = ts.correlators(np.zeros(N), 0.0, 0.0, -np.inf, 0.01, d, 1.0, rng)
    for arm in (out[:, :3], out[:, 3:]):
        c = np.corrcoef(arm.T)
        expect = {(0, 1): 1 - d / 2, (1, 2): 1 - d / 2, (0, 2): 1 - d}
        for (i, j), rho in expect.items():
            # standard error of a sample correlation: (1 - rho^2) / sqrt(N); 5 of them
            assert c[i, j] == pytest.approx(rho, abs=5 * (1 - rho**2) / np.sqrt(N) + 1e-12)
        np.testing.assert_allclose(arm.var(0), 1.0, atol=5 * np.sqrt(2 / N))
    # I and Q arms independent
    assert abs(np.corrcoef(out[:, 1], out[:, 4])[0, 1]) < 5 / np.sqrt(N)


@pytest.mark.parametrize("cn0", [35.0, 45.0])
def test_narrow_wide_band_power_ratio_recovers_cn0(cn0):
    rng = np.random.default_rng(4)
    t, m = 0.02, 20
    out = ts.correlators(np.zeros(N), 0.3, 0.0, cn0, t, 0.5, 1.0, rng)
    nbp = out[:, 1] ** 2 + out[:, 4] ** 2
    wbp = np.array([ts.nwpr_wideband(p, 10 ** (cn0 / 10), 0.0, t, m, g)
                    for p, g in zip(nbp, rng.gamma(m - 1, 1.0, N))])
    est = ts.nwpr_cn0_db_hz(nbp.sum() / wbp.sum(), m, t)
    # tolerance: 4 standard errors of the ratio (delta method on the two sums) carried
    # through the estimator
    mu = nbp.sum() / wbp.sum()
    se = np.std(nbp - mu * wbp) / wbp.mean() / np.sqrt(N)
    hi = ts.nwpr_cn0_db_hz(mu + 4 * se, m, t)
    assert est == pytest.approx(cn0, abs=abs(hi - est))


def _nwpr_blocks(cn0, n_blocks, rng, k=50, t=0.02, m=20):
    """Block estimates from the exact per-epoch draws (prompt = A + complex unit noise,
    wide-band power as the tracking kernel draws it): ratio of sums and mean of ratios."""
    a = np.sqrt(2 * 10 ** (cn0 / 10) * t)
    p = a + rng.standard_normal((n_blocks, k)) + 1j * rng.standard_normal((n_blocks, k))
    nbp = np.abs(p) ** 2
    wbp = nbp / m + 2.0 * rng.gamma(m - 1, 1.0, (n_blocks, k)) / m
    est = np.vectorize(lambda mu: ts.nwpr_cn0_db_hz(mu, m, t))
    return est(nbp.sum(1) / wbp.sum(1)), est((nbp / wbp).mean(1))


@pytest.mark.parametrize("cn0", [20.0, 25.0, 30.0, 35.0, 40.0, 45.0])
def test_nwpr_block_estimate_is_unbiased(cn0):
    """The block's ratio of power sums is unbiased: the ratio of the expectations is the
    formula's exactly. 2000 blocks of 1 s: standard error of the mean estimate <= 0.02 dB
    (block sd 0.73 dB at 20 dB-Hz, 0.14 at 45), so 0.1 dB is 5 standard errors. (The mean
    of the per-epoch ratios, used before, is 0.2 dB low at 20-25 dB-Hz: it fails this.)"""
    sums, _ = _nwpr_blocks(cn0, 2000, np.random.default_rng(int(cn0)))
    assert sums.mean() == pytest.approx(cn0, abs=0.1)
    assert sums.min() > cn0 - 6.0  # > 8 block sd at 20 dB-Hz: no bogus low block


def test_nwpr_noise_only_blocks_give_the_floor_not_a_clamp():
    """A power ratio at or below 1 (noise alone, or a signal far below detection) is the
    floor (0 dB-Hz), not the -73 dB-Hz of a clamp at 1 + 1e-9; at or above M the ceiling.
    Near the deep receiver's 14 dB-Hz threshold the mean of ratios fell to the clamp."""
    m, t = 20, 0.02
    assert ts.nwpr_cn0_db_hz(0.7, m, t) == ts.NWPR_FLOOR_DB_HZ == 0.0
    assert ts.nwpr_cn0_db_hz(1.0, m, t) == ts.NWPR_FLOOR_DB_HZ
    assert ts.nwpr_cn0_db_hz(20.0, m, t) == ts.NWPR_CEILING_DB_HZ == 60.0
    assert ts.nwpr_cn0_db_hz(float("nan"), m, t) == ts.NWPR_FLOOR_DB_HZ
    noise, _ = _nwpr_blocks(-np.inf, 500, np.random.default_rng(3))
    assert noise.min() >= 0.0 and np.mean(noise == 0.0) > 0.3  # about half at the floor
    sums, ratios = _nwpr_blocks(15.0, 3000, np.random.default_rng(15))
    assert np.all(sums >= 0.0) and np.all(ratios >= 0.0)


def test_effective_cn0_formula_hand_values():
    # 45 dB-Hz, J/S 40 dB, Q = 1.5: 1 / (10^-4.5 + 1e4 / (1.5 * 1.023e6)) = 152.71 -> 21.84 dB-Hz
    assert tj.effective_cn0_db_hz(45.0, 40.0, 1.5) == pytest.approx(21.839, abs=0.002)
    assert tj.effective_cn0_db_hz(45.0, -200.0) == pytest.approx(45.0, abs=1e-9)
    # jammer-dominated limit: Q Rc / (J/S) = 1.5345e6 / 1e6 -> 1.86 dB-Hz
    assert tj.effective_cn0_db_hz(200.0, 60.0, 1.5) == pytest.approx(1.860, abs=0.002)
    t = np.array([0.0, 10.0, 20.0])
    got = tj.apply_js(np.full((3, 2), 45.0), t, [(5.0, 10.0, 40.0)])
    np.testing.assert_allclose(got[:, 0], [45.0, tj.effective_cn0_db_hz(45.0, 40.0), 45.0])


def test_jamming_syntax_keeps_drop_and_adds_js():
    drops, js = tj.parse_jamming_windows(["300:60:25", "400:30:js=40"])
    assert drops == ((300.0, 60.0, 25.0),) and js == ((400.0, 30.0, 40.0),)
    for bad in ["300:60:js=abc", "300:-1:js=40", "300:60:js=500"]:
        with pytest.raises(ValueError, match="--gnss-jamming"):
            tj.parse_jamming_windows([bad])
    with pytest.raises(ValueError, match="DROP_DB"):
        tj.parse_jamming_windows(["300:60"])


def test_data_bits_hold_for_twenty_ms():
    rng = np.random.default_rng(5)
    b = ts.data_bits(1000, 4, 0.005, rng)
    assert b.shape == (1000, 4) and set(np.unique(b)) == {-1.0, 1.0}
    assert np.all(b[0::4] == b[3::4])  # four 5 ms epochs per bit
    with pytest.raises(ValueError, match="20 ms"):
        ts.data_bits(10, 1, 0.003, rng)
