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


#: With the spec-derived unmodelled margins (the default since issue 12) both classes fail at
#: this test's edges; measured (loose, heading error / sigma in deg at 360 s and at the end):
#: tactical seed 2: -0.44 / 0.12 (3.7 sigma) and -0.48 / 0.16; with the legacy gain7 noise
#: -0.30 / 0.10 (3.0 sigma) and -0.30 / 0.13: a heading offset fixed on the take-off roll
#: with a sigma 3-4x too small under both noise models (a likely cause, not verified: a
#: lateral accelerometer bias reads as heading on the roll, b_y / a_along ~ 0.03 / 2 rad,
#: while the levelling ties that bias to the tilt); automotive seed 1 at the end: +8.99 / 3.21 (2.8 sigma, consistent, but the sigma
#: above the 3 deg goal; gain7: +4.21 / 2.23). Open, issue 12.
_HEADING_GAP = pytest.mark.xfail(strict=True, reason="heading after the GNSS-track reset on "
                                 "the take-off roll: tactical 3.7 sigma (seed 2, 360 s), "
                                 "automotive sigma 3.2 deg > 3 deg (seed 1, end); open, issue 12")


@pytest.mark.parametrize("imu, tol_deg", [pytest.param("tactical", 0.5, marks=_HEADING_GAP),
                                          pytest.param("automotive", 3.0, marks=_HEADING_GAP)])
def test_other_classes_take_the_heading_from_the_gnss_track(imu, tol_deg):
    for seed in (1, 2):
        res, e = aligned(imu, seed)
        assert not res.info["alignment"]["gyrocompassed"]
        resets = res.info["filter"]["heading_resets"]
        assert len(resets) == 1 and 300.0 < resets[0]["t_s"] < 320.0
        for t in (360.0, float(e.index[-1])):  # after take-off, in the climb
            yaw, sig = _at(e, t).psi_d_rad, _at(res.sigma, t).sigma_psi_d_rad
            # consistent: within the filter's own sigma (3.5 sigma: 4 checks per class at a
            # family-wise false alarm of 2e-3); accurate: that sigma within the class's goal
            assert abs(yaw) < 3.5 * sig and sig < math.radians(tol_deg), (seed, t, yaw, sig)


def test_ground_init_needs_the_stationary_time():
    s = emulate_sensors(truth(), AC, "tactical", GnssConfig(), 1, 100.0)
    with pytest.raises(ValueError, match="align"):
        navigate("loose", truth(), s, AC, init="ground", options=FilterOptions())
    with pytest.raises(ValueError, match="filter scheme"):
        navigate("free", truth(), s, AC, init="ground")
