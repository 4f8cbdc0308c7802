"""Fine alignment in the filter on the runway (ZUPT + GNSS), then take-off.

ground_align_takeoff: 300 s parked, then take-off and climb. The aircraft class
gyrocompasses (coarse, then the filter refines with zero-velocity updates); tactical and
automotive cannot and take the heading from the GNSS track once rolling, then converge
in motion."""
from __future__ import annotations

import math
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from analysis.scoring import nav_errors
from harness.config import load_aircraft
from harness.nav.filter import FilterOptions
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import GnssConfig

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402

AC = load_aircraft("c172x")
OPTS = FilterOptions(align_s=300.0)


def truth():
    return flown("ground_align_takeoff", "c172x").truth


@lru_cache(maxsize=None)
def aligned(imu: str, seed: int):
    s = emulate_sensors(truth(), AC, imu, GnssConfig(), seed, 100.0)
    res = navigate("loose", truth(), s, AC, init="ground", options=OPTS)
    return res, nav_errors(res.nav, truth())


def _at(df, t):
    return df.iloc[min(np.searchsorted(df.index, t), len(df) - 1)]


@pytest.mark.parametrize("seed", [1, 2])
def test_aircraft_class_gyrocompasses_on_the_runway(seed):
    res, e = aligned("aircraft", seed)
    assert res.info["alignment"]["gyrocompassed"]
    assert not res.info["filter"]["heading_resets"]
    for t in (100.0, 299.0):  # parked: heading within 3 sigma; at the end sigma ~0.1 deg
        # (at 100 s the coarse sigma still holds the rocking allowance, ~0.2 deg: the
        # accelerometers resolve a tilt rate over the 50 s coarse window only to
        # VRW sqrt(12 / T^3) / g, which reads as an east rate; alignment.coarse_align)
        yaw, sig = _at(e, t).psi_d_rad, _at(res.sigma, t).sigma_psi_d_rad
        assert abs(yaw) < 3 * sig and sig < math.radians(0.15 if t > 200 else 0.3), (t, yaw, sig)
        assert math.hypot(_at(e, t).vn_m_s, _at(e, t).ve_m_s) < 0.02  # ZUPT
    end = e.index[-1]
    assert abs(_at(e, end).psi_d_rad) < math.radians(0.05)
    assert not res.info["divergence"]["diverged"]


#: Tactical used to fail the consistency check (seed 2, 360 s: -0.44 / 0.12 deg, 3.7 sigma),
#: open through two investigations (ablation: mostly the gyro g-sensitivity, but not
#: directly). The path: the heading reset re-opened the tilt as exactly -b_a / g (the
#: levelling relation, plus 1e-8 rad^2), i.e. it claimed the cross-track specific-force
#: error g psi_h + b_a_h was known to 0.001 m/s^2. It was not (the bias and tilt the
#: standing filter learned with its wrong heading, a 0.07 deg roll against 0.01 m/s^2 of
#: bias). On the take-off roll that residual is confounded with the heading through the
#: along-track acceleration (cross-track error rate = residual - a psi_D), and after
#: lift-off a falls from 1.3 to 0.3 m/s^2, so the residual maps into the heading with
#: gain 1/a while the sigma kept shrinking. The reset now keeps the levelling's residual
#: (the tilt's covariance conditioned on the bias, filter._heading_reset): seed 2 at
#: 360 s -0.39 / 0.137 deg (2.8 sigma).


def no_information_heading_sigma(spec, sigma_reset_rad: float, T_s: float) -> float:
    """The heading sigma T_s after the reset if the filter had learned nothing since: the
    reset's sigma, the z gyro's bias integrated, sigma_b T, and its ARW, ARW^2 T. Before
    the reset (a class that cannot gyrocompass) nothing measures the z gyro's bias, so
    sigma_b is its prior: the turn-on bias and, at rest, the g-sensitivity's bias
    G_g g (per axis sigma_G |g|: the emulator draws G_g element-wise, and the filter's spec
    margin, error_model.UnmodelledTracker, adds it at the first epoch), plus the in-run
    walk over the alignment's 300 s."""
    from harness.sensors.presets import bias_model

    g = 9.80665
    sb2 = (spec.gyro_bias_rad_s**2 + (spec.gyro_g_sensitivity_rad_s_per_m_s2 * g) ** 2
           + bias_model(spec, "gyro").rw_psd * OPTS.align_s)
    return math.sqrt(sigma_reset_rad**2 + sb2 * T_s**2 + spec.arw_rad_s_rt_hz**2 * T_s)


@pytest.mark.parametrize("imu, tol_deg", [("tactical", 0.5), ("automotive", None)])
def test_other_classes_take_the_heading_from_the_gnss_track(imu, tol_deg):
    """Consistent: the heading error within 3.5 of the filter's own sigma (4 checks per
    class at a family-wise false alarm of 2e-3). Accurate: tactical's sigma within 0.5 deg
    (the roll's acceleration makes its heading observable); automotive's below the
    no-information bound (no_information_heading_sigma), i.e. the roll and the climb
    taught the filter its heading. Automotive's former fixed 3 deg goal predated the
    g-sensitivity margin: its z gyro's bias at rest is sigma_G g = 100 deg/h beside a
    20.6 deg/h turn-on bias (both in the emulated sensor), and the heading drifts with it
    in the climb (seed 1: +8.7 / 3.16 deg at the end, 2.75 sigma; the bound there is
    7.6 deg; gain7, which left the g-sensitivity out, claimed 2.23 deg)."""
    from harness.sensors.presets import load_imu_spec

    spec = load_imu_spec(imu)
    for seed in (1, 2):
        res, e = aligned(imu, seed)
        assert not res.info["alignment"]["gyrocompassed"]
        resets = res.info["filter"]["heading_resets"]
        assert len(resets) == 1 and 300.0 < resets[0]["t_s"] < 320.0
        t_r = resets[0]["t_s"]
        # the reset's sigma (filter._heading_reset: the track's 0.1 m/s / speed and a 2 deg
        # allowance), at most its value at the reset's speed threshold
        sig_r = math.hypot(0.1 / OPTS.heading_reset_speed_m_s, math.radians(2.0))
        for t in (360.0, float(e.index[-1])):  # after take-off, in the climb
            yaw, sig = _at(e, t).psi_d_rad, _at(res.sigma, t).sigma_psi_d_rad
            bound = (math.radians(tol_deg) if tol_deg is not None else
                     no_information_heading_sigma(spec, sig_r, t - t_r))
            assert abs(yaw) < 3.5 * sig and sig < bound, (seed, t, yaw, sig, bound)


def test_ground_init_needs_the_stationary_time():
    s = emulate_sensors(truth(), AC, "tactical", GnssConfig(), 1, 100.0)
    with pytest.raises(ValueError, match="align"):
        navigate("loose", truth(), s, AC, init="ground", options=FilterOptions())
    with pytest.raises(ValueError, match="filter scheme"):
        navigate("free", truth(), s, AC, init="ground")
