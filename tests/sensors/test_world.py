"""The honest GNSS world (harness.sensors.world): residual statistics match the configuration.

Tolerances come from the number of independent samples: a Gauss-Markov series of length L
and correlation time tau holds about L / (2 tau) independent values (its variance estimate
has relative sd sqrt(2 tau / L) per series), pooled over the S satellites in view.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harness import frames
from harness.flight.analytic import stationary_truth
from harness.sensors import constellation, propagation, world
from harness.sensors.gnss import emulate_gnss
from harness.sensors.gnss_config import GnssConfig

LAT, LON, ALT = np.radians(45.0), np.radians(10.0), 300.0
CFG = GnssConfig(world="honest")
ARM = np.zeros(3)


@pytest.fixture(scope="module")
def day_geometry():
    """A fixed receiver, 24 h of geometry at 60 s steps (1440 x 31 satellites)."""
    alm = constellation.load_almanac()
    t = np.arange(0.0, 86400.0, 60.0)
    r = np.tile(frames.lla_to_ecef(LAT, LON, ALT), (len(t), 1))
    geo = constellation.geometry(alm, CFG.start_gps_week, CFG.start_tow_s + t, r,
                                 np.zeros_like(r), np.full(len(t), LAT), np.full(len(t), LON))
    return alm, t, geo


def test_configured_ure_is_in_the_gps_range():
    assert 0.5 <= world.ure_rms_m(CFG) <= 1.0  # the 0.5-1 m RMS per satellite


def test_sise_rms_matches_its_geometry_and_the_ure(day_geometry):
    """Visible satellites: sample RMS of u.dr - dc vs its expectation for this geometry
    (sum_e (u.e)^2 sigma_e^2 + sigma_clk^2) within 10 %: 24 h / (2 x 1 h) x ~10 satellites
    in view = 120 independent orbit values (variance sd 13 %, RMS sd 6.5 %; the clock's
    15 min adds more), so 10 % is 1.5 sigma of the slowest term and ~3 sigma overall once
    the three orbit axes and the clock are pooled; and the global URE within 15 %."""
    _, _, geo = day_geometry
    rms, expect = [], []
    for seed in range(3):
        e = world.sise_m(CFG, geo.sat_pos_e, geo.sat_vel_e, geo.los_e, 60.0,
                         np.random.default_rng(seed))
        vis = geo.elevation_rad > 0.0
        r_hat = geo.sat_pos_e / np.linalg.norm(geo.sat_pos_e, axis=-1, keepdims=True)
        u_r = np.einsum("nsk,nsk->ns", geo.los_e, r_hat)
        u_t2 = 1.0 - u_r**2  # along and cross together (both orthogonal to r)
        s_t2 = 0.5 * (CFG.sise_along_sigma_m**2 + CFG.sise_cross_sigma_m**2)
        var = u_r**2 * CFG.sise_radial_sigma_m**2 + u_t2 * s_t2 + CFG.sise_clock_sigma_m**2
        rms.append(np.mean(e[vis] ** 2))
        expect.append(np.mean(var[vis]))
    ratio = np.sqrt(np.mean(rms) / np.mean(expect))
    assert abs(ratio - 1.0) < 0.10, ratio
    assert abs(np.sqrt(np.mean(rms)) / world.ure_rms_m(CFG) - 1.0) < 0.15


def test_iono_residual_fraction_and_correlation(day_geometry):
    """truth / Klobuchar - 1 has sd f = 0.5 (lognormal, exact in expectation) within 10 %;
    the field is correlated as exp(-d^2 / 2 L^2) over pierce-point distance and
    exp(-lag / tau) in time (pooled over seeds; a K = 32 wave realisation has a
    covariance sd of about 1 / sqrt(K) = 0.18, 8 seeds: 0.06, bound 0.2)."""
    alm, t, geo = day_geometry
    lat, lon = np.full(len(t), LAT), np.full(len(t), LON)
    klob = propagation.klobuchar_delay_m(LAT, LON, geo.elevation_rad, geo.azimuth_rad,
                                         (CFG.start_tow_s + t)[:, None], alm.klobuchar_alpha,
                                         alm.klobuchar_beta)
    vis = geo.elevation_rad > np.radians(10.0)
    frac, prods, dists, lag = [], [], [], []
    phi, lam = propagation.pierce_point_sc(LAT, LON, np.maximum(geo.elevation_rad, 0),
                                           geo.azimuth_rad)
    y, x = world.IONO_SHELL_M * phi * np.pi, world.IONO_SHELL_M * np.cos(phi * np.pi) * lam * np.pi
    n_lag = int(CFG.iono_corr_time_s / 60.0)
    for seed in range(8):
        g = world.iono_field(CFG, lat, lon, geo.elevation_rad, geo.azimuth_rad, 60.0,
                             np.random.default_rng(seed))
        frac.append((world.iono_truth_m(CFG, klob, g) / klob - 1.0)[vis])
        for i, j in ((a, b) for a in range(31) for b in range(a + 1, 31)):
            both = vis[:, i] & vis[:, j]
            if both.sum() < 60:
                continue
            d = np.hypot(x[both, i] - x[both, j], y[both, i] - y[both, j])
            prods.append(g[both, i] * g[both, j])
            dists.append(d)
        lag.append(np.mean(g[n_lag:, :][vis[n_lag:] & vis[:-n_lag]]
                           * g[:-n_lag, :][vis[n_lag:] & vis[:-n_lag]]))
    frac = np.concatenate(frac)
    assert abs(frac.std() / CFG.iono_residual_fraction - 1.0) < 0.10, frac.std()
    assert abs(frac.mean()) < 0.1
    prods, dists = np.concatenate(prods), np.concatenate(dists)
    expected = np.exp(-0.5 * (dists / CFG.iono_corr_length_m) ** 2)
    for lo, hi in ((0.0, 300e3), (300e3, 1000e3), (1000e3, 2000e3), (2000e3, 4000e3)):
        b = (dists >= lo) & (dists < hi)
        assert b.sum() > 1000, (lo, hi, b.sum())
        assert abs(prods[b].mean() - expected[b].mean()) < 0.2, (lo, prods[b].mean(),
                                                                 expected[b].mean())
    # the pierce points move (satellite motion), so the lag product is at most exp(-1)
    assert np.mean(lag) < np.exp(-1.0) + 0.2


def test_tropo_truth_differs_from_the_model_as_configured():
    """Zenith truth - model over 400 runs: mean ~ 0, sd = sqrt((0.0022768 dP)^2 +
    (f ZWD)^2) within 10 % (400 samples: sd of the sd 3.5 %); the mappings differ by
    < 3 % at 5 deg and agree at the zenith (both are 1 there by construction)."""
    el = np.full((1, 1), np.pi / 2)
    model = propagation.tropo_delay_m(LAT, np.array([[ALT]]), el)[0, 0]
    diff = np.array([world.tropo_truth_m(CFG, np.array([LAT]), np.array([ALT]), el, 1.0,
                                         np.random.default_rng(s))[0, 0] - model
                     for s in range(400)])
    p = propagation.isa_pressure_hpa(ALT)
    zwd = propagation.wet_zenith_delay_m(ALT)
    sd = np.hypot(0.0022768 * CFG.tropo_pressure_sigma_hpa * p / 1013.25,
                  CFG.tropo_zwd_fraction * zwd)
    assert abs(diff.std() / sd - 1.0) < 0.10, (diff.std(), sd)
    assert abs(diff.mean()) < 3.0 * sd / np.sqrt(400) + 0.002  # + the ZHD curvature terms
    e5 = np.radians(5.0)
    do229 = 1.001 / np.sqrt(0.002001 + np.sin(e5) ** 2)
    niell = world.marini_mapping(e5, world.NIELL_HYDRO_45)
    assert 0.0 < abs(niell / do229 - 1.0) < 0.03
    assert world.marini_mapping(np.pi / 2, world.NIELL_WET_45) == pytest.approx(1.0)


def _horizontal_rms(fixes) -> float:
    r_true = frames.lla_to_ecef(LAT, LON, ALT)
    r = frames.lla_to_ecef(*(fixes[c].to_numpy() for c in ("lat_rad", "lon_rad", "alt_m")))
    d = frames.C_ne(LAT, LON) @ (r - r_true).T
    return float(np.sqrt(np.mean(d[0] ** 2 + d[1] ** 2)))


def test_receiver_sees_the_same_models_in_both_worlds_and_fixes_get_worse():
    """Raw model columns identical in the two worlds; the pseudoranges and the fixes are
    not: the honest residual pr - (range + clock - sat clock + iono + tropo) is larger than
    the known world's, and so is the horizontal fix error."""
    still = stationary_truth(LAT, LON, ALT, 1200.0, 10.0)
    out = {}
    for w in ("known", "honest"):
        cfg = dataclasses.replace(CFG, world=w)
        out[w] = emulate_gnss(still, cfg, ARM, np.random.default_rng(5))
    raw_k, raw_h = out["known"][1], out["honest"][1]
    for col in ("sat_x_m", "sat_clock_m", "iono_m", "tropo_m", "range_m", "clock_bias_m"):
        np.testing.assert_array_equal(raw_k[col], raw_h[col])

    def resid(raw):
        return (raw["pseudorange_m"] - raw["range_m"] - raw["clock_bias_m"]
                + raw["sat_clock_m"] - raw["iono_m"] - raw["tropo_m"]).to_numpy()
    # the honest world adds at least the SISE variance (URE^2, 0.40 m^2 by default) to the
    # known world's noise + multipath. Over 20 min each satellite's SISE is nearly constant
    # (orbit tau 1 h), so the excess is a sample variance of about 10 satellites' values:
    # its 1st percentile is chi2(10) / 10 = 0.26 of the expectation (iono / tropo residuals
    # only add to it)
    excess = np.var(resid(raw_h)) - np.var(resid(raw_k))
    assert excess > 0.26 * world.ure_rms_m(cfg) ** 2, (excess, world.ure_rms_m(cfg))
    assert _horizontal_rms(out["honest"][0]) > _horizontal_rms(out["known"][0])


def test_fix_error_grows_by_the_sise_through_the_geometry():
    """SISE only (no noise, multipath, iono / tropo residual): the horizontal fix error
    RMS over 4 h x 3 seeds equals sqrt(mean_t sum_s (G_Ns^2 + G_Es^2) var_s) within 30 %,
    G = (H^T H)^-1 H^T the receiver's equal-weight gain, var_s the satellite's SISE
    variance along its line of sight. About 3 seeds x 4 h / 2 h x ~10 satellites = 60
    independent orbit draws: variance sd 18 %, RMS sd 9 %, so 30 % is > 3 sigma."""
    still = stationary_truth(LAT, LON, ALT, 4 * 3600.0, 1.0)
    cfg = dataclasses.replace(CFG, sigma_pr_m=0.0, sigma_rr_m_s=0.0, multipath=False,
                              sigma_cn0_db=0.0, iono_residual_fraction=0.0,
                              tropo_pressure_sigma_hpa=0.0, tropo_zwd_fraction=0.0)
    s_t2 = 0.5 * (cfg.sise_along_sigma_m**2 + cfg.sise_cross_sigma_m**2)
    got, pred = [], []
    for seed in range(3):
        fixes, raw = emulate_gnss(still, cfg, ARM, np.random.default_rng(seed))
        got.append(_horizontal_rms(fixes) ** 2)
        acc = []
        sub = raw[np.mod(raw["t_s"].to_numpy(), 60.0) == 0.0]  # geometry: once a minute
        for _, ep in sub.groupby("t_s"):
            el, az = ep["elevation_rad"].to_numpy(), ep["azimuth_rad"].to_numpy()
            los_n = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)], 1)
            sat = ep[["sat_x_m", "sat_y_m", "sat_z_m"]].to_numpy()
            ant = ep[["ant_x_m", "ant_y_m", "ant_z_m"]].to_numpy()
            u_e = (sat - ant) / np.linalg.norm(sat - ant, axis=1, keepdims=True)
            u_r = np.einsum("sk,sk->s", u_e, sat / np.linalg.norm(sat, axis=1, keepdims=True))
            var = (u_r**2 * cfg.sise_radial_sigma_m**2 + (1 - u_r**2) * s_t2
                   + cfg.sise_clock_sigma_m**2)
            h = np.hstack([-los_n, np.ones((len(el), 1))])
            g = np.linalg.solve(h.T @ h, h.T)
            acc.append(np.sum((g[0] ** 2 + g[1] ** 2) * var))
        pred.append(np.mean(acc))
    ratio = np.sqrt(np.mean(got) / np.mean(pred))
    assert abs(ratio - 1.0) < 0.30, ratio
