"""The receiver's range-error budget (harness.sensors.budget) against the honest world.

The budget is what the receiver knows of itself: chosen by ``GnssConfig.budget``, the same
whatever world the pseudoranges are made in. Its ionospheric part (value and gradients of
a field of correlation length L, ``budget.IONO_CORR_LENGTH_M``) is checked against the
horizontal fix error the truth ionosphere of world.py (another field, another length)
causes, through the receiver's own least-squares gain.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harness import frames
from harness.flight.analytic import stationary_truth
from harness.sensors import budget, constellation, propagation, world
from harness.sensors.gnss import emulate_gnss
from harness.sensors.gnss_config import GnssConfig

LAT, LON, ALT = np.radians(45.0), np.radians(10.0), 300.0
ARM = np.zeros(3)


def test_budget_does_not_depend_on_the_world():
    """Same receiver, two worlds: the reported budget (sigma_corr_pr_m and the fixes'
    sigmas) is identical; the 'multipath' budget reports the DO-229 multipath alone."""
    still = stationary_truth(LAT, LON, ALT, 60.0, 10.0)
    out = {}
    for w, b in (("known", "standard"), ("honest", "standard"), ("honest", "multipath")):
        cfg = GnssConfig(world=w, budget=b)
        out[w, b] = emulate_gnss(still, cfg, ARM, np.random.default_rng(3))
    (fk, rk), (fh, rh) = out["known", "standard"], out["honest", "standard"]
    np.testing.assert_array_equal(rk["sigma_corr_pr_m"], rh["sigma_corr_pr_m"])
    for col in ("sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_corr_n_m"):
        # (the two fixes sit metres apart: the same geometry to ~1e-6)
        np.testing.assert_allclose(fk[col], fh[col], rtol=1e-5)
    el = rh["elevation_rad"].to_numpy()
    np.testing.assert_allclose(rh["sigma_corr_pr_m"] ** 2,  # (elevation stored as float32)
                               propagation.airborne_multipath_sigma_m(el) ** 2
                               + budget.SIS_URE_SIGMA_M**2, rtol=1e-6)
    fm, rm = out["honest", "multipath"]
    np.testing.assert_allclose(rm["sigma_corr_pr_m"], propagation.airborne_multipath_sigma_m(el),
                               rtol=1e-6)
    assert (fm["sigma_n_m"] < fh["sigma_n_m"]).all()


def test_bad_budget_is_named():
    with pytest.raises(ValueError, match="GnssConfig.budget = 'exact'.*'standard'"):
        GnssConfig(budget="exact")


def test_iono_terms_keep_each_satellite_variance_and_fall_with_distance():
    """Per satellite the three terms add up to (0.5 I_K)^2 exactly; the implied correlation
    is 1 with itself, falls with the pierce-point separation and is the cosine of
    (1, p / L) vectors (module docstring of budget.py)."""
    el = np.radians([90.0, 60.0, 30.0, 10.0, 10.0])
    az = np.radians([0.0, 0.0, 0.0, 0.0, 180.0])
    iono = np.array([3.0, 3.4, 5.0, 9.0, 9.0])
    c = budget.iono_coefficients_m(el, az, iono)
    np.testing.assert_allclose(np.sum(c * c, axis=1), (0.5 * iono) ** 2, rtol=1e-12)
    cn = c / np.linalg.norm(c, axis=1, keepdims=True)
    rho = cn @ cn.T
    assert np.all(np.diff(rho[0, :4]) < 0.0)  # the zenith vs lower and lower satellites
    y, _ = budget.pierce_offset_m(el, az)
    p = y / budget.IONO_CORR_LENGTH_M
    np.testing.assert_allclose(rho[3, 4], (1 - p[3] ** 2) / (1 + p[3] ** 2), rtol=1e-9)
    assert budget.common_sigmas_m(el, iono, az).shape == (5, len(budget.COMMON_TERMS))


@pytest.fixture(scope="module")
def day():
    """A fixed receiver, 24 h of geometry at 60 s (1440 epochs), its Klobuchar delays."""
    cfg = GnssConfig()
    alm = constellation.load_almanac()
    t = np.arange(0.0, 86400.0, 60.0)
    r = np.tile(frames.lla_to_ecef(LAT, LON, ALT), (len(t), 1))
    lat, lon = np.full(len(t), LAT), np.full(len(t), LON)
    geo = constellation.geometry(alm, cfg.start_gps_week, cfg.start_tow_s + t, r,
                                 np.zeros_like(r), lat, lon)
    klob = propagation.klobuchar_delay_m(LAT, LON, geo.elevation_rad, geo.azimuth_rad,
                                         (cfg.start_tow_s + t)[:, None], alm.klobuchar_alpha,
                                         alm.klobuchar_beta)
    return cfg, lat, lon, geo, klob


def _gain(geo, n, used):
    """Equal-weight least-squares gain rows (north, east) of epoch n over used satellites."""
    el, az = geo.elevation_rad[n, used], geo.azimuth_rad[n, used]
    los_n = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)], 1)
    h = np.hstack([-los_n, np.ones((len(el), 1))])
    return np.linalg.solve(h.T @ h, h.T)[:2]


def test_budget_covers_the_truth_ionosphere_in_the_horizontal(day):
    """Horizontal fix error from the truth ionospheric residual alone (world.iono_field,
    correlation length 1500 km, 30 min) through the least-squares gain G, mean square over
    24 h x 8 seeds, against the budget's G C_I G^T (its own L and its rank-3 expansion;
    the truth is a lognormal random-Fourier field). The budget must cover the
    truth: truth / budget (mean squares) below 1 + 3 sd of its sampling error, the field
    holding about 24 h / 1 h x 8 = 190 independent values (variance sd ~ 10 %) and one
    K = 32 wave realisation a covariance sd of ~1 / sqrt(K) = 0.18 per seed (8 seeds: 6 %),
    so sd ~ 0.12 and the bound 1.35; and it must stay an accuracy figure, not an integrity
    overbound: at most a factor 2 above the truth in variance (ratio > 0.5). Measured: 1.006
    (with a budget of L = 1000 km: 0.58, conservative). The old fully common model (one scale error
    of the whole sky, 0.5 I_K d) put 0.096 m^2 where the truth has 2.2 m^2: its horizontal
    share is checked to be more than 10 x too small, the reason for the gradients."""
    cfg, lat, lon, geo, klob = day
    used = geo.elevation_rad > cfg.elevation_mask_rad
    truth, model = [], []
    for seed in range(8):
        g = world.iono_field(cfg, lat, lon, geo.elevation_rad, geo.azimuth_rad, 60.0,
                             np.random.default_rng(seed))
        resid = world.iono_truth_m(cfg, klob, g) - klob
        for n in range(0, len(lat), 5):
            G = _gain(geo, n, used[n])
            truth.append(np.sum((G @ resid[n, used[n]]) ** 2))
            if seed == 0:  # the budget is not random
                c = budget.iono_coefficients_m(geo.elevation_rad[n, used[n]],
                                               geo.azimuth_rad[n, used[n]], klob[n, used[n]])
                model.append(np.sum((G @ c) ** 2))
    ratio = np.mean(truth) / np.mean(model)
    assert 0.5 < ratio < 1.35, ratio
    old = np.mean([np.sum((_gain(geo, n, used[n]) @ (0.5 * klob[n, used[n]])) ** 2)
                   for n in range(0, len(lat), 5)])
    assert np.mean(truth) > 10.0 * old, (np.mean(truth), old)
