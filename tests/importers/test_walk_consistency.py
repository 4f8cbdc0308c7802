"""Consistency on real data (issue 12, item 7): walk_0827 through the importer.

The .pos "RTK reference" is the receiver's own NAV-PVT solution (the fixes sit on it to
1 mm), so the checks are the ones that still mean something:
  - position+velocity NEES of the navigation against the reference with the filter's
    covariance plus the reference's own sigmas, e^T (P + R_ref)^-1 e, per degree of
    freedom (metrics.json consistency.nees_norm) within [0.5, 2];
  - the innovation sigma ratios of the fix stream (RMS of innovation / predicted sigma) per
    kind (NED pooled) and per channel within [0.7, 1.4] (measured: NEES/6 0.90; pos
    1.02 / 1.39 / 1.37, vel 0.86 / 1.14 / 1.27 n/e/d).
What made it inconsistent (NEES/6 2.0, innovations 1.7-1.9x): the NAV-PVT velocity is the
mean over the 0.25 s measurement interval (valid 0.125 s before the fix time, found in
the data: the innovations' optimum), and the automotive class is not the logger's IMU
(an ICM-20602-class part: its datasheet noise matches the data author's figures). Both are
fixed at the cause (harness.nav.coupling.loose vel_window_s, `--imu icm20602`); the bands
are the issue's. The heading: a handheld logger does not point along its course (the walk
starts ~95 deg off the first course), so `harness process` takes the heading from matching
velocity changes (FilterOptions.heading_reset_mode "velocity_match") and applies the
stationary updates (ZARU in the alignment: the vertical gyro bias); that brought pos_e
from 1.44 to 1.31 (docs/real_data.md).
"""
from __future__ import annotations

import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from importer_data import REPO, WALK, need  # noqa: E402

VEHICLE = REPO / "vehicles" / "handheld_walk_0827.toml"


@lru_cache(maxsize=None)
def walk(imu: str, window: bool = True):
    """process_log on walk_0827 exactly as `harness process DIR --vehicle
    vehicles/handheld_walk_0827.toml --reference DIR/gnss_1730_sf.pos --imu IMU` runs it
    (loose, init ground; the vehicle's kind "handheld" selects the velocity-matching heading
    reset and the stationary updates in process_cli.filter_options; the reference velocity
    is re-timed inside process_log). The CLI gives the same innovations row for row
    (checked: ratios identical to 1e-12)."""
    from harness import process_cli as pc
    from harness.importers import ImportOptions, load_log
    from harness.sensors.presets import load_imu_spec
    from harness.vehicle import load_vehicle

    need(WALK)
    vehicle = load_vehicle(str(VEHICLE))
    log = load_log([str(WALK)], "auto", ImportOptions(vehicle=vehicle))
    ref = pc.load_reference(WALK / "gnss_1730_sf.pos", log)
    if not window:  # the instantaneous-velocity model of before (the test's control)
        log = _instantaneous(log)
    run = pc.process_log(log, vehicle, load_imu_spec(imu), "loose", "ground", (), ref, "ref")
    return run["metrics"], run["run"].result.innovations


def _instantaneous(log):
    import dataclasses

    src = dict(log.source)
    src["fixes"] = "NAV-PVT, velocity taken as instantaneous"
    return dataclasses.replace(log, source=src)


def _ratios(inn) -> dict:
    out = {}
    for kind in ("pos", "vel"):
        for ch in "ned":
            r = inn[(inn.kind == kind) & (inn.channel == ch)].ratio.to_numpy()
            out[f"{kind}_{ch}"] = float(np.sqrt(np.mean(r**2)))
    return out


def test_walk_nees_and_innovations_within_their_bands():
    m, inn = walk("icm20602")
    nees = m["consistency"]["nees_norm"]
    ratios = _ratios(inn)
    print(f"walk_0827 icm20602: NEES/6 {nees:.2f}, innovation ratios "
          + ", ".join(f"{k} {v:.2f}" for k, v in ratios.items()))
    assert 0.5 <= nees <= 2.0, m["consistency"]
    for kind in ("pos", "vel"):
        r = inn[inn.kind == kind].ratio.to_numpy()
        assert 0.7 <= np.sqrt(np.mean(r**2)) <= 1.4, (kind, ratios)
    assert all(0.7 <= v <= 1.4 for k, v in ratios.items() if k[-1] in "ne"), ratios


def test_walk_vertical_innovations_within_the_band():
    """The vertical channels: NAV-PVT's one speed accuracy sAcc split like the position
    (hAcc, vAcc: the same satellite geometry; harness.importers.ubx) rather than
    isotropically (that left vel_d at 1.47 and, through the velocity weights, pos_d 1.43);
    and the fix velocity, a mean over the 0.25 s measurement interval, compared with the
    INS's own mean over that window rather than its value at mid-window (the walker's
    2.2 Hz vertical bounce: a window mean keeps sinc(pi 2.2 0.25) = 0.57 of it, the
    mid-window value all of it; that left vel_d 1.45, pos_d 1.39; now 1.27 / 1.37)."""
    _, inn = walk("icm20602")
    ratios = _ratios(inn)
    assert 0.7 <= ratios["pos_d"] <= 1.4 and 0.7 <= ratios["vel_d"] <= 1.4, ratios


def test_the_velocity_window_is_what_the_data_says():
    """Control: the same run with the velocity taken as instantaneous has the position
    innovations far outside the band (the old 1.9x): the window is the cause, not noise."""
    m_old, inn_old = walk("icm20602", window=False)
    m_new, inn_new = walk("icm20602")
    old, new = _ratios(inn_old), _ratios(inn_new)
    assert max(old["pos_n"], old["pos_e"]) > 1.6, old
    assert max(new["pos_n"], new["pos_e"]) < 1.4, new
    assert m_new["gnss"]["rejected"] < m_old["gnss"]["rejected"]


@pytest.mark.xfail(strict=True, reason="the automotive class (ARW 2 deg/rt-h, turn-on gyro "
                   "bias 0.006 deg/s) is not the walk logger's consumer MEMS: NEES/6 1.31, "
                   "innovation ratios pos 1.30/1.97/1.33, vel 1.28/1.86/1.28 (n/e/d)")
def test_walk_with_the_automotive_class_is_consistent():
    m, inn = walk("automotive")
    assert all(0.7 <= v <= 1.4 for v in _ratios(inn).values())


def test_adaptive_on_the_walk_is_bounded_and_logged():
    """--adaptive on real data: every row carries its factors, within the bounds; the
    summary is in the metrics (docs/real_data.md has the numbers)."""
    from harness import process_cli as pc
    from harness.importers import ImportOptions, load_log
    from harness.nav.adaptive import AdaptiveOptions
    from harness.sensors.presets import load_imu_spec
    from harness.vehicle import load_vehicle

    need(WALK)
    vehicle = load_vehicle(str(VEHICLE))
    log = load_log([str(WALK)], "auto", ImportOptions(vehicle=vehicle))
    ref = pc.load_reference(WALK / "gnss_1730_sf.pos", log)
    ad = AdaptiveOptions()
    run = pc.process_log(log, vehicle, load_imu_spec("icm20602"), "loose", "ground", (), ref,
                         "ref", adaptive=ad)
    inn, m = run["run"].result.innovations, run["metrics"]
    assert inn.r_factor.between(ad.r_min, ad.r_max).all()
    assert inn.q_factor.between(ad.q_min, ad.q_max).all()
    assert set(m["adaptive"]["r_factor"]) == {"pos", "vel"}


def test_adaptive_on_the_walk_is_consistent():
    """Measured NEES/6 1.06 (was 2.79: the velocity-matching heading, fitted without the
    tilt's gravity leak, took a wrong heading with a 4 deg sigma, and the adaptive run's
    different updates before the heading reset made it take a worse one; with the tilt
    term in the fit alone 1.28)."""
    from harness import process_cli as pc
    from harness.importers import ImportOptions, load_log
    from harness.nav.adaptive import AdaptiveOptions
    from harness.sensors.presets import load_imu_spec
    from harness.vehicle import load_vehicle

    need(WALK)
    vehicle = load_vehicle(str(VEHICLE))
    log = load_log([str(WALK)], "auto", ImportOptions(vehicle=vehicle))
    ref = pc.load_reference(WALK / "gnss_1730_sf.pos", log)
    run = pc.process_log(log, vehicle, load_imu_spec("icm20602"), "loose", "ground", (), ref,
                         "ref", adaptive=AdaptiveOptions())
    m = run["metrics"]
    assert 0.5 <= m["consistency"]["nees_norm"] <= 2.0, m["consistency"]
