"""Adaptive noise (harness.nav.adaptive, ``--adaptive``) on the JSBSim acceptance flight.

The fixes are made here from the truth antenna plus white NED noise of known sigma (seeded,
no correlated part), so the true R is known exactly. Told the truth, the R factors stay
near 1 within what a window of N epochs allows; told a third of the noise (true R = 9x the
told one), the adapted R converges to the truth and the position NEES returns to its
chi-square band, where the fixed filter is over-confident by the same factor.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from analysis.consistency import epoch_errors
from analysis.scoring import nav_errors
from harness import frames
from harness.config import load_aircraft
from harness.nav.adaptive import AdaptiveOptions
from harness.nav.filter import FilterOptions
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors
from harness.sensors.gnss import antenna_state
from harness.sensors.gnss_config import GnssConfig

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402

AC = load_aircraft("c172x")
SIG_TRUE = np.array([1.5, 1.5, 3.0, 0.1, 0.1, 0.2])  # NED position (m), velocity (m/s)
AD = AdaptiveOptions()
N_ROWS = 3  # rows of one kind per epoch (NED)


def _white_fixes(sensors, tr, told_scale: float, seed: int) -> pd.DataFrame:
    """The emulator's fix table with its position/velocity replaced by truth + white noise
    of SIG_TRUE and sigmas SIG_TRUE * told_scale; no correlated-error columns."""
    g = sensors.gnss.copy()
    t = tr.index.to_numpy(dtype=float)
    rows = np.clip(np.searchsorted(t, g.index.to_numpy(dtype=float) - 1e-9), 0, len(t) - 1)
    a = antenna_state(tr, AC.gnss_antenna_b_m, rows)
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((len(g), 6)) * SIG_TRUE
    C_en = frames.C_en(a.lat, a.lon)
    r = a.r_e + np.einsum("kij,kj->ki", C_en, z[:, :3])
    lat, lon, alt = frames.ecef_to_lla(r)
    v_n = np.einsum("kji,kj->ki", C_en, a.v_e) + z[:, 3:]
    g["lat_rad"], g["lon_rad"], g["alt_m"] = lat, lon, alt
    g["vn_m_s"], g["ve_m_s"], g["vd_m_s"] = v_n.T
    for col, s in zip(("sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_vn_m_s", "sigma_ve_m_s",
                       "sigma_vd_m_s"), SIG_TRUE * told_scale):
        g[col] = s
    g["fix_type"] = 3
    return g.drop(columns=[c for c in g.columns if c.startswith("sigma_corr_")])


@lru_cache(maxsize=None)
def run(told_scale: float, adaptive: bool, seed: int = 1):
    tr = flown("acceptance", "c172x").truth
    s = emulate_sensors(tr, AC, "tactical", GnssConfig(), seed, 100.0)
    s = dataclasses.replace(s, gnss=_white_fixes(s, tr, told_scale, seed + 100))
    opts = FilterOptions(adaptive=AD if adaptive else None)
    res = navigate("loose", tr, s, AC, options=opts)
    return res, nav_errors(res.nav, tr)


def _pos_nees(res, err, t_from: float) -> tuple[float, int]:
    t = np.asarray(res.covariance["t_s"])
    e = epoch_errors(err, t)[:, :3]
    P = res.covariance["filtered"][:, :3, :3]
    use = np.isfinite(e).all(axis=1) & (t >= t_from)
    nees = np.einsum("ni,ni->n", e[use], np.linalg.solve(P[use], e[use][..., None])[..., 0])
    return float(nees.mean()), int(use.sum())


def _r_history(res, kind: str) -> pd.Series:
    inn = res.innovations
    rows = inn[(inn.kind == kind) & (inn.channel == "n")]
    return pd.Series(rows.r_factor.to_numpy(), index=rows.t_s.to_numpy())


def _single_window_sd(res, kind: str) -> float:
    """Relative sd of one window's variance-factor estimate: sqrt(2 / (N m)) * S / R
    (chi-square: var(y^2) = 2 S^2; R is the told variance times the factor in use)."""
    inn = res.innovations
    rows = inn[(inn.kind == kind) & inn.accepted]
    told = np.repeat((SIG_TRUE[:3] if kind == "pos" else SIG_TRUE[3:])[None], 1, 0)
    sig_told = np.array([told[0]["ned".index(ch)] for ch in rows.channel.astype(str)])
    s_over_r = float(np.median(rows.sigma.to_numpy() ** 2 / (sig_told**2 * rows.r_factor)))
    return math.sqrt(2.0 / (AD.window * N_ROWS)) * s_over_r


def _estimate_sds(res, kind: str) -> pd.Series:
    """Per epoch of ``kind`` (as ``_r_history``), the sd of the factor it was processed
    with, from the rows that estimate used: the accepted rows of the previous
    min(j, window) epochs (adaptive.Adaptive.observe; no estimate, factor 1, before
    min_fill epochs: NaN here). The estimate is s = sum(y^2 - hph) / sum R0 over those
    rows, so with the model right (E y^2 = S0 = hph + R0, the rows independent, y
    Gaussian: var(y^2) = 2 S0^2) its sd is sqrt(2 sum S0^2) / sum R0, S0 = S + R0 (1 - f)
    from the logged S and the factor f in use. A partly filled window (the first
    ``window`` epochs) holds fewer rows and, while the filter converges, a larger S0 / R0
    than the flight's median: the one-number ``_single_window_sd`` (the full window at
    the median S / R) understates it there by sqrt(window / min_fill) x those S / R."""
    inn = res.innovations
    rows = inn[inn.kind == kind]
    told = (SIG_TRUE[:3] if kind == "pos" else SIG_TRUE[3:]) ** 2
    r0 = np.array([told["ned".index(ch)] for ch in rows.channel.astype(str)])
    s0 = rows.sigma.to_numpy() ** 2 + r0 * (1.0 - rows.r_factor.to_numpy())
    ok = rows.accepted.to_numpy(bool)
    ep = pd.DataFrame({"t": rows.t_s.to_numpy(), "s2": np.where(ok, s0**2, 0.0),
                       "r0": np.where(ok, r0, 0.0)}).groupby("t", sort=True).sum()
    c_s2, c_r0 = np.concatenate([[0.0], np.cumsum(ep.s2)]), np.concatenate([[0.0], np.cumsum(ep.r0)])
    j = np.arange(len(ep))
    a = np.maximum(j - AD.window, 0)
    sd = np.sqrt(2.0 * (c_s2[j] - c_s2[a])) / np.maximum(c_r0[j] - c_r0[a], 1e-300)
    return pd.Series(np.where(j >= AD.min_fill, sd, np.nan), index=ep.index.to_numpy())


@pytest.mark.parametrize("kind", ["pos", "vel"])
def test_factors_stay_near_one_when_the_noise_is_known(kind):
    res, _ = run(1.0, True)
    f = _r_history(res, kind)
    assert AD.r_min <= f.min() and f.max() <= AD.r_max
    # every estimate within 4 of its own sd (false alarm ~6e-5 per estimate), the sd from
    # the rows it used (``_estimate_sds``); the full window's sd at the median S / R
    # (``_single_window_sd``) bounds the flight after the first windows. Velocity, seed 1:
    # the largest factor, 1.81, is the estimate at t = 13 s from 12 epochs (S0 / R0 ~ 1.7
    # while the filter converges: sd 0.39, z = 2.1; it failed the full window's 4 sd, 0.67,
    # which does not apply to it); |z| <= 2.6 over the flight, and the velocity
    # innovations' mean y^2 / S is 0.95 / 1.05 / 1.06 N / E / D (the white fix noise, as
    # told: no velocity error beyond the fix noise and the covariance)
    sd = _estimate_sds(res, kind).reindex(f.index)
    est = sd.notna().to_numpy()
    z = (f.to_numpy()[est] - 1.0) / sd.to_numpy()[est]
    assert np.all(np.abs(z) <= 4.0), (float(z.min()), float(z.max()), f.min(), f.max())
    late = f.index >= f.index[0] + 2 * AD.window
    tol = 4.0 * _single_window_sd(res, kind)
    assert np.all(np.abs(f.to_numpy()[late] - 1.0) <= tol), (f[late].min(), f[late].max(), tol)
    # the IMU noise is the spec's: innovations white, Q factor unchanged (at most one
    # false alarm at z_rho = 3 over the flight's windows)
    assert len(res.info["adaptive"]["q_changes"]) <= 1, res.info["adaptive"]["q_changes"]


@pytest.mark.parametrize("kind", ["pos", "vel"])
def test_adaptive_r_converges_to_the_true_noise(kind):
    res, _ = run(1.0 / 3.0, True)
    f = _r_history(res, kind)
    late = f[f.index >= f.index[0] + 0.5 * (f.index[-1] - f.index[0])]
    # true variance factor 9; the second half's mean within 20 % (its sd is one window's
    # sd / sqrt(number of independent windows), a few per cent: 20 % is > 4 sd)
    assert abs(late.mean() / 9.0 - 1.0) <= 0.2, late.mean()
    assert res.info["adaptive"]["r_factor"][kind]["max"] <= AD.r_max
    assert set(res.innovations.columns) >= {"r_factor", "q_factor"}


def test_position_nees_returns_to_its_band():
    res_a, err_a = run(1.0 / 3.0, True)
    res_f, err_f = run(1.0 / 3.0, False)
    t0 = float(res_a.covariance["t_s"][0])
    t_from = t0 + 4 * AD.window  # after the windows have filled and converged
    nees_a, n = _pos_nees(res_a, err_a, t_from)
    nees_f, _ = _pos_nees(res_f, err_f, t_from)
    # band of the mean of chi-square(3) over n epochs, 99 %; consecutive filter epochs are
    # correlated, so the independent count is taken as n / AD.window (conservative)
    k = max(1, n // AD.window)
    lo, hi = chi2.ppf(0.005, 3 * k) / k, chi2.ppf(0.995, 3 * k) / k
    assert lo <= nees_a <= hi, (nees_a, lo, hi)
    assert nees_f > hi, nees_f  # the fixed filter told a third of the noise is not


def test_flag_on_fly_and_process_and_off_by_default():
    from harness.cli import build_parser, _filter_options

    p = build_parser()
    assert p.parse_args(["process", "x", "--adaptive"]).adaptive
    assert not p.parse_args(["process", "x"]).adaptive
    fly = p.parse_args(["fly", "acceptance", "--scheme", "loose", "--adaptive"])
    assert _filter_options(fly).adaptive == AdaptiveOptions()
    assert _filter_options(p.parse_args(["fly", "acceptance", "--scheme", "loose"])).adaptive \
        is None
    assert FilterOptions().adaptive is None


@pytest.mark.parametrize("kw", [{"window": 2}, {"r_min": 0.0}, {"r_max": 0.5},
                                {"q_min": 2.0}, {"min_fill": 100}])
def test_bad_adaptive_options_are_refused_with_the_allowed_range(kw):
    with pytest.raises(ValueError, match="allowed"):
        AdaptiveOptions(**kw)
