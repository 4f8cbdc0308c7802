"""The receiver's least-squares fix (harness.sensors.pvt) and partial visibility."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harness import frames
from harness.conventions import vec
from harness.flight.analytic import circular_turn_truth, stationary_truth
from harness.sensors.gnss import antenna_state, emulate_gnss
from harness.sensors.gnss_config import GnssConfig, parse_partial

LAT, LON = np.radians(45.0), np.radians(10.0)
ARM = np.array([1.5, -0.4, -2.0])
# the receiver's algebra: its models are exact here (world "known") and it knows it (budget
# "multipath": its reported sigma is the code noise alone); the honest world's residuals
# and the standard budget are tested in test_world.py / test_world_budget.py
CLEAN = GnssConfig(sigma_pr_m=0.0, sigma_rr_m_s=0.0, multipath=False, sigma_cn0_db=0.0,
                   world="known", budget="multipath")


def _errors(truth, fixes):
    rows = np.rint(fixes.index.to_numpy() * 200.0).astype(int)
    ant = antenna_state(truth, ARM, rows)
    r_fix = frames.lla_to_ecef(*(fixes[c].to_numpy() for c in ("lat_rad", "lon_rad", "alt_m")))
    C_ne = frames.C_ne(ant.lat, ant.lon)
    d = np.einsum("nij,nj->ni", C_ne, r_fix - ant.r_e)
    v_true = np.einsum("nij,nj->ni", C_ne, ant.v_e)
    dv = vec(fixes, ("vn_m_s", "ve_m_s", "vd_m_s")) - v_true
    return d, dv


@pytest.fixture(scope="module")
def turn():
    return circular_turn_truth(LAT, LON, 1500.0, 60.0, np.radians(30.0), 300.0, 200.0)


def test_noise_free_observables_give_the_true_antenna_state(turn):
    """Clock, Sagnac, ionosphere and troposphere are all undone: mm and mm/s."""
    fixes, _ = emulate_gnss(turn, CLEAN, ARM, np.random.default_rng(1))
    assert (fixes.fix_type == 3).all()
    d, dv = _errors(turn, fixes)
    assert np.abs(d).max() < 1e-3
    assert np.abs(dv).max() < 1e-3


def test_reported_sigma_matches_the_actual_fix_error():
    """White code noise only: error / reported sigma has unit RMS per NED axis (5 %)."""
    still = stationary_truth(LAT, LON, 150.0, 1800.0, 200.0)
    cfg = dataclasses.replace(CLEAN, sigma_pr_m=0.8, sigma_rr_m_s=0.05)
    fixes, _ = emulate_gnss(still, cfg, ARM, np.random.default_rng(3))
    d, dv = _errors(still, fixes)
    s = vec(fixes, ("sigma_n_m", "sigma_e_m", "sigma_d_m"))
    sv = vec(fixes, ("sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s"))
    for ratio in (np.sqrt(np.mean((d / s) ** 2, axis=0)), np.sqrt(np.mean((dv / sv) ** 2, axis=0))):
        assert np.all(np.abs(ratio - 1.0) < 0.06), ratio


def test_partial_visibility_keeps_the_highest_satellites(turn):
    cfg = dataclasses.replace(CLEAN, partial=(parse_partial("100:60:3"),))
    fixes, raw = emulate_gnss(turn, cfg, ARM, np.random.default_rng(1))
    inside = (fixes.index >= 100) & (fixes.index < 160)
    assert (fixes.num_sats[inside] == 3).all() and (fixes.fix_type[inside] == 0).all()
    assert (fixes.fix_type[~inside] == 3).all()
    per_epoch = raw.groupby("t_s").size()
    assert (per_epoch[(per_epoch.index >= 100) & (per_epoch.index < 160)] == 3).all()
    at = raw[raw.t_s == 120.0]
    raw_full = emulate_gnss(turn, CLEAN, ARM, np.random.default_rng(1))[1]
    el_all = np.sort(raw_full[raw_full.t_s == 120.0].elevation_rad.to_numpy())[::-1]
    assert np.allclose(np.sort(at.elevation_rad.to_numpy())[::-1], el_all[:3])


@pytest.mark.parametrize("text", ["1:2", "1:2:3.5", "a:1:3", "1:-2:3"])
def test_parse_partial_rejects_bad_text(text):
    with pytest.raises(ValueError, match="partial"):
        parse_partial(text)


def test_fix_source_is_validated():
    with pytest.raises(ValueError, match="fix_source"):
        GnssConfig(fix_source="magic")
