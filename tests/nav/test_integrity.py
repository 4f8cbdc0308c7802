"""Integrity that never locks out good data (harness.nav.integrity).

Robust (Huber) weighting between the chi-square gate and the gross-error gate, rejection
beyond it, covariance inflation after a run of 3 fully rejected epochs, every event in
innovations.parquet and the metrics; after 15 s and 60 s outages with the consumer-grade
IMU no fix consistent with the truth is rejected and the error recovers at once.
"""
from __future__ import annotations

import dataclasses
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from analysis.scoring import nav_errors
from harness import frames
from harness.config import load_aircraft
from harness.nav.filter import FilterOptions
from harness.nav.navigate import navigate
from harness.nav.schemes import INNOVATION_COLS
from harness.pipeline import emulate_sensors
from harness.sensors.gnss import antenna_state
from harness.sensors.gnss_config import GnssConfig

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402

AC = load_aircraft("c172x")
OUTAGES = ((200.0, 15.0), (400.0, 60.0))
GATE = FilterOptions().gate_prob


@lru_cache(maxsize=None)
def outage_run(seed: int):
    tr = flown("acceptance", "c172x").truth
    s = emulate_sensors(tr, AC, "automotive", GnssConfig(outages=OUTAGES), seed, 100.0)
    return navigate("loose", tr, s, AC), s, tr


def _consistent_fix_times(s, tr) -> np.ndarray:
    """Fix epochs whose position and velocity errors against the truth antenna lie inside
    the receiver's own reported sigmas at the gate probability (chi-square, 3 dof each)."""
    t = tr.index.to_numpy(dtype=float)
    fx = s.gnss[s.gnss.fix_type >= 3]
    rows = np.searchsorted(t, fx.index.to_numpy(dtype=float) - 1e-9)
    a = antenna_state(tr, AC.gnss_antenna_b_m, rows)
    C_ne = frames.C_ne(a.lat, a.lon)
    r_fix = frames.lla_to_ecef(fx.lat_rad.to_numpy(), fx.lon_rad.to_numpy(), fx.alt_m.to_numpy())
    dp = np.einsum("kij,kj->ki", C_ne, r_fix - a.r_e)
    dv = fx[["vn_m_s", "ve_m_s", "vd_m_s"]].to_numpy() - np.einsum("kij,kj->ki", C_ne, a.v_e)
    sp = fx[["sigma_n_m", "sigma_e_m", "sigma_d_m"]].to_numpy()
    sv = fx[["sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s"]].to_numpy()
    g = chi2.ppf(GATE, 3)
    ok = (np.sum((dp / sp) ** 2, axis=1) <= g) & (np.sum((dv / sv) ** 2, axis=1) <= g)
    return fx.index.to_numpy(dtype=float)[ok]


@pytest.mark.parametrize("seed", [1, 2])
def test_no_consistent_fix_is_rejected_and_the_error_recovers_after_outages(seed):
    res, s, tr = outage_run(seed)
    inn = res.innovations
    good = _consistent_fix_times(s, tr)
    assert len(good) > 400  # most of the ~570 fixes outside the outages
    rows = inn[inn.t_s.isin(good)]
    assert rows.accepted.all(), rows[~rows.accepted]
    e = nav_errors(res.nav, tr)
    h = np.hypot(e["north_m"], e["east_m"])
    for start, dur in OUTAGES:
        end = start + dur
        drift = float(h[h.index <= end].iloc[-1])
        after = float(h[(h.index > end) & (h.index <= end + 30.0)].max())
        assert after <= 1.2 * drift, (start, dur, drift, after)


def test_every_weighting_and_rejection_is_recorded():
    res, *_ = outage_run(1)
    inn = res.innovations
    assert list(inn.columns) == list(INNOVATION_COLS)
    g = res.info["gnss"]
    down = (inn.weight > 0) & (inn.weight < 1)
    assert g["downweighted"] == int(down.sum())
    assert g["rejected"] == int((~inn.accepted).sum()) == int((inn.weight == 0).sum())
    assert sum(g["downweighted_by_kind"].values()) == g["downweighted"]
    assert res.info["divergence"]["inflations"] == int(inn.groupby("t_s").inflated.any().sum())


@lru_cache(maxsize=None)
def _level():
    tr = flown("level_short", "c172x").truth
    return tr, emulate_sensors(tr, AC, "tactical", GnssConfig(), 1, 100.0)


def _with_offset(s, t0_s: float, t1_s: float, north_m: float):
    """The fixes in [t0, t1) moved north by ``north_m`` (a fix error the filter cannot
    know about)."""
    fx = s.gnss.copy()
    sel = (fx.index >= t0_s) & (fx.index < t1_s)
    fx.loc[sel, "lat_rad"] += north_m / 6.37e6
    return dataclasses.replace(s, gnss=fx)


def test_a_single_outlier_is_down_weighted_not_dropped():
    """A north position error of 5.5 innovation sigmas at one epoch: beyond the 0.999
    chi-square gate (d^2 > 16.3 at 3 dof) but inside the gross gate (1 - 1e-7: d^2 < 35.9):
    the update runs with weight sqrt(g_soft / d^2) < 1, the velocity rows stay at 1, and
    the old hard gate (robust "none") drops the fix.

    Re-derived for the honest GNSS world: the epoch's own innovations are no longer ~1
    sigma (the fix's slow error puts the down one at 2.2 sigma here), so a fixed 5.5 sigma
    offset crossed the gross gate. The offset k sigma_n now puts d^2 mid-way between the
    gates given them: (r_n + k)^2 + r_e^2 + r_d^2 = (16.3 + 35.9) / 2 = 26.1 (innovation =
    z - z_hat; the NED innovations taken as uncorrelated, a +-10 margin on either gate)."""
    tr, s = _level()
    ref = navigate("loose", tr, s, AC)
    r = ref.innovations.query("t_s == 30.0 and kind == 'pos'").set_index("channel")
    mid = 0.5 * (chi2.ppf(GATE, 3) + chi2.ppf(FilterOptions().reject_prob, 3))
    k = np.sqrt(mid - r.ratio["e"] ** 2 - r.ratio["d"] ** 2) - r.ratio["n"]
    off = k * float(r.sigma["n"])
    res = navigate("loose", tr, _with_offset(s, 30.0, 30.5, off), AC)
    rows = res.innovations[res.innovations.t_s == 30.0]
    pos, vel = rows[rows.kind == "pos"], rows[rows.kind == "vel"]
    assert float(pos.set_index("channel").ratio["n"]) == pytest.approx(r.ratio["n"] + k, abs=0.2)
    assert pos.accepted.all() and (pos.weight < 1).all() and (pos.weight > 0.5).all()
    d2 = chi2.ppf(GATE, 3) / pos.weight.iloc[0] ** 2
    assert chi2.ppf(GATE, 3) < d2 < chi2.ppf(FilterOptions().reject_prob, 3)
    assert (vel.weight == 1).all()
    # the b5cff46 gate would have dropped it
    old = navigate("loose", tr, _with_offset(s, 30.0, 30.5, off), AC,
                   options=FilterOptions(robust="none"))
    assert not old.innovations.query("t_s == 30.0 and kind == 'pos'").accepted.any()


def test_a_run_of_rejections_inflates_within_three_epochs():
    """A persistent 300 m jump of the fixes from t = 30 s (beyond the gross gate): the
    position rows of 30, 31 and 32 s are rejected, the third rejection widens the position
    covariance, and from 33 s the fixes are taken again."""
    tr, s = _level()
    res = navigate("loose", tr, _with_offset(s, 30.0, 1e9, 300.0), AC)
    pos = res.innovations[res.innovations.kind == "pos"].groupby("t_s")
    acc, infl = pos.accepted.any(), pos.inflated.any()
    assert not acc.loc[30.0:32.0].any() and acc.loc[33.0:].all()
    assert list(infl[infl].index) == [32.0]
    assert res.info["divergence"]["inflations"] == 1
