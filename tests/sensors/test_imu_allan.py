"""Allan deviation (allantools) of long static emulated IMUs against each class's spec curve.

The spec curve is the datasheet's (IEEE Std 952-1997 Annex C; IEEE Std 1293 for the
accelerometers), built from the spec numbers alone, never from the emulator's processes:
    sigma^2(tau) = N^2 / tau + BI^2 + K^2 tau / 3 + Q^2 / (4 tau^2)
white noise N (ARW / VRW), the flat bias-instability floor BI (= 0.664 B for a flicker
coefficient B), rate random walk K, and the quantization term of an LSB Q carried to the
next sample (the angle error is uniform on [-Q/2, Q/2] and independent between samples:
AVAR = 6 (Q^2 / 12) / (2 tau^2)).

Two records per class, because the quantities live at different taus:
- white noise: 200 Hz for 600 s. N is fitted by weighted least squares (weights from
  Greenhall's equivalent degrees of freedom, allantools.edf_greenhall) to the three model
  terms; its relative standard deviation is about 0.3 % there (EDF ~ 1e5 at the shortest
  taus), so 10 % is a > 30-sigma bound. The Allan deviation read at tau = 1 s (the
  datasheet way) must be within 10 % of N too: its EDF at 200 Hz x 600 s is about 900,
  a relative standard deviation of 2.4 %, so 10 % is a 4-sigma bound.
- floor and random walk: the record must span thousands of correlation times (T_c =
  100 s .. 1 h), so the emulator runs at a low output rate dt = T_c / 20 (the same code
  path). The measured overlapping Allan deviation at the octave taus from 2 T_c up to
  where the relative standard deviation of an estimate (Greenhall EDF for flicker or
  random-walk noise) reaches 10 % is compared with the spec curve: the ratio must be within
  [0.7, 1.3] (the issue's 30 %, a > 3-sigma bound on each estimate). The record is
  L = 4000 T_c and the test checks that the compared range reaches at least 30 T_c; the
  emulated process itself is within 16 % of the spec curve there (bias_model docstring).
- the random-walk slope: where the spec curve's K^2 tau / 3 term is the largest inside the
  compared range (over at least a factor 4 in tau), the fitted log-log slope of the
  measured curve must be within 0.15 of the spec curve's slope over the same taus (the
  standard error of a slope from >= 3 estimates of <= 10 % sd over ln 4 = 1.39 is about
  0.06, so 0.15 is a 2.5-sigma bound per channel).
"""
from __future__ import annotations

import allantools
import numpy as np
import pytest

from harness.conventions import RATE_COLS, SPECIFIC_FORCE_COLS
from harness.flight.analytic import stationary_truth
from harness.sensors.imu import emulate_imu
from harness.sensors.presets import CLASS_NAMES, bias_model, load_imu_spec


def spec_avar(taus, n_w: float, floor: float, k_rw: float, quant: float) -> np.ndarray:
    """The datasheet curve (module docstring), from the spec's numbers only."""
    taus = np.asarray(taus, dtype=float)
    return n_w**2 / taus + floor**2 + k_rw**2 * taus / 3.0 + quant**2 / (4.0 * taus**2)


def _channels(spec):
    """(columns, N, bias model, quantum) for the gyro and the accelerometer triad."""
    return (
        (RATE_COLS, spec.arw_rad_s_rt_hz, bias_model(spec, "gyro"), spec.gyro_quant_rad),
        (SPECIFIC_FORCE_COLS, spec.vrw_m_s2_rt_hz, bias_model(spec, "accel"),
         spec.accel_quant_m_s),
    )


def _edf(alpha: int, m: np.ndarray, n: int) -> np.ndarray:
    return np.array([allantools.edf_greenhall(alpha=alpha, d=2, m=int(mm), N=n,
                                              overlapping=True) for mm in m])


def fit_white(y: np.ndarray, rate_hz: float, bm, quant: float) -> float:
    """Weighted least-squares N^2 of the AVAR at octave taus up to 60 s (white, bias, RW)."""
    taus, adev, _, _ = allantools.oadev(y, rate=rate_hz, data_type="freq", taus="octave")
    keep = taus <= 60.0
    taus, adev = taus[keep], adev[keep]
    edf = _edf(0, np.rint(taus * rate_hz), len(y))  # white FM dominates at these taus
    sd = adev**2 * np.sqrt(2.0 / edf)
    avar = adev**2 - quant**2 / (4.0 * taus**2)
    shape = bm.avar(taus) - bm.rrw**2 * taus / 3.0
    design = np.stack([1.0 / taus, shape / max(bm.floor**2, 1e-300), taus / 3.0], 1)
    coef, *_ = np.linalg.lstsq(design / sd[:, None], avar / sd, rcond=None)
    return float(coef[0])


def check_white_noise(name: str, duration_s: float, seed: int):
    spec = load_imu_spec(name)
    truth = stationary_truth(0.7, 0.1, 0.0, duration_s, 200.0)
    imu, _ = emulate_imu(truth, spec, np.random.default_rng(seed))
    for cols, n_w, bm, q in _channels(spec):
        for col in cols:
            y = imu[col].to_numpy()
            ratio = np.sqrt(max(fit_white(y, 200.0, bm, q), 0.0)) / n_w
            assert abs(ratio - 1.0) < 0.10, f"{name} {col}: white noise {ratio:.3f} x spec"
            _, adev1, _, _ = allantools.oadev(y, rate=200.0, data_type="freq", taus=[1.0])
            at_1s = adev1[0] / np.sqrt(n_w**2 + q**2 / 4.0)
            assert abs(at_1s - 1.0) < 0.10, f"{name} {col}: ADEV(1 s) {at_1s:.3f} x N"


def _slope_check(name, col, taus, adev, terms):
    """Log-log slope where the random walk is the largest term, against the spec curve's."""
    rw = terms[2] >= np.maximum(np.maximum(terms[0], terms[1]), terms[3])
    if rw.sum() < 3 or taus[rw].max() / taus[rw].min() < 4.0:
        return False
    x = np.log(taus[rw])
    slope = np.polyfit(x, np.log(adev[rw]), 1)[0]
    expected = np.polyfit(x, 0.5 * np.log(terms[:, rw].sum(axis=0)), 1)[0]
    assert abs(slope - expected) < 0.15, (
        f"{name} {col}: random-walk slope {slope:.3f}, spec curve {expected:.3f}")
    return True


def check_floor(name: str, n_corr: float, seed: int, per_corr_time: float = 20.0):
    """Measured ADEV / spec curve in [0.7, 1.3] from 2 T_c on; RRW slope if seen."""
    spec = load_imu_spec(name)
    t_c = max(spec.gyro_bias_corr_time_s, spec.accel_bias_corr_time_s)
    rate = per_corr_time / t_c
    truth = stationary_truth(0.7, 0.1, 0.0, n_corr * t_c, rate)
    imu, _ = emulate_imu(truth, spec, np.random.default_rng(seed), rate_hz=rate)
    slopes = 0
    for cols, n_w, bm, q in _channels(spec):
        t0 = bm.components[0][1]
        for col in cols:
            y = imu[col].to_numpy()
            taus, adev, _, _ = allantools.oadev(y, rate=rate, data_type="freq", taus="octave")
            keep = (taus >= 2.0 * t0) & (taus <= n_corr * t_c / 10.0)
            taus, adev = taus[keep], adev[keep]
            terms = np.stack([n_w**2 / taus, np.full(taus.shape, bm.floor**2),
                              bm.rrw**2 * taus / 3.0, q**2 / (4.0 * taus**2)])
            alpha = np.where(terms[2] > terms[1], -2, -1)  # RW FM or flicker FM
            edf = np.array([_edf(int(a), [m], len(y))[0]
                            for a, m in zip(alpha, np.rint(taus * rate))])
            rel_sd = 1.0 / np.sqrt(2.0 * edf)  # of the deviation (half that of the variance)
            ok = rel_sd < 0.10
            assert ok.all() or taus[~ok].min() > 30.0 * t0, (
                f"{name} {col}: record too short, rel. sd {np.round(rel_sd, 3)} at {taus}")
            taus, adev, terms = taus[ok], adev[ok], terms[:, ok]
            ratio = adev / np.sqrt(terms.sum(axis=0))
            assert np.all(np.abs(ratio - 1.0) < 0.30), (
                f"{name} {col}: ADEV / spec curve {np.round(ratio, 3)} at tau {taus}")
            slopes += _slope_check(name, col, taus, adev, terms)
    return slopes


@pytest.mark.parametrize("name", CLASS_NAMES)
def test_allan_white_noise_recovers_arw_vrw(name):
    check_white_noise(name, duration_s=600.0, seed=1)


@pytest.mark.parametrize("name", CLASS_NAMES)
def test_allan_floor_and_random_walk_follow_the_spec_curve(name):
    check_floor(name, n_corr=4000.0, seed=1)


def test_allan_random_walk_slope_is_checked_somewhere():
    """The automotive class shows its random walk within a 200000 T_c record (random walk
    = floor at 108 T_c (accel) and 432 T_c (gyro)), so the slope check is not vacuous;
    5 samples per T_c (the first compared tau, 2 T_c, is then 10 samples)."""
    assert check_floor("automotive", n_corr=200000.0, seed=3, per_corr_time=5.0) >= 3


@pytest.mark.slow
@pytest.mark.parametrize("name", CLASS_NAMES)
def test_allan_long_records(name):
    check_white_noise(name, duration_s=3600.0, seed=2)
    check_floor(name, n_corr=20000.0, seed=2)
