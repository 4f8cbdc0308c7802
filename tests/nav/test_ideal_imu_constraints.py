"""A zero-noise IMU with the stationary updates and the NHC on: every filter scheme and
init mode runs without a numerical failure (the detector's noise floors, the ZARU's
sigma and the derived ZUPT noise stay positive for a sensor whose spec says 0)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from harness.config import load_aircraft
from harness.nav import constraints as cons
from harness.nav.constraints import ConstraintOptions
from harness.nav.coupling import COUPLINGS
from harness.nav.filter import FilterOptions
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors, receiver_config
from harness.sensors.gnss_config import GnssConfig
from harness.sensors.presets import load_imu_spec

sys.path.insert(0, str(Path(__file__).parent))
import reference_outputs as ref  # noqa: E402
from car_truth import car_truth  # noqa: E402
from test_constraints import CAR  # noqa: E402

AC = load_aircraft("c172x")
ON = ConstraintOptions(stationary=True)


def test_ideal_spec_gives_positive_detector_noise():
    s_f, s_w = cons.window_noise(load_imu_spec("ideal"), 0.01)
    assert s_f > 0 and s_w > 0
    assert np.isfinite(cons.rest_threshold(100, 1e-3))


@pytest.mark.parametrize("scheme", [n for n, k in COUPLINGS.items() if k.filtered])
@pytest.mark.parametrize("init", ["truth", "gnss", "ground"])
def test_ideal_imu_with_stationary_updates(scheme, init):
    profile = "ground" if init == "ground" else "level_short"
    tr = ref._truth(profile)
    s = emulate_sensors(tr, AC, "ideal", receiver_config(scheme, GnssConfig()), 1, 100.0)
    opts = FilterOptions(align_s=75.0 if init == "ground" else 0.0, constraints=ON)
    res = navigate(scheme, tr, s, AC, init=init, options=opts)
    assert res.info["divergence"]["non_pd_events"] == 0
    assert np.isfinite(res.sigma.to_numpy()).all()
    assert np.isfinite(res.nav_smoothed[["lat_rad", "lon_rad", "alt_m"]].to_numpy()).all()


def test_ideal_imu_car_with_stop_and_nhc():
    """The car stops mid-run: with a perfect IMU the detector fires (T = 0 at rest), the
    ZUPT / ZARU / NHC rows are applied and P stays positive definite."""
    tr = car_truth(120.0, 100.0)
    s = emulate_sensors(tr, CAR, "ideal", GnssConfig(), 1, 100.0)
    res = navigate("loose", tr, s, CAR, init="truth", options=FilterOptions(constraints=ON))
    kinds = set(res.innovations.kind.astype(str))
    assert {"zupt_rest", "zaru", "nhc"} <= kinds
    assert res.info["divergence"]["non_pd_events"] == 0
    assert np.isfinite(res.nav_smoothed[["lat_rad", "lon_rad"]].to_numpy()).all()
