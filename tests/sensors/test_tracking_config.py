"""The one range validator (harness/field_ranges.py on harness.units.check_range) behind
GnssConfig, TrackingConfig and DeepConfig: every bad value names the class and field (and
the file and table when read from TOML), the value in its unit and the allowed range."""
from __future__ import annotations

import math

import pytest

from harness.field_ranges import unit_of
from harness.nav.coupling.deep_track import DeepConfig
from harness.sensors.gnss_config import GnssConfig, gnss_config_from_table
from harness.sensors.tracking_config import TrackingConfig

CASES = [
    (GnssConfig, {"rate_hz": 30.0}, "GnssConfig.rate_hz = 30 Hz", "1 to 20 Hz"),
    (GnssConfig, {"jamming_q": 5.0}, "GnssConfig.jamming_q = 5 ", "0.5 to 3 (the spectral"),
    (GnssConfig, {"elevation_mask_rad": 3.0}, "elevation_mask_rad = 3 rad",
     "-1.5708 to 1.5708 rad"),
    (GnssConfig, {"corr_time_s": 0.0}, "GnssConfig.corr_time_s = 0 s", "> 0 s"),
    (GnssConfig, {"sise_radial_sigma_m": -1.0}, "sise_radial_sigma_m = -1 m", ">= 0 m"),
    (GnssConfig, {"iono_residual_fraction": math.nan}, "iono_residual_fraction = nan", ">= 0"),
    (TrackingConfig, {"t_int_s": 0.05}, "TrackingConfig.t_int_s = 0.05 s", "0.001 to 0.02 s"),
    (TrackingConfig, {"pll_bn_hz": 0.0}, "TrackingConfig.pll_bn_hz = 0 Hz", "> 0 Hz"),
    (TrackingConfig, {"n_channels": 0}, "TrackingConfig.n_channels = 0 ", ">= 1"),
    (TrackingConfig, {"osc_h0_short": math.inf}, "osc_h0_short = inf", "any finite number"),
    (DeepConfig, {"cn0_min_db_hz": 60.0}, "DeepConfig.cn0_min_db_hz = 60 dB-Hz",
     "0 to 45 dB-Hz"),
    (DeepConfig, {"reacq_interval_s": 0.0}, "DeepConfig.reacq_interval_s = 0 s", "> 0 s"),
    (DeepConfig, {"pr_floor_m": -0.1}, "DeepConfig.pr_floor_m = -0.1 m", ">= 0 m"),
]


@pytest.mark.parametrize("cls, kwargs, named, allowed", CASES)
def test_out_of_range_names_field_value_unit_and_range(cls, kwargs, named, allowed):
    with pytest.raises(ValueError) as exc:
        cls(**kwargs)
    msg = str(exc.value)
    assert named in msg and "is out of range; allowed: " + allowed in msg, msg
    assert "\n" not in msg


def test_bounds_are_inclusive_and_defaults_valid():
    for cls in (GnssConfig, TrackingConfig, DeepConfig):
        cls()
    TrackingConfig(t_int_s=0.001)
    TrackingConfig(t_int_s=0.020)
    GnssConfig(rate_hz=1.0)
    GnssConfig(rate_hz=20.0)
    DeepConfig(cn0_min_db_hz=0.0, pr_floor_m=0.0, rr_floor_m_s=0.0)


def test_toml_errors_name_the_file_and_table():
    with pytest.raises(ValueError, match=r"^p\.toml \[gnss\]: GnssConfig\.rate_hz = 50 Hz is "
                                         r"out of range; allowed: 1 to 20 Hz$"):
        gnss_config_from_table({"rate_hz": 50.0}, "p.toml [gnss]")
    with pytest.raises(ValueError, match=r"p\.toml \[gnss\]: GnssConfig\.jamming_q"):
        gnss_config_from_table({"jamming_q": 0.1}, "p.toml [gnss]")


def test_the_other_checks_keep_their_messages():
    with pytest.raises(ValueError, match="TrackingConfig.pll_order = 4: expected 2 or 3"):
        TrackingConfig(pll_order=4)
    with pytest.raises(ValueError, match="loop bandwidth x T too large"):
        TrackingConfig(pll_bn_hz=25.0)
    with pytest.raises(ValueError, match="GnssConfig.model"):
        GnssConfig(model="magic")


def test_units_from_the_field_names():
    assert [unit_of(n) for n in ("rate_hz", "t_int_s", "cn0_min_db_hz", "rr_floor_m_s",
                                 "pr_floor_m", "elevation_mask_rad", "spacing_chips",
                                 "tropo_pressure_sigma_hpa", "n_channels")] == [
        "Hz", "s", "dB-Hz", "m/s", "m", "rad", "chips", "hPa", ""]
