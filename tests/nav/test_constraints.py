"""Stationary detector, ZUPT / ZARU at rest and the non-holonomic constraint
(harness.nav.constraints) on closed-form truths: a car that stops mid-run, a body at rest,
and a JSBSim level flight (the constraints must stay off in flight)."""
from __future__ import annotations

import math
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom

from analysis.scoring import nav_errors
from harness import conventions as c
from harness.config import load_aircraft
from harness.flight.analytic import stationary_truth
from harness.nav import constraints as cons
from harness.nav.constraints import ConstraintOptions
from harness.nav.filter import FilterOptions
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import GnssConfig
from harness.sensors.imu import emulate_imu
from harness.sensors.presets import load_imu_spec
from harness.sensors.streams import sensor_rngs
from harness.vehicle import Vehicle, load_vehicle

sys.path.insert(0, str(Path(__file__).parent))
from car_truth import car_truth  # noqa: E402

STOP = (60.0, 90.0)
OUTAGE = (100.0, 30.0)  # GNSS outage while driving S-turns after the stop
CAR = Vehicle("car", "car", "", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), nhc_sigma_m_s=0.05,
              wheel_contact_b_m=(0.0, 0.0, 0.5))


@lru_cache(maxsize=None)
def _car():
    return car_truth(150.0, 100.0, STOP)


@lru_cache(maxsize=None)
def _car_run(seed: int, stationary: bool, nhc: bool):
    tr = _car()
    s = emulate_sensors(tr, CAR, "tactical", GnssConfig(outages=(OUTAGE,)), seed, 100.0)
    opts = FilterOptions(constraints=ConstraintOptions(stationary=stationary, nhc=nhc))
    return navigate("loose", tr, s, CAR, init="truth", options=opts)


def _windows(imu, n):
    """Non-overlapping windows of n samples: (f, w) interval means, (k, n, 3) each."""
    dt = np.diff(imu.index.to_numpy(float))[:, None]
    f = c.vec(imu, c.DV_COLS)[1:] / dt
    w = c.vec(imu, c.DTHETA_COLS)[1:] / dt
    k = len(f) // n
    return f[:k * n].reshape(k, n, 3), w[:k * n].reshape(k, n, 3)


@pytest.mark.parametrize("cls", ["tactical", "automotive"])
def test_detector_false_alarm_rate_at_rest_matches_its_chi_square(cls):
    """At rest, the fraction of 1 s windows declared moving is p_fa: with p_fa = 0.05 and
    600 independent windows the count is Binomial(600, 0.05); the test accepts its
    central 99.9% (so a correct detector fails it once in a thousand seeds)."""
    spec = load_imu_spec(cls)
    tr = stationary_truth(math.radians(45.0), 0.0, 300.0, 600.0, 100.0)
    imu, _ = emulate_imu(tr, spec, sensor_rngs(4)["imu"], rate_hz=100.0)
    n, p_fa = 100, 0.05
    s_f, s_w = cons.window_noise(spec, 0.01)
    thr = cons.rest_threshold(n, p_fa)
    F, W = _windows(imu, n)
    moving = sum(cons.rest_statistic(f, w, s_f, s_w) > thr for f, w in zip(F, W))
    lo, hi = binom.ppf(0.0005, len(F), p_fa), binom.ppf(0.9995, len(F), p_fa)
    assert lo <= moving <= hi, (moving, lo, hi)


def test_detector_never_declares_the_moving_car_at_rest():
    """Driving S-turns (yaw rate 0.15 rad/s peak): the IMU variance test alone (no
    velocity check) finds no window at rest; with p_fa = 1e-3 the threshold is 1.18x the
    statistic's mean at rest, while turning raises it by orders of magnitude."""
    spec = load_imu_spec("tactical")
    tr = _car()
    imu, _ = emulate_imu(tr[(tr.index >= 15.0) & (tr.index < 50.0)], spec,
                         sensor_rngs(2)["imu"], rate_hz=100.0)
    s_f, s_w = cons.window_noise(spec, 0.01)
    thr = cons.rest_threshold(100, 1e-3)
    F, W = _windows(imu, 100)
    assert not any(cons.rest_statistic(f, w, s_f, s_w) <= thr for f, w in zip(F, W))


@pytest.mark.parametrize("seed", [1, 2])
def test_stop_mid_run_triggers_zupt_and_zaru_only_while_stopped(seed):
    res = _car_run(seed, True, False)
    inn = res.innovations
    for kind in ("zupt_rest", "zaru"):
        t = inn.t_s[inn.kind == kind].to_numpy()
        # a 1 s window is at rest from STOP[0] + 1 s; the car drives off at STOP[1] (its
        # speed is below 1 mm/s for the first 0.1 s of the smooth start)
        assert t.min() >= STOP[0] + 1.0 - 1e-9 and t.max() <= STOP[1] + 0.1, (kind, t)
        # at most one update per window: 29 windows fit, p_fa = 1e-3 misses at most one
        assert len(t) // 3 >= 28, (kind, len(t))
    counts = res.info["filter"]["constraints"]
    assert counts["zupt_rest"] == int((inn.kind == "zupt_rest").sum())
    assert counts["zaru"] == int((inn.kind == "zaru").sum())
    # at rest the ZUPT holds the velocity: error below 3 x the ZUPT sigma (1 cm/s)
    e = nav_errors(res.nav, _car())
    rest = e[(e.index > STOP[0] + 5.0) & (e.index < STOP[1])]
    assert float(np.max(np.hypot(rest.vn_m_s, rest.ve_m_s))) < 0.03


def test_nhc_reduces_the_velocity_error_in_an_outage():
    """30 s GNSS outage while turning, tactical IMU: the lateral and vertical velocity
    the NHC pins (sigma 5 cm/s) bound the drift, which grows as g psi t and b t without
    it; over two seeds the horizontal velocity RMS in the outage must drop at least
    by half (measured: 0.11 -> 0.034 m/s, 0.10 -> 0.047 m/s) and the NHC rows appear."""
    for seed in (1, 2):
        errs = []
        for nhc in (False, True):
            res = _car_run(seed, False, nhc)
            e = nav_errors(res.nav, _car())
            out = e[(e.index >= OUTAGE[0]) & (e.index < sum(OUTAGE))]
            errs.append(float(np.sqrt(np.mean(out.vn_m_s**2 + out.ve_m_s**2))))
            n_rows = int((res.innovations.kind == "nhc").sum())
            assert (n_rows > 0) == nhc and res.info["filter"]["constraints"]["nhc"] == n_rows
        assert errs[1] < 0.5 * errs[0], (seed, errs)


def test_constraints_stay_off_for_an_aircraft_in_flight():
    """Smooth level flight looks like rest to the IMU variance test; the velocity check
    (the GNSS velocity must be consistent with zero) keeps the stationary updates off,
    and an aircraft has no NHC."""
    sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
    from flight_cache import flown

    ac = load_aircraft("c172x")
    tr = flown("level_short", "c172x").truth
    s = emulate_sensors(tr, ac, "tactical", GnssConfig(), 1, 100.0)
    opts = FilterOptions(constraints=ConstraintOptions(stationary=True))
    res = navigate("loose", tr, s, ac, init="truth", options=opts)
    kinds = set(res.innovations.kind.astype(str))
    assert not kinds & set(cons.KINDS), kinds
    counts = res.info["filter"]["constraints"]
    assert counts["zupt_rest"] == counts["zaru"] == counts["nhc"] == 0


def test_vehicle_toml_constraints_table(tmp_path):
    p = tmp_path / "car.toml"
    p.write_text('name = "car"\nkind = "car"\n[sensors]\ngnss_antenna_b_m = [0, 0, -1]\n'
                 "[constraints]\nnhc_sigma_m_s = 0.1\nwheel_contact_b_m = [-1.2, 0, 0.4]\n")
    v = load_vehicle(str(p))
    assert v.nhc_sigma_m_s == pytest.approx(0.1) and v.wheel_contact_b_m == (-1.2, 0.0, 0.4)
    p.write_text('name = "walker"\nkind = "handheld"\n[constraints]\nnhc_sigma_m_s = 0.1\n')
    with pytest.raises(ValueError, match=r"constraints.*kind car.*'handheld'"):
        load_vehicle(str(p))
    p.write_text('name = "car"\nkind = "car"\n[constraints]\nnhc_sigma_m_s = -1\n')
    with pytest.raises(ValueError, match="nhc_sigma"):
        load_vehicle(str(p))


def test_bad_constraint_options_name_the_field():
    with pytest.raises(ValueError, match="false_alarm_prob"):
        ConstraintOptions(stationary=True, false_alarm_prob=1.5).check()


def test_detector_on_the_walk_0827_recording():
    """Real data (handheld u-blox + MEMS logger, shared/data/walk_0827), the IMU's
    datasheet noise (icm20602 preset): the logger lies still for the first second and
    from about 116 s to 128 s (then it is picked up), and is carried in tight turns in
    between. The variance
    test finds the first window at rest and no window at rest while walking (10-110 s),
    where the statistic exceeds its 1e-3 threshold by orders of magnitude."""
    sys.path.insert(0, str(Path(__file__).parents[1] / "importers"))
    from importer_data import WALK, need

    from harness.importers import ImportOptions, load_log

    log = load_log([need(WALK)], "auto",
                   ImportOptions(vehicle=load_vehicle("handheld_walk_0827")))
    spec = load_imu_spec("icm20602")
    t = log.imu.index.to_numpy(float)
    dt = float(np.median(np.diff(t)))
    n = int(round(1.0 / dt))
    s_f, s_w = cons.window_noise(spec, dt)
    thr = cons.rest_threshold(n, 1e-3)
    F, W = _windows(log.imu, n)
    rest = np.array([cons.rest_statistic(f, w, s_f, s_w) <= thr for f, w in zip(F, W)])
    t_w = t[1:len(rest) * n + 1:n] - t[0]
    assert rest[0]
    walking = (t_w > 10.0) & (t_w < 110.0)
    assert walking.sum() > 80 and not rest[walking].any()
    assert rest[(t_w > 117.0) & (t_w < 127.0)].all()


def test_cli_flag_turns_the_stationary_updates_on():
    from harness import cli

    parser = cli.build_parser()
    on = parser.parse_args(["fly", "level_short", "--scheme", "loose", "--stationary-updates"])
    off = parser.parse_args(["fly", "level_short", "--scheme", "loose"])
    assert cli._filter_options(on).constraints.stationary
    assert not cli._filter_options(off).constraints.stationary
